"""Support polygons: planar convex regions of contact points, as half-planes.

The polygon is the convex hull, in the ground plane (world x, y), of the contact points:
the corners of each sole (points given in the sole frame's axes) or points given in the
world. Its half-planes ``N p ≤ d`` have unit outward normals, so ``d − N p`` is the distance
(m) of p to each edge line, and a margin m shrinks the polygon to ``N p ≤ d − m``.
Plain geometry below tasks and constraints: ``CoMRegionTask`` and ``CoMInSupport`` both use it.
"""

from __future__ import annotations

from itertools import combinations
from typing import Sequence

import numpy as np

from .errors import DimensionError, InvalidSettingError, as_array, check_positive


def sole_rectangle(front: float, back: float, left: float, right: float) -> np.ndarray:
    """Corners (4, 3) of a sole: x from −back to front, y from −right to left (m, sole axes, z = 0)."""
    for value, what in ((front, "front"), (back, "back"), (left, "left"), (right, "right")):
        check_positive(value, f"sole {what} (m)", allow_zero=True)
    return np.array([[front, left, 0.0], [-back, left, 0.0], [-back, -right, 0.0], [front, -right, 0.0]])


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Vertices (k, 2) of the convex hull of 2-D points, counter-clockwise (Andrew's monotone chain)."""
    pts = sorted(set(map(tuple, np.round(np.asarray(points, float), 12))))
    if len(pts) < 3:
        return np.array(pts)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


class SupportPolygon:
    """A convex polygon in the world's (x, y) plane, from points or from contact frames.

    Args:
        points: (k, 2) or (k, 3) world points (z ignored); their convex hull is used.
    """

    def __init__(self, points):
        pts = as_array(points, "support points")
        if pts.ndim != 2 or pts.shape[1] not in (2, 3) or not np.isfinite(pts).all():
            raise DimensionError(f"support points must be a finite (k, 2) or (k, 3) array, got shape {pts.shape}")
        self.vertices = convex_hull(pts[:, :2])
        if len(self.vertices) < 3:
            raise InvalidSettingError("a support polygon needs at least 3 points that are not collinear")
        edges = np.roll(self.vertices, -1, axis=0) - self.vertices
        normals = np.column_stack((edges[:, 1], -edges[:, 0]))  # outward for a counter-clockwise hull
        self.normals = normals / np.linalg.norm(normals, axis=1)[:, None]
        self.offsets = np.einsum("ij,ij->i", self.normals, self.vertices)
        self._center: np.ndarray | None = None

    @classmethod
    def from_frames(cls, robot, q, frames: Sequence[str], corners=None) -> "SupportPolygon":
        """Hull of the contact points of `frames` at configuration q.

        corners: (k, 3) points in each frame's axes (m), e.g. :func:`sole_rectangle`; a dict
        frame -> points for different soles; None for the frame origins.
        """
        robot.update(robot.check_q(q))
        return cls(contact_points(robot, [robot.frame_id(f) for f in frames], frames, corners))

    def halfplanes(self, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(N, d − margin): N p ≤ d − margin keeps p at least `margin` (m) inside every edge."""
        margin = check_positive(margin, "support margin (m)", allow_zero=True)
        if margin > self.inscribed_radius():
            raise InvalidSettingError(f"margin {margin} m leaves nothing of the support polygon "
                                      f"(its inscribed radius is {self.inscribed_radius():.4f} m)")
        return self.normals, self.offsets - margin

    def distance_inside(self, point) -> float:
        """Signed distance (m) of `point` (x, y) to the nearest edge line: > 0 inside."""
        p = np.asarray(point, float)[:2]
        return float(np.min(self.offsets - self.normals @ p))

    def chebyshev_center(self) -> np.ndarray:
        """Centre of the largest inscribed disc.

        The LP max t s.t. n_iᵀp + t ≤ d_i has an optimal vertex where three rows are tight:
        the few edges of a support polygon make enumerating the triples exact and cheap.
        """
        if self._center is None:
            triples = np.array(list(combinations(range(len(self.offsets)), 3)))
            M = np.concatenate((self.normals[triples], np.ones(triples.shape + (1,))), axis=2)
            regular = np.abs(np.linalg.det(M)) > 1e-12
            sol = np.linalg.solve(M[regular], self.offsets[triples[regular]][..., None])[..., 0]
            feasible = np.all(sol[:, :2] @ self.normals.T + sol[:, 2:] <= self.offsets + 1e-12, axis=1)
            best = sol[feasible][np.argmax(sol[feasible, 2])]
            self._center = best[:2]
        return self._center

    def inscribed_radius(self) -> float:
        return self.distance_inside(self.chebyshev_center())

    def __repr__(self) -> str:
        return f"SupportPolygon({len(self.vertices)} vertices)"


def contact_points(robot, frame_ids: Sequence[int], frames: Sequence[str], corners) -> np.ndarray:
    """World points (k, 3) of the contact corners of each frame at the robot's last update."""
    points = []
    for fid, name in zip(frame_ids, frames):
        local = corners.get(name) if isinstance(corners, dict) else corners
        local = np.zeros((1, 3)) if local is None else np.asarray(local, float).reshape(-1, 3)
        M = robot.frame_placement(fid)
        points.append(local @ M.rotation.T + M.translation)
    return np.vstack(points)
