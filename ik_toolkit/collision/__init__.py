"""Collision avoidance at control rate on coal.

- :mod:`.geometry`: convex hulls or capsules enclosing the collision meshes;
- :mod:`.distance`: the real-time geometry of a robot (``CollisionModel.of(robot)``), pair
  filtering, signed distances, witness points, distance Jacobians;
- :mod:`.avoidance`: the velocity-damper constraint ``CollisionAvoidance``;
- :mod:`.penetration`: Toussaint's collision-penetration map as a task;
- :mod:`.validity`: valid configurations, motions and paths (real-time geometry, then the meshes).

The obstacles they keep clear of are the robot's world, ``robot.obstacles`` (``ik_toolkit.obstacles``,
below this package): the robot knows nothing of collision.
"""

from .avoidance import CollisionAvoidance
from .distance import CollisionModel, PairDistances
from .geometry import convex_hull, fit_capsule, simplify
from ..obstacles import Obstacle, ObstacleSet
from .penetration import CollisionPenetrationTask
from .validity import PathCheck, ValidityChecker, Verdict

__all__ = ["CollisionAvoidance", "CollisionPenetrationTask", "CollisionModel", "PairDistances", "Obstacle",
           "ObstacleSet", "convex_hull", "fit_capsule", "simplify", "ValidityChecker", "Verdict", "PathCheck"]
