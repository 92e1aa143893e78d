"""The sources' experiments, reproduced as data: tests assert on it, notebooks plot it.

- :func:`tzafestas_triangle`, :func:`tzafestas_circle`: Tzafestas et al., §5, the 7-dof two-elbow arm.
- :func:`iterating_ik`: Toussaint, slide 30, "iterating IK to follow a trajectory".
- :func:`dual_arm_coordinated_motion`: Chiaverini et al., §5, the absolute frame of Talos's hands moves
  while their relative pose is held.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .constraints import JointLimits, VelocityLimits
from .errors import InvalidSettingError, as_vector, check_positive
from .interpolation import PosePath, interpolate_poses, pose_path
from .robot import Robot, load_robot
from .solvers import DifferentialIK
from .tasks import DualArmAbsoluteTask, DualArmRelativeTask, PositionTask, PostureTask
from .trajectory import Trajectory, track

__all__ = ["Reproduction", "IteratingIK", "TZAFESTAS_TWISTS", "tzafestas_arm", "tzafestas_triangle", "tzafestas_circle",
           "planar_arm", "iterating_ik", "TALOS_HOLD", "talos_arms", "dual_arm_coordinated_motion", "frame_positions"]


@dataclass
class Reproduction:
    """One experiment: the robot, the desired path, the tracked trajectory and the headline figures.

    ``summary`` holds the numbers the source reports (errors in m and rad, iterations, joint
    return in rad); ``trajectory.errors`` holds them sample by sample.
    """

    name: str
    robot: Robot
    path: PosePath
    trajectory: Trajectory
    summary: dict[str, float] = field(default_factory=dict)


def frame_positions(robot: Robot, q: np.ndarray, frame: str) -> np.ndarray:
    """(N, 3) world positions of `frame` along the configurations q (N, nq)."""
    return np.array([robot.frame_pose(qk, frame).translation for qk in q])


# ---------------------------------------------------------------------------- Tzafestas et al.
#: DH twists α1..α7 (rad) chosen for Tzafestas et al.'s arm, which the paper does not give. Joint 1 is
#: vertical, joints 2 and 3 are the two parallel elbows, d4 = 1 m is a forearm along joint 4's
#: axis, and joints 4-7 form a wrist with consecutive axes at right angles at one point.
#: The arm is far from singular on both paths (smallest singular value of the 6x7 Jacobian
#: about 0.15 at either start).
TZAFESTAS_TWISTS = (np.pi / 2, 0.0, np.pi / 2, -np.pi / 2, np.pi / 2, -np.pi / 2, 0.0)


def tzafestas_arm(twists=TZAFESTAS_TWISTS) -> Robot:
    """Tzafestas et al.'s 7-dof two-elbow all-revolute arm: d1 = a2 = a3 = d4 = 1 m, d5 = a6 = a7 = 0.

    Standard DH rows (a, α, d, θ_offset) with every other length 0 and no offsets; the
    frame ``ee`` is the wrist centre with the wrist's orientation.
    """
    a = (0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    d = (1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    return Robot.from_dh([(a[i], twists[i], d[i], 0.0) for i in range(7)], name="tzafestas_7dof")


def _track_summary(robot: Robot, q0: np.ndarray, traj: Trajectory, frame: str) -> dict[str, float]:
    end = robot.frame_pose(traj.q[-1], frame).translation
    start = robot.frame_pose(q0, frame).translation
    return {
        "max_position_error": float(traj.error("position").max()),
        "max_orientation_error": float(traj.error("orientation").max()),
        "max_iterations": int(traj.iterations[1:].max()),
        "mean_iterations": float(traj.iterations[1:].mean()),
        "joint_return": float(np.abs(robot.difference(q0, traj.q[-1])).max()),
        "closing_error": float(np.linalg.norm(end - start)),
        "samples": len(traj),
    }


def _horizontal_frame(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors of the horizontal plane: u radially outwards through p, w = z × u."""
    u = np.array([p[0], p[1], 0.0])
    u /= np.linalg.norm(u)
    return u, np.cross([0.0, 0.0, 1.0], u)


