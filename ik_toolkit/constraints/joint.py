"""Joint position, velocity and acceleration limits as bounds on v."""

from __future__ import annotations

import numpy as np

from .._index import as_slice
from ..errors import InvalidSettingError, as_array, as_vector, check_fraction, check_positive
from .base import Bounds, Constraint


class JointLimits(Constraint):
    """Position limits: the integrated step q ⊕ v·dt never leaves [q_low, q_high].

    Bounded coordinates get ``(q_low − q)·g/dt ≤ v ≤ (q_high − q)·g/dt`` with the gain g in
    (0, 1] (the fraction of the remaining distance one step may cover; the default 0.5, as in
    Pink, approaches a limit geometrically instead of reaching it in one step). A coordinate that
    starts outside its limits may move back but not further out: its bound towards the
    violated side becomes 0, so the box always contains v = 0 and the QP stays feasible.
    """

    rank = 0
    admits_zero = True

    def __init__(self, gain: float = 0.5):
        self.gain = check_positive(gain, "JointLimits gain")
        if self.gain > 1:
            raise InvalidSettingError(f"JointLimits gain must lie in (0, 1], got {gain}")

    def bind(self, robot):
        lim = robot.limits
        # Every coordinate bounded, in order (fixed-base arms): no scatter needed.
        self._dense = lim.q_index.size == robot.nv and np.array_equal(lim.q_index, lim.v_index) \
            and np.array_equal(lim.v_index, np.arange(robot.nv))
        # Contiguous runs (a floating base, then the joints): slices, views instead of gathers
        self._q_at, self._v_at = as_slice(lim.q_index), as_slice(lim.v_index)
        return self

    def compute(self, robot, q, dt, v_prev):
        lim = robot.limits
        scale = self.gain / dt
        if self._dense:
            return Bounds(np.minimum((lim.lower - q) * scale, 0.0), np.maximum((lim.upper - q) * scale, 0.0))
        x = q[self._q_at]
        lower = np.full(robot.nv, -np.inf)
        upper = np.full(robot.nv, np.inf)
        lower[self._v_at] = np.minimum((lim.lower - x) * scale, 0.0)
        upper[self._v_at] = np.maximum((lim.upper - x) * scale, 0.0)
        return Bounds(lower, upper)


class VelocityLimits(Constraint):
    """|v_i| ≤ v_max,i (rad/s or m/s).

    Args:
        limits: scalar or (nv,) limits; default the URDF's velocity limits. Coordinates with
            no URDF limit (a free flyer) stay unbounded unless given here.
        scale: factor applied to the limits, in (0, 1].
    """

    rank = 1
    static = True
    admits_zero = True

    def __init__(self, limits=None, scale: float = 1.0):
        self.scale = check_fraction(scale, "VelocityLimits scale")
        self._limits_arg = limits
        self._limits = None

    def bind(self, robot):
        if self._limits_arg is None:
            lim = robot.velocity_limit.copy()
        else:
            arr = as_array(self._limits_arg, "VelocityLimits limits")
            lim = np.full(robot.nv, float(arr)) if arr.ndim == 0 else as_vector(arr, robot.nv, "VelocityLimits limits")
            if np.any(np.isnan(lim)) or np.any(lim <= 0):
                raise InvalidSettingError("velocity limits must be > 0 (use inf for none)")
        self._limits = lim * self.scale
        return self

    def compute(self, robot, q, dt, v_prev):
        return Bounds(-self._limits, self._limits)


class AccelerationLimits(Constraint):
    """|v − v_prev| ≤ a_max·dt, and braking before the position limits: |v| ≤ √(2 a_max d).

    ``v_prev`` is the velocity of the previous step (DifferentialIK keeps it; pass
    ``v_prev=`` to ``step`` to override). d is the distance to the limit ahead (rad or m).

    Args:
        limits: a_max, scalar or (nv,) in rad/s² or m/s².
    """

    rank = 2

    def __init__(self, limits):
        self._limits_arg = limits

    def bind(self, robot):
        arr = as_array(self._limits_arg, "AccelerationLimits limits")
        lim = np.full(robot.nv, float(arr)) if arr.ndim == 0 else as_vector(arr, robot.nv, "AccelerationLimits limits")
        if np.any(np.isnan(lim)) or np.any(lim <= 0):
            raise InvalidSettingError("acceleration limits must be > 0 (use inf for none)")
        self._limits = lim
        return self

    def compute(self, robot, q, dt, v_prev):
        a = self._limits
        lower = v_prev - a * dt
        upper = v_prev + a * dt
        lim = robot.limits
        x = q[lim.q_index]
        ai = a[lim.v_index]
        upper[lim.v_index] = np.minimum(upper[lim.v_index], np.sqrt(2 * ai * np.maximum(lim.upper - x, 0.0)))
        lower[lim.v_index] = np.maximum(lower[lim.v_index], -np.sqrt(2 * ai * np.maximum(x - lim.lower, 0.0)))
        return Bounds(lower, upper)
