"""Solving one level: its QP on a backend, warm-started, and the active-set iterations that make it exact.

A level at v = v0 + Z z is solved by the first of these that applies:

1. the closed form (``least_squares.LevelLS.closed_form``) when it meets every hard row;
2. on DAQP (native, in C), the level's QP warm-started with the rows active at the previous
   step (its model kept while the level's rows and freedom are the same); its proximal
   iterations handle the semi-definite Hessian and make its answer exact, and its multipliers
   tell which rows the level needs;
3. on other backends, a primal–dual active set (Hintermüller, Ito & Kunisch 2002) from the
   previous step's active rows (hold them as equalities, take the least-squares step in what
   is left, check the KKT conditions); then the backend's QP, whose near-active rows the same
   KKT iterations make exact. Levels with inequality rows go to the backend with their slacks.

Invariant: rows a level *needs* (active with a positive multiplier) hold at every optimum of
it and are fixed for the levels below, which keeps those small and away from degenerate
vertices (more active bounds than freedom, as when a level saturates the velocity limits).
``LevelSolver`` keeps the warm starts (per level: the active rows, the DAQP model, a generic
backend's previous answer); ``reset`` forgets them.
"""

from __future__ import annotations

import math
import time

import daqp
import numpy as np

from .. import qp as qp_module
from ..qp import QProblem, daqp_active
from ..result import StepStatus
from .least_squares import LevelLS, least_squares
from .numerics import FEASIBILITY_TOL, MU, PROX_ETA, SLACK_TOL, largest
from .rows import HardRows, Rows, as_qproblem

_PROX_ITERATIONS = 20     # proximal iterations of a level QP on a generic backend, at most
_POLISH_ITERATIONS = 40   # active-set changes allowed when making a QP's answer exact


