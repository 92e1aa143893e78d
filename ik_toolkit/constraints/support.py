"""The centre of mass kept inside the support polygon of the active contacts (a hard constraint).

The polygon's geometry (``SupportPolygon``: half-planes ``N p ≤ d`` with unit outward normals,
so ``d − N p`` is the distance of p to each edge line, in m) is in ``ik_toolkit.support_polygon``.
"""

from __future__ import annotations

from typing import Sequence

from ..errors import InvalidSettingError, check_positive
from ..support_polygon import SupportPolygon, contact_points, convex_hull, sole_rectangle
from .base import Constraint, Inequality

__all__ = ["CoMInSupport", "SupportPolygon", "contact_points", "convex_hull", "sole_rectangle"]


class CoMInSupport(Constraint):
    """Hard constraint: the centre of mass stays inside the support polygon, `margin` (m) from its edges.

    The polygon follows the contacts: the convex hull of the `corners` of `frames` at each
    step (or a fixed `polygon`). Rows ``N J_com,xy v ≤ (g/dt)(d − m − N c_xy)`` with g in
    (0, 1] the fraction of the distance to the shrunk edge one step may cover (first order);
    a CoM found outside (the second-order error of a step) is pulled back at that rate.

    Args:
        frames: contact frames (e.g. the two soles); or
        polygon: a fixed SupportPolygon instead.
        corners: sole corners in frame axes (see :func:`sole_rectangle`), or per-frame dict.
        margin: m ≥ 0.
        gain: g in (0, 1]; 0.5 (default) halves the distance to the edge per step, which keeps
            the second-order overshoot of approaching it far below a millimetre.
    """

    rank = 5

    def __init__(self, frames: Sequence[str] | None = None, corners=None, margin: float = 0.0,
                 polygon: SupportPolygon | None = None, gain: float = 0.5):
        if (frames is None) == (polygon is None):
            raise InvalidSettingError("CoMInSupport needs either contact frames or a fixed polygon")
        self.frames = None if frames is None else list(frames)
        self.corners = corners
        self.polygon = polygon
        self.margin = check_positive(margin, "CoMInSupport margin (m)", allow_zero=True)
        self.gain = check_positive(gain, "CoMInSupport gain")
        if self.gain > 1:
            raise InvalidSettingError(f"CoMInSupport gain must lie in (0, 1], got {gain}")
        if polygon is not None:
            polygon.halfplanes(self.margin)  # raises now if the margin leaves nothing

    def bind(self, robot):
        self._ids = None if self.frames is None else [robot.frame_id(f) for f in self.frames]
        return self

    def current_polygon(self, robot) -> SupportPolygon:
        """The polygon at the robot's last update."""
        if self.polygon is not None:
            return self.polygon
        return SupportPolygon(contact_points(robot, self._ids, self.frames, self.corners))

    def compute(self, robot, q, dt, v_prev):
        N, d = self.current_polygon(robot).halfplanes(self.margin)
        margin = d - N @ robot.com()[:2]
        return Inequality(N @ robot.com_jacobian()[:2], margin * (self.gain / dt))
