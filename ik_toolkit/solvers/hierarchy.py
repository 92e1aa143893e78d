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
eliminated: ``v = v* + Z z`` with Z an orthonormal basis of their common null space (QR
factors, appended to level by level), so each level is a least-squares problem in the
r = dim z freedom left to it, with the hard rows as ``lo ≤ D z ≤ hi`` (D = Z's rows for
the bounds).

Each level is solved by the first of these that applies:

1. the closed form: the least-norm least-squares step in that freedom (the recursive task
   priority of Siciliano & Slotine 1991), when it meets every hard row — without active
   inequalities the cascade is that closed form, exactly. Consecutive levels of equality
   tasks take theirs from one QR of their stacked rows (nested: the columns of Q for a level
   span its rows in what the levels before it leave);
2. the level's QP in z. On DAQP (native, in C) it is warm-started with the rows active at
   the previous step, and a level that had active rows then goes there directly; DAQP's
   proximal iterations handle the semi-definite Hessian and make its answer exact, and its
   multipliers tell which rows the level needs. On other backends a primal–dual active set
   (Hintermüller, Ito & Kunisch 2002) from the previous step's active rows comes first (hold
   them as equalities, take the least-squares step in what is left, check the KKT
   conditions); then the backend's QP, whose near-active rows the same KKT iterations make
   exact. Levels with inequality rows go to the backend with their slacks.

On DAQP, once the levels above a level were all met and it had active bounds, the next steps
solve it and them in one QP (``_one_shot``): its least squares with their rows as equalities.
Where the levels above can be met within the bounds, meeting them is their optimum, so this is
the same level k, without the closed forms above it; where they cannot, DAQP finds the QP
infeasible and the cascade solves the step.

Rows that a level needs (active with a positive multiplier) hold at every optimum of it
and are fixed for the levels below, which keeps those small and away from degenerate
vertices (more active bounds than freedom, as when a level saturates the velocity limits).

Regularisation: the last level adds ``damping · vᵀ M v`` (M the joint metric, identity by
default), as the weighted QP does, so that one level *is* the weighted QP. The levels above
are exact.

After integration, Newton-chord iterations within the limits bring the contacts and the
top level back to their predicted position-level outcome (see ``projection_iterations``).

