"""The cascade: one strict step, level by level, from the highest priority down.

``TaskHierarchy.step`` evaluates the stack and the constraints, solves the levels in order
(``solve``), integrates, and hands the result to the projection. Each level is solved in the
freedom the levels above leave (v = v + Z z, Z an orthonormal basis, appended to level by
level): by a run of nested closed forms (``least_squares.closed_forms``), the level's own
closed form or QP (``level_qp.LevelSolver``), or, on DAQP, with the levels above in one QP
(``one_shot.OneShot``). Invariants: a level never changes what the levels above achieved
(their achieved rows stay achieved, their holding inequality rows keep holding); the hard
constraints hold at the answer, or the status says they cannot be met.
"""

from __future__ import annotations

import functools
import itertools
import math
import time
from dataclasses import dataclass

import numpy as np

from ..._index import as_slice
from ...constraints.base import Constraint
from ...tasks.base import Task
from ...tasks.inequality import InequalityTask
from .. import qp as qp_module
from ..gain_ratio import GainRatioDamping
from ..qp import make_backend
from ..result import HierarchicalStepResult, LevelReport, StepStatus
from ..safeguard import secure
from .core import for_cascade
from .least_squares import LevelLS, closed_forms, least_squares
from .level_qp import LevelSolver
from .numerics import HARD_TOL, QP_TOLERANCE, inside
from .one_shot import OneShot, met
from .projection import Projection
from .rows import HardRows


@dataclass
class _Level:
    priority: int
    equality: list[Task]
    inequality: list[InequalityTask]
    eq_rows: slice | np.ndarray
    ineq_rows: slice | np.ndarray

    @functools.cached_property
    def names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.equality + self.inequality)

    @functools.cached_property
    def equality_dim(self) -> int:
        """Rows of its equality tasks."""
        return sum(t.dim for t in self.equality)