def tzafestas_triangle(direction: str = "counterclockwise", side: float = 0.3, segment_time: float = 2.0,
                       dt: float = 0.025, iterations: int = 2, tolerance: float = 1e-5,
                       posture_weight: float | None = None, robot: Robot | None = None) -> Reproduction:
    """Tzafestas et al.: trace a triangle from q0 = 0.2 rad on every joint, at 25 ms samples.

    The paper gives neither the vertices nor the orientation: here an equilateral triangle
    of `side` m in the horizontal plane, starting at the wrist position at q0, first edge
    radially towards the base, wrist orientation held. Each edge is a drive transformation
    with r = t/T (the linear profile) over `segment_time` s; 3 × 80 samples as the paper's
    Fig. 2. Without a posture task the arm comes back to the start point in another
    configuration, as the paper notes.

    Args:
        direction: ``"counterclockwise"`` or ``"clockwise"`` seen from above (+z).
    """
    if direction not in ("counterclockwise", "clockwise"):
        raise InvalidSettingError(f"direction must be 'counterclockwise' or 'clockwise', got {direction!r}")
    check_positive(side, "side (m)")
    check_positive(segment_time, "segment_time (s)")
    robot = robot or tzafestas_arm()
    q0 = np.full(7, 0.2)
    start = robot.frame_pose(q0, "ee")
    p0 = start.translation
    u, w = _horizontal_frame(p0)
    b = p0 - side * u
    c = p0 - side * (0.5 * u + np.sqrt(3.0) / 2.0 * w)  # (b − p0) × (c − p0) is along +z
    corners = [p0, b, c, p0] if direction == "counterclockwise" else [p0, c, b, p0]
    path = pose_path([pin.SE3(start.rotation, p) for p in corners], segment_time, dt, profile="linear")
    traj = track(robot, q0, "ee", path, iterations=iterations, tolerance=tolerance, posture_weight=posture_weight)
    return Reproduction(f"tzafestas_triangle_{direction}", robot, path, traj, _track_summary(robot, q0, traj, "ee"))


def tzafestas_circle(radius: float = 0.1, period: float = 3.0, dt: float = 0.025, iterations: int = 2,
                     tolerance: float = 1e-5, posture_weight: float | None = 1e-6, robot: Robot | None = None) -> Reproduction:
    """Tzafestas et al.: a 0.1 m horizontal circle from q0 = (0.4, 0.4, 0.4, 0.2, 0.2, 0.2, 0.2), wrist orientation constant.

    The paper centres it at (2.165, 0.958, −0.566); with :data:`TZAFESTAS_TWISTS` the wrist
    at q0 is at (2.151, 0.909, 1.410), which is not on that circle (the twists are ours),
    so the circle here passes through the wrist position at q0 with its centre `radius` m
    radially towards the base, in the horizontal plane ("vertical to the world z-axis").
    One turn takes `period` s (120 samples of 25 ms as the paper's Fig. 3). The posture task
    to q0 keeps the redundant motion cyclic: the paper ends within 0.05 rad of q0.
    """
    check_positive(radius, "radius (m)")
    check_positive(period, "period (s)")
    robot = robot or tzafestas_arm()
    q0 = np.array([0.4, 0.4, 0.4, 0.2, 0.2, 0.2, 0.2])
    start = robot.frame_pose(q0, "ee")
    u, w = _horizontal_frame(start.translation)
    centre = start.translation - radius * u
    n = int(round(period / dt))
    angles = 2.0 * np.pi * np.arange(n + 1) / n
    poses = [pin.SE3(start.rotation, centre + radius * (np.cos(a) * u + np.sin(a) * w)) for a in angles]
    path = PosePath(np.arange(n + 1) * (period / n), poses)
    traj = track(robot, q0, "ee", path, iterations=iterations, tolerance=tolerance, posture_weight=posture_weight)
    summary = _track_summary(robot, q0, traj, "ee")
    summary["centre_x"], summary["centre_y"], summary["centre_z"] = (float(x) for x in centre)
    return Reproduction("tzafestas_circle", robot, path, traj, summary)


