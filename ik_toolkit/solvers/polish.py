"""Exact answers from iterative QP backends: a primal–dual active-set polish.

ADMM (OSQP) and augmented-Lagrangian (ProxQP) solvers stop at a residual tolerance. On the
ill-conditioned QPs of differential IK (H = Jᵀ W J + λ I with weights from 1e4 down to a
posture's 1e-4 and λ = 1e-6: condition numbers of 1e9) a dual residual ε leaves v off by up to
ε / λ_min in the weakly weighted directions, so that a robot at rest keeps drifting at 1e-5 rad/s,
and an absolute ε of 1e-9 is not reachable at all (ProxQP then runs to its iteration limit).

From the backend's answer x (clipped to the bounds), the rows within ``_ACTIVE`` of a bound are
held as equalities, and a primal active-set method solves

    minimise ½ xᵀ H x + cᵀ x   s.t.  lower ≤ x ≤ upper,  G x ≤ h,  A x = b:

the KKT system with the held rows gives the minimiser y on them; x moves towards y until a row
that is not held would be crossed, which is then held; at y, the held row whose multiplier has
the wrong sign is freed (Nocedal & Wright, Numerical Optimization, §16.5). When no multiplier
is wrong, x meets the KKT conditions: the exact optimum, to round-off. It does what OSQP's own polishing does, for every
backend. When it does not settle within a few changes (a degenerate vertex, dependent rows) the
backend's answer stands.
"""

from __future__ import annotations

import numpy as np

_ACTIVE = 1e-6       # a row this close to its bound at the backend's answer starts held
_FEASIBLE = 1e-9     # accepted violation of a row that is not held (units of the row)
_ITERATIONS = 60     # active-set changes, at most


def polish(qp, x: np.ndarray) -> np.ndarray | None:
    """The exact optimum of QProblem `qp` near the backend's answer `x`, or None (see module doc)."""
    n = x.shape[0]
    lower = np.full(n, -np.inf) if qp.lower is None else qp.lower
    upper = np.full(n, np.inf) if qp.upper is None else qp.upper
    G = qp.G if qp.G is not None and qp.G.shape[0] else np.zeros((0, n))
    h = qp.h if G.shape[0] else np.zeros(0)
    A = qp.A if qp.A is not None and qp.A.shape[0] else np.zeros((0, n))
    b = qp.b if A.shape[0] else np.zeros(0)
    near = lambda bound: _ACTIVE * (1.0 + np.abs(np.where(np.isfinite(bound), bound, 0.0)))  # (±inf: never near)
    x = np.minimum(np.maximum(x, lower), upper)
    at_low = x <= lower + near(lower)
    at_up = (x >= upper - near(upper)) & ~at_low
    rows = G @ x >= h - near(h)  # (and the crossed ones: the first minimiser meets them)
    for _ in range(_ITERATIONS):
        y, mu = _kkt(qp.H, qp.c, lower, upper, at_low, at_up, G[rows], h[rows], A, b)
        if y is None:
            return None
        # Move towards y until the first row that is not held would be crossed (the ratio test)
        p = y - x
        free = ~(at_low | at_up)
        with np.errstate(divide="ignore", invalid="ignore"):
            to_low = np.where(free & (p < 0.0), (lower - x) / p, np.inf)
            to_up = np.where(free & (p > 0.0), (upper - x) / p, np.inf)
            Gp = G @ p
            to_row = np.where(~rows & (Gp > 0.0), (h - G @ x) / Gp, np.inf)
        steps = np.concatenate((to_low, to_up, to_row))
        i = int(steps.argmin())
        if steps[i] < 1.0:  # blocked: hold that row
            x = x + max(steps[i], 0.0) * p
            if i < n:
                at_low[i] = True
            elif i < 2 * n:
                at_up[i - n] = True
            else:
                rows[i - 2 * n] = True
            continue
        x = y
        # At the minimiser on the held rows: their multipliers (≥ 0 at the optimum), bounds from the gradient
        held = int(rows.sum())
        gradient = qp.H @ y + qp.c + G[rows].T @ mu[:held] + (A.T @ mu[held:] if A.shape[0] else 0.0)
        signs = np.concatenate((np.where(at_low, gradient, np.inf), np.where(at_up, -gradient, np.inf),
                                _scatter(rows, mu[:held])))
        i = int(signs.argmin())
        if signs[i] >= -1e-9 * (1.0 + np.abs(qp.c).max(initial=0.0) + np.abs(gradient).max()):
            return y  # the KKT conditions hold
        if i < n:  # free the held row that pulls the wrong way most
            at_low[i] = False
        elif i < 2 * n:
            at_up[i - n] = False
        else:
            rows[i - 2 * n] = False
    return None


def _scatter(mask, values):
    """values at the True entries of mask, +inf elsewhere."""
    out = np.full(mask.shape, np.inf)
    out[mask] = values
    return out


def _kkt(H, c, lower, upper, at_low, at_up, Gw, hw, A, b):
    """x with the held bounds fixed and the held rows Gw x = hw, A x = b, stationary on the rest;
    and the multipliers of [Gw; A]. (None, None) when the system is singular."""
    x = np.where(at_low, lower, np.where(at_up, upper, 0.0))
    free = ~(at_low | at_up)
    E = np.concatenate((Gw, A))
    e = np.concatenate((hw, b)) - E[:, ~free] @ x[~free]
    Ef = E[:, free]
    m, k = Ef.shape
    K = np.zeros((k + m, k + m))
    K[:k, :k] = H[np.ix_(free, free)]
    K[:k, k:], K[k:, :k] = Ef.T, Ef
    rhs = np.concatenate((-(c[free] + H[np.ix_(free, ~free)] @ x[~free]), e))
    try:
        sol = np.linalg.solve(K, rhs)
    except np.linalg.LinAlgError:
        return None, None
    if not np.all(np.isfinite(sol)) or np.abs(K @ sol - rhs).max(initial=0.0) > 1e-9 * (1.0 + np.abs(rhs).max(initial=0.0)):
        return None, None
    x[free] = sol[:k]
    return x, sol[k:]