class TaskHierarchy:
    """Solves DifferentialIK steps level by level (``hierarchy="strict"``), or as one weighted level.

    Built by DifferentialIK; uses its robot, its task stacking, its constraint evaluation and
    its integration, and adds the cascade and the top-level projection.

    Args:
        ik: the DifferentialIK.
        strict: one level per priority (True) or every task in one weighted level (False:
            the weighted QP). Inequality tasks are bounds: a priority's inequality tasks form a
            level of their own, before its equality tasks (weighted: before all of them).
        projection_iterations: iterations, at most (a Gauss–Newton step, then chord steps),
            that bring the contacts, else the top priority's equality tasks, back to the
            position-level outcome the velocity step predicted for them (their residual
            r + J v·dt), removing the O((v·dt)²) error of
            integrating v that otherwise shows as foot drift; 0 disables. Each iteration stays
            within the velocity and position limits.
        adapt_damping: the last level's damping adapts (``solvers/gain_ratio.py``).

    Attributes:
        active_set_iterations: active-set changes allowed to a level from the previous step's
            active set before a generic backend's QP (8); 0 sends every level with an active
            constraint to the backend's QP. (DAQP is warm-started with that active set instead.)
        one_shot: on DAQP, a level whose levels above were all met at the previous step, and which
            then had active bounds, is solved with them in one QP, their rows as equalities
            (``one_shot.OneShot``; True), the hard equalities (contacts) as its first rows. Without
            general rows (G v ≤ h) only.
    """

    def __init__(self, ik, strict: bool = True, projection_iterations: int = 4, adapt_damping: bool = True):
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
            rows = lambda ids: as_slice([r for i in ids for r in range(offsets[i], offsets[i + 1])])
            if ineq:  # a priority's inequality tasks are bounds: met first, then its equality tasks in what they leave
                self.levels.append(_Level(priority, [], [ik.tasks[i] for i in ineq], rows([]), rows(ineq)))
            if eq or not ineq:
                self.levels.append(_Level(priority, [ik.tasks[i] for i in eq], [], rows(eq), rows([])))
        if not self.levels:  # no task: still find the least-norm v that meets the constraints
            self.levels.append(_Level(0, [], [], slice(0, 0), slice(0, 0)))
        # Runs of consecutive levels of equality tasks (the last excepted): one QR gives their closed
        # forms (see least_squares.closed_forms): the levels, their stacked rows, where each level's rows end
        self._runs: dict[int, tuple] = {}
        all_rows = np.arange(offsets[-1])
        simple = [bool(lvl.equality) and not lvl.inequality for lvl in self.levels[:-1]]
        for k in range(len(simple)):
            ks = list(itertools.takewhile(lambda i: simple[i], range(k, len(simple))))
            if len(ks) >= 2:
                index = [all_rows[self.levels[i].eq_rows] for i in ks]
                self._runs[k] = (ks, as_slice(np.concatenate(index).tolist()), np.cumsum([0] + [i.size for i in index]).tolist())
        # Levels k ≥ 1 that one DAQP QP may solve with every level above (all of equality tasks):
        # k -> the rows of the levels above it (see one_shot.py)
        self._shootable: dict[int, slice | np.ndarray] = {}
        self._upto: dict[int, slice | np.ndarray] = {}  # k -> the rows of the levels up to k
        for k in range(1, len(self.levels)):
            if all(lvl.equality and not lvl.inequality for lvl in self.levels[: k + 1]):
                self._shootable[k] = as_slice(np.concatenate([all_rows[lvl.eq_rows] for lvl in self.levels[:k]]).tolist())
                self._upto[k] = as_slice(np.concatenate([all_rows[lvl.eq_rows] for lvl in self.levels[: k + 1]]).tolist())
        self._rows_above = np.cumsum([0] + [all_rows[lvl.eq_rows].size for lvl in self.levels]).tolist()
        self._contacts: list[Constraint] = [c for c in ik.constraints if hasattr(c, "task") and hasattr(c, "residual")]
        # What the projection corrects: the contacts' tasks, else the top priority's equality tasks (the
        # contacts are the level above level 0, as the same rows at priority 0 would be); and the rows
        # of the stack (the level below those) that it must leave unchanged
        # (velocity-level tasks have no position-level error to correct: r ≡ 0)
        priorities = sorted({lvl.priority for lvl in self.levels})
        top = [lvl for lvl in self.levels if lvl.priority == priorities[0]]  # (its inequality level first)
        top_tasks = [t for lvl in top for t in lvl.equality if not t.velocity_level]
        index = {id(t): i for i, t in enumerate(ik.tasks)}
        top_rows = as_slice([r for t in top_tasks for r in range(offsets[index[id(t)]], offsets[index[id(t)] + 1])])
        if self._contacts:
            projected, below = [c.task for c in self._contacts], top
        else:
            projected = top_tasks
            below = [lvl for lvl in self.levels if lvl.priority in priorities[1:2] or (lvl.priority == priorities[0] and lvl.inequality)]
        keep_rows = as_slice([r for lvl in below for r in np.concatenate((all_rows[lvl.eq_rows], all_rows[lvl.ineq_rows])).tolist()])
        self.projection = Projection(ik, projected, sum(t.dim for t in projected), self._contacts,
                                     top_rows, keep_rows, self.projection_iterations)
        # Level QPs stop at a primal tolerance of 1e-8 at the finest: at the degenerate vertex of a
        # saturated level (more active bounds than free dimensions) DAQP reports feasible problems
        # infeasible below that.
        self.backend = ik.backend
        if ik.backend.tolerance < QP_TOLERANCE and type(ik.backend).__module__ == qp_module.__name__:
            self.backend = make_backend(ik.backend.name, QP_TOLERANCE)
        self.level_solver = LevelSolver(self.backend)
        self.one_shot_qp = OneShot(self._upto, [lvl.equality_dim for lvl in self.levels], self.backend.tolerance)
        # The last level's damping, raised after a step that overshot it (gain_ratio.py). The levels
        # above stay exact: a level's ratio there also reads the second-order effect of the motion
        # of the levels below it, which its own damping cannot remove.
        self.damping_control = GainRatioDamping(ik.damping, ik._target_tasks) if adapt_damping and self.levels[-1].equality else None
        #: the stack's evaluation, one-shot QP and projection in ik_toolkit._core (``core.py``), or None:
        #: the Python path (``ik.cascade.core = None`` puts one instance on it)
        self.core = None
        self.reset()
        self.core = for_cascade(self)
        self.one_shot = True

    @property
    def active_set_iterations(self) -> int:
        """See ``LevelSolver.active_set_iterations``."""
        return self.level_solver.active_set_iterations

    @active_set_iterations.setter
    def active_set_iterations(self, value: int) -> None:
        self.level_solver.active_set_iterations = int(value)

    def reset(self) -> None:
        """Forget the warm starts: a step after it depends only on its arguments."""
        self.level_solver.reset()
        self.one_shot_qp.reset()
        self.projection.reset()
        self._shot: int | None = None  # the level to solve in one shot with the levels above at the next step
        if self.damping_control is not None:
            self.damping_control.reset()
        if self.core is not None:
            self.core.reset()

    def step(self, q: np.ndarray, dt: float) -> HierarchicalStepResult:
        ik, robot, core = self.ik, self.ik.robot, self.core
        if core is None:
            robot.update(q, copy=False)  # (q: DifferentialIK.step's validated copy)
            values, J, e, w, r = ik._stack_tasks(dt)
        else:  # (bounds only: the core's constraints)
            values, J, e, w, r, lower, upper, relaxed = core.evaluate(q, dt)
            G = h = A = b = None
        control, damping = self.damping_control, None
        if control is not None:  # the last level's rows
            rows = self.levels[-1].eq_rows
            r_last, w_last = r[rows], ik.merit_weights(w)[rows]
            damping = control.update(q, r_last, w_last)
        if core is None:
            lower, upper, G, h, A, b, relaxed = ik._evaluate_constraints(q, dt)
        v, status, reports, qp, backend_status = self.solve(J, e, w, values, dt, lower, upper, G, h, A, b, damping)
        if relaxed and status == StepStatus.OK:
            status = StepStatus.RELAXED
        v = np.minimum(np.maximum(v, lower), upper)
        eager = {t.name: t.errors(robot, values[t.name]) for t in ik._robot_error_tasks}
        q_plain = ik._integrate(q, v, dt)
        q_next = q_plain
        if self.strict and self.projection_iterations > 0:
            if core is None:
                q_next = self.projection.project(q_plain, v, dt, lower, upper, values, J, w, r, G)
            else:
                q_next = core.project(self.projection, q_plain, v, dt, lower, upper, values, J, w, r)
        # (the guarantees: a projection that breaks the velocity box or a collision distance is undone)
        v, q_next, status = secure(ik, q, v, q_next, dt, lower, upper, status, q_next is not q_plain)
        if control is not None and self._last_moved:  # (a last level with no freedom left took no step of its own)
            control.expect(q_next, r_last, w_last, J[rows], v, dt)
        ik.v_prev = v
        ik._warm = v
        return HierarchicalStepResult(q_next, v, status, values, qp, backend_status, ik._task_tuple, eager, robot, reports)

    def solve(self, J, e, w, values, dt, lower, upper, G=None, h=None, A=None, b=None, damping=None):
        """The cascade on stacked task rows (J, ẋ* = e, W = w) and hard constraints; `damping`: the
        last level's (default the step's).

        Returns (v, status, a function making the level reports, the last QP handed to a generic
        backend or None, backend status text).
        """
        ik = self.ik
        n = J.shape[1]
        scale = ik._metric_scale  # v = scale ⊙ ṽ: the cascade runs in ṽ, where least norm is least M-norm
        if scale is not None:
            J = J * scale
            lower, upper = lower / scale, upper / scale
            G = None if G is None else G * scale
            A = None if A is None else A * scale
        status = StepStatus.OK
        levels = self.level_solver
        levels.clear_info()
        # v = v + Z z: Z an orthonormal basis of the freedom the rows fixed so far leave (None: all)
        v, Z = np.zeros(n), None
        hard_eq = (A, b) if A is not None and A.shape[0] else (None, None)  # (the contacts)
        hard = None  # the hard rows, made when a level is solved after the one shot
        sw = np.sqrt(w)
        Jw, ew = J * sw[:, None], sw * e  # weighted rows: level k minimises ‖Jw v − ew‖² over its rows
        ineq, methods, times, frees = {}, [], [], []
        failed = False
        last_k = len(self.levels) - 1
        solved, broken = {}, None  # from a run of closed forms: level -> (v, Z) after it; the level it stopped at
        # No general rows: the one shot may apply, the hard equalities (contacts) as its first rows,
        # the level above level 0 as the same rows at priority 0 would be
        plain = levels.native and G is None
        shot, self._shot, start = self._shot, None, 0
        if shot is not None and plain and self.one_shot:
            t0 = time.perf_counter()
            last = shot == last_k
            lam = (ik.damping if damping is None else damping) if last else 0.0
            out = self.one_shot_qp.solve(shot, Jw, ew, lower, upper, lam, last, levels.active.get(shot), *hard_eq)
            if out is not None:
                v, Z, again = out
                if again:
                    self._shot = shot
                start = shot + 1
                methods += ["one_shot"] * shot + ["qp"]
                held = 0 if hard_eq[0] is None else hard_eq[0].shape[0]
                frees += [n - held - used for used in self._rows_above[: shot + 1]]
                times += [0.0] * shot + [time.perf_counter() - t0]
        if not start and hard_eq[0] is not None:  # hard equalities (contacts) come first
            v, Z = least_squares(A, b, need_null=True)
            if np.abs(A @ v - b).max() > 1e-6:
                status = StepStatus.INFEASIBLE
                plain = False  # (the one shot would hold them)
        for k, lvl in enumerate(self.levels):
            if k < start:
                continue
            t0 = time.perf_counter()
            free = n if Z is None else Z.shape[1]
            frees.append(free)
            if lvl.inequality:
                bounds = [t.rate_bounds(values[t.name], dt) for t in lvl.inequality]
                ineq[k] = (J[lvl.ineq_rows], np.concatenate([bd[0] for bd in bounds]),
                           np.concatenate([bd[1] for bd in bounds]), w[lvl.ineq_rows])
            if failed or free == 0:
                methods.append("failed" if failed else "no_freedom")
                times.append(time.perf_counter() - t0)
                continue
            if hard is None:
                hard = HardRows(lower, upper, G, h)
            if k in self._runs and k not in solved and k != broken:
                solved, broken = closed_forms(self._run(k), Jw, ew, v, Z, hard)
            if k in solved:
                v, Z = solved[k]
                methods.append("closed_form")
                levels.active.pop(k, None)
                times.append(time.perf_counter() - t0)
                continue
            last = k == last_k
            lam = (ik.damping if damping is None else damping) if last else 0.0
            ls = LevelLS(Jw[lvl.eq_rows], ew[lvl.eq_rows], v, Z, lam, not last)
            if k in ineq:
                method, z, kept, failure = levels.inequality_level(k, ls, hard.seen_from(v, Z), v, Z, ineq[k], hard)
            else:
                method, z, kept, failure = levels.equality_level(k, ls, hard, v, Z, k != broken)
            if z is None:
                status, failed = failure, True
            else:
                v = v + (z if Z is None else np.dot(Z, z))
                if not last:
                    if kept is not None:
                        Z = kept if Z is None else np.dot(Z, kept)
            if (plain and self.one_shot and method == "qp" and k in self._shootable and k in levels.active
                    and all(m == "closed_form" for m in methods) and met(self._shootable[k], Jw, ew, v)):
                self._shot = k  # the levels above met exactly, level k at active bounds: one QP next step
            methods.append(method)
            times.append(time.perf_counter() - t0)
        # The hard constraints hold at the answer, or they cannot be met (a one-shot QP that nothing
        # changed after holds them to DAQP's tolerance)
        if status == StepStatus.OK and not (start and hard is None):
            tol = HARD_TOL
            if not (inside(v, lower - tol, upper + tol) and (G is None or inside(G @ v, -np.inf, h + tol))
                    and (A is None or not A.shape[0] or inside(A @ v, b - tol, b + tol))):
                status = StepStatus.INFEASIBLE
        self._last_moved = methods[-1] not in ("no_freedom", "held", "failed")
        reports = functools.partial(self._reports, v, Jw, ew, ineq, methods, frees, times)
        qp_last, backend_status = levels.qp_info
        return (v if scale is None else v * scale), status, reports, qp_last, backend_status

    def _run(self, k):
        """The run of closed-form levels from k, up to the first that DAQP starts warm (it had
        active rows at the previous step, see _equality_level)."""
        ks, index, offsets = self._runs[k]
        if self.level_solver.native:
            for i, j in enumerate(ks):
                if j in self.level_solver.active:
                    ks, offsets = ks[:i], offsets[: i + 1]
                    break
        return ks, index, offsets

    def _reports(self, v, Jw, ew, ineq, methods, frees, times) -> list[LevelReport]:
        res = Jw @ v - ew  # √W (J v − ẋ*), every row at once
        reports = []
        for k, lvl in enumerate(self.levels):
            r = res[lvl.eq_rows]
            viol = 0.0
            if k in ineq:
                C, lo, hi, wi = ineq[k]
                y = C @ v
                d = np.sqrt(wi) * (y - np.minimum(np.maximum(y, lo), hi))
                viol = float(np.sqrt(d @ d))
            reports.append(LevelReport(lvl.priority, lvl.names, math.sqrt(r @ r), viol, methods[k], frees[k], times[k]))
        return reports
