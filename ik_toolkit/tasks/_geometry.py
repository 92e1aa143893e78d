"""SO(3)/SE(3) error maps shared by every frame-based task.

Convention for every frame task: positions and angular velocities are expressed in the
axes of a *reference* (the world, or the reference frame of a relative task); the 6 x nv
Jacobian ``J6 = [J_lin; J_ang]`` gives the velocity of the point and the angular velocity
in those axes (Pinocchio's LOCAL_WORLD_ALIGNED for the world). Orientation errors compare
``R_e = R R_t^T`` (current times inverse target, in reference axes) so that they vanish
at the target and ``ė = E ω``.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin

from ..errors import InvalidSettingError, as_rotation, as_se3, check_choice  # noqa: F401 (re-exported: the tasks' pose checks)

ORIENTATION_ERRORS = ("log", "quaternion", "angle_axis", "euler")


def skew(w: np.ndarray) -> np.ndarray:
    """S(w) with S(w) x = w × x."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def check_orientation_error(kind: str) -> str:
    return check_choice(kind, ORIENTATION_ERRORS, "orientation error")


def orientation_error(R: np.ndarray, R_target: np.ndarray, kind: str = "log") -> tuple[np.ndarray, np.ndarray]:
    """Orientation residual e (3,) and E (3 x 3) with ė = E ω (ω in reference axes, rad/s).

    kinds (Chiaverini et al., §2), with R_e = R R_t^T = exp(θ u):
      - ``log``: e = θ u (rad), E = Jlog3(R_e) R_e^T.
      - ``quaternion``: e = 2 ε of the unit quaternion (η ≥ 0, ε) of R_e (≈ θ u), E = η I − S(ε).
      - ``angle_axis``: e = sin θ u = vee(R_e − R_e^T)/2, E = (tr(R_e) I − R_e)/2.
      - ``euler``: e = rpy(R) − rpy(R_t) wrapped to (−π, π] (roll-pitch-yaw, Z-Y-X),
        E = T(rpy)^-1 mapping ω (world) to rpy rates; singular at pitch = ±π/2.
    """
    if kind == "log":  # (np.dot: on 3 x 3 arrays `@` costs about 1 µs more per call)
        R_e = np.dot(R, R_target.T)
        # Jlog3(R_e) R_eᵀ = J_r⁻¹(e) R_eᵀ = J_l⁻¹(e) = J_r⁻¹(e)ᵀ: one product fewer
        return pin.log3(R_e), pin.Jlog3(R_e).T
    if kind == "quaternion":
        quat = pin.Quaternion(R @ R_target.T)
        eta, eps = quat.w, np.array([quat.x, quat.y, quat.z])
        if eta < 0:
            eta, eps = -eta, -eps
        return 2.0 * eps, eta * np.eye(3) - skew(eps)
    if kind == "angle_axis":
        R_e = R @ R_target.T
        e = 0.5 * np.array([R_e[2, 1] - R_e[1, 2], R_e[0, 2] - R_e[2, 0], R_e[1, 0] - R_e[0, 1]])
        return e, 0.5 * (np.trace(R_e) * np.eye(3) - R_e)
    if kind == "euler":
        rpy = pin.rpy.matrixToRpy(R)
        if abs(np.cos(rpy[1])) < 1e-2:
            warnings.warn(
                "Euler (roll-pitch-yaw) orientation error near its representation singularity "
                f"(pitch = {rpy[1]:.4f} rad ≈ ±π/2): use 'log' or 'quaternion'",
                RuntimeWarning,
                stacklevel=3,
            )
        e = rpy - pin.rpy.matrixToRpy(R_target)
        e = (e + np.pi) % (2 * np.pi) - np.pi
        return e, pin.rpy.computeRpyJacobianInverse(rpy, pin.ReferenceFrame.WORLD)
    raise InvalidSettingError(f"unknown orientation error '{kind}'")


def point_jacobian(J6: np.ndarray, arm: np.ndarray) -> np.ndarray:
    """Jacobian (3 x nv) of a point rigidly attached at `arm` (reference axes) from the origin."""
    return J6[:3] - np.dot(skew(arm), J6[3:])


def relative_kinematics(robot, frame: int, reference: int) -> tuple[pin.SE3, np.ndarray]:
    """Pose of `frame` in `reference` and its Jacobian in reference axes.

    Returns ``(refMf, J6)`` with ``J6 = [R_ref^T (J_f − J_ref − S(p_f − p_ref) ... )]``:
    linear rows: rate of ``R_ref^T (p_f − p_ref)``; angular rows: ``R_ref^T (ω_f − ω_ref)``
    (Toussaint, relative position / vector maps).
    """
    oMf = robot.frame_placement(frame)
    oMr = robot.frame_placement(reference)
    Jf = robot.frame_jacobian(frame)
    Jr = robot.frame_jacobian(reference)
    Rt = oMr.rotation.T
    J_lin = Jf[:3] - Jr[:3] + skew(oMf.translation - oMr.translation) @ Jr[3:]
    J6 = np.vstack((Rt @ J_lin, Rt @ (Jf[3:] - Jr[3:])))
    return oMr.actInv(oMf), J6