# ---------------------------------------------------------------------------- Toussaint
def planar_arm(lengths=(1.0, 1.5, 0.5)) -> Robot:
    """A planar arm of revolute joints about z (Mellodge's 3-link example: l = 1, 1.5, 0.5 m)."""
    return Robot.from_dh([(float(l), 0.0, 0.0, 0.0) for l in lengths], name="planar_arm")


@dataclass
class IteratingIK:
    """Toussaint's loop ``q_t = q_t−1 + J♯(y_t − φ(q_t−1))``, ``y_t = y0 + (t/T)(y* − y0)``, for several T.

    Attributes:
        robot: the arm.
        start: y0 (m); target: y* (m).
        runs: T -> Trajectory of the loop (``errors[...]["norm"]`` is |φ(q_t) − y_t|).
        gauss_newton: T = 1 with the step iterated (slide 32) until |φ(q) − y*| < 1e-9 m.
    """

    robot: Robot
    start: np.ndarray
    target: np.ndarray
    runs: dict[int, Trajectory]
    gauss_newton: Trajectory

    def deviation(self, steps: int) -> np.ndarray:
        """|φ(q_t) − y_t| (m), t = 0..T."""
        return self.runs[steps].error("norm")

    @property
    def summary(self) -> dict[str, float]:
        """Max deviation from y_0:T and final error, per T (m), and the iterated T = 1 error."""
        out = {}
        for T, traj in self.runs.items():
            out[f"max_deviation_T{T}"] = float(traj.error("norm").max())
            out[f"final_error_T{T}"] = float(traj.error("norm")[-1])
        out["gauss_newton_error"] = float(self.gauss_newton.error("norm")[-1])
        out["gauss_newton_iterations"] = int(self.gauss_newton.iterations[-1])
        out["distance"] = float(np.linalg.norm(self.target - self.start))
        return out


def iterating_ik(steps=(1, 2, 5, 10, 100), target=(1.5, 1.0, 0.0), q0=None, robot: Robot | None = None) -> IteratingIK:
    """Toussaint, slide 30: follow the straight line to y* in T steps, one pseudo-inverse step each.

    Each step is one linearisation of φ at q_t−1: the step lands on y_t only up to the
    second-order term, so φ(q_t) ≠ y_t; the feedback (y_t − φ(q_t−1)) then stops the errors
    from accumulating, and halving the step size divides the deviation by about four. With
    T = 1 and y* far the single linear step misses by a large fraction of the distance;
    iterating it (Gauss-Newton, slide 32) converges.

    The robot is Mellodge's planar 3-link arm (l = 1, 1.5, 0.5 m; q0 = 45°, 60°, −20°);
    J♯ is the pseudo-inverse (the QP with damping 1e-6, no constraints); dt = 1 per step.
    """
    robot = robot or planar_arm()
    q0 = np.deg2rad([45.0, 60.0, -20.0]) if q0 is None else robot.check_q(q0, "q0")
    y0 = robot.frame_pose(q0, "ee").translation
    y_star = as_vector(target, 3, "target (m)")
    task = PositionTask("ee")
    ik = DifferentialIK(robot, [task], [])
    line = lambda T: interpolate_poses(pin.SE3(np.eye(3), y0), pin.SE3(np.eye(3), y_star), T + 1, profile="linear")
    runs = {int(T): track(ik, q0, task, line(int(T)), 1.0) for T in steps}
    gauss_newton = track(ik, q0, task, line(1), 1.0, iterations=100, tolerance=1e-9)
    return IteratingIK(robot, y0, y_star, runs, gauss_newton)


