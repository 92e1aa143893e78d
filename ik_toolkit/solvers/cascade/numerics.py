"""The cascade's tolerances and its two smallest helpers, shared by every part of it.

The per-step paths write products as np.dot: on arrays this small, ``@`` (the matmul ufunc)
costs about 1 µs more per call (numpy 2.4), tens of calls per step.
"""

from __future__ import annotations

import numpy as np

FEASIBILITY_TOL = 1e-7   # accepted constraint violation of a level's step (units of v), clipped after
SLACK_TOL = 1e-8         # an inequality row with a larger slack is violated at its optimum
RANK_RCOND = 1e-9        # singular values (QR pivots) below this fraction of the largest are null
DAMPED_RCOND = 1e-10     # damping below this fraction of ‖B‖²: the undamped least-norm step instead
GRAM_RCOND = 1e-6        # Cholesky pivots² below this fraction of the largest: ill-conditioned, use QR or SVD
MU = 1e-6                # relative proximal weight of the level QPs (their Hessians are semi-definite)
PROX_ETA = 1e-12         # DAQP's proximal iterations stop when a step moves x by less than this / ε
QP_TOLERANCE = 1e-8      # primal tolerance of the level QPs, at the finest
MOVING = 1e-12           # a row of D = (row) Z below this was fixed above: it constrains nothing
CROSSED = 1e-6           # violation at which a generic backend's level answer is accepted; the levels below
                         # widen the bounds it crosses by that much to it
HARD_TOL = CROSSED + FEASIBILITY_TOL  # the step's hard rows hold to this, or it is infeasible


def largest(x) -> float:
    """max(x) of a non-empty array (on small arrays argmax is a fraction of a reduction's cost)."""
    return float(x.flat[x.argmax()])


def inside(x, lo, hi) -> bool:
    """lo ≤ x ≤ hi everywhere."""
    return not np.count_nonzero((x < lo) | (x > hi))
