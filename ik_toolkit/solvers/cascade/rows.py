"""The hard rows of a step, and the same rows seen from a level's freedom.

``HardRows`` holds the bounds lower ≤ v ≤ upper and the general rows lo ≤ C v ≤ hi (G v ≤ h,
then the inequality rows the levels solved so far keep); ``Rows`` is what they become in a
level's freedom z (v = v0 + Z z): lo ≤ D z ≤ hi, with stable ids across levels and steps
(coordinate i for a bound, n + j for general row j) for warm starts. Rows that no longer move
(fixed above) are left out.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from ..qp import QProblem
from .numerics import CROSSED, FEASIBILITY_TOL, MOVING, RANK_RCOND, inside

_NEAR_ACTIVE = 1e-7       # a row this close to its bound at a generic backend's answer is active


class HardRows:
    """The hard inequality rows of a step, in v: the bounds and the general rows lo ≤ C v ≤ hi
    (G v ≤ h, then the inequality rows kept by the levels solved so far)."""

    _identity: dict = {}  # n -> (I_n, arange(n)): the rows of the bounds when nothing is fixed yet

    def __init__(self, lower, upper, G, h):
        self.lower, self.upper = lower, upper
        self.n = lower.shape[0]
        self._lo_tol, self._hi_tol = lower - FEASIBILITY_TOL, upper + FEASIBILITY_TOL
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

    def seen_from(self, v0, Z) -> "Rows":
        """The rows as ``lo ≤ D z ≤ hi`` for v = v0 + Z z (Z None: z = v − v0, every coordinate a
        row, ±inf bounds kept). Rows that no longer move (fixed above) are left out; bounds that
        v0 crosses by a tolerance-level amount are widened to v0."""
        n = self.n
        lo, hi = self.lower - v0, self.upper - v0
        if Z is None:
            (D, ids), simple = self.identity(n), n
        else:
            ids = (self.bounded & (np.square(Z).sum(axis=1) > MOVING * MOVING)).nonzero()[0]
            D, simple = Z[ids], 0
            lo, hi = lo[ids], hi[ids]
        if self.C is not None:
            y0 = self.C @ v0
            CZ = self.C if Z is None else self.C @ Z
            rows = np.abs(CZ).max(axis=1, initial=0.0) > MOVING
            D = np.concatenate((D, CZ[rows]))
            ids = np.concatenate((ids, n + np.flatnonzero(rows)))
            lo, hi = np.concatenate((lo, (self.lo - y0)[rows])), np.concatenate((hi, (self.hi - y0)[rows]))
        # (up to CROSSED: the violation at which a generic backend's answer of a level above is accepted)
        lo = lo - np.minimum(np.maximum(lo, 0.0), CROSSED)
        hi = hi - np.maximum(np.minimum(hi, 0.0), -CROSSED)
        return Rows(D, lo, hi, ids, simple)

    def hold(self, v) -> bool:
        """Do the rows hold at v (to FEASIBILITY_TOL)?"""
        if not inside(v, self._lo_tol, self._hi_tol):
            return False
        tol = FEASIBILITY_TOL
        return self.C is None or inside(self.C @ v, self.lo - tol, self.hi + tol)


@dataclass
class Rows:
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
        return bool(over.max(initial=-np.inf) <= FEASIBILITY_TOL and under.max(initial=-np.inf) <= FEASIBILITY_TOL)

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
            rank = int((pivots > RANK_RCOND * max(pivots.max(initial=0.0), 1.0)).sum())
            chosen = np.sort(jpvt[:rank] - 1)
            W, sides = W[chosen], sides[chosen]
        return W, sides


def as_qproblem(H, f, rows: Rows) -> QProblem:
    """½ xᵀH x + fᵀx  s.t. rows.lo ≤ D x ≤ rows.hi as a QProblem: the first rows.simple rows as the bounds
    of x, the others as one-sided rows G x ≤ h (those with a finite side)."""
    s = rows.simple
    D, lo, hi = rows.D[s:], rows.lo[s:], rows.hi[s:]
    up, down = np.isfinite(hi), np.isfinite(lo)
    G = np.concatenate((D[up], -D[down])) if up.any() or down.any() else None
    h = None if G is None else np.concatenate((hi[up], -lo[down]))
    return QProblem(H, f, rows.lo[:s] if s else None, rows.hi[:s] if s else None, G, h)
