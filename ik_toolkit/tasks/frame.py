"""Frame tasks: pose, position and orientation of a frame, absolute or relative.

All residuals and Jacobians are in the axes of the reference: the world (Pinocchio's
LOCAL_WORLD_ALIGNED: linear rows are the velocity of the point, angular rows the angular
velocity, both in world axes) or, for the relative variants, the reference frame.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..errors import InvalidSettingError, as_vector
from ._geometry import (
    as_rotation,
    as_se3,
    check_orientation_error,
    orientation_error,
    point_jacobian,
    relative_kinematics,
)
from .base import Task, TaskValue, pose_weight

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class _FrameBased(Task):
    """Resolves `frame` (and an optional `reference` frame) and evaluates their kinematics."""

    def __init__(self, frame: str, reference: str | None = None, **kwargs):
        self.frame = frame
        self.reference = reference
        self._fid = -1
        self._rid = -1
        super().__init__(**kwargs)

    def _default_name(self) -> str:
        rel = f"|{self.reference}" if self.reference else ""
        return f"{type(self).__name__}({self.frame}{rel})"

    def _bind(self, robot) -> None:
        self._fid = robot.frame_id(self.frame)
        self._rid = robot.frame_id(self.reference) if self.reference is not None else -1

    def _kinematics(self, robot) -> tuple[pin.SE3, np.ndarray]:
        """(pose of the frame in the reference, 6 x nv Jacobian in reference axes)."""
        if self._rid < 0:  # hot path: straight to Pinocchio (updateFramePlacement is cheaper than data.oMf[i])
            model, data = robot.model, robot.data
            return pin.updateFramePlacement(model, data, self._fid), pin.getFrameJacobian(model, data, self._fid, _LWA)
        return relative_kinematics(robot, self._fid, self._rid)

    @property
    def errors_need_robot(self) -> bool:
        # log and quaternion errors give the rotation angle from the residual alone
        return getattr(self, "orientation_error_kind", "log") not in ("log", "quaternion")

    def _require_target(self):
        if self.target is None:
            raise ValueError(f"{self.name} has no target: call set_target(...) first")


POSE_ERRORS = ("decoupled", "se3")


class FrameTask(_FrameBased):
    """Full pose of a frame: 6 rows [position (m); orientation (rad)].

    ``pose_error="decoupled"`` (default): r = [p − p_t; e_R] in reference axes (world-aligned,
    or the reference frame's), e_R chosen by `orientation_error`; the origin heads for its
    target along a straight line (Chiaverini et al.'s position + orientation error).
    ``pose_error="se3"``: r = log6(T_t⁻¹ T), the twist from the target to the frame in the
    frame's own axes, J = Jlog6 · J^LOCAL (Pink's error); the frame moves along a screw.

    Args:
        frame: frame name.
        target: pinocchio.SE3, pose of the frame in the world (or in `reference`).
        position_weight: weight of the 3 position rows, 1/m² · s².
        orientation_weight: weight of the 3 orientation rows, 1/rad² · s².
        orientation_error: ``log`` (default), ``quaternion``, ``angle_axis`` or ``euler``.
        pose_error: ``decoupled`` (default) or ``se3``.
        reference: optional reference frame (then this is a relative pose task).
    """

    dim = 6

    def __init__(self, frame: str, target: pin.SE3 | None = None, position_weight=1.0, orientation_weight=1.0,
                 orientation_error: str = "log", reference: str | None = None, pose_error: str = "decoupled", **kwargs):
        if pose_error not in POSE_ERRORS:
            raise InvalidSettingError(f"unknown pose error '{pose_error}'; choose one of {', '.join(POSE_ERRORS)}")
        if pose_error == "se3" and orientation_error != "log":
            raise InvalidSettingError("the se3 pose error is the SE(3) log map: orientation_error must be 'log'")
        self.pose_error = pose_error
        self.orientation_error_kind = check_orientation_error(orientation_error)
        self._target: pin.SE3 | None = None
        kwargs.setdefault("weight", pose_weight(position_weight, orientation_weight, type(self).__name__))
        super().__init__(frame, reference, **kwargs)
        if target is not None:
            self.set_target(target)

    @property
    def target(self) -> pin.SE3 | None:
        """Target pose (world, or `reference`, ← frame)."""
        return self._target

    @target.setter
    def target(self, target: pin.SE3) -> None:
        self.set_target(target)

    def set_target(self, target: pin.SE3) -> None:
        """Target pose (world, or `reference`, ← frame)."""
        self._target = as_se3(target, f"{self.name} target")
        # numpy copies: reading SE3 attributes through the bindings costs ~1 µs each. R R_tᵀ is taken
        # as an SE3 product (R_tᵀ, 0): in Pinocchio that costs less than np.dot on the rotation's view.
        self._p_target, self._R_target = self._target.translation.copy(), self._target.rotation.copy()
        self._R_target_T_se3 = pin.SE3(np.ascontiguousarray(self._R_target.T), np.zeros(3))

    def _current_value(self, robot) -> pin.SE3:
        return pin.SE3(self._kinematics(robot)[0])  # a copy: the placement is live

    def _compute(self, robot) -> TaskValue:
        if self._target is None:
            self._require_target()
        pose, J6 = self._kinematics(robot)
        if self.pose_error == "se3":
            tMf = self._target.actInv(pose)
            Rt = pose.rotation.T  # reference axes -> the frame's own axes (Pinocchio's LOCAL)
            J_local = np.vstack((Rt @ J6[:3], Rt @ J6[3:]))
            return TaskValue(pin.log6(tMf).vector, pin.Jlog6(tMf) @ J_local)
        r, M = self._decoupled(pose)
        if self.orientation_error_kind == "log":  # the common case: e = log3(R_e), ė = Jlog3(R_e) R_eᵀ ω = Jlog3(R_e)ᵀ ω
            J6[3:] = np.dot(pin.Jlog3(M).T, J6[3:])  # (see _geometry.orientation_error); J6 is a fresh array
        else:
            J6[3:] = np.dot(M, J6[3:])
        return TaskValue(r, J6)

    def _decoupled(self, pose: pin.SE3) -> tuple[np.ndarray, np.ndarray]:
        """r = [p − p_t; e_R] at `pose`, and what the orientation rows' Jacobian needs: R_e = R R_tᵀ
        for the log error, else the map E from ω to ė."""
        if self.orientation_error_kind == "log":
            R_e = (pose * self._R_target_T_se3).rotation
            e_o, M = pin.log3(R_e), R_e
        else:
            e_o, M = orientation_error(pose.rotation, self._R_target, self.orientation_error_kind)
        return np.concatenate((pose.translation - self._p_target, e_o)), M

    def _residual(self, robot) -> np.ndarray:
        if self._rid >= 0 or self._target is None:
            return self._compute(robot).residual
        pose = pin.updateFramePlacement(robot.model, robot.data, self._fid)
        if self.pose_error == "se3":
            return pin.log6(self._target.actInv(pose)).vector
        return self._decoupled(pose)[0]

    def errors(self, robot, value: TaskValue) -> dict[str, float]:
        """Position error (m) and rotation angle to the target (rad)."""
        r = value.residual
        if self.pose_error == "se3":  # r = log6(T_t⁻¹ T): ‖translation of exp6(r)‖ = ‖p − p_t‖
            dp = pin.exp6(r).translation
            return {"position": float(np.sqrt(dp @ dp)), "orientation": float(np.sqrt(r[3:] @ r[3:]))}
        return {"position": float(np.sqrt(r[:3] @ r[:3])), "orientation": _rotation_angle(self, robot, r[3:], self._R_target)}


def _rotation_angle(task: _FrameBased, robot, e_o: np.ndarray, R_target: np.ndarray) -> float:
    """Angle (rad) of R R_t^T, read off the residual where the error kind allows it."""
    if task.orientation_error_kind == "log":
        return float(np.sqrt(e_o @ e_o))
    if task.orientation_error_kind == "quaternion":
        return float(2.0 * np.arcsin(min(np.linalg.norm(e_o) / 2.0, 1.0)))
    R = task._kinematics(robot)[0].rotation
    return float(np.linalg.norm(pin.log3(R @ R_target.T)))


class RelativeFrameTask(FrameTask):
    """Pose of `frame` in `reference` (both moving): ``refMf → target``."""

    def __init__(self, frame: str, reference: str, target: pin.SE3 | None = None, **kwargs):
        super().__init__(frame, target, reference=reference, **kwargs)


class PositionTask(_FrameBased):
    """Position of a point attached to a frame: 3 rows ``p − p_t`` (m).

    Args:
        frame: frame name.
        target: (3,) position in the world (or `reference`) in m.
        offset: (3,) point in the frame's own axes (m); default the frame origin.
        reference: optional reference frame; the position is then ``R_ref^T (p − p_ref)``.
        weight: 1/m² · s², scalar or per axis.
    """

    dim = 3

    def __init__(self, frame: str, target=None, offset=(0.0, 0.0, 0.0), reference: str | None = None, **kwargs):
        self.offset = as_vector(offset, 3, "PositionTask offset")
        self.target: np.ndarray | None = None
        super().__init__(frame, reference, **kwargs)
        if target is not None:
            self.set_target(target)

    def set_target(self, target) -> None:
        self.target = as_vector(target.translation if isinstance(target, pin.SE3) else target, 3, f"{self.name} target")

    def _current_value(self, robot) -> np.ndarray:
        pose = self._kinematics(robot)[0]
        return pose.translation + pose.rotation @ self.offset

    def _compute(self, robot) -> TaskValue:
        self._require_target()
        pose, J6 = self._kinematics(robot)
        arm = pose.rotation @ self.offset
        return TaskValue(pose.translation + arm - self.target, point_jacobian(J6, arm))


class RelativePositionTask(PositionTask):
    """Position of a point of `frame` in `reference` axes: ``R_ref^T (p − p_ref)`` (Toussaint)."""

    def __init__(self, frame: str, reference: str, target=None, offset=(0.0, 0.0, 0.0), **kwargs):
        super().__init__(frame, target, offset=offset, reference=reference, **kwargs)


class OrientationTask(_FrameBased):
    """Orientation of a frame: 3 rows, error chosen among log / quaternion / angle_axis / euler.

    Args:
        frame: frame name.
        target: rotation (3x3, SE3 or Quaternion) in the world (or `reference`).
        orientation_error: see :func:`ik_toolkit.tasks._geometry.orientation_error`.
        weight: 1/rad² · s².
    """

    dim = 3

    def __init__(self, frame: str, target=None, orientation_error: str = "log", reference: str | None = None, **kwargs):
        self.orientation_error_kind = check_orientation_error(orientation_error)
        self.target: np.ndarray | None = None
        super().__init__(frame, reference, **kwargs)
        if target is not None:
            self.set_target(target)

    def set_target(self, target) -> None:
        self.target = as_rotation(target, f"{self.name} target")

    def _current_value(self, robot) -> np.ndarray:
        return self._kinematics(robot)[0].rotation.copy()

    def _compute(self, robot) -> TaskValue:
        self._require_target()
        pose, J6 = self._kinematics(robot)
        e, E = orientation_error(pose.rotation, self.target, self.orientation_error_kind)
        return TaskValue(e, E @ J6[3:])

    def errors(self, robot, value: TaskValue) -> dict[str, float]:
        return {"orientation": _rotation_angle(self, robot, value.residual, self.target)}
