"""Cartesian paths checked before they run: reachability and collisions, sample by sample.

``check_cartesian_path(robot, q0, frame, path)`` runs :func:`ik_toolkit.track` (closed-loop
IK, the motion the robot would make) on a copy of the robot, then walks the samples in order:
a sample fails when the tracked pose misses its target by more than the tolerances
(unreachable: out of the workspace, at a joint limit or a singularity), or when the motion
from the previous sample is not free of collision on the original meshes (checked at 1 mm /
0.01 rad between samples). The first failure is reported with its reason; when there is none,
``check.trajectory`` is what ``track(robot, q0, frame, path, ...)`` gives with the same
settings, ready to run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..collision.validity import ValidityChecker
from ..errors import check_positive
from ..interpolation import PosePath
from ..trajectory import Trajectory, track


@dataclass
class CartesianCheck:
    """The verdict on a Cartesian path.

    Attributes:
        ok: every sample reachable and every motion between samples free of collision.
        first_failure: index of the first failing sample (-1 if none).
        reason: why it fails ("" if ok).
        trajectory: the tracked joint motion (every sample, also past a failure).
        position_error, orientation_error: (N,) tracking errors (m, rad) per sample.
    """

    ok: bool
    first_failure: int
    reason: str
    trajectory: Trajectory
    position_error: np.ndarray
    orientation_error: np.ndarray

    def __bool__(self) -> bool:
        return self.ok


def check_cartesian_path(robot, q0, frame: str, poses, dt=None, *, position_tolerance: float = 1e-3,
                         orientation_tolerance: float = 1e-2, checker: ValidityChecker | None = None,
                         resolution: tuple[float, float] = (1e-3, 0.01), **track_settings) -> CartesianCheck:
    """Check the Cartesian path `poses` of `frame` from `q0` before running it.

    Args:
        robot, q0, frame, poses, dt: as for :func:`ik_toolkit.track` (a PosePath carries its
            own times; straight lines come from :func:`ik_toolkit.interpolate_poses`,
            waypoint paths from :func:`ik_toolkit.pose_path`).
        position_tolerance, orientation_tolerance: largest tracking error of a reachable
            sample (m, rad).
        checker: the ValidityChecker (default: margin 0 on the robot's obstacles); its
            real-time geometry checks each sample, the meshes each motion between samples.
        resolution: (m, rad) sampling of the motion between samples on the meshes.
        track_settings: passed to ``track`` (iterations, tolerance, gain, posture_weight, ...).
    """
    position_tolerance = check_positive(position_tolerance, "position_tolerance (m)")
    orientation_tolerance = check_positive(orientation_tolerance, "orientation_tolerance (rad)")
    q0 = robot.check_q(q0, "q0")
    checker = checker or ValidityChecker(robot, margin=0.0)
    trajectory = track(robot.copy(), q0, frame, poses, dt, **track_settings)
    task = trajectory.info["task"]
    position = trajectory.error("position", task)
    orientation = trajectory.errors[task].get("orientation", np.zeros(len(trajectory)))
    for k, q in enumerate(trajectory.q):
        reason = ""
        if position[k] > position_tolerance or orientation[k] > orientation_tolerance:
            reason = (f"sample {k} (t = {trajectory.times[k]:.3f} s) is not reached: position error "
                      f"{position[k]:.3g} m, orientation error {orientation[k]:.3g} rad")
        elif not (verdict := checker.check(q)):
            reason = f"sample {k} (t = {trajectory.times[k]:.3f} s): {verdict.reason}"
        elif k and not (motion := checker.check_path(trajectory.q[k - 1:k + 1], *resolution)):
            reason = f"motion to sample {k} (t = {trajectory.times[k]:.3f} s): {motion.reason}"
        if reason:
            return CartesianCheck(False, k, reason, trajectory, position, orientation)
    return CartesianCheck(True, -1, "", trajectory, position, orientation)


def straight_line(T0, T1, duration: float, dt: float, profile: str = "sine") -> PosePath:
    """Poses along the straight line (and fixed-axis rotation) from T0 to T1 in `duration` s, every ≤ dt."""
    from ..interpolation import pose_path

    return pose_path([T0, T1], check_positive(duration, "duration (s)"), dt, profile)
