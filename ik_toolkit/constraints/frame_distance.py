"""Distance between two points of the robot (two frames) kept within [d_min, d_max].

With p_a, p_b the points (world, m), d = ‖p_a − p_b‖ and n = (p_a − p_b)/d, the rate is
ḋ = nᵀ (J_a − J_b) v (J_a, J_b the points' linear Jacobians, world axes). The rows, first order
in the step as for the joint limits, let one step cover at most the fraction g of the margin:

    −J_d v ≤ (g/dt)(d − d_min),    J_d v ≤ (g/dt)(d_max − d).

A distance found outside its range (a start there, or the second-order error of a step) is
brought back at that rate, as the centre of mass of ``CoMInSupport``: the crossing stays of the
order of that second-order error, (v·dt)² / d for a point sliding along the limit.
"""

from __future__ import annotations

import numpy as np

from ..errors import InvalidSettingError, as_vector, check_positive
from ..tasks._geometry import point_jacobian
from .base import Constraint, Inequality


class FrameDistance(Constraint):
    """d_min ≤ ‖p_a − p_b‖ ≤ d_max between points of two robot frames (m): two inequality rows at most.

    Args:
        frame_a, frame_b: frame names.
        min_distance, max_distance: d_min ≥ 0 and d_max (m); None leaves that side open.
        offset_a, offset_b: the points in their frame's axes (m), default the frame origins.
        gain: g in (0, 1], the fraction of the margin one step may cover (default 0.5).
    """

    rank = 5

    def __init__(self, frame_a: str, frame_b: str, min_distance: float | None = None, max_distance: float | None = None,
                 offset_a=(0.0, 0.0, 0.0), offset_b=(0.0, 0.0, 0.0), gain: float = 0.5):
        if min_distance is None and max_distance is None:
            raise InvalidSettingError("FrameDistance needs min_distance, max_distance or both")
        self.min_distance = None if min_distance is None else check_positive(min_distance, "FrameDistance min_distance (m)", allow_zero=True)
        self.max_distance = None if max_distance is None else check_positive(max_distance, "FrameDistance max_distance (m)")
        if self.min_distance is not None and self.max_distance is not None and self.min_distance > self.max_distance:
            raise InvalidSettingError(f"FrameDistance: min_distance {min_distance} m > max_distance {max_distance} m")
        self.frame_a, self.frame_b = frame_a, frame_b
        self.offset_a = as_vector(offset_a, 3, "FrameDistance offset_a")
        self.offset_b = as_vector(offset_b, 3, "FrameDistance offset_b")
        self.gain = check_positive(gain, "FrameDistance gain")
        if self.gain > 1:
            raise InvalidSettingError(f"FrameDistance gain must lie in (0, 1], got {gain}")

    @property
    def name(self) -> str:
        return f"FrameDistance({self.frame_a},{self.frame_b})"

    def bind(self, robot):
        self._a, self._b = robot.frame_id(self.frame_a), robot.frame_id(self.frame_b)
        if self._a == self._b and np.allclose(self.offset_a, self.offset_b):
            raise InvalidSettingError(f"{self.name}: the two points are the same")
        return self

    def _point(self, robot, fid: int, offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        M = robot.frame_placement(fid)
        arm = M.rotation @ offset
        return M.translation + arm, point_jacobian(robot.frame_jacobian(fid), arm)

    def distance(self, robot) -> tuple[float, np.ndarray]:
        """(d in m, ∂d/∂q (nv,)) at the robot's last update. Where the points meet (d = 0) the
        direction is undefined; the world z axis is used."""
        pa, Ja = self._point(robot, self._a, self.offset_a)
        pb, Jb = self._point(robot, self._b, self.offset_b)
        delta = pa - pb
        d = float(np.sqrt(delta @ delta))
        n = delta / d if d > 1e-12 else np.array([0.0, 0.0, 1.0])
        return d, n @ (Ja - Jb)

    def compute(self, robot, q, dt, v_prev):
        d, J = self.distance(robot)
        scale = self.gain / dt
        G, h = [], []
        if self.min_distance is not None:
            G.append(-J)
            h.append((d - self.min_distance) * scale)
        if self.max_distance is not None:
            G.append(J)
            h.append((self.max_distance - d) * scale)
        return Inequality(np.array(G), np.array(h))
