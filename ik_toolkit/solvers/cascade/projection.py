"""The projection after integration: Newton-chord steps that hold the contacts, else the top level.

Integrating a first-order step leaves an O((v·dt)²) error in every task, which shows as foot
drift. After ``q_next = q ⊕ v·dt`` these iterations bring the contacts' tasks (the level above
level 0), or without contacts the top level's equality tasks, to the residual the step predicted
for them, r + J v·dt: a Gauss–Newton step
with their Jacobians at q_next, then chord steps that reuse them. Each correction δ is the least
(M-)norm one within the room the limits leave, dt·(lower − v) ≤ δ ≤ dt·(upper − v), that meets
the corrected rows and leaves the next level's rows (and the hard inequalities) unchanged.
"""

from __future__ import annotations

import math

import daqp
import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from ..qp import DAQP_EQUALITY, QProblem, make_backend, time_cap
from .least_squares import least_squares
from .numerics import GRAM_RCOND, MU, QP_TOLERANCE, largest, inside

PROJECTION_TOL = 1e-7    # position-level error (m, rad) the top-level projection may leave
# A chord step multiplies the error by about twice the ratio of the last two errors (‖J(q) − J(q₀)‖
# grows with the first correction); on the Talos benchmark's 30 targets the error after it was at
# most 12 · size² / previous. Below the tolerance by that bound, it is not evaluated.
_CHORD_RATE = 12.0
_EXACT_MAP = 1e-8         # |Jr P + I| below this: the projection's correction map meets its rows


