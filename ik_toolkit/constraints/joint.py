"""Joint position, velocity and acceleration limits as bounds on v."""

from __future__ import annotations

import warnings

import numpy as np

from .._index import as_slice
from ..errors import DimensionError, InvalidSettingError, as_array, check_fraction, check_positive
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


#: Velocity bounds of a floating base (linear m/s, angular rad/s) for the fallback step of an
#: infeasible problem, where the URDF gives the base none and VelocityLimits(base_limits=...)
#: does not set them: a floating base never flies away.
BASE_VELOCITY_LIMITS = (1.0, 2.0)

_warned_unlimited: set = set()  # (robot name, joints) already warned about


def limit_vector(value, nv: int, what: str) -> np.ndarray:
    """Per-coordinate limits > 0 from a scalar or an (nv,) vector; +inf (no limit) is allowed."""
    arr = as_array(value, what)
    if arr.ndim == 0:
        arr = np.full(nv, float(arr))
    if arr.shape != (nv,):
        raise DimensionError(f"{what} has shape {arr.shape}, expected a scalar or ({nv},)")
    if np.isnan(arr).any() or (arr <= 0).any():
        raise InvalidSettingError(f"{what} must be > 0 (use inf for none), got {arr}")
    return arr


def base_coordinates(robot) -> tuple[np.ndarray, np.ndarray]:
    """Indices in v of the floating base's linear and angular coordinates (free flyer: 3 + 3,
    planar: 2 + 1), found by joint type."""
    linear, angular = [], []
    model = robot.model
    for j in range(1, model.njoints):
        if model.parents[j] != 0:
            continue
        kind, i = model.joints[j].shortname(), model.idx_vs[j]
        if kind == "JointModelFreeFlyer":
            linear += [i, i + 1, i + 2]
            angular += [i + 3, i + 4, i + 5]
        elif kind == "JointModelPlanar":
            linear += [i, i + 1]
            angular += [i + 2]
    return np.array(linear, dtype=int), np.array(angular, dtype=int)


def default_velocity_limits(robot, base_limits=BASE_VELOCITY_LIMITS) -> np.ndarray:
    """The URDF's velocity limits (rad/s, m/s; a limit of 0 or none is +inf), the floating base
    bounded by `base_limits` = (linear m/s, angular rad/s) unless it is None."""
    lim = np.array(robot.velocity_limit, dtype=float)  # (+inf where the URDF gives 0 or none)
    if base_limits is not None:
        linear, angular = base_coordinates(robot)
        lim[linear], lim[angular] = base_limits
    return lim


def _warn_unlimited(robot) -> None:
    """Warn once per robot that joints whose URDF velocity limit is 0 or absent are not limited."""
    model = robot.model
    base = set(np.concatenate(base_coordinates(robot)).tolist())
    names = [model.names[j] for j in range(1, model.njoints) if model.joints[j].nv
             and model.idx_vs[j] not in base and np.isinf(robot.velocity_limit[model.idx_vs[j]])]
    key = (robot.name, tuple(names))
    if names and key not in _warned_unlimited:
        _warned_unlimited.add(key)
        warnings.warn(f"VelocityLimits: the URDF gives {', '.join(names)} a velocity limit of 0 or none: "
                      "not limited (pass limits=... to bound them)", stacklevel=3)


class VelocityLimits(Constraint):
    """|v_i| ≤ v_max,i (rad/s or m/s).

    Args:
        limits: scalar or (nv,) limits, +inf for none on a coordinate; default the URDF's
            velocity limits, where a limit of 0 or none means no limit (with one warning naming
            those joints), and a floating base bounded by `base_limits`.
        scale: factor applied to the limits, in (0, 1].
        base_limits: (linear m/s, angular rad/s) bounds of a floating base's coordinates when
            `limits` is None; None (default) leaves the base unbounded, except in the fallback
            step of an infeasible problem, which ``BASE_VELOCITY_LIMITS`` bounds.
    """

    rank = 1
    static = True
    admits_zero = True

    def __init__(self, limits=None, scale: float = 1.0, base_limits=None):
        self.scale = check_fraction(scale, "VelocityLimits scale")
        if limits is not None:
            limit_vector(limits, np.size(limits), "VelocityLimits limits")  # (the values now, the size at bind)
        if base_limits is not None:
            base_limits = tuple(check_positive(x, "VelocityLimits base_limits") if x != np.inf else np.inf
                                for x in _pair(base_limits, "VelocityLimits base_limits"))
        self.base_limits = base_limits
        self._limits_arg = limits
        self._limits = None

    def bind(self, robot):
        if self._limits_arg is None:
            _warn_unlimited(robot)
            lim = default_velocity_limits(robot, self.base_limits)
        else:
            lim = limit_vector(self._limits_arg, robot.nv, "VelocityLimits limits")
        self._limits = lim * self.scale
        return self

    @property
    def limits(self) -> np.ndarray | None:
        """The bound |v| ≤ limits (nv,) once bound to a robot, else None."""
        return self._limits

    def compute(self, robot, q, dt, v_prev):
        return Bounds(-self._limits, self._limits)


def _pair(value, what: str) -> tuple[float, float]:
    try:
        pair = tuple(float(x) for x in value)
    except (TypeError, ValueError) as exc:
        raise InvalidSettingError(f"{what} must be (linear m/s, angular rad/s), got {value!r}") from exc
    if len(pair) != 2:
        raise InvalidSettingError(f"{what} must be (linear m/s, angular rad/s), got {value!r}")
    return pair


class AccelerationLimits(Constraint):
    """|v − v_prev| ≤ a_max·dt, and braking before the position limits: |v| ≤ √(2 a_max d).

    ``v_prev`` is the velocity of the previous step (DifferentialIK keeps it; pass
    ``v_prev=`` to ``step`` to override). d is the distance to the limit ahead (rad or m).

    Args:
        limits: a_max, scalar or (nv,) in rad/s² or m/s², +inf for none on a coordinate.
    """

    rank = 2

    def __init__(self, limits):
        limit_vector(limits, np.size(limits), "AccelerationLimits limits")  # (the values now, the size at bind)
        self._limits_arg = limits

    def bind(self, robot):
        self._limits = limit_vector(self._limits_arg, robot.nv, "AccelerationLimits limits")
        self._finite = np.isfinite(self._limits)
        return self

    def compute(self, robot, q, dt, v_prev):
        a = self._limits
        lower = v_prev - a * dt
        upper = v_prev + a * dt
        lim = robot.limits
        x = q[lim.q_index]
        ai = a[lim.v_index]
        finite = self._finite[lim.v_index]  # (√(2·∞·0) is NaN: no braking where a_max is infinite)
        ai_f = np.where(finite, ai, 0.0)
        brake_up = np.where(finite, np.sqrt(2 * ai_f * np.maximum(lim.upper - x, 0.0)), np.inf)
        brake_down = np.where(finite, np.sqrt(2 * ai_f * np.maximum(x - lim.lower, 0.0)), np.inf)
        upper[lim.v_index] = np.minimum(upper[lim.v_index], brake_up)
        lower[lim.v_index] = np.maximum(lower[lim.v_index], -brake_down)
        return Bounds(lower, upper)
