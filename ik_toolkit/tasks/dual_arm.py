"""Cooperative dual-arm task space (Chiaverini et al., eqs. 44-64).

Absolute frame: p_a = (p1 + p2)/2, R_a = R1 exp(½ log(R1ᵀ R2)) (eq. 45).
Relative frame: ᵃp_r = R_aᵀ (p2 − p1) (eq. 48) and ¹R_2 = R1ᵀ R2 (eq. 47).
Jacobians are exact derivatives of these maps (eq. 50's ω_a = (ω1 + ω2)/2 is its
first-order approximation).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from ._geometry import as_se3, check_orientation_error, orientation_error, skew
from .base import Task, TaskValue, pose_weight


class DualArmKinematics(NamedTuple):
    """Absolute and relative frames of two end effectors with their Jacobians (world axes)."""

    absolute: pin.SE3          # world ← absolute frame
    relative: pin.SE3          # translation ᵃp_r (absolute axes), rotation ¹R₂
    J_absolute: np.ndarray     # 6 x nv: [ṗ_a; ω_a] in world axes
    J_relative: np.ndarray     # 6 x nv: [d/dt ᵃp_r (absolute axes); ω_rel (frame-1 axes)]


def dual_arm_kinematics(robot, frame1: int, frame2: int) -> DualArmKinematics:
    """Evaluate eqs. 44-48 and their exact Jacobians at the robot's last update."""
    M1, M2 = robot.frame_placement(frame1), robot.frame_placement(frame2)
    J1, J2 = robot.frame_jacobian(frame1), robot.frame_jacobian(frame2)
    R1, R2 = M1.rotation, M2.rotation
    X = R1.T @ R2
    xi = pin.log3(X)
    R_a = R1 @ pin.exp3(0.5 * xi)
    xi_dot = pin.Jlog3(X) @ R2.T @ (J2[3:] - J1[3:])
    J_ang_a = J1[3:] + R_a @ pin.Jexp3(0.5 * xi) @ (0.5 * xi_dot)
    p_r = M2.translation - M1.translation
    J_abs = np.vstack((0.5 * (J1[:3] + J2[:3]), J_ang_a))
    J_rel = np.vstack((R_a.T @ (J2[:3] - J1[:3] + skew(p_r) @ J_ang_a), R1.T @ (J2[3:] - J1[3:])))
    absolute = pin.SE3(R_a, 0.5 * (M1.translation + M2.translation))
    relative = pin.SE3(X, R_a.T @ p_r)
    return DualArmKinematics(absolute, relative, J_abs, J_rel)


class _DualArmTask(Task):
    dim = 6
    errors_need_robot = True

    def __init__(self, frame1: str, frame2: str, target: pin.SE3 | None = None, position_weight=1.0,
                 orientation_weight=1.0, orientation_error: str = "log", **kwargs):
        self.frame1, self.frame2 = frame1, frame2
        self.orientation_error_kind = check_orientation_error(orientation_error)
        self.target = None
        kwargs.setdefault("weight", pose_weight(position_weight, orientation_weight, type(self).__name__))
        super().__init__(**kwargs)
        if target is not None:
            self.set_target(target)

    def _default_name(self) -> str:
        return f"{type(self).__name__}({self.frame1},{self.frame2})"

    def _bind(self, robot) -> None:
        self._f1, self._f2 = robot.frame_id(self.frame1), robot.frame_id(self.frame2)

    def set_target(self, target: pin.SE3) -> None:
        self.target = as_se3(target, f"{self.name} target")

    def current(self, robot) -> pin.SE3:
        """The absolute / relative frame at the robot's last update (use it as a target to hold it)."""
        self.bind(robot)
        return self._current_value(robot)

    def _current_value(self, robot) -> pin.SE3:
        return self._select(dual_arm_kinematics(robot, self._f1, self._f2))[0]

    def _compute(self, robot) -> TaskValue:
        if self.target is None:
            raise ValueError(f"{self.name} has no target: call set_target(...) first")
        pose, J6 = self._select(dual_arm_kinematics(robot, self._f1, self._f2))
        e_o, E = orientation_error(pose.rotation, self.target.rotation, self.orientation_error_kind)
        return TaskValue(np.concatenate((pose.translation - self.target.translation, e_o)), np.vstack((J6[:3], E @ J6[3:])))

    def errors(self, robot, value: TaskValue) -> dict[str, float]:
        pose = self._select(dual_arm_kinematics(robot, self._f1, self._f2))[0]
        angle = np.linalg.norm(pin.log3(pose.rotation @ self.target.rotation.T))
        return {"position": float(np.linalg.norm(value.residual[:3])), "orientation": float(angle)}


class DualArmAbsoluteTask(_DualArmTask):
    """Absolute frame of two end effectors (eqs. 44-45) to a world pose; 6 rows [m; rad]."""

    def _select(self, k: DualArmKinematics):
        return k.absolute, k.J_absolute


class DualArmRelativeTask(_DualArmTask):
    """Relative frame (eqs. 47-48): target translation ᵃp_r (absolute axes, m), rotation ¹R₂."""

    def _select(self, k: DualArmKinematics):
        return k.relative, k.J_relative