# ---------------------------------------------------------------------------- Chiaverini et al.
_ARM_JOINTS = [f"arm_{side}_{i}_joint" for side in ("left", "right") for i in range(1, 8)]
#: Left arm joints 1-7 (rad) of the start posture: elbows bent, wrists away from the
#: singular straight wrist of half_sitting; the right arm mirrors it.
TALOS_HOLD = (0.0, 0.4, 0.0, -1.6, -0.5, -0.5, 0.1)


def talos_arms(talos: Robot | None = None) -> Robot:
    """Talos's two 7-dof arms on a fixed base: the reduced model with every other joint locked at half_sitting.

    The base, legs, torso, head and grippers are locked (``pinocchio.buildReducedModel``),
    so the base cannot drift and q = (left arm 1-7, right arm 1-7). Its ``home`` is
    :data:`TALOS_HOLD`, hands 0.77 m apart in front of the chest.
    """
    talos = talos or load_robot("talos")
    model = talos.model
    lock = [j for j in range(1, model.njoints) if model.names[j] not in _ARM_JOINTS]
    reduced = pin.buildReducedModel(model, lock, talos.home)
    left = np.array(TALOS_HOLD)
    right = left * np.array([-1, -1, -1, 1, -1, -1, 1])  # mirror about the sagittal plane
    return Robot(reduced, name="talos_arms", postures={"hold": np.concatenate((left, right))}, home="hold",
                 end_effectors={"left_hand": talos.end_effectors["left_hand"], "right_hand": talos.end_effectors["right_hand"]})


def dual_arm_coordinated_motion(segment_time: float = 1.5, dt: float = 0.01, posture_weight: float = 1e-6,
                                robot: Robot | None = None) -> Reproduction:
    """Chiaverini et al., §5: move the absolute frame of the two hands, hold their relative pose (a grasped object).

    Stack: DualArmAbsoluteTask (tracked: the path below), DualArmRelativeTask held at its
    start value (the object does not deform), PostureTask to the start (weight
    `posture_weight`, resolves the 2 redundant dof), joint position and velocity limits.
    The path (sine profile, `segment_time` s per leg): lift 0.1 m; then 0.1 m forward with
    0.2 rad about the vertical; back to the start.
    """
    robot = robot or talos_arms()
    q0 = robot.home
    left, right = robot.end_effectors["left_hand"], robot.end_effectors["right_hand"]
    absolute, relative = DualArmAbsoluteTask(left, right), DualArmRelativeTask(left, right)
    robot.update(q0)
    A0 = absolute.current(robot)
    relative.set_target(relative.current(robot))
    ik = DifferentialIK(robot, [absolute, relative, PostureTask(q0, weight=posture_weight)], [JointLimits(), VelocityLimits()])
    lifted = pin.SE3(A0.rotation, A0.translation + np.array([0.0, 0.0, 0.1]))
    turned = pin.SE3(pin.exp3(np.array([0.0, 0.0, 0.2])) @ A0.rotation, A0.translation + np.array([0.1, 0.0, 0.1]))
    path = pose_path([A0, lifted, turned, A0], segment_time, dt, profile="sine")
    traj = track(ik, q0, absolute, path)
    rel = traj.errors[relative.name]
    travel = np.linalg.norm(path.positions - A0.translation, axis=1)
    summary = {
        "relative_position_error": float(rel["position"].max()),
        "relative_orientation_error": float(rel["orientation"].max()),
        "absolute_position_error": float(traj.error("position").max()),
        "absolute_orientation_error": float(traj.error("orientation").max()),
        "absolute_travel": float(travel.max()),
        "within_limits": bool(all(robot.within_limits(q, 1e-9) for q in traj.q)),
        "samples": len(traj),
    }
    return Reproduction("dual_arm_coordinated_motion", robot, path, traj, summary)