class Projection:
    """The projection of a cascade's steps.

    Args:
        ik: the DifferentialIK (its robot, integration and metric).
        tasks: what is corrected: the contacts' tasks, else the top level's equality tasks.
        split: how many of their rows form the first group, met first where not all can be.
        contacts: the FrameContact constraints whose tasks are `tasks` (their values at the step's
            q are read off them), or empty: then `tasks` is the top level, read off the step's stack
            (rows `top_rows`).
        top_rows: the top level's rows of the stack.
        keep_rows: rows of the stack (the next level's) that the correction must leave unchanged.
        iterations: at most this many corrections (0: none).
    """

    def __init__(self, ik, tasks: list, split: int, contacts: list, top_rows, keep_rows, iterations: int) -> None:
        self.ik = ik
        self.tasks, self.split, self.contacts = tasks, split, contacts
        self.top_rows, self.keep_rows = top_rows, keep_rows
        self.iterations = iterations
        self._daqp = None
        self.reset()

    def reset(self) -> None:
        self._bounded_model, self._bounded = None, None  # the correction's DAQP model, the shape of its rows

    def _projection_backend(self):
        """DAQP for the projection's small bounded least squares, whatever the levels' backend.

        Its answer is a position correction of 1e-3 m that must land within 1e-9: an active-set
        solver gets that exactly, where ADMM (osqp) and augmented Lagrangian (proxsuite) stop
        at their tolerance, which then shows as micrometre drift.
        """
        if self._daqp is None:
            self._daqp = make_backend("daqp", QP_TOLERANCE)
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
                model.settings = {"primal_tol": QP_TOLERANCE, "time_limit": time_cap(n, m)}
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

        δ is the least (M-)norm correction of the first `split` rows, then that of the others in
        what the first leave free, then, in what is left,
        the δ that changes least the rows Kr (the next level and the hard inequalities: a CoM
        region must not be pushed out by correcting the feet). When M = [Jr; Kr] has full row
        rank every row is met, so that nesting is the least-norm solution of M δ = [−err; 0]:
        δ = Mᵀ (M Mᵀ)⁻¹ [−err; 0], one Cholesky factorisation. Otherwise the nesting as a matrix
        P (δ = P err), exact when Jr P = −I."""
        M = Jr if Kr is None else np.concatenate((Jr, Kr))
        if M.shape[0] <= M.shape[1]:
            gram = np.dot(M, M.T)
            L, info = lapack.dpotrf(gram, lower=1)
            if info == 0 and not np.count_nonzero(L.diagonal() <= math.sqrt(GRAM_RCOND * largest(gram.diagonal()))):
                pad = None if Kr is None else np.zeros(Kr.shape[0])
                return (lambda err: np.dot(lapack.dpotrs(L, -err if pad is None else np.concatenate((-err, pad)), lower=1)[0], M)), True
        minus_eye = -np.eye(Jr.shape[0])
        P, N = least_squares(Jr[:split], minus_eye[:split], need_null=True)
        if split < Jr.shape[0]:
            Jt = Jr[split:]
            y, Nt = least_squares(Jt @ N, minus_eye[split:] - Jt @ P, need_null=True, scale=abs(Jt).max(initial=0.0))
            P, N = P + N @ y, N @ Nt
        if Kr is not None and N.shape[1]:
            P = P + N @ least_squares(Kr @ N, -(Kr @ P), scale=abs(Kr).max(initial=0.0))[0]
        return P.dot, abs(Jr @ P - minus_eye).max() < _EXACT_MAP

    def project(self, q_next, v, dt, lower, upper, values, J, w, r, G=None):
        """Newton-chord iterations on the contacts (else the top level's equality tasks), within the limits.

        Target: the residual each of them was predicted to reach, r + J v·dt. The first
        iteration is a Gauss–Newton step with their Jacobians at q ⊕ v·dt (the error falls
        quadratically); the next ones reuse its Jacobians (DAQP's model) and evaluate
        only the residuals (placements, no Jacobians): each multiplies the error by about
        ‖J(now) − J(first)‖, of the order of the first correction (Talos reaching, 30 targets
        of ``benchmarks/talos_wholebody.py``: 1.5e-3 m after the step, 3e-6 after the
        Gauss–Newton step, 3e-8 after one chord step). They stop below PROJECTION_TOL
        (0.1 µm: a tenth of the 1 µm the soles must hold; a tighter 1e-10 costs two more
        chord steps, +40 µs on that benchmark), or after a chord step whose predicted error
        (_CHORD_RATE · e_k² / e_{k−1}, the linear rate of the chord iteration) is below it:
        that saves evaluating its result. Each correction δ is the least-norm one within the room
        the limits leave, dt·(lower − v) ≤ δ ≤ dt·(upper − v), that meets the corrected rows and
        leaves the next level's rows unchanged (``_bounded_correction``).
        """
        tasks, split = self.tasks, self.split
        if not tasks:
            return q_next
        ik, robot = self.ik, self.ik.robot
        if self.contacts:
            # (evaluated at q by the step's constraints; the robot is still at q)
            at_q = [c.value if getattr(c, "value", None) is not None else c.task.compute(robot) for c in self.contacts]
            predicted = np.concatenate([val.residual for val in at_q]) + dt * (np.concatenate([val.jacobian for val in at_q]) @ v)
            weights = np.sqrt(np.concatenate([t.weights for t in tasks]))
        else:  # the top level's rows of the stack
            top = self.top_rows
            predicted = r[top] + dt * np.dot(J[top], v)
            weights = np.sqrt(w[top])
        keep = J[self.keep_rows] if G is None else np.concatenate((J[self.keep_rows], G))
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
        for _ in range(self.iterations):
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
            if size < PROJECTION_TOL:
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
                if not (exact and inside(delta, lo, hi)):
                    partial = delta if inside(delta, lo, hi) else None  # (rows it cannot all meet)
                    mode = "qp"
            exact = within = mode != "qp"
            if mode == "qp":
                # Within the box: the first group (contacts, else the top level) as equalities,
                # the rest in least squares; if that fails, the map's partial step if it fits
                Jc, Jt = Jn[:split], Jn[split:]
                H = Jt.T @ Jt
                H.flat[:: H.shape[0] + 1] += MU * max(1.0, float(H.diagonal().max(initial=0.0)))
                qp = QProblem(H, err[split:] @ Jt, np.minimum(lo, 0.0), np.maximum(hi, 0.0), A=Jc, b=-err[:split])
                sol = self._projection_backend().solve(qp)
                if sol.x is not None and sol.success:
                    delta = np.minimum(np.maximum(sol.x, lo), hi)
                elif partial is not None:
                    delta = partial
                else:
                    break
            q_before = q_next
            q_next = ik._integrate(q_next, delta if scale is None else delta * scale, 1.0)
            if previous is not None and exact and within and _CHORD_RATE * size * size < PROJECTION_TOL * previous:
                break  # the chord step just taken leaves ≈ size²/previous: below the tolerance, unevaluated
            # The room shrinks by the motion made, which the position limits may have clipped: by δ, the
            # corrections of two iterations no longer cancel, and together they left the velocity box
            moved = pin.difference(robot.model, q_before, q_next)
            if scale is not None:
                moved = moved / scale
            lo, hi = lo - moved, hi - moved
        return q_next
