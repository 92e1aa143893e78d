"""Strict task priorities: a cascade of least-squares levels under hard constraints.

Levels are the tasks' priorities (0 is the highest). Level k solves, in v (size nv),

    minimise    ‖J_k v − ẋ*_k‖²_W  +  ‖s‖²_W          (equality tasks; slack s of its inequality rows)
    subject to  the hard constraints: bounds, G v ≤ h, A v = b (limits, contacts, support polygon),
                lo_k ≤ C_k v − s ≤ hi_k                (its inequality tasks),
                every level j < k kept at its optimum

(a cascade of QPs, Kanoun, Lamiraux & Wieber 2011). A level's optimum is unique in its
task space, so "kept at its optimum" is linear: the rows it achieved stay achieved,
``F_j v = F_j v*_j`` (its equality rows and its violated inequality rows), and its
inequality rows that hold keep holding, ``lo_j ≤ C_j v ≤ hi_j``. The achieved rows are
eliminated with the projector N onto their common null space, ``v = v* + N u``, so every
lower level sees only the freedom left, in a QP of fixed size nv.

Each level is solved by the first of these that applies:

1. the closed form: the minimum-norm least-squares step in that null space (the recursive
   task priority of Siciliano & Slotine 1991), when it meets every hard constraint and kept
   inequality — without active inequalities the cascade is that closed form, exactly;
2. a primal–dual active set on the bounds, warm-started with the bounds active at the
   previous control step: fix them, take the least-squares step in what is left, check the
   KKT conditions (levels with inequality rows skip it);
3. the level's QP on the backend (the rows fixed above eliminated), then polished into the
   exact optimum by active-set iterations on its KKT system, or by proximal iterations
   when that does not settle.

Bounds that a level needs (active with a positive multiplier) hold at every optimum of it
and are fixed for the levels below, which keeps those small and away from degenerate
vertices (more active bounds than freedom, as when a level saturates the velocity limits).

Regularisation: the last level adds ``damping · vᵀ M v`` (M the joint metric, identity by
default), as the weighted QP does, so that one level *is* the weighted QP. The levels above
are exact: their semi-definite QPs get a proximal term only, μ‖x − x_c‖² with the centre
moved to each solution (μ = 1e-6 relative), which converges to the exact optimum.

After integration, Gauss–Newton iterations within the limits bring the contacts and the
top level back to their predicted position-level outcome (see ``projection_iterations``).

Metric: with M = diag(m), the cascade runs in ṽ = M^{1/2} v (Jacobian columns scaled by
m^{-1/2}), where least norm is least M-norm (seed 003, eq. 74).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from ..constraints.base import Constraint
from ..tasks.base import Task
from ..tasks.inequality import InequalityTask
from .differential import StepResult, StepStatus
from . import qp as qp_module
from .qp import QProblem, make_backend

_FEASIBILITY_TOL = 1e-7   # accepted constraint violation of a closed-form step (units of v), clipped after
_SLACK_TOL = 1e-8         # an inequality row with a larger slack is violated at its optimum
_RANK_RCOND = 1e-9        # singular values below this fraction of the largest are null
_DAMPED_RCOND = 1e-10     # damping below this fraction of ‖B‖²: the SVD, not the damped Cholesky
_EIG_KEEP = 1e-8          # eigenvalues of B Bᵀ above this fraction of the largest are B's (σ ratio 1e-4)
_EIG_ROUNDOFF = 1e-14     # and below this one round-off; in between, the SVD decides
_GRAM_RCOND = 1e-6        # Cholesky pivots² below this fraction of the largest: ill-conditioned, use the SVD
_MU = 1e-6                # relative proximal weight of the level QPs (their Hessians are semi-definite)
_PROX_ITERATIONS = 20     # proximal iterations of a level QP, at most (they stop once x settles)
_QP_TOLERANCE = 1e-8      # primal tolerance of the level QPs, at the finest
_POLISH_ITERATIONS = 40   # active-set changes allowed when polishing a QP's answer
_POLISH_DRIFT = 1e-6      # how far a polished answer may leave its active rows (then clipped)
_PROJECTION_TOL = 1e-10   # position-level error (m, rad) left by the top-level projection
_DEGENERATE = 1e-10       # pivot² of N[A, A] below which the active bounds are dependent


@dataclass(frozen=True)
class LevelReport:
    """One priority level of a strict step.

    Attributes:
        priority: the tasks' priority (0 highest).
        tasks: names of its tasks.
        residual: ‖√W (J v − ẋ*)‖ of its equality tasks at the returned v.
        violation: ‖√W dist(C v, [lo, hi])‖ of its inequality rows at the returned v.
        method: ``closed_form``, ``active_set``, ``qp``, ``no_freedom`` (nothing left to move) or
            ``failed`` (the backend failed at this level or above; the levels above stand).
        free_dims: dimension of the null space left to it by the levels above.
        seconds: wall time spent on the level.
    """

    priority: int
    tasks: tuple[str, ...]
    residual: float
    violation: float
    method: str
    free_dims: int
    seconds: float


@dataclass
class HierarchicalStepResult(StepResult):
    """A StepResult with one LevelReport per priority level (``levels``)."""

    levels: tuple = ()


@dataclass
class _Level:
    priority: int
    equality: list[Task]
    inequality: list[InequalityTask]
    eq_rows: slice | np.ndarray
    ineq_rows: slice | np.ndarray

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.equality + self.inequality)


def _rows(index: list[int]) -> slice | np.ndarray:
    """A slice when the rows are contiguous (a view, no copy), else an index array."""
    if index and index == list(range(index[0], index[-1] + 1)):
        return slice(index[0], index[-1] + 1)
    return np.array(index, dtype=int)


def min_norm_step(B: np.ndarray, r: np.ndarray, damping: float = 0.0, scale: float = 0.0, rcond: float = _RANK_RCOND):
    """x = argmin ‖B x − r‖² + damping ‖x‖² of least norm, and K with KᵀK the projector on B's rows.

    Well-conditioned full row rank (the usual case): Cholesky of B Bᵀ (m x m),
    x = Bᵀ (B Bᵀ + damping I)⁻¹ r. Otherwise the SVD, with singular values below
    ``rcond · max(σ_max, scale)`` treated as zero: `scale` is the size of the rows before
    they were projected on a null space, so that rows the levels above already fixed
    (left as round-off) count for nothing. K is returned only without damping (None
    otherwise); it has rank(B) orthonormal rows.
    """
    m, n = B.shape
    if m == 0:
        return np.zeros(n), np.zeros((0, n))
    gram = B @ B.T
    if damping > 0:
        # (B Bᵀ + λI)⁻¹ amplifies the round-off left in B (rows projected on a null space) by
        # 1/λ: with a tiny λ, the SVD, which drops round-off directions, instead
        if damping >= _DAMPED_RCOND * max(gram.diagonal().max(), scale * scale):
            gram.flat[:: m + 1] += damping
            L, info = lapack.dpotrf(gram, lower=1, clean=1)
            if info == 0:
                return B.T @ lapack.dpotrs(L, r, lower=1)[0], None
    else:
        L, info = lapack.dpotrf(gram, lower=1, clean=1)
        if info == 0 and L.diagonal().min() ** 2 > _GRAM_RCOND * max(gram.diagonal().max(), scale * scale):
            Linv = lapack.dtrtri(L, lower=1)[0]
            K = Linv @ B
            return K.T @ (Linv @ r), K
    # Rank-deficient (a saturated level has more rows than freedom left): the eigenvalues of
    # B Bᵀ when they split cleanly into B's and round-off; the SVD of B when some lie between
    lam, U = lapack.dsyevd(B @ B.T, compute_v=1, lower=1)[:2]
    ref = max(lam[-1], scale * scale)
    keep = lam > _EIG_KEEP * ref
    if not ((lam > _EIG_ROUNDOFF * ref) & ~keep).any():
        U, S = U[:, keep], np.sqrt(lam[keep])
        if damping > 0:
            return B.T @ (U @ ((U.T @ r) / (lam[keep] + damping))), None
        K = (U / S).T @ B  # orthonormal rows (to ε / the kept σ_min²)
        return K.T @ ((U.T @ r) / S), K
    U, S, Vt = np.linalg.svd(B, full_matrices=False)
    keep = S > rcond * max(S[0], scale)  # directions of round-off are not directions of B
    U, S, Vt = U[:, keep], S[keep], Vt[keep]
    if damping > 0:
        return Vt.T @ (S / (S * S + damping) * (U.T @ r)), None
    return Vt.T @ ((U.T @ r) / S), Vt


def _step_in(Jh, eh, va, Na, damping, scale):
    """A level's least-norm least-squares step in the affine set va + range(Na): (v, K, gradient).

    v = va − Na va + B⁺(eh − Jh (va − Na va)) with B = Jh Na; K as in min_norm_step; the
    gradient g = Jhᵀ(Jh v − eh) + damping v of the level at v.
    """
    Nva = Na @ va
    x, K = min_norm_step(Jh @ Na, eh - Jh @ (va - Nva), damping, scale)
    v = va - Nva + x
    return v, K, (Jh @ v - eh) @ Jh + damping * v


class TaskHierarchy:
    """Solves DifferentialIK steps level by level (``hierarchy="strict"``), or as one weighted level.

    Built by DifferentialIK; uses its robot, its task stacking, its constraint evaluation and
    its integration, and adds the cascade and the top-level projection.

    Args:
        ik: the DifferentialIK.
        strict: one level per priority (True) or every task in one weighted level (False:
            the weighted QP, extended by inequality tasks).
        projection_iterations: Gauss–Newton iterations that bring the top level's equality
            tasks and the contacts back to the position-level outcome the velocity step
            predicted for them (their residual r + J v·dt), removing the O((v·dt)²) error of
            integrating v that otherwise shows as foot drift; 0 disables. Each iteration stays
            within the velocity and position limits.

    Attributes:
        active_set_iterations: guesses allowed to the active-set step of a level (8); 0 sends
            every level with an active constraint to the backend's QP.
    """

    def __init__(self, ik, strict: bool = True, projection_iterations: int = 2):
        self.ik = ik
        self.strict = strict
        self.projection_iterations = int(projection_iterations)
        offsets = np.cumsum([0] + [t.dim for t in ik.tasks])
        groups: dict[int, list[int]] = {}
        for i, t in enumerate(ik.tasks):
            groups.setdefault(t.priority if strict else 0, []).append(i)
        self.levels: list[_Level] = []
        for priority in sorted(groups):
            idx = groups[priority]
            eq = [i for i in idx if not isinstance(ik.tasks[i], InequalityTask)]
            ineq = [i for i in idx if isinstance(ik.tasks[i], InequalityTask)]
            rows = lambda ids: _rows([r for i in ids for r in range(offsets[i], offsets[i + 1])])
            self.levels.append(_Level(priority, [ik.tasks[i] for i in eq], [ik.tasks[i] for i in ineq], rows(eq), rows(ineq)))
        if not self.levels:  # no task: still find the least-norm v that meets the constraints
            self.levels.append(_Level(0, [], [], slice(0, 0), slice(0, 0)))
        self._contacts: list[Constraint] = [c for c in ik.constraints if hasattr(c, "task") and hasattr(c, "residual")]
        # Level QPs stop at a primal tolerance of 1e-8 at the finest: at the degenerate vertex of a
        # saturated level (more active bounds than free dimensions) DAQP reports feasible problems
        # infeasible below that.
        self.backend = ik.backend
        if ik.backend.tolerance < _QP_TOLERANCE and type(ik.backend).__module__ == qp_module.__name__:
            self.backend = make_backend(ik.backend.name, _QP_TOLERANCE)
        self._warm: dict[int, np.ndarray] = {}
        self._daqp = None
        self._active: dict[int, np.ndarray] = {}  # per level: bounds active at the previous step (+1/−1)
        self.active_set_iterations = 8

    # ------------------------------------------------------------------ one step
    def step(self, q: np.ndarray, dt: float) -> HierarchicalStepResult:
        ik, robot = self.ik, self.ik.robot
        robot.update(q)
        if ik.tasks:
            values, J, e, w = ik._stack_tasks(dt)
        else:
            values, J, e, w = {}, np.zeros((0, robot.nv)), np.zeros(0), np.zeros(0)
        lower, upper, G, h, A, b, relaxed = ik._evaluate_constraints(q, dt)
        v, status, reports, qp, backend_status = self.solve(J, e, w, values, dt, lower, upper, G, h, A, b)
        if relaxed and status == StepStatus.OK:
            status = StepStatus.RELAXED
        v = np.minimum(np.maximum(v, lower), upper)
        eager = {t.name: t.errors(robot, values[t.name]) for t in ik._robot_error_tasks}
        q_next = ik._integrate(q, v, dt)
        if self.strict and self.projection_iterations > 0:
            q_next = self._project(q_next, v, dt, lower, upper, values, G)
        ik.v_prev = v
        ik._warm = v
        return HierarchicalStepResult(q_next, v, status, values, qp, backend_status, ik._task_tuple, eager, tuple(reports))

    # ------------------------------------------------------------------ the cascade
    def solve(self, J, e, w, values, dt, lower, upper, G=None, h=None, A=None, b=None):
        """The cascade on stacked task rows (J, ẋ* = e, W = w) and hard constraints.

        Returns (v, status, level reports, last QP or None, backend status text).
        """
        ik = self.ik
        n = J.shape[1]
        scale = ik._metric_scale  # v = scale ⊙ ṽ: the cascade runs in ṽ, where least norm is least M-norm
        if scale is not None:
            J = J * scale
            lower, upper = lower / scale, upper / scale
            G = None if G is None else G * scale
            A = None if A is None else A * scale
        status, qp_last, backend_status = StepStatus.OK, None, ""
        # v = v0 + N u: N projects on the null space of the rows fixed so far (None: N = I)
        v0, N, free = np.zeros(n), None, n
        if A is not None and A.shape[0]:  # hard equalities (contacts) come first
            v0, K = min_norm_step(A, b)
            N, free = np.eye(n) - K.T @ K, n - K.shape[0]
            if np.abs(A @ v0 - b).max() > 1e-6:
                status = StepStatus.INFEASIBLE
        sw = np.sqrt(w)
        Jw, ew = J * sw[:, None], sw * e  # weighted rows: level k minimises ‖Jw v − ew‖² over its rows
        kept = ([], [], [])  # inequality rows that hold at their level's optimum: C, lo, hi
        ineq, methods, times, frees = {}, [], [], []
        failed = False
        last_k = len(self.levels) - 1
        for k, lvl in enumerate(self.levels):
            t0 = time.perf_counter()
            frees.append(free)
            if lvl.inequality:
                bounds = [t.rate_bounds(values[t.name], dt) for t in lvl.inequality]
                ineq[k] = (J[lvl.ineq_rows], np.concatenate([bd[0] for bd in bounds]),
                           np.concatenate([bd[1] for bd in bounds]), w[lvl.ineq_rows])
            if failed or free == 0:
                methods.append("failed" if failed else "no_freedom")
                times.append(time.perf_counter() - t0)
                continue
            last = k == last_k
            Jh, eh = Jw[lvl.eq_rows], ew[lvl.eq_rows]
            B = Jh if N is None else Jh @ N
            damping = ik.damping if last else 0.0
            # Least-norm v among the least-squares steps: v = v0 − N v0 + B⁺(eh − Jh v0 + B v0)
            Nv0 = v0 if N is None else N @ v0
            row_scale = abs(Jh).max(initial=0.0)
            x, fixed = min_norm_step(B, eh - Jh @ (v0 - Nv0), damping, row_scale)
            v = v0 - Nv0 + x
            level_ineq = ineq.get(k)
            keep = None  # rows of this level's inequalities kept below (None: all)
            N_next, removed = None, 0  # projector left to the levels below, and the dimensions it removed
            if self._feasible(v, lower, upper, G, h, kept, level_ineq):
                methods.append("closed_form")
                self._active.pop(k, None)
                if not last and fixed.shape[0]:
                    N_next, removed = (np.eye(n) if N is None else N) - fixed.T @ fixed, fixed.shape[0]
            else:
                found = None
                if self.active_set_iterations and level_ineq is None:
                    found = self._active_set(k, Jh, eh, v0, N, damping, lower, upper, G, h, kept, v, fixed, last, row_scale)
                if found is not None:
                    methods.append("active_set")
                    v, N_next, removed = found
                else:
                    self._active.pop(k, None)
                    # One solve, then the exact optimum by polishing its active set; proximal
                    # iterations only when that does not settle (or for inequality levels)
                    qp_last, backend_status, v_qp, slack = self._level_qp(
                        k, Jh, eh, v0, N, free, damping, lower, upper, G, h, kept, level_ineq,
                        1 if level_ineq is None else _PROX_ITERATIONS)
                    if v_qp is None and slack is None and level_ineq is None:
                        # The backend failed although v0 meets every constraint (ProxQP and OSQP
                        # misreport some degenerate levels infeasible): the KKT active-set
                        # iterations from v0 solve the level exactly instead
                        rescued = self._polish(Jh, eh, v0, N, damping, lower, upper, G, h, kept, v0, last, row_scale)
                        if rescued is not None:
                            v, N_next, removed = rescued
                            methods.append("active_set")
                            if not last:
                                N, free = N_next, free - removed
                            v0 = v
                            times.append(time.perf_counter() - t0)
                            continue
                    if v_qp is None:
                        status = StepStatus.INFEASIBLE if slack is not None else StepStatus.SOLVER_FAILED
                        failed = True
                        methods.append("failed")
                        times.append(time.perf_counter() - t0)
                        continue
                    methods.append("qp")
                    v = v_qp
                    polished = None
                    if level_ineq is None:  # the exact optimum and its multipliers, from the QP's active set
                        if G is None and not kept[0]:  # bounds only: the active-set step, seeded by the QP
                            self._active[k] = ((v >= upper - _FEASIBILITY_TOL).astype(np.int8)
                                               - (v <= lower + _FEASIBILITY_TOL).astype(np.int8))
                            polished = self._active_set(k, Jh, eh, v0, N, damping, lower, upper, G, h, kept, v,
                                                        fixed, last, row_scale)
                        if polished is None:
                            polished = self._polish(Jh, eh, v0, N, damping, lower, upper, G, h, kept, v, last,
                                                    row_scale)
                        if polished is None:
                            _, _, v_prox, _ = self._level_qp(k, Jh, eh, v0, N, free, damping, lower, upper, G, h,
                                                             kept, None, _PROX_ITERATIONS)
                            v = v if v_prox is None else v_prox
                    # the bounds active at the answer are the next step's guess for the active set
                    answer = v if polished is None else polished[0]
                    self._active[k] = ((answer >= upper - _FEASIBILITY_TOL).astype(np.int8)
                                       - (answer <= lower + _FEASIBILITY_TOL).astype(np.int8))
                    if polished is not None:
                        v, N_next, removed = polished
                    elif not last:  # fix what the level achieved: its equality rows, its violated inequality rows
                        rows = [B]  # and the bounds it needs (positive multipliers)
                        C_fix = None
                        if level_ineq is not None:
                            keep = np.abs(slack) <= _SLACK_TOL
                            C_fix = level_ineq[0][~keep]
                            rows.append(C_fix if N is None else C_fix @ N)
                            row_scale = max(row_scale, abs(C_fix).max(initial=0.0))
                        needed = self._needed_bounds(Jh, eh, v, N, lower, upper, G, h, kept, level_ineq, keep, slack)
                        if needed.size:
                            rows.append(np.eye(n)[needed] if N is None else N[needed])
                            row_scale = max(row_scale, 1.0)
                        F = np.vstack(rows) if len(rows) > 1 else B
                        fixed = min_norm_step(F, np.zeros(F.shape[0]), 0.0, row_scale)[1]
                        if fixed.shape[0]:
                            N_next, removed = (np.eye(n) if N is None else N) - fixed.T @ fixed, fixed.shape[0]
            if not last:
                if N_next is not None:
                    N, free = N_next, free - removed
                if level_ineq is not None:
                    for store, part in zip(kept, level_ineq[:3]):
                        store.append(part if keep is None else part[keep])
            v0 = v
            times.append(time.perf_counter() - t0)
        if status == StepStatus.OK:  # the hard constraints hold at the answer, or they cannot be met
            worst = max(float((lower - v0).max(initial=0.0)), float((v0 - upper).max(initial=0.0)))
            if G is not None:
                worst = max(worst, float((G @ v0 - h).max(initial=0.0)))
            if A is not None and A.shape[0]:
                worst = max(worst, float(abs(A @ v0 - b).max()))
            if worst > 1e-6:
                status = StepStatus.INFEASIBLE
        reports = self._reports(v0, J, e, w, ineq, methods, frees, times)
        return (v0 if scale is None else v0 * scale), status, reports, qp_last, backend_status

    @staticmethod
    def _feasible(v, lower, upper, G, h, kept, level_ineq) -> bool:
        """Does v meet the bounds, G v ≤ h, the kept inequality rows and the level's own?"""
        tol = _FEASIBILITY_TOL
        if not ((lower - tol <= v).all() and (v <= upper + tol).all()):
            return False
        if G is not None and not (G @ v <= h + tol).all():
            return False
        checks = list(zip(*kept)) + ([level_ineq[:3]] if level_ineq is not None else [])
        for C, lo, hi in checks:
            y = C @ v
            if not ((lo - tol <= y).all() and (y <= hi + tol).all()):
                return False
        return True

    def _active_set(self, k, Jh, eh, v0, N, damping, lower, upper, G, h, kept, v_free, K_free, last, scale):
        """Primal–dual active set on the bounds (Hintermüller, Ito & Kunisch 2002).

        Guess which bounds hold with equality (those of this level at the previous step,
        plus those the unconstrained step crosses), fix them, take the least-squares step in
        what is left, then check the KKT conditions: every other bound holds and every fixed
        one has a multiplier of the right sign, σ μ = −N[A, A]⁻¹ (N g)[A] with g the
        gradient of the level. A few guesses settle it when the active set moves slowly
        from one control step to the next; otherwise (or at a degenerate vertex) the caller
        falls back to the QP. Bounds with positive multipliers stay active in every optimum
        of the level, so they are frozen for the levels below, which keeps them small.

        Returns (v, projector for the levels below or None, dimensions removed), or None.
        """
        n = v0.shape[0]
        Nm = np.eye(n) if N is None else N
        previous = self._active.get(k)
        state = np.zeros(n, np.int8) if previous is None else previous.copy()  # +1 upper, −1 lower, 0 free
        tol = _FEASIBILITY_TOL
        if previous is None:  # no guess from the previous step: the bounds the free step crosses
            state[v_free > upper + tol] = 1
            state[v_free < lower - tol] = -1
        for _ in range(self.active_set_iterations):
            idx = state.nonzero()[0]
            if idx.size == 0:
                return None
            NAA = Nm[idx][:, idx]
            L, info = lapack.dpotrf(NAA, lower=1, clean=1)
            dependent = idx[:0]
            if info != 0 or L.diagonal().min() ** 2 < _DEGENERATE:
                # A degenerate vertex (more active bounds than freedom): fix an independent subset,
                # chosen by pivoted Cholesky; the others must then hold by themselves
                Lp, piv, rank, _ = lapack.dpstrf(NAA, lower=1, tol=1e-9)
                if rank == 0:
                    return None
                chosen = np.zeros(idx.size, bool)
                chosen[piv[:rank] - 1] = True
                idx, dependent = idx[chosen], idx[~chosen]
                L, info = lapack.dpotrf(Nm[idx][:, idx], lower=1, clean=1)
                if info != 0:
                    return None
            side = state[idx].astype(float)
            Linv = lapack.dtrtri(L, lower=1)[0]
            Ka = Linv @ Nm[idx]  # KaᵀKa = N[:, A] N[A, A]⁻¹ N[A, :]
            target = np.where(side > 0, upper[idx], lower[idx])
            va = v0 + (Linv @ (target - v0[idx])) @ Ka  # nearest point of the affine set on the bounds
            Na = Nm - Ka.T @ Ka
            v, K, g = _step_in(Jh, eh, va, Na, damping, scale)
            if dependent.size:
                dep_target = np.where(state[dependent] > 0, upper[dependent], lower[dependent])
                off = abs(v[dependent] - dep_target) > tol
                if off.any():  # the guess does not hold together: free those, they return if crossed
                    state[dependent[off]] = 0
                    continue
            mu = -side * (Linv.T @ (Linv @ (Nm @ g)[idx]))
            mu_tol = 1e-9 * (1.0 + abs(g).max())
            wrong = mu < -mu_tol
            up, down = v > upper + tol, v < lower - tol
            crossing = (up | down) & (state == 0)
            if not wrong.any() and not crossing.any():
                if not self._feasible(v, lower, upper, G, h, kept, None):
                    return None
                self._active[k] = state
                if last:
                    return v, None, 0
                frozen = mu > mu_tol
                if not frozen.all():  # weakly active bounds stay free below: fix only the others
                    if frozen.any():
                        f_idx = idx[frozen]
                        Lf = lapack.dpotrf(Nm[f_idx][:, f_idx], lower=1, clean=1)[0]
                        Kf = lapack.dtrtri(Lf, lower=1)[0] @ Nm[f_idx]
                        Na = Nm - Kf.T @ Kf
                        K = min_norm_step(Jh @ Na, np.zeros(Jh.shape[0]), 0.0, scale)[1]
                    else:
                        Na, K = Nm, K_free
                return v, Na - K.T @ K, int(frozen.sum()) + K.shape[0]
            state[idx[wrong]] = 0
            state[up & (state == 0)] = 1
            state[down & (state == 0)] = -1
        return None

    @staticmethod
    def _needed_bounds(Jh, eh, v, N, lower, upper, G, h, kept, level_ineq, keep, slack) -> np.ndarray:
        """Bounds active at a level's optimum v with a positive multiplier (indices).

        Such a bound holds with equality at every optimum of the level (complementary
        slackness holds between any optimal primal and dual pair), so the levels below may
        treat it as fixed: at a saturated level this removes the degenerate vertex (more
        active bounds than free dimensions) that the backends of the levels below choke on.
        Multipliers: the least-squares solution of N (g + Σ σ_i μ_i e_i + Σ λ_j c_j) = 0 over
        the active bounds and inequality rows, with g the gradient of the level (its violated
        inequality rows pull with w s); it is used only when it is exact and of the right
        signs, i.e. a KKT certificate.
        """
        tol = _FEASIBILITY_TOL
        n = v.shape[0]
        side = np.where(v >= upper - tol, 1.0, 0.0) - np.where(v <= lower + tol, 1.0, 0.0)
        idx = side.nonzero()[0]
        if N is not None:
            idx = idx[N.diagonal()[idx] > 1e-9]  # coordinates not fixed already
        if idx.size == 0:
            return idx
        cols, signs = [np.eye(n)[idx] * side[idx][:, None]], [np.ones(idx.size)]
        inequalities = list(zip(*kept))
        if G is not None:
            inequalities.append((G, np.full(h.shape, -np.inf), h))
        if level_ineq is not None:
            held = keep if keep is not None else slice(None)
            inequalities.append((level_ineq[0][held], level_ineq[1][held], level_ineq[2][held]))
        for C, lo, hi in inequalities:
            y = C @ v
            for sign, at in ((1.0, y >= hi - tol), (-1.0, y <= lo + tol)):
                if at.any():
                    cols.append(sign * C[at])
                    signs.append(np.ones(int(at.sum())))
        M = np.vstack(cols).T
        if N is not None:
            M = N @ M
        g = (Jh @ v - eh) @ Jh
        if level_ineq is not None:
            g = g + (level_ineq[3] * slack) @ level_ineq[0]
        Ng = g if N is None else N @ g
        y, *_ = np.linalg.lstsq(M, -Ng, rcond=1e-10)
        scale = 1e-9 * (1.0 + abs(g).max())
        signed = np.concatenate(signs) > 0
        if abs(M @ y + Ng).max() > 1e3 * scale or (y[signed] < -1e3 * scale).any():
            return idx[:0]  # not a KKT certificate (degenerate or inexact): fix nothing
        return idx[y[: idx.size] > 1e3 * scale * max(1.0, abs(y).max())]

    def _polish(self, Jh, eh, v0, N, damping, lower, upper, G, h, kept, v_qp, last, row_scale):
        """The exact optimum of a level solved by a QP, and what it fixes for the levels below.

        The backend's answer is exact only to its tolerance and proximal iterations; a level
        whose objective is flat in some direction can then be off by more than 1e-6. From the
        constraints active at its answer, primal–dual active-set iterations on the KKT system
        (all rows one-sided, aᵀv ≤ b: the bounds, G, the kept inequalities) find the exact
        optimum: least squares in the null space of the active rows, then add the most
        violated row or drop the most negative multiplier. The active rows with positive
        multipliers hold at every optimum of the level and are fixed below it.

        Returns (v, projector for the levels below or None, dimensions removed), or None.
        """
        n = v0.shape[0]
        tol = _FEASIBILITY_TOL
        blocks, rhs = [np.eye(n), -np.eye(n)], [upper, -lower]
        if G is not None:
            blocks.append(G)
            rhs.append(h)
        for C, lo, hi in zip(*kept):
            blocks += [C, -C]
            rhs += [hi, -lo]
        R, b = np.vstack(blocks), np.concatenate(rhs)
        finite = np.isfinite(b)
        R, b = R[finite], b[finite]
        Nm = np.eye(n) if N is None else N
        active = R @ v_qp >= b - tol
        for _ in range(_POLISH_ITERATIONS):
            A = R[active]
            AN = A @ Nm
            x_a, K_a = min_norm_step(AN, b[active] - A @ v0, 0.0, 1.0)
            va = v0 + x_a
            if active.any() and abs(A @ va - b[active]).max() > tol:
                return None  # the active rows cannot all hold: give up (keep the QP's answer)
            Na = Nm - K_a.T @ K_a
            v, K, g = _step_in(Jh, eh, va, Na, damping, row_scale)
            Ng = Nm @ g
            y = -np.linalg.lstsq(AN.T, Ng, rcond=1e-12)[0] if active.any() else np.zeros(0)
            scale = 1e-9 * (1.0 + abs(g).max())
            if active.any() and abs(AN.T @ y + Ng).max() > 1e3 * scale:
                return None
            excess = R @ v - b
            if active.any() and excess[active].max() > _POLISH_DRIFT:
                return None  # near-dependent active rows: the least squares drifted off them
            excess[active] = -np.inf
            if excess.max(initial=-np.inf) > tol:
                active[int(np.argmax(excess))] = True
            elif y.size and y.min() < -1e3 * scale:
                active[np.flatnonzero(active)[int(np.argmin(y))]] = False
            else:
                if last:
                    return v, None, 0
                needed = A[y > 1e3 * scale * max(1.0, abs(y).max(initial=0.0))]
                F = np.vstack((needed @ Nm, Jh @ Nm)) if needed.shape[0] else Jh @ Nm
                K = min_norm_step(F, np.zeros(F.shape[0]), 0.0, max(row_scale, 1.0))[1]
                return v, Nm - K.T @ K, K.shape[0]
        return None

    def _level_qp(self, k, Jh, eh, v0, N, free, damping, lower, upper, G, h, kept, ineq, iterations):
        """The QP of one level in x = (z, s): v = v0 + Z z with Z a basis of range(N), s the
        slack of the level's inequality rows.

        minimise ‖Jh v − eh‖² + λ‖v‖² + ‖s‖²_W  s.t.  bounds, G v ≤ h, the kept inequality
        rows, lo ≤ C v − s ≤ hi, with λ the damping (last level) or 0. The rows fixed above
        are eliminated, so the backend sees no equality: at a degenerate vertex (more active
        bounds than free dimensions, as when a level saturates the velocity limits) the
        solvers stay reliable. Bounds that v0 crosses by a tolerance-level amount are widened
        to v0. The Hessian is only semi-definite: proximal iterations (+ μ‖x − x_c‖², the
        centre x_c moved to each solution) keep it well conditioned for the backend and
        converge to the exact optimum, which a fixed μ‖x‖² would bias.

        Returns (QProblem, backend status, v, slack); v is None on failure, and then slack
        is None when the backend gave no answer, an empty array when it found no feasible x.
        """
        n = Jh.shape[1]
        if N is None:  # nothing fixed yet: z = v − v0, and the bounds stay simple bounds
            Z = None
            r = n
        else:  # N = Z Zᵀ by pivoted Cholesky (N is a projector: its rank is clear-cut)
            L, piv, r, _ = lapack.dpstrf(N, lower=1, tol=1e-9)
            Z = np.empty((n, r))
            Z[piv - 1] = np.tril(L)[:, :r]
        p = 0 if ineq is None else ineq[0].shape[0]
        JZ = Jh if Z is None else Jh @ Z
        Hzz = JZ.T @ JZ
        mu = _MU * max(1.0, float(Hzz.diagonal().max(initial=0.0)))
        metric = np.eye(r) if Z is None else Z.T @ Z  # ‖Δv‖² = zᵀ (ZᵀZ) z
        H = np.zeros((r + p, r + p))
        c0 = np.zeros(r + p)
        H[:r, :r] = Hzz + (damping + mu) * metric
        c0[:r] = (Jh @ v0 - eh) @ JZ + damping * (v0 if Z is None else v0 @ Z)
        lo_v = np.minimum(lower, np.maximum(v0, lower - 1e-7)) - v0  # bounds on Δv = Z z
        hi_v = np.maximum(upper, np.minimum(v0, upper + 1e-7)) - v0
        rows, rhs = [], []

        def add(M, bound, sign, slack_rows=None):
            """sign · (M z − slack) ≤ sign · bound, on the rows where the bound is finite.

            Rows with nothing left to move (M z ≡ 0 and no slack: coordinates fixed above) are
            left out; they hold at v0 and would only confuse the backends' scaling."""
            finite = np.isfinite(bound)
            if slack_rows is None:
                finite &= abs(M).max(axis=1) > 1e-12
            if not finite.any():
                return
            block = np.zeros((int(finite.sum()), r + p))
            block[:, :r] = sign * M[finite]
            if slack_rows is not None:
                block[:, r:] = -sign * slack_rows[finite]
            rows.append(block)
            rhs.append(sign * bound[finite])

        lo_x = hi_x = None
        if Z is None:
            lo_x, hi_x = np.full(r + p, -np.inf), np.full(r + p, np.inf)
            lo_x[:r], hi_x[:r] = lo_v, hi_v
        else:
            add(Z, hi_v, 1.0)
            add(Z, lo_v, -1.0)
        if G is not None:
            Gv0 = G @ v0
            add(G if Z is None else G @ Z, np.maximum(h, np.minimum(Gv0, h + 1e-7)) - Gv0, 1.0)
        for C, lo, hi in zip(*kept):
            y0 = C @ v0
            CZ = C if Z is None else C @ Z
            add(CZ, np.maximum(hi, np.minimum(y0, hi + 1e-7)) - y0, 1.0)
            add(CZ, np.minimum(lo, np.maximum(y0, lo - 1e-7)) - y0, -1.0)
        if ineq is not None:
            C, lo, hi, wi = ineq
            H[r:, r:] = np.diag(wi + mu)  # weighted slack
            y0 = C @ v0
            CZ = C if Z is None else C @ Z
            add(CZ, hi - y0, 1.0, np.eye(p))
            add(CZ, lo - y0, -1.0, np.eye(p))
        Gq = np.vstack(rows) if rows else None
        hq = np.concatenate(rhs) if rhs else None
        qp = QProblem(H, c0.copy(), lo_x, hi_x, Gq, hq)
        prox = np.zeros((r + p, r + p))
        prox[:r, :r] = mu * metric
        prox[r:, r:] = mu * np.eye(p)
        centre = np.zeros(r + p)
        warm = self._warm.get(k)
        x = warm if warm is not None and warm.shape == c0.shape else None
        for _ in range(iterations):
            qp.c = c0 - prox @ centre
            sol = self.backend.solve(qp, x)
            if sol.x is None:
                return qp, sol.status, None, None
            if not sol.success or qp.violation(sol.x) > 1e-6:
                # v0 (z = 0) meets every constraint unless the hard ones cannot be met at all
                feasible = qp.violation(np.zeros(r + p)) <= 1e-9 and p == 0
                return qp, sol.status, None, None if feasible else np.zeros(0)
            x = sol.x
            step = abs(x - centre).max()
            centre = x
            if step <= 1e-12 * (1.0 + abs(x).max()):
                break
        self._warm[k] = x
        z = x[:r]
        return qp, sol.status, v0 + (z if Z is None else Z @ z), x[r:]

    def _reports(self, v, J, e, w, ineq, methods, frees, times) -> list[LevelReport]:
        reports = []
        for k, lvl in enumerate(self.levels):
            rows = lvl.eq_rows
            res = np.sqrt(w[rows]) * (J[rows] @ v - e[rows])
            viol = 0.0
            if k in ineq:
                C, lo, hi, wi = ineq[k]
                y = C @ v
                d = np.sqrt(wi) * (y - np.minimum(np.maximum(y, lo), hi))
                viol = float(np.sqrt(d @ d))
            reports.append(LevelReport(lvl.priority, lvl.names, float(np.sqrt(res @ res)), viol, methods[k], frees[k], times[k]))
        return reports

    # ------------------------------------------------------------------ top-level projection
    def _projection_backend(self):
        """DAQP for the projection's small bounded least squares, whatever the levels' backend.

        Its answer is a position correction of 1e-3 m that must land within 1e-9: an active-set
        solver gets that exactly, where ADMM (osqp) and augmented Lagrangian (proxsuite) stop
        at their tolerance, which then shows as micrometre drift.
        """
        if self._daqp is None:
            self._daqp = make_backend("daqp", _QP_TOLERANCE)
        return self._daqp

    def _project(self, q_next, v, dt, lower, upper, values, G=None):
        """Gauss–Newton on the contacts, then on the top level's equality tasks, within the limits.

        Target: the residual each of them was predicted to reach, r + J v·dt. Each iteration
        takes the least (M-)norm correction δ of the contact residuals, then that of the
        top level's in what the contacts leave free, then, in what is left, the δ that
        changes least the rows of the next level and the hard inequalities (a CoM region
        must not be pushed out by correcting the feet); it moves only the coordinates with
        room on both sides: dt·(lower − v) ≤ δ ≤ dt·(upper − v) (else a bounded QP).
        """
        ik, robot = self.ik, self.ik.robot
        groups = [g for g in ([c.task for c in self._contacts], list(self.levels[0].equality)) if g]
        if not groups:
            return q_next
        tasks = [t for group in groups for t in group]
        at_q = dict(values)
        at_q.update({c.task.name: c.task.compute(robot) for c in self._contacts})  # robot still at q
        predicted = np.concatenate([at_q[t.name].residual + dt * (at_q[t.name].jacobian @ v) for t in tasks])
        weights = np.sqrt(np.concatenate([t.weights for t in tasks]))
        split = sum(t.dim for t in groups[0])
        keep = [values[t.name].jacobian for lvl in self.levels[1:2] for t in lvl.equality + lvl.inequality]
        if G is not None:
            keep.append(G)
        keep = np.concatenate(keep) if keep else None  # rows to leave unchanged, at first order
        scale = ik._metric_scale
        v_eff = v
        for _ in range(self.projection_iterations):
            robot.update(q_next)
            now = [t.compute(robot) for t in tasks]
            err = weights * (np.concatenate([val.residual for val in now]) - predicted)
            if abs(err).max() < _PROJECTION_TOL:
                break
            Jn = np.concatenate([val.jacobian for val in now]) * weights[:, None]
            lo, hi = dt * (lower - v_eff), dt * (upper - v_eff)
            if scale is not None:  # solve in δ̃ = δ / scale (least M-norm)
                Jn, lo, hi = Jn * scale, lo / scale, hi / scale
            # Coordinates at a limit (no room on one side, e.g. saturated velocities) stay put
            room = (lo < -1e-12) & (hi > 1e-12)
            Jr = Jn[:, room]
            step, K = min_norm_step(Jr[:split], -err[:split])
            if len(groups) > 1:
                Jt = Jr[split:] - (Jr[split:] @ K.T) @ K  # top level in the null space of the contacts
                x, Kt = min_norm_step(Jt, -err[split:] - Jr[split:] @ step, 0.0, abs(Jr[split:]).max(initial=0.0))
                step, K = step + x, np.vstack((K, Kt))
            if keep is not None:
                Kr = keep[:, room] if scale is None else (keep * scale)[:, room]
                Kn = Kr - (Kr @ K.T) @ K
                step = step + min_norm_step(Kn, -(Kr @ step), 0.0, abs(Kr).max(initial=0.0))[0]
            delta = np.zeros_like(v)
            delta[room] = step
            exact = abs(Jr @ step + err).max() < _PROJECTION_TOL
            within = bool((lo <= delta).all() and (delta <= hi).all())
            if not (exact and within):
                # Within the box: the first group (contacts, else the top level) as equalities,
                # the rest in least squares; if that fails, the partial step if it fits
                Jc, Jt = Jn[:split], Jn[split:]
                H = Jt.T @ Jt
                H.flat[:: H.shape[0] + 1] += _MU * max(1.0, float(H.diagonal().max(initial=0.0)))
                qp = QProblem(H, err[split:] @ Jt, np.minimum(lo, 0.0), np.maximum(hi, 0.0), A=Jc, b=-err[:split])
                sol = self._projection_backend().solve(qp)
                if sol.x is not None and sol.success:
                    delta = np.minimum(np.maximum(sol.x, lo), hi)
                elif not within:
                    break
            if scale is not None:
                delta = delta * scale
            q_next = ik._integrate(q_next, delta, 1.0)
            v_eff = v_eff + delta / dt
        return q_next
