"""Shared planning scenes: obstacles around a catalog robot and the poses its tool is sent to.

Used by the tests, the motion-planning notebook and ``benchmarks/planning.py``, so that the
same queries are measured everywhere. Sizes in m, poses world ← object; each robot stands
at the world origin.

- ``"shelf"`` (Panda): a table, a box on it between the robot and a two-level shelf; the
  hand goes from above the table on one side over the box into the shelf.
- ``"pillar"`` (UR5): a floor and a pillar in front; the tool goes from one side of the
  pillar to the other.
- ``"tabletop"`` (any arm): a table and a low box; pick-and-place poses on either side.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import coal
import numpy as np
import pinocchio as pin

from ..errors import unknown_name


def _pose(xyz, rpy=(0.0, 0.0, 0.0)) -> pin.SE3:
    return pin.SE3(pin.rpy.rpyToMatrix(*rpy), np.asarray(xyz, dtype=float))


@dataclass
class Scene:
    """Obstacles (name, coal shape, pose) and named tool poses of one robot."""

    name: str
    robot: str
    frame: str
    obstacles: list[tuple[str, coal.CollisionGeometry, pin.SE3]]
    poses: dict[str, pin.SE3] = field(default_factory=dict)
    queries: list[tuple[str, str]] = field(default_factory=list)  # (start pose, goal pose) names

    def apply(self, robot) -> None:
        """Add the scene's obstacles to `robot` (replacing obstacles of the same names)."""
        for name, geometry, placement in self.obstacles:
            if name in robot.obstacles:
                robot.remove_obstacle(name)
            robot.add_obstacle(name, geometry, placement)

    def clear(self, robot) -> None:
        """Remove the scene's obstacles from `robot`."""
        for name, _, _ in self.obstacles:
            if name in robot.obstacles:
                robot.remove_obstacle(name)


_DOWN = (np.pi, 0.0, 0.0)  # tool z axis pointing down
_FORWARD = (0.0, np.pi / 2, 0.0)  # tool z axis along world +x


def _shelf() -> Scene:
    board = 0.02
    obstacles = [
        ("table", coal.Box(0.6, 1.2, 0.04), _pose([0.5, 0.0, -0.02])),
        ("box", coal.Box(0.14, 0.3, 0.3), _pose([0.4, 0.0, 0.15])),
        ("shelf_back", coal.Box(board, 0.6, 0.8), _pose([0.86, 0.0, 0.4])),
        ("shelf_left", coal.Box(0.3, board, 0.8), _pose([0.72, 0.3, 0.4])),
        ("shelf_right", coal.Box(0.3, board, 0.8), _pose([0.72, -0.3, 0.4])),
        ("shelf_bottom", coal.Box(0.3, 0.6, board), _pose([0.72, 0.0, 0.3])),
        ("shelf_middle", coal.Box(0.3, 0.6, board), _pose([0.72, 0.0, 0.56])),
        ("shelf_top", coal.Box(0.3, 0.6, board), _pose([0.72, 0.0, 0.8])),
    ]
    poses = {
        "left": _pose([0.35, 0.4, 0.25], _DOWN),
        "right": _pose([0.35, -0.4, 0.25], _DOWN),
        "shelf_low": _pose([0.66, 0.0, 0.43], _FORWARD),
        "shelf_high": _pose([0.68, 0.1, 0.67], _FORWARD),
    }
    queries = [("left", "shelf_low"), ("right", "shelf_high"), ("left", "shelf_high"), ("right", "shelf_low")]
    return Scene("shelf", "panda", "panda_hand_tcp", obstacles, poses, queries)


def _pillar() -> Scene:
    obstacles = [
        ("floor", coal.Box(2.0, 2.0, 0.04), _pose([0.0, 0.0, -0.03])),
        ("pillar", coal.Cylinder(0.08, 1.6), _pose([0.45, 0.0, 0.8])),
    ]
    poses = {
        "left": _pose([0.35, 0.4, 0.3], _DOWN),
        "right": _pose([0.35, -0.4, 0.3], _DOWN),
        "left_high": _pose([0.3, 0.45, 0.6], _DOWN),
        "right_low": _pose([0.45, -0.3, 0.15], _DOWN),
    }
    queries = [("left", "right"), ("left_high", "right_low"), ("right", "left_high"), ("right_low", "left")]
    return Scene("pillar", "ur5", "tool0", obstacles, poses, queries)


def _tabletop(robot: str = "panda") -> Scene:
    frames = {"panda": "panda_hand_tcp", "ur5": "tool0"}
    if robot not in frames:
        raise unknown_name("tabletop robot", robot, list(frames))
    obstacles = [
        ("table", coal.Box(1.0, 1.4, 0.04), _pose([0.45, 0.0, -0.02])),
        ("crate", coal.Box(0.2, 0.2, 0.2), _pose([0.45, 0.0, 0.1])),
    ]
    poses = {"pick": _pose([0.45, 0.3, 0.12], _DOWN), "place": _pose([0.45, -0.3, 0.12], _DOWN)}
    return Scene("tabletop", robot, frames[robot], obstacles, poses, [("pick", "place")])


SCENES = {"shelf": _shelf, "pillar": _pillar, "tabletop": _tabletop}


def scene(name: str, **options) -> Scene:
    """Scene `name` (``"shelf"``, ``"pillar"``, ``"tabletop"``; tabletop takes robot="panda" or "ur5")."""
    if name not in SCENES:
        raise unknown_name("planning scene", name, list(SCENES))
    return SCENES[name](**options)


def configuration(robot, checker, frame: str, pose: pin.SE3, reference: np.ndarray | None = None, rng: int = 0) -> np.ndarray | None:
    """The valid IK branch of `pose` nearest to `reference` (default home), or None.

    The scenes' configurations come from the descent (``method="numeric"``): the same on every
    machine and every version of the closed forms, so that the scenes' queries stay the same."""
    from ..global_ik import all_solutions

    reference = robot.home if reference is None else reference
    for q in all_solutions(robot, {frame: pose}, reference, timeout=1.0, rng=rng, method="numeric"):
        if checker.is_valid(q):
            return q
    return None