Metric: with M = diag(m), the cascade runs in ṽ = M^{1/2} v (Jacobian columns scaled by
m^{-1/2}), where least norm is least M-norm (seed 003, eq. 74).
"""

from __future__ import annotations

import functools
import itertools
import math
import time
from dataclasses import dataclass, field

import daqp
import numpy as np
from scipy.linalg import lapack

from .._index import as_slice
from ..constraints.base import Constraint
from ..tasks.base import Task
from ..tasks.inequality import InequalityTask
from .differential import StepResult, StepStatus
from .gain_ratio import GainRatioDamping
from . import qp as qp_module
from .qp import DAQP_EQUALITY, QProblem, daqp_active, make_backend

# The per-step paths write products as np.dot: on arrays this small, `@` (the matmul ufunc)
# costs about 1 µs more per call (numpy 2.4), tens of calls per step.

_FEASIBILITY_TOL = 1e-7   # accepted constraint violation of a level's step (units of v), clipped after
_SLACK_TOL = 1e-8         # an inequality row with a larger slack is violated at its optimum
_RANK_RCOND = 1e-9        # singular values (QR pivots) below this fraction of the largest are null
_DAMPED_RCOND = 1e-10     # damping below this fraction of ‖B‖²: the undamped least-norm step instead
_GRAM_RCOND = 1e-6        # Cholesky pivots² below this fraction of the largest: ill-conditioned, use QR or SVD
_MU = 1e-6                # relative proximal weight of the level QPs (their Hessians are semi-definite)
_PROX_ETA = 1e-12         # DAQP's proximal iterations stop when a step moves x by less than this / ε
_PROX_ITERATIONS = 20     # proximal iterations of a level QP on a generic backend, at most
_QP_TOLERANCE = 1e-8      # primal tolerance of the level QPs, at the finest
_POLISH_ITERATIONS = 40   # active-set changes allowed when making a QP's answer exact
_NEAR_ACTIVE = 1e-7       # a row this close to its bound at a generic backend's answer is active
_MOVING = 1e-12           # a row of D = (row) Z below this was fixed above: it constrains nothing
_PROJECTION_TOL = 1e-7    # position-level error (m, rad) the top-level projection may leave
# A chord step multiplies the error by about twice the ratio of the last two errors (‖J(q) − J(q₀)‖
# grows with the first correction); on the Talos benchmark's 30 targets the error after it was at
# most 12 · size² / previous. Below the tolerance by that bound, it is not evaluated.
_CHORD_RATE = 12.0
_EXACT_MAP = 1e-8         # |Jr P + I| below this: the projection's correction map meets its rows


@dataclass(frozen=True)
class LevelReport:
    """One priority level of a strict step.

    Attributes:
        priority: the tasks' priority (0 highest).
        tasks: names of its tasks.
        residual: ‖√W (J v − ẋ*)‖ of its equality tasks at the returned v.
        violation: ‖√W dist(C v, [lo, hi])‖ of its inequality rows at the returned v.
        method: ``closed_form``, ``active_set``, ``qp``, ``one_shot`` (met exactly as equality rows
            of the next QP level's problem, see ``TaskHierarchy.one_shot``), ``no_freedom``
            (nothing left to move) or ``failed`` (the backend failed at this level or above; the
            levels above stand).
        free_dims: dimension of the null space left to it by the levels above.
        seconds: wall time spent on the level (a run of closed forms is counted on its first level,
            a one-shot QP on its QP level).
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
    """A StepResult with one LevelReport per priority level (``levels``, made on first access)."""

    _levels: object = field(default=(), repr=False)  # the reports, or the function that makes them

    @property
    def levels(self) -> tuple:
        if callable(self._levels):
            self._levels = tuple(self._levels())
        return self._levels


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


def _top(x) -> float:
    """max(x) of a non-empty array (on small arrays argmax is a fraction of a reduction's cost)."""
    return float(x.flat[x.argmax()])


def _within(x, lo, hi) -> bool:
    """lo ≤ x ≤ hi everywhere."""
    return not np.count_nonzero((x < lo) | (x > hi))


def _split(M: np.ndarray, scale: float = 0.0):
    """QR of M (r x k): (Q1, Q2, R) with M = Q1 R and [Q1 Q2] orthogonal (r x r), so Q2 is an
    orthonormal basis of the complement of range(M); None when M is not of full column rank
    (k > r, or a pivot |R_ii| ≤ _RANK_RCOND · max(max_j |R_jj|, scale)).
    R is returned with LAPACK's reflectors below its diagonal: triangular solves read only
    its upper triangle."""
    r, k = M.shape
    if k > r:
        return None
    if k == 0:
        return np.zeros((r, 0)), np.eye(r), np.zeros((0, 0))
    qr, tau, _, info = lapack.dgeqrf(M)
    pivots = np.abs(qr.diagonal())
    if info or np.count_nonzero(pivots <= _RANK_RCOND * max(_top(pivots), scale)):
        return None
    Q = np.zeros((r, r), order="F")
    Q[:, :k] = qr
    Q = lapack.dorgqr(Q, tau, overwrite_a=1)[0]
    return Q[:, :k], Q[:, k:], qr[:k]


def _least_squares(B: np.ndarray, c: np.ndarray, yd=None, damping: float = 0.0, need_null: bool = False,
                   scale: float = 0.0):
    """y = argmin ‖B y − c‖² + damping ‖y − yd‖², the minimiser nearest yd when undamped, and an
    orthonormal basis of null(B) (columns) when need_null.

    c may be a matrix (one right-hand side per column; yd is then None = 0). Cholesky of the
    Gram matrix (B Bᵀ for a wide B, BᵀB for a tall one, which then has no null space) when it
    is well conditioned or damped; for the null space of a wide B, QR of Bᵀ,
    y = yd + Q1 R⁻ᵀ (c − B yd). Otherwise the SVD, with singular values below
    ``_RANK_RCOND · max(σ_max, scale)`` null: `scale` is the size of the rows before they were
    restricted to the freedom left, so that rows the levels above already fixed count for
    nothing. Damping below ``_DAMPED_RCOND · ‖B‖²`` would only amplify round-off: the undamped
    step is taken instead.
    """
    m, d = B.shape
    if d == 0:
        return np.zeros((0,) + np.shape(c)[1:]), (np.zeros((0, 0)) if need_null else None)
    if yd is not None:
        c = c - B @ yd
    wide = m <= d
    if m and not (need_null and wide):  # (a tall B of full column rank has no null space)
        gram = B @ B.T if wide else B.T @ B
        top = max(_top(gram.diagonal()), scale * scale)
        lam = damping if damping >= _DAMPED_RCOND * top else 0.0
        if lam:
            gram.flat[:: gram.shape[0] + 1] += lam
        L, info = lapack.dpotrf(gram, lower=1)
        if info == 0 and (lam or not np.count_nonzero(L.diagonal() ** 2 <= _GRAM_RCOND * top)):
            x = B.T @ lapack.dpotrs(L, c, lower=1)[0] if wide else lapack.dpotrs(L, B.T @ c, lower=1)[0]
            return (x if yd is None else yd + x), (np.zeros((d, 0)) if need_null else None)
    split = _split(B.T, scale) if wide else None
    if split is not None:
        Q1, Q2, R = split
        x = Q1 @ lapack.dtrtrs(R, c, trans=1)[0] if m else np.zeros((d,) + np.shape(c)[1:])
        null = Q2
    else:
        U, S, Vt = np.linalg.svd(B)
        rank = int((S > _RANK_RCOND * max(S[0] if S.size else 0.0, scale)).sum())
        x = Vt[:rank].T @ ((U[:, :rank] / S[:rank]).T @ c)
        null = Vt[rank:].T
    return (x if yd is None else yd + x), (null if need_null else None)


class _HardRows:
    """The hard inequality rows of a step, in v: the bounds and the general rows lo ≤ C v ≤ hi
    (G v ≤ h, then the inequality rows kept by the levels solved so far)."""

    _identity: dict = {}  # n -> (I_n, arange(n)): the rows of the bounds when nothing is fixed yet

    def __init__(self, lower, upper, G, h):
        self.lower, self.upper = lower, upper
        self.n = lower.shape[0]
        self._lo_tol, self._hi_tol = lower - _FEASIBILITY_TOL, upper + _FEASIBILITY_TOL
        self.blocks = [] if G is None else [(G, np.full(h.shape, -np.inf), h)]
        self._stack()

    @classmethod
    def identity(cls, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(I_n, arange(n)), made once per size."""
        if n not in cls._identity:
            cls._identity[n] = (np.eye(n), np.arange(n))
        return cls._identity[n]

    @functools.cached_property
    def bounded(self):
        return np.isfinite(self.lower) | np.isfinite(self.upper)

    def keep(self, C, lo, hi):
        """Inequality rows that the levels below must keep holding."""
        if C.shape[0]:
            self.blocks.append((C, lo, hi))
            self._stack()

    def _stack(self):
        self.C = np.concatenate([b[0] for b in self.blocks]) if self.blocks else None
        if self.C is not None:
            self.lo, self.hi = np.concatenate([b[1] for b in self.blocks]), np.concatenate([b[2] for b in self.blocks])

    def seen_from(self, v0, Z) -> "_Rows":
        """The rows as ``lo ≤ D z ≤ hi`` for v = v0 + Z z (Z None: z = v − v0, every coordinate a
        row, ±inf bounds kept). Rows that no longer move (fixed above) are left out; bounds that
        v0 crosses by a tolerance-level amount are widened to v0."""
        n = self.n
        lo, hi = self.lower - v0, self.upper - v0
        if Z is None:
            (D, ids), simple = self.identity(n), n
        else:
            ids = (self.bounded & (np.square(Z).sum(axis=1) > _MOVING * _MOVING)).nonzero()[0]
            D, simple = Z[ids], 0
            lo, hi = lo[ids], hi[ids]
        if self.C is not None:
            y0 = self.C @ v0
            CZ = self.C if Z is None else self.C @ Z
            rows = np.abs(CZ).max(axis=1, initial=0.0) > _MOVING
            D = np.concatenate((D, CZ[rows]))
            ids = np.concatenate((ids, n + np.flatnonzero(rows)))
            lo, hi = np.concatenate((lo, (self.lo - y0)[rows])), np.concatenate((hi, (self.hi - y0)[rows]))
        lo = lo - np.minimum(np.maximum(lo, 0.0), 1e-7)
        hi = hi - np.maximum(np.minimum(hi, 0.0), -1e-7)
        return _Rows(D, lo, hi, ids, simple)

    def hold(self, v) -> bool:
        """Do the rows hold at v (to _FEASIBILITY_TOL)?"""
        if not _within(v, self._lo_tol, self._hi_tol):
            return False
        tol = _FEASIBILITY_TOL
        return self.C is None or _within(self.C @ v, self.lo - tol, self.hi + tol)


@dataclass
class _Rows:
    """Hard rows seen from a level's freedom: lo ≤ D z ≤ hi; `ids` names them across levels and
    steps (coordinate i for a bound, n + j for general row j); the first `simple` rows are the
    identity (bounds of z itself)."""

    D: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    ids: np.ndarray
    simple: int

    def excess(self, z):
        """(y − hi, lo − y) at y = D z."""
        y = np.dot(self.D, z)
        return y - self.hi, self.lo - y

    def feasible(self, z) -> bool:
        over, under = self.excess(z)
        return bool(over.max(initial=-np.inf) <= _FEASIBILITY_TOL and under.max(initial=-np.inf) <= _FEASIBILITY_TOL)

    def active(self, W, sides):
        """The rows W held at their bound (side +1 upper, −1 lower) as Aw z ≤ bw, with equality."""
        return self.D[W] * sides[:, None], np.where(sides > 0, self.hi[W], -self.lo[W])

    def near_active(self, z, tol=_NEAR_ACTIVE):
        """Independent rows within tol of a bound at z (pivoted QR picks them): (W, sides)."""
        over, under = self.excess(z)
        up, down = np.flatnonzero(over >= -tol), np.flatnonzero((under >= -tol) & (over < -tol))
        W, sides = np.concatenate((up, down)), np.concatenate((np.ones(up.size), -np.ones(down.size)))
        if W.size:
            Aw = self.D[W] * sides[:, None]
            qr, jpvt, _, _, _ = lapack.dgeqp3(Aw.T)
            pivots = np.abs(qr.diagonal())
            rank = int((pivots > _RANK_RCOND * max(pivots.max(initial=0.0), 1.0)).sum())
            chosen = np.sort(jpvt[:rank] - 1)
            W, sides = W[chosen], sides[chosen]
        return W, sides


class _LevelLS:
    """A level's least squares in its freedom z:  ‖B z − c‖² + damping ‖z − zd‖²  (B = Jh Z,
    c = ẋ* − Jh v0, zd = −Zᵀ v0: least ‖z − zd‖ is least ‖v‖)."""

    def __init__(self, Jh, eh, v0, Z, damping, below: bool):
        self.Jh, self.v0, self.Z = Jh, v0, Z
        self.B = Jh if Z is None else np.dot(Jh, Z)
        self.c = eh - np.dot(Jh, v0)
        self.damping, self.below = damping, below
        self.H = None  # BᵀB, once a QP has formed it

    @functools.cached_property
    def zd(self):
        return -self.v0 if self.Z is None else -np.dot(self.v0, self.Z)

    @functools.cached_property
    def scale(self) -> float:
        """Size of the level's rows before they were restricted to its freedom (for rank decisions)."""
        return _top(np.abs(self.Jh)) if self.Jh.size else 0.0

    def closed_form(self):
        """(z, freedom left below or None for the last level) with no hard row held."""
        return _least_squares(self.B, self.c, self.zd, self.damping, self.below, self.scale)

    def solve(self, Aw, bw, free: bool = False):
        """Optimum with the rows Aw z = bw held: (z, μ, |gradient|max, freedom), with μ the
        multipliers of Aw z ≤ bw (all ≥ 0 at an optimum of the inequality-constrained level) and,
        when `free`, an orthonormal basis of what the level and those rows leave below; None when
        the rows are dependent."""
        B, c, zd = self.B, self.c, self.zd
        if not Aw.shape[0]:
            z, null = _least_squares(B, c, zd, self.damping, free, self.scale)
            return z, np.zeros(0), 0.0, null
        split = _split(Aw.T)
        if split is None:
            return None
        Q1, Q2, R = split
        zp = Q1 @ lapack.dtrtrs(R, bw, trans=1)[0]
        y, null = _least_squares(B @ Q2, c - B @ zp, (zd - zp) @ Q2, self.damping, free, self.scale)
        z = zp + Q2 @ y
        g = (B @ z - c) @ B + self.damping * (z - zd)
        mu = -lapack.dtrtrs(R, Q1.T @ g)[0]
        return z, mu, float(np.abs(g).max(initial=0.0)), (None if null is None else Q2 @ null)

    def freedom(self, Aw):
        """Orthonormal basis (r x ·) of what the level and the independent rows Aw held leave to the
        levels below: empty when [Aw; B] has full column rank (Cholesky of its Gram matrix tells),
        else from QR."""
        r = self.B.shape[1]
        if not Aw.shape[0]:
            return _least_squares(self.B, np.zeros(self.B.shape[0]), need_null=True, scale=self.scale)[1]
        if Aw.shape[0] >= r:  # (independent rows: they fix everything)
            return np.zeros((r, 0))
        if Aw.shape[0] + self.B.shape[0] >= r:
            gram = (np.dot(self.B.T, self.B) if self.H is None else self.H) + np.dot(Aw.T, Aw)
            L, info = lapack.dpotrf(gram, lower=1)
            if info == 0 and not np.count_nonzero(L.diagonal() <= math.sqrt(_GRAM_RCOND * _top(gram.diagonal()))):
                return np.zeros((r, 0))
        split = _split(Aw.T)
        if split is None:  # (dependent held rows: those of a degenerate vertex)
            M = np.concatenate((Aw, self.B))
            return _least_squares(M, np.zeros(M.shape[0]), need_null=True, scale=max(self.scale, 1.0))[1]
        Q2 = split[1]
        return Q2 @ _least_squares(self.B @ Q2, np.zeros(self.B.shape[0]), need_null=True, scale=self.scale)[1]


def _as_qproblem(H, f, rows: _Rows) -> QProblem:
    """½ xᵀH x + fᵀx  s.t. rows.lo ≤ D x ≤ rows.hi as a QProblem: the first rows.simple rows as the bounds
    of x, the others as one-sided rows G x ≤ h (those with a finite side)."""
    s = rows.simple
    D, lo, hi = rows.D[s:], rows.lo[s:], rows.hi[s:]
    up, down = np.isfinite(hi), np.isfinite(lo)
    G = np.concatenate((D[up], -D[down])) if up.any() or down.any() else None
    h = None if G is None else np.concatenate((hi[up], -lo[down]))
    return QProblem(H, f, rows.lo[:s] if s else None, rows.hi[:s] if s else None, G, h)


class TaskHierarchy:
    """Solves DifferentialIK steps level by level (``hierarchy="strict"``), or as one weighted level.

    Built by DifferentialIK; uses its robot, its task stacking, its constraint evaluation and
    its integration, and adds the cascade and the top-level projection.

    Args:
        ik: the DifferentialIK.
        strict: one level per priority (True) or every task in one weighted level (False:
            the weighted QP, extended by inequality tasks).
        projection_iterations: iterations, at most (a Gauss–Newton step, then chord steps),
            that bring the top level's equality tasks and the contacts back to the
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
            (``_one_shot``; True). Without hard equalities or general rows only.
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
            self.levels.append(_Level(priority, [ik.tasks[i] for i in eq], [ik.tasks[i] for i in ineq], rows(eq), rows(ineq)))
        if not self.levels:  # no task: still find the least-norm v that meets the constraints
            self.levels.append(_Level(0, [], [], slice(0, 0), slice(0, 0)))
        # Runs of consecutive levels of equality tasks (the last excepted): one QR gives their closed
        # forms (see _closed_forms): the levels, their stacked rows, where each level's rows end
        self._runs: dict[int, tuple] = {}
        all_rows = np.arange(offsets[-1])
        simple = [bool(lvl.equality) and not lvl.inequality for lvl in self.levels[:-1]]
        for k in range(len(simple)):
            ks = list(itertools.takewhile(lambda i: simple[i], range(k, len(simple))))
            if len(ks) >= 2:
                index = [all_rows[self.levels[i].eq_rows] for i in ks]
                self._runs[k] = (ks, as_slice(np.concatenate(index).tolist()), np.cumsum([0] + [i.size for i in index]).tolist())
        # Levels k ≥ 1 that one DAQP QP may solve with every level above (all of equality tasks):
        # k -> the rows of the levels above it (see _one_shot)
        self._shootable: dict[int, slice | np.ndarray] = {}
        self._upto: dict[int, slice | np.ndarray] = {}  # k -> the rows of the levels up to k
        for k in range(1, len(self.levels)):
            if all(lvl.equality and not lvl.inequality for lvl in self.levels[: k + 1]):
                self._shootable[k] = as_slice(np.concatenate([all_rows[lvl.eq_rows] for lvl in self.levels[:k]]).tolist())
                self._upto[k] = as_slice(np.concatenate([all_rows[lvl.eq_rows] for lvl in self.levels[: k + 1]]).tolist())
        self._rows_above = np.cumsum([0] + [all_rows[lvl.eq_rows].size for lvl in self.levels]).tolist()
        self._contacts: list[Constraint] = [c for c in ik.constraints if hasattr(c, "task") and hasattr(c, "residual")]
        # What the projection corrects: the contacts' tasks, then the top level's equality tasks (split
        # after the first group: the contacts, else the top level)
        groups = [g for g in ([c.task for c in self._contacts], list(self.levels[0].equality)) if g]
        self._projected = ([t for group in groups for t in group], sum(t.dim for t in groups[0]) if groups else 0)
        # Rows of the stack (the next level's) that the projection must leave unchanged
        below = self.levels[1:2]
        self._keep_rows = as_slice([r for lvl in below for r in np.concatenate((all_rows[lvl.eq_rows], all_rows[lvl.ineq_rows])).tolist()])
        # Level QPs stop at a primal tolerance of 1e-8 at the finest: at the degenerate vertex of a
        # saturated level (more active bounds than free dimensions) DAQP reports feasible problems
        # infeasible below that.
        self.backend = ik.backend
        if ik.backend.tolerance < _QP_TOLERANCE and type(ik.backend).__module__ == qp_module.__name__:
            self.backend = make_backend(ik.backend.name, _QP_TOLERANCE)
        self._daqp_native = isinstance(self.backend, qp_module.DaqpBackend)
        self._daqp = None
        # The last level's damping, raised after a step that overshot it (gain_ratio.py). The levels
        # above stay exact: a level's ratio there also reads the second-order effect of the motion
        # of the levels below it, which its own damping cannot remove.
        self.damping_control = GainRatioDamping(ik.damping, ik._target_tasks) if adapt_damping and self.levels[-1].equality else None
        self.reset()
        self._qp_info = (None, "")  # the last level QP handed to a backend, and its status text
        self.active_set_iterations = 8
        self.one_shot = True

    def reset(self) -> None:
        """Forget the warm starts: a step after it depends only on its arguments."""
        self._warm: dict[int, np.ndarray] = {}  # per level: a generic backend's previous answer
        self._active: dict[int, tuple] = {}  # per level: rows active at the previous step (ids, sides)
        self._positions: dict[int, tuple] = {}  # per level: (ids of the rows then, positions of those active)
        self._models: dict[int, tuple] = {}  # per level: (its rows and freedom, the DAQP model solving its QP)
        self._shot: int | None = None  # the level solved in one shot with the levels above (see _one_shot)
        self._shot_model: tuple | None = None  # (its level and sizes, the DAQP model of that QP, its constraint matrix)
        self._bounded_model, self._bounded = None, None  # the projection's DAQP model, the shape of its rows
        if self.damping_control is not None:
            self.damping_control.reset()

    # ------------------------------------------------------------------ one step
    def step(self, q: np.ndarray, dt: float) -> HierarchicalStepResult:
        ik, robot = self.ik, self.ik.robot
        robot.update(q, copy=False)  # (q: DifferentialIK.step's validated copy)
        values, J, e, w, r = ik._stack_tasks(dt)
        control, damping = self.damping_control, None
        if control is not None:  # the last level's rows
            rows = self.levels[-1].eq_rows
            r_last, w_last = r[rows], w[rows]
            damping = control.update(q, r_last, w_last)
        lower, upper, G, h, A, b, relaxed = ik._evaluate_constraints(q, dt)
        v, status, reports, qp, backend_status = self.solve(J, e, w, values, dt, lower, upper, G, h, A, b, damping)
        if relaxed and status == StepStatus.OK:
            status = StepStatus.RELAXED
        v = np.minimum(np.maximum(v, lower), upper)
        eager = {t.name: t.errors(robot, values[t.name]) for t in ik._robot_error_tasks}
        q_next = ik._integrate(q, v, dt)
        if self.strict and self.projection_iterations > 0:
            q_next = self._project(q_next, v, dt, lower, upper, values, J, w, r, G)
        if control is not None and self._last_moved:  # (a last level with no freedom left took no step of its own)
            control.expect(q_next, r_last, w_last, J[rows], v, dt)
        ik.v_prev = v
        ik._warm = v
        return HierarchicalStepResult(q_next, v, status, values, qp, backend_status, ik._task_tuple, eager, reports)

    # ------------------------------------------------------------------ the cascade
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
        self._qp_info = (None, "")
        # v = v + Z z: Z an orthonormal basis of the freedom the rows fixed so far leave (None: all)
        v, Z = np.zeros(n), None
        if A is not None and A.shape[0]:  # hard equalities (contacts) come first
            v, Z = _least_squares(A, b, need_null=True)
            if np.abs(A @ v - b).max() > 1e-6:
                status = StepStatus.INFEASIBLE
        hard = None  # the hard rows, made when a level is solved after the one shot
        sw = np.sqrt(w)
        Jw, ew = J * sw[:, None], sw * e  # weighted rows: level k minimises ‖Jw v − ew‖² over its rows
        ineq, methods, times, frees = {}, [], [], []
        failed = False
        last_k = len(self.levels) - 1
        solved, broken = {}, None  # from a run of closed forms: level -> (v, Z) after it; the level it stopped at
        plain = self._daqp_native and Z is None and G is None  # (no contacts, no general rows: the one shot may apply)
        shot, self._shot, start = self._shot, None, 0
        if shot is not None and plain and self.one_shot:
            t0 = time.perf_counter()
            out = self._one_shot(shot, Jw, ew, lower, upper, shot == last_k, damping)
            if out is not None:
                v, Z = out
                start = shot + 1
                methods += ["one_shot"] * shot + ["qp"]
                frees += [n - used for used in self._rows_above[: shot + 1]]
                times += [0.0] * shot + [time.perf_counter() - t0]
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
                hard = _HardRows(lower, upper, G, h)
            if k in self._runs and k not in solved and k != broken:
                solved, broken = self._closed_forms(self._run(k), Jw, ew, v, Z, hard)
            if k in solved:
                v, Z = solved[k]
                methods.append("closed_form")
                self._active.pop(k, None)
                times.append(time.perf_counter() - t0)
                continue
            last = k == last_k
            lam = (ik.damping if damping is None else damping) if last else 0.0
            ls = _LevelLS(Jw[lvl.eq_rows], ew[lvl.eq_rows], v, Z, lam, not last)
            if k in ineq:
                method, z, kept, failure = self._inequality_level(k, ls, hard.seen_from(v, Z), v, Z, ineq[k], hard)
            else:
                method, z, kept, failure = self._equality_level(k, ls, hard, v, Z, k != broken)
            if z is None:
                status, failed = failure, True
            else:
                v = v + (z if Z is None else np.dot(Z, z))
                if not last:
                    if kept is not None:
                        Z = kept if Z is None else np.dot(Z, kept)
            if (plain and self.one_shot and method == "qp" and k in self._shootable and k in self._active
                    and all(m == "closed_form" for m in methods) and self._met(self._shootable[k], Jw, ew, v)):
                self._shot = k  # the levels above met exactly, level k at active bounds: one QP next step
            methods.append(method)
            times.append(time.perf_counter() - t0)
        # The hard constraints hold at the answer, or they cannot be met (a one-shot QP that nothing
        # changed after holds them to DAQP's tolerance)
        if status == StepStatus.OK and not (start and hard is None):
            if not (_within(v, lower - 1e-6, upper + 1e-6) and (G is None or _within(G @ v, -np.inf, h + 1e-6))
                    and (A is None or not A.shape[0] or _within(A @ v, b - 1e-6, b + 1e-6))):
                status = StepStatus.INFEASIBLE
        self._last_moved = methods[-1] not in ("no_freedom", "failed")
        reports = functools.partial(self._reports, v, Jw, ew, ineq, methods, frees, times)
        qp_last, backend_status = self._qp_info
        return (v if scale is None else v * scale), status, reports, qp_last, backend_status

    @staticmethod
    def _met(rows, Jw, ew, v) -> bool:
        """Are the weighted rows met exactly at v (to round-off)?"""
        e = ew[rows]
        return _top(np.abs(np.dot(Jw[rows], v) - e)) <= 1e-9 * (1.0 + _top(np.abs(e)))

    def _one_shot(self, k, Jw, ew, lower, upper, last: bool, damping):
        """Levels 0 … k as one DAQP QP: level k's least squares under the bounds, with the rows of
        the levels above as equalities,

            minimise ‖s‖² + damping ‖v‖²  s.t.  E v = e,  B v − s = c,  lower ≤ v ≤ upper

        (s the residual of level k's rows B v ≈ c: a diagonal Hessian, which DAQP factors for free,
        where BᵀB would be a dense semi-definite one; its proximal iterations make the answer
        exact). When the levels above can all be met within the bounds, meeting them *is* their
        optimum, which the cascade keeps fixed below, so this is the cascade's level k — without
        the QR closed forms above it and the QP in the freedom they leave. Used at the steps after
        one where the levels above were met and level k had active bounds; the model keeps DAQP's
        working set from step to step.

        Returns (v, freedom left below: orthonormal columns, or None for the last level), or None
        when DAQP does not solve it (the levels above cannot all be met within the bounds): the
        cascade then solves the step."""
        rows = self._upto[k]  # [E; B] and [e; c]
        EB, ec = Jw[rows], ew[rows]
        m, n = EB.shape
        p = self.levels[k].equality_dim
        lam = (self.ik.damping if damping is None else damping) if last else 0.0
        hi, lo = np.concatenate((upper, ec)), np.concatenate((lower, ec))
        model = self._shot_model
        try:
            if model is not None and model[0] == (k, n, m, lam):
                _, model, A = model
                A[:, :n] = EB
                model.update(A=A, bupper=hi, blower=lo)
            else:
                H = np.diag(np.concatenate((np.full(n, lam), np.ones(p))))
                A = np.zeros((m, n + p))
                A[:, :n], A[m - p:, n:] = EB, -np.eye(p)
                sense = np.zeros(hi.shape[0], dtype=np.int32)
                sense[n:] = DAQP_EQUALITY  # the rows above and the residual's definition
                previous = self._active.get(k)  # the cascade's level k at the previous step: its active bounds
                if previous is not None:
                    ids, sides = previous
                    own = ids < n
                    sense[ids[own]] = daqp_active(sides[own])
                model = daqp.Model()
                model.setup(H, np.zeros(n + p), A, hi, lo, sense)
                prox = 0.0 if lam >= _MU else _MU  # (the Hessian's largest entry is 1)
                model.settings = {"primal_tol": self.backend.tolerance, "eps_prox": prox, "eta_prox": _PROX_ETA}
                self._shot_model = ((k, n, m, lam), model, A)
            x, _, exitflag, info = model.solve()
        except Exception:  # (the cascade solves the step and reports what fails)
            self._shot_model = None
            return None
        if exitflag < 1 or not math.isfinite(np.dot(x, x)):
            self._shot_model = None
            return None
        v, size = x[:n], np.abs(info["lam"][:n])  # (the bounds' multipliers)
        top = _top(size)
        if top > 0.0:  # (no bound active: the closed forms are exact and cheaper next step)
            self._shot = k
        if last:
            return v, None
        # What the levels below may still move: null([E; B; the needed bounds]), the bounds needed those
        # with a multiplier. It is {0} when the rows [E; B] on the other coordinates have full column
        # rank (QR pivots tell); else its basis
        others = size <= 1e-9 * (1.0 + top)
        F = EB[:, others]
        if not F.shape[1]:
            return v, np.zeros((n, 0))
        if F.shape[0] >= F.shape[1]:
            qr, _, _, info = lapack.dgeqrf(F)
            pivots = np.abs(qr.diagonal())
            if info == 0 and pivots.min() > _RANK_RCOND * pivots.max():
                return v, np.zeros((n, 0))
        basis = _least_squares(F, np.zeros(F.shape[0]), need_null=True, scale=_top(np.abs(F)))[1]
        null = np.zeros((n, basis.shape[1]))
        null[others] = basis
        return v, null

    def _run(self, k):
        """The run of closed-form levels from k, up to the first that DAQP starts warm (it had
        active rows at the previous step, see _equality_level)."""
        ks, index, offsets = self._runs[k]
        if self._daqp_native:
            for i, j in enumerate(ks):
                if j in self._active:
                    ks, offsets = ks[:i], offsets[: i + 1]
                    break
        return ks, index, offsets

    @staticmethod
    def _closed_forms(run, Jw, ew, v0, Z, hard: _HardRows):
        """The closed forms of a run of levels (equality tasks, not the last) from one QR.

        Their rows stacked in z, [B_k; B_k+1; …]ᵀ = Q R: the columns of Q for level i span its rows
        in what the levels before it leave, so its least-norm step is Q_i w_i with Rᵀ w = c − B zd
        (forward substitution), and the columns after them are the freedom it leaves — the
        per-level closed forms, nested. Returns ({level: (v, Z) after it} for the levels in order
        up to the first whose rows are rank-deficient or whose closed form breaks a hard row, the
        level whose closed form broke a hard row or None)."""
        ks, index, offsets = run
        if len(ks) < 2:
            return {}, None
        Jh = Jw[index][: offsets[-1]]
        B = Jh if Z is None else np.dot(Jh, Z)
        r = B.shape[1]
        m = sum(1 for end in offsets[1:] if end <= r)  # levels whose rows fit
        if m < 1:
            return {}, None
        rows = offsets[m]
        qr, tau, _, info = lapack.dgeqrf(B[:rows].T)
        if info:
            return {}, None
        pivots = np.abs(qr.diagonal())
        scale = _top(pivots) if Z is None else max(_top(pivots), _top(np.abs(Jh[:rows])))  # (rows fixed above: round-off)
        small = pivots <= _RANK_RCOND * scale
        if np.count_nonzero(small):  # a rank-deficient level and those after it take their own closed form (SVD)
            first = int(small.argmax())
            m = sum(1 for end in offsets[1:] if end <= first)
            if m < 1:
                return {}, None
            rows = offsets[m]
        Q = np.zeros((r, r), order="F")
        Q[:, :rows] = qr[:, :rows]
        Q = lapack.dorgqr(Q, tau[:rows], overwrite_a=1)[0]
        zd = -v0 if Z is None else -np.dot(v0, Z)
        c = ew[index][:rows] - np.dot(Jh[:rows], v0) - np.dot(B[:rows], zd) if v0.any() else ew[index][:rows]
        w = lapack.dtrtrs(qr[:rows, :rows], c, trans=1)[0]
        solved, z = {}, zd
        for i in range(m):
            a, b = offsets[i], offsets[i + 1]
            z = z + np.dot(Q[:, a:b], w[a:b])
            v = v0 + (z if Z is None else np.dot(Z, z))
            if not hard.hold(v):
                return solved, ks[i]
            solved[ks[i]] = (v, Q[:, b:] if Z is None else np.dot(Z, Q[:, b:]))
        return solved, None

    def _equality_level(self, k, ls: _LevelLS, hard: _HardRows, v0, Z, closed_form: bool = True):
        """A level of equality tasks at v = v0 + Z z: (method, z or None, freedom left below or None,
        failure status).

        The closed form first, unless DAQP solves the level's QP and the level had active rows
        at the previous step (warm-started with them, its QP costs no more than the closed form's
        check) or its closed form is known to break a hard row (`closed_form` False)."""
        native = self._daqp_native
        skip = native and (k in self._active or not closed_form)
        if not skip:
            z, free = ls.closed_form()
            if hard.hold(v0 + (z if Z is None else np.dot(Z, z))):
                self._active.pop(k, None)
                return "closed_form", z, free, None
        rows = hard.seen_from(v0, Z)
        if not skip and self.active_set_iterations and not native:  # the backend's QP is costly: guess first
            settled = self._settle(ls, rows, *self._guess(k, rows, z), self.active_set_iterations)
            if settled is not None:
                return self._settled(k, "active_set", ls, rows, settled)
        z, W, sides, failure = self._level_backend(k, ls, rows)
        if z is not None and native:  # DAQP's optimum is exact, its multipliers tell the needed rows
            if not W.size:
                self._active.pop(k, None)
                return "qp", z, ls.freedom(rows.D[:0]) if ls.below else None, None
            lam, sides = sides, np.sign(sides)
            self._remember(k, rows, W, sides)
            size = np.abs(lam)
            needed = W[size > 1e-9 * (1.0 + _top(size))]
            return "qp", z, ls.freedom(rows.D[needed]) if ls.below else None, None
        method = "qp"
        if z is None:
            # The backend failed although the previous level's point meets every hard row (ProxQP
            # and OSQP misreport some degenerate levels infeasible): active-set iterations from there
            origin = np.zeros(ls.B.shape[1])
            if not rows.feasible(origin):
                self._active.pop(k, None)
                return "failed", None, None, failure
            method, z, (W, sides) = "active_set", origin, rows.near_active(origin)
        settled = self._settle(ls, rows, W, sides, _POLISH_ITERATIONS)
        if settled is not None:
            return self._settled(k, method, ls, rows, settled)
        self._active.pop(k, None)
        if method == "qp":  # the QP's answer as it is: its rows fixed, the bounds left to hold below
            return method, z, ls.freedom(rows.D[:0]) if ls.below else None, None
        return "failed", None, None, failure

    def _settled(self, k, method, ls: _LevelLS, rows: _Rows, settled):
        """(method, z, freedom left below, None) of a level settled by the active set."""
        z, W, sides, mu, gmax, free = settled
        self._remember(k, rows, W, sides)
        needed = mu > 1e-9 * (1.0 + gmax)
        if ls.below and np.count_nonzero(needed) < needed.size:  # weakly active rows stay free below: fix only the others
            free = ls.freedom(rows.D[W[needed]])
        return method, z, free, None

    def _remember(self, k, rows: _Rows, W, sides):
        """Rows W (positions in rows, at their sides) active at level k, for the next step's warm start."""
        self._active[k] = (rows.ids[W], sides)
        self._positions[k] = (rows.ids.tobytes(), W)

    def _previous(self, k, rows: _Rows):
        """The rows active at level k at the previous step that are rows now: (W, sides), or None."""
        previous = self._active.get(k)
        if previous is None or not rows.ids.size:
            return None
        ids, sides = previous
        if self._positions[k][0] == rows.ids.tobytes():  # the same rows as then: the same positions
            return self._positions[k][1], sides
        pos = np.minimum(np.searchsorted(rows.ids, ids), rows.ids.size - 1)
        found = rows.ids[pos] == ids
        return pos[found], sides[found]

    def _guess(self, k, rows: _Rows, z):
        """Rows to hold first: those active at the previous step, else those the closed form crosses."""
        previous = self._previous(k, rows)
        if previous is not None:
            return previous
        over, under = rows.excess(z)
        up, down = np.flatnonzero(over > _FEASIBILITY_TOL), np.flatnonzero(under > _FEASIBILITY_TOL)
        return np.concatenate((up, down)), np.concatenate((np.ones(up.size), -np.ones(down.size)))

    @staticmethod
    def _settle(ls: _LevelLS, rows: _Rows, W, sides, iterations: int):
        """Primal–dual active set from the guess (W, sides): hold the rows W at their bounds, take the
        level's least squares, then hold the most crossed row, or else free the held row of most
        negative multiplier, until neither is left (the KKT conditions: the exact optimum).

        Returns (z, W, sides, μ, |gradient|max, freedom left below), or None when it does not settle
        within `iterations` changes or the held rows are dependent (a degenerate vertex)."""
        tol = _FEASIBILITY_TOL
        for _ in range(iterations + 1):
            solved = ls.solve(*rows.active(W, sides), free=ls.below)
            if solved is None:
                return None
            z, mu, gmax, free = solved
            over, under = rows.excess(z)
            over[W] = under[W] = -np.inf
            i, j = int(np.argmax(over)), int(np.argmax(under))
            worst = max(over[i], under[j])
            if worst > tol:  # hold the most crossed row
                W, sides = np.append(W, i if over[i] >= under[j] else j), np.append(sides, 1.0 if over[i] >= under[j] else -1.0)
            elif mu.size and mu.min() < -1e-9 * (1.0 + gmax):  # free the held row that pulls the wrong way most
                keep = np.arange(W.size) != int(np.argmin(mu))
                W, sides = W[keep], sides[keep]
            else:
                return z, W, sides, mu, gmax, free
        return None

    def _level_backend(self, k, ls: _LevelLS, rows: _Rows):
        """The level's QP in z on the backend: (z, active rows W, their sides, failure status); z is None
        on failure.

        DAQP is called natively, warm-started with the previous step's active rows (its model is
        kept while the level's rows and freedom are the same, and keeps its working set): its
        working set is the active set and, instead of the sides, its multipliers are returned
        (their signs are the sides); its proximal iterations (to _PROX_ETA) handle the
        semi-definite Hessian and make its answer exact. Other backends get the QP with a proximal term; their active set is
        read off the answer (rows within _NEAR_ACTIVE of a bound)."""
        if not self._daqp_native:
            qp, text, z, s = self._level_qp(k, ls, rows, None, 1)
            self._qp_info = (qp, text)
            if z is None:
                return None, None, None, StepStatus.INFEASIBLE if s is not None else StepStatus.SOLVER_FAILED
            return (z, *rows.near_active(z), None)
        B = ls.B
        ls.H = H = np.dot(B.T, B)
        f = -np.dot(ls.c, B)
        prox = _MU * max(1.0, _top(H.diagonal()))
        if ls.damping:
            H = H.copy()  # (ls.H stays BᵀB)
            H.flat[:: H.shape[0] + 1] += ls.damping
            f = f - ls.damping * ls.zd
            prox = 0.0 if ls.damping >= prox else prox  # definite enough: no proximal iterations
        D = rows.D[rows.simple:]
        shape = (rows.ids.tobytes(), H.shape[0])
        model = self._models.get(k)
        settings = {"primal_tol": self.backend.tolerance, "eps_prox": prox, "eta_prox": _PROX_ETA}
        try:
            if model is not None and model[0] == shape:  # the same rows as at the previous step: the model
                model = model[1]                           # keeps its working set (the warm start)
                model.settings = settings
                # (no general rows: DAQP's update fails on an empty A, which cannot have changed)
                model.update(H=H, f=f, A=D if D.shape[0] else None, bupper=rows.hi, blower=rows.lo)
                x, _, exitflag, info = model.solve()
            else:
                sense = np.zeros(rows.lo.shape[0], dtype=np.int32)
                previous = self._previous(k, rows)
                if previous is not None:  # warm start: the previous step's active rows
                    sense[previous[0]] = daqp_active(previous[1])
                model = daqp.Model()
                model.setup(H, f, D, rows.hi, rows.lo, sense)
                model.settings = settings
                x, _, exitflag, info = model.solve()
                self._models[k] = (shape, model)
            if exitflag < 1:  # from scratch, in case the warm start misled it (dependent rows, cycling)
                x, _, exitflag, info = daqp.solve(H, f, D, rows.hi, rows.lo, np.zeros(rows.lo.shape[0], dtype=np.int32),
                                                  **settings)
                self._models.pop(k, None)
        except Exception as exc:  # a backend error is a status, never a crash of the step
            self._qp_info = (None, f"daqp raised {type(exc).__name__}: {exc}")
            return None, None, None, StepStatus.SOLVER_FAILED
        self._qp_info = (None, qp_module._daqp_status(exitflag))  # (no QProblem: DAQP took the rows two-sided)
        if exitflag < 1 or not math.isfinite(np.dot(x, x)):
            return None, None, None, StepStatus.INFEASIBLE if exitflag == -1 else StepStatus.SOLVER_FAILED
        lam = info["lam"]
        W = lam.nonzero()[0]
        return x, W, lam[W], None

    def _level_qp(self, k, ls: _LevelLS, rows: _Rows, ineq, iterations: int):
        """The QP of one level on the backend, in x = (z, s) with s the slack of its inequality rows.

        minimise ‖B z − c‖² + damping ‖z − zd‖² + ‖s‖²_W  s.t.  lo ≤ D z ≤ hi (the hard rows),
        lo_k ≤ C z − s ≤ hi_k (its inequality rows, `ineq` = (C Z, lo_k, hi_k, W) relative to v0,
        or None). The Hessian is only semi-definite: proximal iterations (+ μ‖x − x_c‖², the
        centre x_c moved to each solution) keep it well conditioned for the backend and converge
        to the exact optimum, which a fixed μ‖x‖² would bias.

        Returns (QProblem, backend status, z, slack); z is None on failure, and then slack is None
        when the backend gave no answer, an empty array when it found no feasible x.
        """
        B = ls.B
        r = B.shape[1]
        p = 0 if ineq is None else ineq[0].shape[0]
        Hzz = B.T @ B
        mu = _MU * max(1.0, float(Hzz.diagonal().max(initial=0.0)))
        H = np.zeros((r + p, r + p))
        H[:r, :r] = Hzz
        H.flat[:: r + p + 1] += mu
        H.flat[: r * (r + p + 1): r + p + 1] += ls.damping
        c0 = np.zeros(r + p)
        c0[:r] = -(ls.c @ B) - ls.damping * ls.zd
        if p:
            CZ, lo, hi, wi = ineq
            H[r:, r:] += np.diag(wi)
            D = np.zeros((rows.D.shape[0] + p, r + p))
            D[: rows.D.shape[0], :r] = rows.D
            D[rows.D.shape[0]:, :r], D[rows.D.shape[0]:, r:] = CZ, -np.eye(p)
            rows = _Rows(D, np.concatenate((rows.lo, lo)), np.concatenate((rows.hi, hi)), rows.ids, 0)
        qp = _as_qproblem(H, c0.copy(), rows)
        warm = self._warm.get(k)
        x = warm if warm is not None and warm.shape == c0.shape else None
        centre = np.zeros(r + p)
        for _ in range(iterations):
            qp.c = c0 - mu * centre
            sol = self.backend.solve(qp, x)
            if sol.x is None:
                return qp, sol.status, None, None
            if not sol.success or qp.violation(sol.x) > 1e-6:
                # v0 (x = 0) meets every constraint unless the hard ones cannot be met at all
                feasible = qp.violation(np.zeros(r + p)) <= 1e-9 and p == 0
                return qp, sol.status, None, None if feasible else np.zeros(0)
            x = sol.x
            step = abs(x - centre).max()
            centre = x
            if step <= 1e-12 * (1.0 + abs(x).max()):
                break
        self._warm[k] = x
        return qp, sol.status, x[:r], x[r:]

    def _inequality_level(self, k, ls: _LevelLS, rows: _Rows, v0, Z, ineq, hard: _HardRows):
        """A level with inequality rows (C, lo, hi, W in v): (method, z, freedom left below, failure).

        Its rows that hold at its optimum are kept as hard rows below; those it cannot meet are
        fixed where they ended, with its equality rows and the hard rows it needs."""
        C, lo, hi, wi = ineq
        y0 = C @ v0
        CZ = C if Z is None else C @ Z
        own = (CZ, lo - y0, hi - y0, wi)
        z, free = ls.closed_form()
        y = CZ @ z
        tol = _FEASIBILITY_TOL
        if rows.feasible(z) and (own[1] - tol <= y).all() and (y <= own[2] + tol).all():
            if ls.below:
                hard.keep(C, lo, hi)
            return "closed_form", z, free, None
        qp, text, z, s = self._level_qp(k, ls, rows, own, _PROX_ITERATIONS)
        self._qp_info = (qp, text)
        if z is None:
            return "failed", None, None, StepStatus.INFEASIBLE if s is not None else StepStatus.SOLVER_FAILED
        if not ls.below:
            return "qp", z, None, None
        hold = np.abs(s) <= _SLACK_TOL
        needed = self._needed_rows(ls, rows, z, own, hold, s)
        F = np.concatenate((ls.B, CZ[~hold], rows.D[needed]))
        scale = max(ls.scale, float(abs(CZ[~hold]).max(initial=0.0)), 1.0 if needed.size else 0.0)
        free = _least_squares(F, np.zeros(F.shape[0]), need_null=True, scale=scale)[1]
        hard.keep(C[hold], lo[hold], hi[hold])
        return "qp", z, free, None

    @staticmethod
    def _needed_rows(ls: _LevelLS, rows: _Rows, z, own, hold, slack) -> np.ndarray:
        """Hard rows active at a level's optimum z with a positive multiplier (positions in rows).

        Such a row holds with equality at every optimum of the level (complementary slackness
        holds between any optimal primal and dual pair), so the levels below may treat it as
        fixed: at a saturated level this removes the degenerate vertex (more active bounds than
        free dimensions) that the backends of the levels below choke on. Multipliers: the
        least-squares solution of g + Σ σ_i μ_i d_i + Σ λ_j c_j = 0 over the active hard rows and
        the level's held rows at a bound, with g the gradient of the level in z (its violated
        inequality rows pull with w s); used only when it is exact and of the right signs, i.e.
        a KKT certificate."""
        tol = _FEASIBILITY_TOL
        over, under = rows.excess(z)
        side = np.where(over >= -tol, 1.0, 0.0) - np.where(under >= -tol, 1.0, 0.0)
        idx = np.flatnonzero(side)
        if idx.size == 0:
            return idx
        CZ, lo, hi, wi = own
        y = CZ[hold] @ z
        at_hi, at_lo = y >= hi[hold] - tol, y <= lo[hold] + tol
        M = np.concatenate((rows.D[idx] * side[idx][:, None], CZ[hold][at_hi], -CZ[hold][at_lo])).T
        g = (ls.B @ z - ls.c) @ ls.B + (wi * slack) @ CZ
        y, *_ = np.linalg.lstsq(M, -g, rcond=1e-10)
        scale = 1e-9 * (1.0 + abs(g).max())
        if abs(M @ y + g).max() > 1e3 * scale or (y < -1e3 * scale).any():
            return idx[:0]  # not a KKT certificate (degenerate or inexact): fix nothing
        return idx[y[: idx.size] > 1e3 * scale * max(1.0, abs(y).max())]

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

    def _bounded_correction(self, A, err, lo, hi):
        """The projection's correction on DAQP: δ = argmin ‖δ‖² s.t. A δ = [−err; 0], lo ≤ δ ≤ hi
        (A: the corrected rows, then the rows to leave unchanged; None: the previous call's, as
        a chord step wants). The Hessian is the identity, which DAQP factors for free; its model
        and working set are kept from call to call. None when DAQP finds no such δ (dependent rows,
        or the box too tight): the nested map of ``_correction`` then."""
        m, n = self._bounded if A is None else A.shape
        b, kept = -err, np.zeros(m - err.shape[0])
        hi_all, lo_all = np.concatenate((hi, b, kept)), np.concatenate((lo, b, kept))
        model = self._bounded_model
        try:
            if A is None:
                model.update(bupper=hi_all, blower=lo_all)
            elif model is not None and self._bounded == A.shape:
                model.update(A=A, bupper=hi_all, blower=lo_all)
            else:
                sense = np.zeros(n + m, dtype=np.int32)
                sense[n:] = DAQP_EQUALITY
                model = daqp.Model()
                model.setup(np.eye(n), np.zeros(n), A, hi_all, lo_all, sense)
                model.settings = {"primal_tol": _QP_TOLERANCE}
                self._bounded_model, self._bounded = model, A.shape
            x, _, exitflag, _ = model.solve()
        except Exception:  # (the nested map then)
            self._bounded_model = None
            return None
        if exitflag < 1 or not math.isfinite(np.dot(x, x)):
            self._bounded_model = None
            return None
        return np.minimum(np.maximum(x, lo), hi)

    @staticmethod
    def _correction(Jr, split: int, Kr):
        """The Gauss–Newton correction on the rows Jr: (correct, exact), ``correct(err)`` the step
        δ for errors err of those rows, exact when it zeroes them.

        δ is the least (M-)norm correction of the first `split` rows (the contacts), then that
        of the others (the top level) in what the contacts leave free, then, in what is left,
        the δ that changes least the rows Kr (the next level and the hard inequalities: a CoM
        region must not be pushed out by correcting the feet). When M = [Jr; Kr] has full row
        rank every row is met, so that nesting is the least-norm solution of M δ = [−err; 0]:
        δ = Mᵀ (M Mᵀ)⁻¹ [−err; 0], one Cholesky factorisation. Otherwise the nesting as a matrix
        P (δ = P err), exact when Jr P = −I."""
        M = Jr if Kr is None else np.concatenate((Jr, Kr))
        if M.shape[0] <= M.shape[1]:
            gram = np.dot(M, M.T)
            L, info = lapack.dpotrf(gram, lower=1)
            if info == 0 and not np.count_nonzero(L.diagonal() <= math.sqrt(_GRAM_RCOND * _top(gram.diagonal()))):
                pad = None if Kr is None else np.zeros(Kr.shape[0])
                return (lambda err: np.dot(lapack.dpotrs(L, -err if pad is None else np.concatenate((-err, pad)), lower=1)[0], M)), True
        minus_eye = -np.eye(Jr.shape[0])
        P, N = _least_squares(Jr[:split], minus_eye[:split], need_null=True)
        if split < Jr.shape[0]:
            Jt = Jr[split:]
            y, Nt = _least_squares(Jt @ N, minus_eye[split:] - Jt @ P, need_null=True, scale=abs(Jt).max(initial=0.0))
            P, N = P + N @ y, N @ Nt
        if Kr is not None and N.shape[1]:
            P = P + N @ _least_squares(Kr @ N, -(Kr @ P), scale=abs(Kr).max(initial=0.0))[0]
        return P.dot, abs(Jr @ P - minus_eye).max() < _EXACT_MAP

    def _project(self, q_next, v, dt, lower, upper, values, J, w, r, G=None):
        """Newton-chord iterations on the contacts and the top level's equality tasks, within the limits.

        Target: the residual each of them was predicted to reach, r + J v·dt. The first
        iteration is a Gauss–Newton step with their Jacobians at q ⊕ v·dt (the error falls
        quadratically); the next ones reuse its Jacobians (DAQP's model) and evaluate
        only the residuals (placements, no Jacobians): each multiplies the error by about
        ‖J(now) − J(first)‖, of the order of the first correction (Talos reaching, 30 targets
        of ``benchmarks/talos_wholebody.py``: 1.5e-3 m after the step, 3e-6 after the
        Gauss–Newton step, 3e-8 after one chord step). They stop below _PROJECTION_TOL
        (0.1 µm: a tenth of the 1 µm the soles must hold; a tighter 1e-10 costs two more
        chord steps, +40 µs on that benchmark), or after a chord step whose predicted error
        (_CHORD_RATE · e_k² / e_{k−1}, the linear rate of the chord iteration) is below it:
        that saves evaluating its result. Each correction δ is the least-norm one within the room
        the limits leave, dt·(lower − v) ≤ δ ≤ dt·(upper − v), that meets the corrected rows and
        leaves the next level's rows unchanged (``_bounded_correction``).
        """
        tasks, split = self._projected
        if not tasks:
            return q_next
        ik, robot = self.ik, self.ik.robot
        if self._contacts:
            at_q = [values[t.name] if t.name in values else t.compute(robot) for t in tasks]  # robot still at q
            predicted = np.concatenate([val.residual for val in at_q]) + dt * (np.concatenate([val.jacobian for val in at_q]) @ v)
            weights = np.sqrt(np.concatenate([t.weights for t in tasks]))
        else:  # the top level's rows of the stack
            top = self.levels[0].eq_rows
            predicted = r[top] + dt * np.dot(J[top], v)
            weights = np.sqrt(w[top])
        keep = J[self._keep_rows] if G is None else np.concatenate((J[self._keep_rows], G))
        keep = keep if keep.shape[0] else None  # rows to leave unchanged, at first order
        scale = ik._metric_scale
        lo, hi = dt * (lower - v), dt * (upper - v)  # the room of δ, shrunk by each correction
        if scale is not None:  # solve in δ̃ = δ / scale (least M-norm)
            lo, hi = lo / scale, hi / scale
            keep = None if keep is None else keep * scale
        room = Jn = A = None
        # The correction: DAQP on the whole box (``_bounded_correction``); where it finds none, the nested
        # map on the coordinates with room (``_correction``), exact when it meets its rows within the box;
        # else a QP that keeps the first group exact and the rest in least squares
        mode = "daqp"
        size = None  # ‖err‖ of the last evaluation (the one before it: previous)
        for _ in range(self.projection_iterations):
            if Jn is None:
                robot.update(q_next)
                now = [t.compute(robot) for t in tasks]
                r_now = np.concatenate([val.residual for val in now])
                Jn = np.concatenate([val.jacobian for val in now]) * weights[:, None]
                if scale is not None:
                    Jn = Jn * scale
            else:
                robot.update(q_next, jacobians=False)
                r_now = np.concatenate([t.residual(robot) for t in tasks])
            err = weights * (r_now - predicted)
            size, previous = math.sqrt(np.dot(err, err)), size
            if size < _PROJECTION_TOL:
                break
            delta = partial = None
            if mode == "daqp":
                fresh = A is None
                if fresh:
                    A = Jn if keep is None else np.concatenate((Jn, keep))
                delta = self._bounded_correction(A if fresh else None, err, lo, hi)
                if delta is None:
                    mode = "map"
            if mode == "map":
                if room is None:  # coordinates at a limit (no room on one side, e.g. saturated velocities) stay put
                    room = (lo < -1e-12) & (hi > 1e-12)
                    correct, exact = self._correction(Jn[:, room], split, None if keep is None else keep[:, room])
                delta = np.zeros(v.shape[0])
                delta[room] = correct(err)
                if not (exact and _within(delta, lo, hi)):
                    partial = delta if _within(delta, lo, hi) else None  # (rows it cannot all meet)
                    mode = "qp"
            exact = within = mode != "qp"
            if mode == "qp":
                # Within the box: the first group (contacts, else the top level) as equalities,
                # the rest in least squares; if that fails, the map's partial step if it fits
                Jc, Jt = Jn[:split], Jn[split:]
                H = Jt.T @ Jt
                H.flat[:: H.shape[0] + 1] += _MU * max(1.0, float(H.diagonal().max(initial=0.0)))
                qp = QProblem(H, err[split:] @ Jt, np.minimum(lo, 0.0), np.maximum(hi, 0.0), A=Jc, b=-err[:split])
                sol = self._projection_backend().solve(qp)
                if sol.x is not None and sol.success:
                    delta = np.minimum(np.maximum(sol.x, lo), hi)
                elif partial is not None:
                    delta = partial
                else:
                    break
            q_next = ik._integrate(q_next, delta if scale is None else delta * scale, 1.0)
            if previous is not None and exact and within and _CHORD_RATE * size * size < _PROJECTION_TOL * previous:
                break  # the chord step just taken leaves ≈ size²/previous: below the tolerance, unevaluated
            lo, hi = lo - delta, hi - delta
        return q_next
