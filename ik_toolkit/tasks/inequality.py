"""Inequality tasks: rows that ask ``lower ≤ g(q) ≤ upper`` instead of ``g(q) = target``.

At the velocity level, with the same gain K (1/s) as every task (K = 1/dt by default, the
whole margin in one step) and the first-order prediction g(q ⊕ v·dt) ≈ g + J v·dt:

    ẋ_d + K (lower − g)  ≤  J v  ≤  ẋ_d + K (upper − g)

Inside the region the rows leave v free; a region that holds stays held (for linear g).

An inequality task is a bound, in every mode: at its priority it is met before that priority's
equality tasks, which then move only in what it leaves (``hierarchy="weighted"``: before all
the weighted tasks, whatever their weights), and the levels below keep its rows that hold.
Where the hard constraints and the higher priorities leave it no room, the weighted slack of
its violated rows is least (see ``solvers/cascade/``); its weight only matters there, and
between inequality tasks of one priority.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import DimensionError, InvalidSettingError, as_array, check_positive
from ..support_polygon import SupportPolygon
from .base import Task
from .frame import PositionTask
from .joint_space import CoMTask


class InequalityValue(NamedTuple):
    """An inequality task evaluated at the robot's last update.

    residual: violation g − clip(g, lower, upper) (zero inside the region), units of g.
    jacobian: J = ∂g/∂q (dim x nv).
    lower, upper: signed margins ``lower − g`` (≤ 0 inside) and ``upper − g`` (≥ 0 inside),
        ±inf for an open side.
    """

    residual: np.ndarray
    jacobian: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


class InequalityTask(Task):
    """Base class: subclasses implement ``_bind`` and ``_region(robot) -> (g, J, lower, upper)``.

    Weights apply to the squared slack of violated rows, ``‖J v − clip(J v)‖²_W``.
    The gain must be > 0 (a zero gain would make an open side ``0 · inf``).
    """

    def __init__(self, *, gain: float | None = None, **kwargs):
        if gain is not None:
            check_positive(gain, f"{type(self).__name__} gain (1/s)")
        super().__init__(gain=gain, **kwargs)

    def _region(self, robot) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError

    def _compute(self, robot) -> InequalityValue:
        g, J, lower, upper = self._region(robot)
        return InequalityValue(g - np.minimum(np.maximum(g, lower), upper), J, lower - g, upper - g)

    def rate_bounds(self, value: InequalityValue, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) with lo ≤ J v ≤ hi, in units of g per second."""
        gain = 1.0 / dt if self.gain is None else self.gain
        lo, hi = gain * value.lower, gain * value.upper
        if self.feedforward is not None:
            lo, hi = lo + self.feedforward, hi + self.feedforward
        return lo, hi

    def errors(self, robot, value) -> dict[str, float]:
        """``violation``: norm of the distance of g to its region (0 inside)."""
        r = value.residual
        return {"violation": float(np.sqrt(r @ r))}


def _bounds(lower, upper, dim: int, what: str) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = (np.full(dim, sign * np.inf) if x is None else _side(x, dim, f"{what} {side}")
              for x, sign, side in ((lower, -1, "lower"), (upper, 1, "upper")))
    if np.isnan(lo).any() or np.isnan(hi).any() or np.any(lo > hi):
        raise InvalidSettingError(f"{what}: need lower <= upper (±inf for an open side), got {lo} and {hi}")
    return lo, hi


def _side(value, dim: int, what: str) -> np.ndarray:
    """One side of a box: a scalar or (dim,) of numbers (±inf allowed: an open side)."""
    arr = as_array(value, what)
    if arr.ndim == 0:
        return np.full(dim, float(arr))
    if arr.shape != (dim,):
        raise DimensionError(f"{what} has shape {arr.shape}, expected a scalar or ({dim},)")
    return arr


class PositionRangeTask(InequalityTask):
    """A point of `frame` inside the box ``lower ≤ p ≤ upper`` (m, world axes): 3 rows.

    A bound (see the module doc): it holds whenever the hard constraints and the tasks of
    higher priority allow, in the weighted mode too.

    Args:
        frame: frame name.
        lower, upper: (3,) or scalar bounds in m; None or ±inf leaves a side open.
        offset: point in the frame's axes (m), default the origin.
        weight: on the squared slack, where the box cannot be met, 1/m² · s².
    """

    dim = 3

    def __init__(self, frame: str, lower=None, upper=None, offset=(0.0, 0.0, 0.0), **kwargs):
        self.frame = frame
        self.lower, self.upper = _bounds(lower, upper, 3, "PositionRangeTask")
        self._point = PositionTask(frame, target=np.zeros(3), offset=offset)
        super().__init__(**kwargs)

    def _default_name(self) -> str:
        return f"PositionRangeTask({self.frame})"

    def _bind(self, robot) -> None:
        self._point.bind(robot)

    def _region(self, robot):
        value = self._point.compute(robot)  # target 0: the residual is the position itself
        return value.residual, value.jacobian, self.lower, self.upper


class CoMRegionTask(InequalityTask):
    """Centre of mass (x, y) inside a convex polygon shrunk by `margin`: ``N c_xy ≤ d − margin``.

    One row per polygon edge (unit outward normals, m). Use a fixed
    :class:`ik_toolkit.support_polygon.SupportPolygon` (e.g. built from the soles at the start);
    for a polygon that follows the contacts as hard constraint, see ``CoMInSupport``.

    Args:
        polygon: a SupportPolygon, or (k, 2) vertices of a convex region in the world.
        margin: distance (m) kept from every edge, ≥ 0.
        weight: on the squared slack, 1/m² · s².
    """

    def __init__(self, polygon, margin: float = 0.0, **kwargs):
        self.polygon = polygon if isinstance(polygon, SupportPolygon) else SupportPolygon(polygon)
        self.margin = check_positive(margin, "CoMRegionTask margin (m)", allow_zero=True)
        self._normals, self._offsets = self.polygon.halfplanes(self.margin)
        self.dim = self._normals.shape[0]
        self._com = CoMTask(target=np.zeros(3))
        super().__init__(**kwargs)

    def _region(self, robot):
        value = self._com.compute(robot)
        N = self._normals
        return N @ value.residual[:2], N @ value.jacobian[:2], np.full(self.dim, -np.inf), self._offsets