class LevelSolver:
    """The level QPs of a cascade, with their warm starts.

    Args:
        backend: the levels' QP backend (DAQP is called natively).

    Attributes:
        active_set_iterations: active-set changes allowed to a level from the previous step's
            active set before a generic backend's QP (8); 0 sends every level with an active
            constraint to the backend's QP. (DAQP is warm-started with that active set instead.)
        active: level -> (ids, sides) of the rows active at the previous step.
        qp_info: (the last level QP handed to a generic backend or None, its status text).
    """

    def __init__(self, backend) -> None:
        self.backend = backend
        self._daqp_native = isinstance(backend, qp_module.DaqpBackend)
        self.active_set_iterations = 8
        self.reset()

    def reset(self) -> None:
        """Forget the warm starts."""
        self._warm: dict[int, np.ndarray] = {}  # per level: a generic backend's previous answer
        self._active: dict[int, tuple] = {}  # per level: rows active at the previous step (ids, sides)
        self._positions: dict[int, tuple] = {}  # per level: (ids of the rows then, positions of those active)
        self._models: dict[int, tuple] = {}  # per level: (its rows and freedom, the DAQP model solving its QP)
        self._rescued = False  # the level being solved went to the rescue after native DAQP failed on it
        self._qp_info = (None, "")

    @property
    def native(self) -> bool:
        """Is the backend DAQP, called natively?"""
        return self._daqp_native

    @property
    def active(self) -> dict:
        return self._active

    @property
    def qp_info(self) -> tuple:
        return self._qp_info

    def clear_info(self) -> None:
        self._qp_info = (None, "")

    def equality_level(self, k, ls: LevelLS, hard: HardRows, v0, Z, closed_form: bool = True):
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
        self._rescued = False
        z, W, sides, failure = self._level_backend(k, ls, rows)
        if z is not None and native and not self._rescued:  # DAQP's optimum is exact, its multipliers tell the needed rows
            if not W.size:
                self._active.pop(k, None)
                return "qp", z, ls.freedom(rows.D[:0]) if ls.below else None, None
            lam, sides = sides, np.sign(sides)
            self._remember(k, rows, W, sides)
            size = np.abs(lam)
            needed = W[size > 1e-9 * (1.0 + largest(size))]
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
        return self._held(ls)  # (the origin meets every hard row: the step so far stands)

    @staticmethod
    def _held(ls: LevelLS):
        """A level every backend failed on although z = 0 meets its hard rows: it takes no step and
        leaves no freedom below (method ``held``)."""
        r = ls.B.shape[1]
        return "held", np.zeros(r), (np.zeros((r, 0)) if ls.below else None), None

    def _settled(self, k, method, ls: LevelLS, rows: Rows, settled):
        """(method, z, freedom left below, None) of a level settled by the active set."""
        z, W, sides, mu, gmax, free = settled
        self._remember(k, rows, W, sides)
        needed = mu > 1e-9 * (1.0 + gmax)
        if ls.below and np.count_nonzero(needed) < needed.size:  # weakly active rows stay free below: fix only the others
            free = ls.freedom(rows.D[W[needed]])
        return method, z, free, None

    def _remember(self, k, rows: Rows, W, sides):
        """Rows W (positions in rows, at their sides) active at level k, for the next step's warm start."""
        self._active[k] = (rows.ids[W], sides)
        self._positions[k] = (rows.ids.tobytes(), W)

    def _previous(self, k, rows: Rows):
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

    def _guess(self, k, rows: Rows, z):
        """Rows to hold first: those active at the previous step, else those the closed form crosses."""
        previous = self._previous(k, rows)
        if previous is not None:
            return previous
        over, under = rows.excess(z)
        up, down = np.flatnonzero(over > FEASIBILITY_TOL), np.flatnonzero(under > FEASIBILITY_TOL)
        return np.concatenate((up, down)), np.concatenate((np.ones(up.size), -np.ones(down.size)))

    @staticmethod
    def _settle(ls: LevelLS, rows: Rows, W, sides, iterations: int):
        """Primal–dual active set from the guess (W, sides): hold the rows W at their bounds, take the
        level's least squares, then hold the most crossed row, or else free the held row of most
        negative multiplier, until neither is left (the KKT conditions: the exact optimum).

        Returns (z, W, sides, μ, |gradient|max, freedom left below), or None when it does not settle
        within `iterations` changes or the held rows are dependent (a degenerate vertex)."""
        tol = FEASIBILITY_TOL
        # A guess may hold a row at a side it does not have (an open side, ±inf: the rows kept from a level
        # with inequality rows change from step to step, and their ids with them): never held there
        finite = np.isfinite(np.where(sides > 0, rows.hi[W], rows.lo[W]))
        if not finite.all():
            W, sides = W[finite], sides[finite]
        for _ in range(iterations + 1):
            solved = ls.solve(*rows.active(W, sides), free=ls.below)
            if solved is None:
                return None
            z, mu, gmax, free = solved
            over, under = rows.excess(z)
            if not over.size:  # no row moves in this freedom (the levels above fixed every bounded coordinate)
                return z, W, sides, mu, gmax, free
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

    def _level_backend(self, k, ls: LevelLS, rows: Rows):
        """The level's QP in z on the backend: (z, active rows W, their sides, failure status); z is None
        on failure.

        DAQP is called natively, warm-started with the previous step's active rows (its model is
        kept while the level's rows and freedom are the same, and keeps its working set): its
        working set is the active set and, instead of the sides, its multipliers are returned
        (their signs are the sides); its proximal iterations (to PROX_ETA) handle the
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
        prox = MU * max(1.0, largest(H.diagonal()))
        if ls.damping:
            H = H.copy()  # (ls.H stays BᵀB)
            H.flat[:: H.shape[0] + 1] += ls.damping
            f = f - ls.damping * ls.zd
            prox = 0.0 if ls.damping >= prox else prox  # definite enough: no proximal iterations
        D = rows.D[rows.simple:]
        shape = (rows.ids.tobytes(), H.shape[0])
        model = self._models.get(k)
        settings = {"primal_tol": self.backend.tolerance, "eps_prox": prox, "eta_prox": PROX_ETA,
                    "time_limit": qp_module.time_cap(H.shape[0], rows.lo.shape[0])}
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
            if rows.feasible(np.zeros(H.shape[0])):  # a feasible level DAQP failed on (its iteration or time cap)
                self._rescued = True  # (answered as a generic backend's: polished by the active set)
                qp, text, z, _ = self._level_qp(k, ls, rows, None, 1)
                self._qp_info = (qp, text)
                if z is not None:
                    return (z, *rows.near_active(z), None)
            return None, None, None, StepStatus.INFEASIBLE if exitflag == -1 else StepStatus.SOLVER_FAILED
        lam = info["lam"]
        W = lam.nonzero()[0]
        return x, W, lam[W], None

    def _level_qp(self, k, ls: LevelLS, rows: Rows, ineq, iterations: int):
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
        # v0 (z = 0, the slacks taking up the level's own rows) meets the hard rows: then the level is
        # feasible, and a backend that fails on it failed, not the problem (solver_failed, not infeasible)
        feasible = rows.feasible(np.zeros(r))
        Hzz = B.T @ B
        mu = MU * max(1.0, float(Hzz.diagonal().max(initial=0.0)))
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
            rows = Rows(D, np.concatenate((rows.lo, lo)), np.concatenate((rows.hi, hi)), rows.ids, 0)
        qp = as_qproblem(H, c0.copy(), rows)
        warm = self._warm.get(k)
        x = warm if warm is not None and warm.shape == c0.shape else None
        centre = np.zeros(r + p)
        t0, cap = time.perf_counter(), qp_module.time_cap(r + p, rows.D.shape[0])
        rescued = False  # the backend failed on this feasible level: the rescue's DAQP from then on
        for i in range(iterations):
            qp.c = c0 - mu * centre
            sol = qp_module.rescue(qp, self.backend.tolerance) if rescued else self.backend.solve(qp, x)
            if (sol.x is None or not sol.success or qp.violation(sol.x) > 1e-6) and not rescued:
                sol, rescued = qp_module.rescue(qp, self.backend.tolerance), True
            if sol.x is None or not sol.success or qp.violation(sol.x) > 1e-6:
                if i:  # (the previous proximal iterate stands: it meets every row)
                    break
                # no answer: the backend failed (solver_failed); no feasible one: the hard rows cannot be met
                return qp, sol.status, None, None if sol.x is None or feasible else np.zeros(0)
            x = sol.x
            if time.perf_counter() - t0 > cap:  # (bounded time: this iterate meets every row)
                break
            step = abs(x - centre).max()
            centre = x
            if step <= 1e-12 * (1.0 + abs(x).max()):
                break
        self._warm[k] = x
        return qp, sol.status, x[:r], x[r:]

    def inequality_level(self, k, ls: LevelLS, rows: Rows, v0, Z, ineq, hard: HardRows):
        """A level with inequality rows (C, lo, hi, W in v): (method, z, freedom left below, failure).

        Its rows that hold at its optimum are kept as hard rows below; those it cannot meet are
        fixed where they ended, with its equality rows and the hard rows it needs."""
        C, lo, hi, wi = ineq
        y0 = C @ v0
        CZ = C if Z is None else C @ Z
        own = (CZ, lo - y0, hi - y0, wi)
        z, free = ls.closed_form()
        y = CZ @ z
        tol = FEASIBILITY_TOL
        if rows.feasible(z) and (own[1] - tol <= y).all() and (y <= own[2] + tol).all():
            if ls.below:
                hard.keep(C, lo, hi)
            return "closed_form", z, free, None
        qp, text, z, s = self._level_qp(k, ls, rows, own, _PROX_ITERATIONS)
        self._qp_info = (qp, text)
        if z is None:
            if rows.feasible(np.zeros(ls.B.shape[1])):
                return self._held(ls)
            return "failed", None, None, StepStatus.INFEASIBLE if s is not None else StepStatus.SOLVER_FAILED
        if not ls.below:
            return "qp", z, None, None
        hold = np.abs(s) <= SLACK_TOL
        needed = self._needed_rows(ls, rows, z, own, hold, s)
        F = np.concatenate((ls.B, CZ[~hold], rows.D[needed]))
        scale = max(ls.scale, float(abs(CZ[~hold]).max(initial=0.0)), 1.0 if needed.size else 0.0)
        free = least_squares(F, np.zeros(F.shape[0]), need_null=True, scale=scale)[1]
        hard.keep(C[hold], lo[hold], hi[hold])
        return "qp", z, free, None

    @staticmethod
    def _needed_rows(ls: LevelLS, rows: Rows, z, own, hold, slack) -> np.ndarray:
        """Hard rows active at a level's optimum z with a positive multiplier (positions in rows).

        Such a row holds with equality at every optimum of the level (complementary slackness
        holds between any optimal primal and dual pair), so the levels below may treat it as
        fixed: at a saturated level this removes the degenerate vertex (more active bounds than
        free dimensions) that the backends of the levels below choke on. Multipliers: the
        least-squares solution of g + Σ σ_i μ_i d_i + Σ λ_j c_j = 0 over the active hard rows and
        the level's held rows at a bound, with g the gradient of the level in z (its violated
        inequality rows pull with w s); used only when it is exact and of the right signs, i.e.
        a KKT certificate."""
        tol = FEASIBILITY_TOL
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
