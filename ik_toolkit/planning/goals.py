"""Goal configurations of a planning query: given, or the global IK's branches of a frame pose.

A pose goal ``{frame: pose}`` (world ← frame) is solved by :func:`ik_toolkit.all_solutions`
over the planned joints only: when some joints are frozen the IK runs on a reduced model
(``pinocchio.buildReducedModel``) with them locked at the start's values. Every branch is
then checked for validity; the valid ones are the goal set.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import InvalidSettingError
from ..tasks._geometry import as_se3


@dataclass(frozen=True)
class GoalSet:
    """The valid goal configurations and what happened to the others."""

    configurations: list[np.ndarray]
    rejected: list[str]  # one reason per candidate left out
    candidates: int


def pose_goal(value) -> dict | None:
    """``{frame: SE3}`` if `value` reads as a pose goal, else None."""
    if isinstance(value, dict):
        if not value:
            raise InvalidSettingError("an empty dict is no goal: give {frame: pose}")
        return {frame: as_se3(pose, f"goal pose of '{frame}'") for frame, pose in value.items()}
    return None


def _ik_robot(space):
    """The robot the IK solves on, the reference its branches are sorted by (home), and the map of its q into the full q."""
    robot = space.robot
    locked = [j for j in range(1, robot.model.njoints) if j not in space.joint_ids]
    if not locked:
        return robot, robot.home, lambda q: q
    from ..robot import Robot

    reduced = pin.buildReducedModel(robot.model, locked, space.start)
    kept_q = np.concatenate([np.arange(robot.model.idx_qs[robot.model.getJointId(reduced.names[j])],
                                       robot.model.idx_qs[robot.model.getJointId(reduced.names[j])] + reduced.nqs[j])
                             for j in range(1, reduced.njoints)]).astype(int)
    sub = Robot(reduced, name=f"{robot.name} (planned joints)",
                postures={"home": robot.home[kept_q]}, home="home")

    def lift(q_sub: np.ndarray) -> np.ndarray:
        q = space.start.copy()
        q[kept_q] = q_sub
        return q

    return sub, sub.home, lift


def goal_configurations(space, reject, goal, ik_timeout: float, seed: int, max_goals: int) -> GoalSet:
    """The valid goal configurations of `goal`: a configuration, ``{frame: pose}``, or a list of these.

    ``reject(q)`` says why a candidate is not valid ("" when it is). IK branches come
    nearest to the robot's home posture first (away from the limits: on the shelf, 8 of 8
    pose queries planned within 2 s, against 5 of 8 with the branches nearest the start);
    at most `max_goals` valid ones are kept
    (each one more is a tree root that RRT-Connect grows from, diluting its effort).
    """
    items = goal if isinstance(goal, (list, tuple)) and not _is_configuration(space, goal) else [goal]
    candidates, rejected = [], []
    for item in items:
        pose = pose_goal(item)
        if pose is None:
            candidates.append(("given", space.robot.check_q(item, "goal")))
            continue
        robot, reference, lift = _ik_robot(space)
        from ..global_ik import all_solutions

        branches = all_solutions(robot, pose, reference, timeout=ik_timeout, rng=seed)
        if len(branches) < max_goals and branches.method != "numeric":
            # A swept closed form (a 7-joint arm) gives the branches at one value of the swept
            # joint; the descents spread over the self-motion manifold: more roots for the tree.
            branches = all_solutions(robot, pose, reference, timeout=ik_timeout, rng=seed, method="numeric")
        if not branches:
            rejected.append(f"no IK solution reaches {', '.join(pose)} at the given pose")
        candidates += [("IK branch", lift(q)) for q in branches]
    valid = []
    for origin, q in candidates:
        reason = space.frozen_mismatch(q) or reject(q)
        if reason:
            rejected.append(f"{origin}: {reason}")
        elif len(valid) < max_goals:
            valid.append(q)
    return GoalSet(valid, rejected, len(candidates))


def _is_configuration(space, value) -> bool:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return arr.ndim == 1 and arr.shape[0] == space.robot.nq
