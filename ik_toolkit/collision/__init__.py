"""Collision avoidance at control rate on coal.

- :mod:`.geometry`: convex hulls or capsules enclosing the collision meshes;
- :mod:`.obstacles`: the obstacle registry behind ``robot.add_obstacle`` / ``move_obstacle``;
- :mod:`.distance`: pair filtering, signed distances, witness points, distance Jacobians;
- :mod:`.avoidance`: the velocity-damper constraint ``CollisionAvoidance``;
- :mod:`.penetration`: seed 000's collision-penetration map as a task.
"""

from .avoidance import CollisionAvoidance
from .distance import CollisionModel, PairDistances
from .geometry import convex_hull, fit_capsule, simplify
from .obstacles import Obstacle, ObstacleSet
from .penetration import CollisionPenetrationTask

__all__ = ["CollisionAvoidance", "CollisionPenetrationTask", "CollisionModel", "PairDistances", "Obstacle",
           "ObstacleSet", "convex_hull", "fit_capsule", "simplify"]
