"""The level least squares and their closed forms.

A level's problem in the freedom z that the levels above leave (v = v0 + Z z) is

    minimise ‖B z − c‖² + damping ‖z − zd‖²      (B = Jh Z, c = ẋ* − Jh v0, zd = −Zᵀ v0)

``least_squares`` solves it (Cholesky of the Gram matrix, QR for a null space, SVD when
rank-deficient) with the minimiser nearest zd, i.e. least ‖v‖; ``LevelLS`` holds one level's
problem and its solve with a set of hard rows held as equalities (the active-set step);
``closed_forms`` gives the nested closed forms of a run of equality levels from one QR.
Invariant: rank decisions are relative to the size of the rows *before* restriction to the
freedom left (``scale``), so rows fixed above count for nothing.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy.linalg import lapack

from .numerics import DAMPED_RCOND, GRAM_RCOND, RANK_RCOND, largest
from .rows import HardRows


def split_qr(M: np.ndarray, scale: float = 0.0):
    """QR of M (r x k): (Q1, Q2, R) with M = Q1 R and [Q1 Q2] orthogonal (r x r), so Q2 is an
    orthonormal basis of the complement of range(M); None when M is not of full column rank
    (k > r, or a pivot |R_ii| ≤ RANK_RCOND · max(max_j |R_jj|, scale)).
    R is returned with LAPACK's reflectors below its diagonal: triangular solves read only
    its upper triangle."""
    r, k = M.shape
    if k > r:
        return None
    if k == 0:
        return np.zeros((r, 0)), np.eye(r), np.zeros((0, 0))
    qr, tau, _, info = lapack.dgeqrf(M)
    pivots = np.abs(qr.diagonal())
    if info or np.count_nonzero(pivots <= RANK_RCOND * max(largest(pivots), scale)):
        return None
    Q = np.zeros((r, r), order="F")
    Q[:, :k] = qr
    Q = lapack.dorgqr(Q, tau, overwrite_a=1)[0]
    return Q[:, :k], Q[:, k:], qr[:k]


def least_squares(B: np.ndarray, c: np.ndarray, yd=None, damping: float = 0.0, need_null: bool = False,
                   scale: float = 0.0):
    """y = argmin ‖B y − c‖² + damping ‖y − yd‖², the minimiser nearest yd when undamped, and an
    orthonormal basis of null(B) (columns) when need_null.

    c may be a matrix (one right-hand side per column; yd is then None = 0). Cholesky of the
    Gram matrix (B Bᵀ for a wide B, BᵀB for a tall one, which then has no null space) when it
    is well conditioned or damped; for the null space of a wide B, QR of Bᵀ,
    y = yd + Q1 R⁻ᵀ (c − B yd). Otherwise the SVD, with singular values below
    ``RANK_RCOND · max(σ_max, scale)`` null: `scale` is the size of the rows before they were
    restricted to the freedom left, so that rows the levels above already fixed count for
    nothing. Damping below ``DAMPED_RCOND · ‖B‖²`` would only amplify round-off: the undamped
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
        top = max(largest(gram.diagonal()), scale * scale)
        lam = damping if damping >= DAMPED_RCOND * top else 0.0
        if lam:
            gram.flat[:: gram.shape[0] + 1] += lam
        L, info = lapack.dpotrf(gram, lower=1)
        if info == 0 and (lam or not np.count_nonzero(L.diagonal() ** 2 <= GRAM_RCOND * top)):
            x = B.T @ lapack.dpotrs(L, c, lower=1)[0] if wide else lapack.dpotrs(L, B.T @ c, lower=1)[0]
            return (x if yd is None else yd + x), (np.zeros((d, 0)) if need_null else None)
    split = split_qr(B.T, scale) if wide else None
    if split is not None:
        Q1, Q2, R = split
        x = Q1 @ lapack.dtrtrs(R, c, trans=1)[0] if m else np.zeros((d,) + np.shape(c)[1:])
        null = Q2
    else:
        U, S, Vt = np.linalg.svd(B)
        rank = int((S > RANK_RCOND * max(S[0] if S.size else 0.0, scale)).sum())
        x = Vt[:rank].T @ ((U[:, :rank] / S[:rank]).T @ c)
        null = Vt[rank:].T
    return (x if yd is None else yd + x), (null if need_null else None)


class LevelLS:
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
        return largest(np.abs(self.Jh)) if self.Jh.size else 0.0

    def closed_form(self):
        """(z, freedom left below or None for the last level) with no hard row held."""
        return least_squares(self.B, self.c, self.zd, self.damping, self.below, self.scale)

    def solve(self, Aw, bw, free: bool = False):
        """Optimum with the rows Aw z = bw held: (z, μ, |gradient|max, freedom), with μ the
        multipliers of Aw z ≤ bw (all ≥ 0 at an optimum of the inequality-constrained level) and,
        when `free`, an orthonormal basis of what the level and those rows leave below; None when
        the rows are dependent."""
        B, c, zd = self.B, self.c, self.zd
        if not Aw.shape[0]:
            z, null = least_squares(B, c, zd, self.damping, free, self.scale)
            return z, np.zeros(0), 0.0, null
        split = split_qr(Aw.T)
        if split is None:
            return None
        Q1, Q2, R = split
        zp = Q1 @ lapack.dtrtrs(R, bw, trans=1)[0]
        y, null = least_squares(B @ Q2, c - B @ zp, (zd - zp) @ Q2, self.damping, free, self.scale)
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
            return least_squares(self.B, np.zeros(self.B.shape[0]), need_null=True, scale=self.scale)[1]
        if Aw.shape[0] >= r:  # (independent rows: they fix everything)
            return np.zeros((r, 0))
        if Aw.shape[0] + self.B.shape[0] >= r:
            gram = (np.dot(self.B.T, self.B) if self.H is None else self.H) + np.dot(Aw.T, Aw)
            L, info = lapack.dpotrf(gram, lower=1)
            if info == 0 and not np.count_nonzero(L.diagonal() <= math.sqrt(GRAM_RCOND * largest(gram.diagonal()))):
                return np.zeros((r, 0))
        split = split_qr(Aw.T)
        if split is None:  # (dependent held rows: those of a degenerate vertex)
            M = np.concatenate((Aw, self.B))
            return least_squares(M, np.zeros(M.shape[0]), need_null=True, scale=max(self.scale, 1.0))[1]
        Q2 = split[1]
        return Q2 @ least_squares(self.B @ Q2, np.zeros(self.B.shape[0]), need_null=True, scale=self.scale)[1]


def closed_forms(run, Jw, ew, v0, Z, hard: HardRows):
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
    scale = largest(pivots) if Z is None else max(largest(pivots), largest(np.abs(Jh[:rows])))  # (rows fixed above: round-off)
    small = pivots <= RANK_RCOND * scale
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
