"""Obstacles of the environment: convex coal shapes at world poses, changeable at any rate.

The registry is plain data of the robot's world, owned by the Robot (``robot.obstacles``, shared
with its copies) and below every layer that reads it: the collision model
(``ik_toolkit.collision``) mirrors it into its own geometry when the set of obstacles changes
and copies the poses when they change; the viewer draws it. Every call validates its input
before changing anything.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import coal
import numpy as np
import pinocchio as pin

from .errors import InvalidSettingError, as_se3, unknown_name

# Shapes with a signed distance and witness points in coal's GJK/EPA: the convex ones.
OBSTACLE_SHAPES = (coal.Sphere, coal.Box, coal.Capsule, coal.Cylinder, coal.Cone, coal.Ellipsoid, coal.ConvexBase)


def _check_size(name: str, geometry: coal.CollisionGeometry) -> None:
    """Dimensions finite and > 0 (coal builds ``Sphere(-1)`` without a word), vertices finite."""
    sizes = {a: getattr(geometry, a) for a in ("radius", "halfLength", "halfSide", "radii") if hasattr(geometry, a)}
    values = np.concatenate([np.ravel(np.asarray(x, dtype=float)) for x in sizes.values()]) if sizes else np.zeros(0)
    if not np.all(np.isfinite(values)) or np.any(values <= 0):
        raise InvalidSettingError(f"obstacle '{name}': the {type(geometry).__name__}'s dimensions must be finite and > 0 (m), "
                                  f"got {', '.join(f'{a}={x}' for a, x in sizes.items())}")
    if isinstance(geometry, coal.ConvexBase) and geometry.num_points and not np.all(np.isfinite(np.array(geometry.points()))):
        raise InvalidSettingError(f"obstacle '{name}': the convex shape has NaN or inf vertices")


@dataclass
class Obstacle:
    """One obstacle: a convex coal shape and its pose ``oMo`` (world ← obstacle)."""

    name: str
    geometry: coal.CollisionGeometry
    placement: pin.SE3


class ObstacleSet:
    """Obstacles by name.

    ``structure_version`` changes when obstacles are added or removed, ``pose_version``
    when any of them moves; the collision model uses them to know what to refresh.
    """

    def __init__(self) -> None:
        self._items: dict[str, Obstacle] = {}
        self.structure_version = 0
        self.pose_version = 0

    # -------------------------------------------------------------- changes
    def add(self, name: str, geometry: coal.CollisionGeometry, placement) -> Obstacle:
        """Add obstacle `name` (a convex coal shape) at `placement` (pinocchio.SE3 or 4x4, world ← obstacle)."""
        if not isinstance(name, str) or not name:
            raise InvalidSettingError(f"obstacle name must be a non-empty string, got {name!r}")
        if name in self._items:
            raise InvalidSettingError(f"obstacle '{name}' already exists: use move_obstacle to change its pose")
        if not isinstance(geometry, OBSTACLE_SHAPES):
            raise InvalidSettingError(
                f"obstacle '{name}': geometry must be a convex coal shape (Sphere, Box, Capsule, Cylinder, Cone, "
                f"Ellipsoid or Convex; see ik_toolkit.collision.convex_hull for meshes), got {type(geometry).__name__}"
            )
        _check_size(name, geometry)
        obstacle = Obstacle(name, geometry, as_se3(placement, f"placement of obstacle '{name}'"))
        self._items[name] = obstacle
        self.structure_version += 1
        return obstacle

    def move(self, name: str, placement) -> None:
        """New pose of obstacle `name` (world ← obstacle); cheap enough for every control step."""
        obstacle = self[name]
        obstacle.placement = as_se3(placement, f"placement of obstacle '{name}'")
        self.pose_version += 1

    def remove(self, name: str) -> None:
        self[name]  # raises with suggestions if unknown
        del self._items[name]
        self.structure_version += 1

    # -------------------------------------------------------------- reading
    def __getitem__(self, name: str) -> Obstacle:
        try:
            return self._items[name]
        except (KeyError, TypeError):
            raise unknown_name("obstacle", str(name), list(self._items)) from None

    def __contains__(self, name: object) -> bool:
        return name in self._items

    def __iter__(self) -> Iterator[Obstacle]:
        return iter(self._items.values())

    def __len__(self) -> int:
        return len(self._items)

    @property
    def names(self) -> list[str]:
        return list(self._items)

    def __repr__(self) -> str:
        return f"ObstacleSet({', '.join(self._items) or 'empty'})"

