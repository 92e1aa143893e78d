"""The one-shot level: a level and every level above it as one DAQP QP.

On DAQP, once the levels above level k were all met exactly and level k had active bounds,
the next steps solve levels 0 … k as

    minimise ‖s‖² + λ ‖v‖²  s.t.  E v = e,  B v − s = c,  lower ≤ v ≤ upper

(E, e: the hard equalities (contacts), then the weighted rows of the levels above, held as
equalities; s: the residual of level k's
rows B v ≈ c, a variable so that the Hessian is diagonal, which DAQP factors for free, where
BᵀB would be a dense semi-definite one; its proximal iterations make the answer exact).
Invariant: where the levels above can be met within the bounds, meeting them *is* their
optimum, which the cascade keeps fixed below, so this is the cascade's level k — without the
QR closed forms above it and the QP in the freedom they leave. Where they cannot, DAQP finds
the QP infeasible and the cascade solves the step. Without general rows (G v ≤ h) only.
"""

from __future__ import annotations

import math

import daqp
import numpy as np
from scipy.linalg import lapack

from ..qp import DAQP_EQUALITY, daqp_active, time_cap
from .least_squares import least_squares
from .numerics import MU, PROX_ETA, RANK_RCOND, largest


def met(rows, Jw, ew, v) -> bool:
    """Are the weighted rows met exactly at v (to round-off)?"""
    e = ew[rows]
    return largest(np.abs(np.dot(Jw[rows], v) - e)) <= 1e-9 * (1.0 + largest(np.abs(e)))


class OneShot:
    """The one-shot QP of a cascade, its DAQP model kept from step to step (DAQP's working set).

    Args:
        upto: level k -> the rows of the stack of levels 0 … k (those the one shot may solve).
        level_dims: level k -> the number of its (equality) rows.
        tolerance: DAQP's primal tolerance.
    """

    def __init__(self, upto: dict, level_dims: list[int], tolerance: float) -> None:
        self.upto, self.level_dims, self.tolerance = upto, level_dims, tolerance
        self.reset()

    def reset(self) -> None:
        self._model: tuple | None = None  # (its level and sizes, the DAQP model of that QP, its constraint matrix)

    def solve(self, k, Jw, ew, lower, upper, lam: float, last: bool, previous=None, A=None, b=None):
        """Levels 0 … k at the weighted rows (Jw, ew), λ = `lam` (the last level's damping, else 0);
        `previous`: the (ids, sides) of level k's rows active at the previous step, for a cold start;
        A v = b: hard equalities (the contacts, as a level above level 0), or None.

        Returns (v, freedom left below: orthonormal columns, or None for the last level, whether a
        bound was active: the one shot is worth trying again next step), or None when DAQP does not
        solve it (the levels above cannot all be met within the bounds)."""
        rows = self.upto[k]  # [E; B] and [e; c]
        EB, ec = Jw[rows], ew[rows]
        if A is not None:
            EB, ec = np.concatenate((A, EB)), np.concatenate((b, ec))
        m, n = EB.shape
        p = self.level_dims[k]
        hi, lo = np.concatenate((upper, ec)), np.concatenate((lower, ec))
        model = self._model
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
                if previous is not None:  # the cascade's level k at the previous step: its active bounds
                    ids, sides = previous
                    own = ids < n
                    sense[ids[own]] = daqp_active(sides[own])
                model = daqp.Model()
                model.setup(H, np.zeros(n + p), A, hi, lo, sense)
                prox = 0.0 if lam >= MU else MU  # (the Hessian's largest entry is 1)
                model.settings = {"primal_tol": self.tolerance, "eps_prox": prox, "eta_prox": PROX_ETA,
                                  "time_limit": time_cap(n + p, m)}
                self._model = ((k, n, m, lam), model, A)
            x, _, exitflag, info = model.solve()
        except Exception:  # (the cascade solves the step and reports what fails)
            self._model = None
            return None
        if exitflag < 1 or not math.isfinite(np.dot(x, x)):
            self._model = None
            return None
        v, size = x[:n], np.abs(info["lam"][:n])  # (the bounds' multipliers)
        top = largest(size)
        again = top > 0.0  # (no bound active: the closed forms are exact and cheaper next step)
        if last:
            return v, None, again
        # What the levels below may still move: null([E; B; the needed bounds]), the bounds needed those
        # with a multiplier. It is {0} when the rows [E; B] on the other coordinates have full column
        # rank (QR pivots tell); else its basis
        others = size <= 1e-9 * (1.0 + top)
        F = EB[:, others]
        if not F.shape[1]:
            return v, np.zeros((n, 0)), again
        if F.shape[0] >= F.shape[1]:
            qr, _, _, info = lapack.dgeqrf(F)
            pivots = np.abs(qr.diagonal())
            if info == 0 and pivots.min() > RANK_RCOND * pivots.max():
                return _on_face(EB, ec, self.level_dims[k], v, size, lower, upper), np.zeros((n, 0)), again
        basis = least_squares(F, np.zeros(F.shape[0]), need_null=True, scale=largest(np.abs(F)))[1]
        null = np.zeros((n, basis.shape[1]))
        null[others] = basis
        return v, null, again


_AT_BOUND = 1e-9  # a coordinate this close to a bound at the QP's answer is held there (m/s, rad/s)


def _on_face(EB, ec, p: int, v, size, lower, upper):
    """The unique optimum of a level above the last, exactly, on the QP's active face: DAQP's
    proximal iterations stop at a tolerance (3e-8 from it on the Talos benchmark). With the
    coordinates at a bound held there (a multiplier, or within _AT_BOUND), the rest solve
    min ‖B v − c‖² s.t. E v = e: one KKT system. v as it is where that system is singular."""
    held = (size > 0.0) | (v <= lower + _AT_BOUND) | (v >= upper - _AT_BOUND)
    free = ~held
    exact = v.copy()
    exact[held] = np.where(v[held] >= 0.5 * (lower[held] + upper[held]), upper[held], lower[held])
    A = EB[:, free]
    rhs = ec - np.dot(EB[:, held], exact[held])
    E, B = A[:-p], A[-p:]
    r, m = A.shape[1], E.shape[0]
    K = np.zeros((r + m, r + m))
    K[:r, :r] = np.dot(B.T, B)
    K[:r, r:], K[r:, :r] = E.T, E
    try:
        x = np.linalg.solve(K, np.concatenate((np.dot(rhs[-p:], B), rhs[:-p])))
    except np.linalg.LinAlgError:
        return v
    if not math.isfinite(np.dot(x, x)):
        return v
    exact[free] = x[:r]
    return exact
