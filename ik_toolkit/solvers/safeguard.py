"""What every step guarantees, enforced on the step it returns.

After the QP (or the cascade and its projection) has given v and q_next = q ⊕ v·dt (corrected):

- q_next and v are finite: otherwise v = 0 (q stays), status ``solver_failed``;
- a fallback step (``infeasible`` / ``solver_failed``) is q ⊕ v·dt, uncorrected, within the
  fallback velocity box (the velocity limits; a floating base its default bounds,
  ``BASE_VELOCITY_LIMITS``): v is scaled down as a whole, which keeps its direction (and with it
  what it met of the equality rows J v = 0), never clipped coordinate by coordinate;
- a corrected step (the strict projection) moves at a rate |q_next ⊖ q|/dt within the bounds of
  v: a correction that breaks them (clipped at the position limits, its parts no longer cancel)
  is undone;
- the constraints that can be checked at the position level (``Constraint.holds``: collision
  distances on the real-time geometry) hold at q_next, or hold no worse than at q: otherwise the
  correction is undone, then v halved until they do (v = 0 at worst, where q stays).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from .result import StepStatus

_RATE_TOL = 1e-7       # relative slack of |q_next ⊖ q|/dt against the bounds of v (round-off of exp/log)
_HALVINGS = 8          # halvings of v tried before v = 0


def fallback_limits(robot, constraints) -> np.ndarray:
    """|v| bounds (nv,) of a fallback step: the VelocityLimits among `constraints`, where finite,
    else the URDF's limits, the floating base bounded by ``BASE_VELOCITY_LIMITS``."""
    from ..constraints.joint import VelocityLimits, default_velocity_limits

    box = default_velocity_limits(robot)
    for c in constraints:
        if isinstance(c, VelocityLimits) and c.limits is not None:
            box = np.where(np.isfinite(c.limits), c.limits, box)
    return box


def _rate_within(model, q, q_next, dt, lower, upper) -> bool:
    rate = pin.difference(model, q, q_next) / dt
    slack = _RATE_TOL * (1.0 + np.abs(rate))
    return bool(np.all(rate >= lower - slack) and np.all(rate <= upper + slack))


def secure(ik, q, v, q_next, dt, lower, upper, status, corrected: bool):
    """The step (v, q_next, status) made to hold the guarantees above (see the module docstring).

    `corrected`: q_next is q ⊕ v·dt moved further by a correction (the strict projection)."""
    robot = ik.robot
    if not (math.isfinite(np.dot(v, v)) and math.isfinite(np.dot(q_next, q_next))):  # (cheaper than isfinite().all())
        if np.all(np.isfinite(v)):
            q_next, corrected = ik._integrate(q, v, dt), False
        if not (np.all(np.isfinite(v)) and np.all(np.isfinite(q_next))):
            v, q_next, corrected, status = np.zeros(robot.nv), ik._integrate(q, np.zeros(robot.nv), dt), False, StepStatus.SOLVER_FAILED
    if status in (StepStatus.INFEASIBLE, StepStatus.SOLVER_FAILED):  # (no correction of a fallback step)
        excess = float(np.max(np.abs(v) / ik._fallback_limits, initial=0.0))
        if excess > 1.0:
            v = v / excess
        if excess > 1.0 or corrected:
            q_next, corrected = ik._integrate(q, v, dt), False
    if corrected and not _rate_within(robot.model, q, q_next, dt, lower, upper):
        q_next, corrected = ik._integrate(q, v, dt), False
    checks = ik._position_checks
    if checks:
        for halving in range(_HALVINGS + 2):
            robot.update(q_next)
            if all(c.holds(robot, q, q_next) for c in checks):
                break
            if corrected:
                q_next, corrected = ik._integrate(q, v, dt), False
                continue
            v = v * 0.5 if halving < _HALVINGS else np.zeros(robot.nv)
            q_next = ik._integrate(q, v, dt)
    return v, q_next, status
