"""Quadratic programs and the backends that solve them.

The problem, in velocity units (v in rad/s or m/s, size n = nv):

    minimise   ½ vᵀ H v + cᵀ v
    subject to lower ≤ v ≤ upper,   G v ≤ h,   A v = b

Backends see only these matrices. ``proxsuite`` (dense ProxQP, warm-started, native box
constraints), ``osqp`` (native API, problem object reused while the sparsity is the same)
and ``daqp`` (dual active set, simple bounds) are called natively; any other qpsolvers
solver is reachable as ``"qpsolvers:<name>"``.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass

import numpy as np

from ..errors import InvalidSettingError
from .polish import polish

_BIG = 1e20  # what "no bound" becomes for solvers that dislike inf


@dataclass
class QProblem:
    """An inspectable QP (see module docstring). Absent parts are None."""

    H: np.ndarray
    c: np.ndarray
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    G: np.ndarray | None = None
    h: np.ndarray | None = None
    A: np.ndarray | None = None
    b: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.c.shape[0]

    def objective(self, v: np.ndarray) -> float:
        return float(0.5 * v @ self.H @ v + self.c @ v)

    def violation(self, v: np.ndarray, bounds: bool = True) -> float:
        """Largest constraint violation of v (0 when feasible); `bounds=False` skips the box."""
        if not bounds and self.G is None and self.A is None:
            return 0.0
        worst = 0.0
        if bounds and self.lower is not None:
            worst = max(worst, float(np.max(self.lower - v, initial=0.0)), float(np.max(v - self.upper, initial=0.0)))
        if self.G is not None and self.G.shape[0]:
            worst = max(worst, float((self.G @ v - self.h).max()))
        if self.A is not None and self.A.shape[0]:
            worst = max(worst, float(np.max(np.abs(self.A @ v - self.b), initial=0.0)))
        return worst


@dataclass
class QPSolution:
    """Backend answer: x (None when the backend found none), success flag and its own status text."""

    x: np.ndarray | None
    success: bool
    status: str
    iterations: int = 0


class Backend:
    """Base class; `solve` never raises: a backend failure becomes an unsuccessful QPSolution.

    The answers of backends that stop at a residual tolerance (``exact`` False) are polished to
    the exact optimum (``solvers/polish.py``); a polished answer is a success whatever the
    backend's own status (e.g. its iteration limit), and its status text says so.
    """

    #: the backend's answer is exact (an active-set solver): no polish
    exact = False

    def __init__(self, name: str, tolerance: float = 1e-9):
        self.name = name
        self.tolerance = tolerance
        self._cache: dict = {}

    def __repr__(self) -> str:
        return f"{type(self).__name__}(tolerance={self.tolerance})"

    def solve(self, qp: QProblem, warm_start: np.ndarray | None = None) -> QPSolution:
        try:
            sol = self._solve(qp, warm_start)
        except Exception as exc:  # a backend error is a status, never a crash of the step
            return QPSolution(None, False, f"{self.name} raised {type(exc).__name__}: {exc}")
        if self.exact or sol.x is None:
            return sol
        x = polish(qp, sol.x)
        return sol if x is None else QPSolution(x, True, f"{sol.status}, polished", sol.iterations)

    def _solve(self, qp: QProblem, warm_start) -> QPSolution:
        raise NotImplementedError


def time_cap(n: int, m: int) -> float:
    """Wall-time budget (s) of one QP with n variables and m constraint rows: 50 ms, or 5e-8 s per
    (n + m)³ (some 50 dense factorisations of its size) when that is more. A backend that reaches it
    stops and reports failure; the step then takes its bounded fallback."""
    return max(0.05, 5e-8 * float(n + m) ** 3)


def iteration_cap(n: int, m: int) -> int:
    """Outer iterations allowed to an iterative backend (ProxQP, OSQP) on a QP of that size."""
    return 50 + 2 * (n + m)


#: ProxQP's inner (semi-smooth Newton) iterations per outer one, at most: its default, 1500,
#: lets a QP near infeasibility run 1.5 million inner iterations (tens of seconds; some 50 µs
#: each on a 9-variable QP).
PROXQP_INNER_ITERATIONS = 10


def _rows(qp: QProblem) -> int:
    return (0 if qp.G is None else qp.G.shape[0]) + (0 if qp.A is None else qp.A.shape[0])


def _finite_bounds(qp: QProblem) -> tuple[np.ndarray, np.ndarray]:
    n = qp.n
    if qp.lower is None:
        return np.full(n, -_BIG), np.full(n, _BIG)
    return np.maximum(qp.lower, -_BIG), np.minimum(qp.upper, _BIG)


class ProxsuiteBackend(Backend):
    """Dense ProxQP with native box constraints, re-used and warm-started across steps.

    The problem object is kept per shape (n, n_eq, n_in) and updated in place; the
    previous solution seeds the next one. Infeasibility detection uses a loose
    ``eps_primal_inf`` so that tiny bound crossings (1e-6 rad, as in Pink's use) are not
    declared infeasible; our joint-limit bounds always contain v = 0 anyway.

    ProxQP needs thousands of iterations to reach an absolute 1e-9 on the steps where velocity
    bounds become active (Talos, condition number 1e9), and stops short of the optimum by
    1e-2 rad/s at its iteration limit; the polish (``solvers/polish.py``) makes the answer exact
    from the active set it has found long before. So its iterations are capped at
    ``max_iterations``.
    """

    #: ProxQP iterations per solve, at most: enough to find the active set the polish completes
    max_iterations = 100

    def __init__(self, tolerance: float = 1e-9):
        super().__init__(name="proxsuite", tolerance=tolerance)
        import proxsuite

        self._proxsuite = proxsuite
        self._iteration_cost: dict = {}  # shape -> seconds per inner iteration at its last solve

    def _solve(self, qp, warm_start):
        proxqp = self._proxsuite.proxqp
        n = qp.n
        n_eq = 0 if qp.A is None else qp.A.shape[0]
        n_in = 0 if qp.G is None else qp.G.shape[0]
        key = (n, n_eq, n_in)
        solver = self._cache.get(key)
        lb, ub = _finite_bounds(qp)
        A = qp.A if n_eq else None
        b = qp.b if n_eq else None
        C = qp.G if n_in else None
        u = qp.h if n_in else None
        l = np.full(n_in, -_BIG) if n_in else None
        if solver is None:
            solver = proxqp.dense.QP(n, n_eq, n_in, True)
            s = solver.settings
            s.eps_abs = self.tolerance
            s.eps_rel = 0.0
            s.eps_primal_inf = 1e-5
            s.eps_dual_inf = 1e-5
            s.max_iter = max(self.max_iterations, iteration_cap(n, n_eq + n_in))  # (no time limit in ProxQP: capped)
            s.max_iter_in = PROXQP_INNER_ITERATIONS
            s.verbose = False
            s.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            solver.init(qp.H, qp.c, A, b, C, l, u, lb, ub)
            self._cache[key] = solver
        else:
            solver.update(qp.H, qp.c, A, b, C, l, u, lb, ub, update_preconditioner=False)
        # ProxQP has no time limit: its outer iterations are capped so that, at the cost per inner
        # iteration its last solve of this shape took, the solve stays within time_cap
        cost = self._iteration_cost.get(key)
        if cost is not None:
            budget = time_cap(n, n_eq + n_in) / (cost * PROXQP_INNER_ITERATIONS)
            solver.settings.max_iter = int(min(iteration_cap(n, n_eq + n_in), max(10.0, budget)))
        t0 = time.perf_counter()
        if warm_start is not None:
            solver.solve(warm_start, None, None)
        else:
            solver.solve()
        info = solver.results.info
        if info.iter:
            self._iteration_cost[key] = (time.perf_counter() - t0) / info.iter
        ok = info.status in (proxqp.QPSolverOutput.PROXQP_SOLVED, proxqp.QPSolverOutput.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE)
        x = solver.results.x.copy()
        return QPSolution(x if np.all(np.isfinite(x)) else None, ok and np.all(np.isfinite(x)), str(info.status), int(info.iter))


class OsqpBackend(Backend):
    """OSQP (ADMM) through its native API; bounds become identity rows of its constraint matrix.

    The OSQP object is kept while the problem's shape is unchanged and updated in place
    (P and A values, q, l, u); its previous solution warm-starts the next solve.
    """

    #: ADMM iterations per solve, at most (the polish makes the answer exact, see ProxsuiteBackend)
    max_iterations = 1000

    def __init__(self, tolerance: float = 1e-9):
        super().__init__(name="osqp", tolerance=tolerance)
        import osqp
        import scipy.sparse as sp

        self._osqp, self._sp = osqp, sp

    def _solve(self, qp, warm_start):
        sp = self._sp
        n = qp.n
        lb, ub = _finite_bounds(qp)
        rows = [np.eye(n)]
        lo, up = [lb], [ub]
        if qp.G is not None and qp.G.shape[0]:
            rows.append(qp.G)
            lo.append(np.full(qp.G.shape[0], -_BIG))
            up.append(qp.h)
        if qp.A is not None and qp.A.shape[0]:
            rows.append(qp.A)
            lo.append(qp.b)
            up.append(qp.b)
        M = np.vstack(rows)
        l, u = np.concatenate(lo), np.concatenate(up)
        P = np.triu(qp.H)
        key = (n, M.shape[0])
        entry = self._cache.get(key)
        # Dense sparsity patterns keep the structure fixed, so update() stays valid.
        P_csc = sp.csc_matrix((P.ravel(order="F")[np.triu(np.ones((n, n), bool)).ravel(order="F")],
                               *_triu_pattern(n)), shape=(n, n))
        A_csc = sp.csc_matrix((M.ravel(order="F"), *_dense_pattern(*M.shape)), shape=M.shape)
        if entry is None:
            solver = self._osqp.OSQP()
            solver.setup(P_csc, qp.c, A_csc, l, u, verbose=False, eps_abs=self.tolerance, eps_rel=self.tolerance,
                         polishing=False, max_iter=max(iteration_cap(n, M.shape[0] - n), 4000), warm_starting=True,
                         time_limit=time_cap(n, M.shape[0] - n))
            self._cache[key] = solver
        else:
            solver = entry
            solver.update(q=qp.c, l=l, u=u, Px=P_csc.data, Ax=A_csc.data)
        if warm_start is not None:
            solver.warm_start(x=warm_start)
        res = solver.solve(raise_error=False)
        ok = res.info.status_val in (1, 2)  # solved, solved inaccurate
        x = None if res.x is None or not np.all(np.isfinite(res.x)) else np.array(res.x)
        return QPSolution(x, ok and x is not None, str(res.info.status), int(res.info.iter))


_PATTERNS: dict = {}


def _dense_pattern(m: int, n: int):
    key = ("dense", m, n)
    if key not in _PATTERNS:
        _PATTERNS[key] = (np.tile(np.arange(m), n), np.arange(0, m * n + 1, m))
    return _PATTERNS[key]


def _triu_pattern(n: int):
    key = ("triu", n)
    if key not in _PATTERNS:
        indices = np.concatenate([np.arange(j + 1) for j in range(n)])
        indptr = np.concatenate(([0], np.cumsum(np.arange(1, n + 1))))
        _PATTERNS[key] = (indices, indptr)
    return _PATTERNS[key]


_DAQP_STATUS = {1: "optimal", 2: "soft optimal", -1: "infeasible", -2: "cycling", -3: "unbounded",
                -4: "iteration limit", -5: "nonconvex", -6: "initial working set overdetermined"}


# DAQP's constraint sense flags: 1 active, 2 at the lower bound, 4 immutable (a row that is
# active and immutable is an equality)
DAQP_EQUALITY = 5


def daqp_active(sides: np.ndarray) -> np.ndarray:
    """Sense flags that start DAQP's working set with these rows held, at their upper (side +1,
    flag 1) or lower (side −1, flag 3) bound."""
    return 2 - sides.astype(np.int32)


def _daqp_status(exitflag: int) -> str:
    status = _DAQP_STATUS.get(exitflag)
    return status if status is not None else f"exitflag {exitflag}"


class DaqpBackend(Backend):
    """DAQP dual active-set solver; v's bounds are passed as its simple bounds.

    `proximal` > 0: DAQP's proximal-point iterations with that weight, for a Hessian that is only
    semi-definite (or nearly so); 0 (default) factors H as it is."""

    exact = True

    def __init__(self, tolerance: float = 1e-9, proximal: float = 0.0):
        super().__init__(name="daqp", tolerance=tolerance)
        import daqp

        self._daqp = daqp
        self.proximal = float(proximal)

    def _solve(self, qp, warm_start):
        n = qp.n
        m_in = 0 if qp.G is None else qp.G.shape[0]
        m_eq = 0 if qp.A is None else qp.A.shape[0]
        key = (n, m_in, m_eq)
        fixed = self._cache.get(key)
        if fixed is None:  # per shape: sense flags, the -inf lower side of G v <= h, an empty A
            sense = np.zeros(n + m_in + m_eq, dtype=np.int32)
            sense[n + m_in:] = DAQP_EQUALITY
            fixed = self._cache[key] = (sense, np.full(m_in, -np.inf), np.zeros((0, n)))
        sense, no_lower, empty = fixed
        lb = qp.lower if qp.lower is not None else np.full(n, -np.inf)  # DAQP takes ±inf bounds
        ub = qp.upper if qp.upper is not None else np.full(n, np.inf)
        if m_in == 0 and m_eq == 0:  # bounds only: the hot path
            A, upper, lower = empty, ub, lb
        elif m_eq == 0:
            A, upper, lower = qp.G, np.concatenate((ub, qp.h)), np.concatenate((lb, no_lower))
        elif m_in == 0:
            A, upper, lower = qp.A, np.concatenate((ub, qp.b)), np.concatenate((lb, qp.b))
        else:
            A = np.concatenate((qp.G, qp.A))
            upper, lower = np.concatenate((ub, qp.h, qp.b)), np.concatenate((lb, no_lower, qp.b))
        x, _, exitflag, _ = self._daqp.solve(qp.H, qp.c, A, upper, lower, sense, primal_tol=self.tolerance,
                                             time_limit=time_cap(n, m_in + m_eq), eps_prox=self.proximal)
        with np.errstate(over="ignore"):  # (a diverged answer: the check says so, no warning)
            finite = math.isfinite(np.dot(x, x))
        return QPSolution(x if finite else None, exitflag >= 1 and finite, _daqp_status(exitflag))


_RESCUE: dict = {}  # proximal weight -> the DAQP backend of `rescue`, made on first use
_RESCUE_PROXIMAL = (1e-6, 1e-3)  # tried in turn: a larger weight takes more proximal iterations, fails less


def rescue(qp: QProblem, tolerance: float = 1e-9) -> QPSolution:
    """Solve a QP that another backend failed on, as it may although the QP is feasible: DAQP,
    exact active set, on the problem scaled to a unit Hessian diagonal (the optimum is the same)
    with proximal iterations (a semi-definite Hessian; a far optimum, where DAQP's first working
    sets report feasible problems infeasible), then OSQP (dependent equality rows). Unsuccessful
    when those fail too, or their answer violates the constraints by more than 1e-6."""
    scale = 1.0 / max(float(qp.H.diagonal().max(initial=0.0)), 1e-300)
    scaled = QProblem(qp.H * scale, qp.c * scale, qp.lower, qp.upper, qp.G, qp.h, qp.A, qp.b)
    for proximal in _RESCUE_PROXIMAL + (None,):
        backend = _RESCUE.get(proximal)
        if backend is None:  # (last, OSQP: ADMM takes dependent equality rows, which DAQP calls infeasible)
            backend = _RESCUE[proximal] = DaqpBackend(tolerance, proximal=proximal) if proximal else OsqpBackend(1e-7)
        if proximal:
            backend.tolerance = max(tolerance, 1e-9)
        sol = backend.solve(scaled)
        if sol.x is not None and sol.success and qp.violation(sol.x) <= 1e-6:
            return sol
    return QPSolution(None if sol.x is None else sol.x, False, sol.status, sol.iterations)


# The settings through which qpsolvers' solvers take the backend's tolerance (their own names);
# solvers missing here run on their defaults, and the polish makes their answers exact.
_QPSOLVERS_TOLERANCE = {
    "clarabel": ("tol_feas", "tol_gap_abs", "tol_gap_rel"),
    "cvxopt": ("abstol", "reltol", "feastol"),
    "daqp": ("primal_tol",),
    "ecos": ("abstol", "reltol", "feastol"),
    "osqp": ("eps_abs", "eps_rel"),
    "piqp": ("eps_abs", "eps_rel"),
    "proxqp": ("eps_abs",),
    "qpalm": ("eps_abs", "eps_rel"),
    "scs": ("eps_abs", "eps_rel"),
}


class QpsolversBackend(Backend):
    """Any solver that qpsolvers knows, by name (``"qpsolvers:quadprog"``, ``"qpsolvers:clarabel"`` ...).

    The tolerance reaches the solver through its own settings (``_QPSOLVERS_TOLERANCE``), the
    previous answer is its initial guess, and its answer is polished (see Backend).
    """

    def __init__(self, solver: str, tolerance: float = 1e-9):
        super().__init__(name=f"qpsolvers:{solver}", tolerance=tolerance)
        import qpsolvers

        if solver not in qpsolvers.available_solvers:
            raise InvalidSettingError(
                f"qpsolvers solver '{solver}' is not installed; available: {', '.join(sorted(qpsolvers.available_solvers))}"
            )
        self._qpsolvers, self.solver = qpsolvers, solver
        self.exact = solver in ("daqp", "quadprog")  # active-set solvers
        self._settings = {key: tolerance for key in _QPSOLVERS_TOLERANCE.get(solver, ())}
        native = {"osqp": OsqpBackend, "proxqp": ProxsuiteBackend}.get(solver)
        if native is not None:  # the same iteration cap as the native backend (the polish completes it)
            self._settings["max_iter"] = native.max_iterations

    def _solve(self, qp, warm_start):
        G = qp.G if qp.G is not None and qp.G.shape[0] else None
        A = qp.A if qp.A is not None and qp.A.shape[0] else None
        lb, ub = (None, None) if qp.lower is None else _finite_bounds(qp)
        problem = self._qpsolvers.Problem(qp.H, qp.c, G, None if G is None else qp.h, A, None if A is None else qp.b, lb, ub)
        with warnings.catch_warnings():  # (its status is ours to report: no warning per step)
            warnings.simplefilter("ignore")
            solution = self._qpsolvers.solve_problem(problem, self.solver, initvals=warm_start, **self._settings)
        x = solution.x
        if x is None or np.shape(x) != (qp.n,) or not np.all(np.isfinite(x)):
            return QPSolution(None, False, "no solution found")
        # (an answer short of the tolerance is kept for the polish, which may make it exact)
        return QPSolution(np.asarray(x, dtype=float), bool(solution.found), "solved" if solution.found else "not solved")


BACKENDS = ("daqp", "proxsuite", "osqp")


def make_backend(name: str | Backend, tolerance: float = 1e-9) -> Backend:
    """A backend from its name: ``daqp``, ``proxsuite``, ``osqp`` or ``qpsolvers:<solver>``."""
    if isinstance(name, Backend):
        return name
    if name == "proxsuite":
        return ProxsuiteBackend(tolerance)
    if name == "osqp":
        return OsqpBackend(tolerance)
    if name == "daqp":
        return DaqpBackend(tolerance)
    if isinstance(name, str) and name.startswith("qpsolvers:"):
        return QpsolversBackend(name.split(":", 1)[1], tolerance)
    raise InvalidSettingError(f"unknown QP backend '{name}'; choose one of {', '.join(BACKENDS)} or 'qpsolvers:<name>'")
