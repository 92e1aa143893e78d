"""Serial arms from Denavit-Hartenberg parameters (standard convention).

Row i gives the transform from frame i−1 to frame i:
``T_i = Rz(θ_i) · Tz(d_i) · Tx(a_i) · Rx(α_i)``; a revolute joint adds q_i to θ_i, a
prismatic one adds q_i to d_i. Joint i therefore moves about / along z_{i−1}. Lengths in
m, angles in rad. Frames ``link1 … linkN`` are the DH frames; ``ee`` is frame N.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import pinocchio as pin

from .errors import DimensionError, InvalidSettingError, as_list, as_vector, check_positive


def _rot(axis: str, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def dh_transform(a: float, alpha: float, d: float, theta: float) -> pin.SE3:
    """Rz(θ) Tz(d) Tx(a) Rx(α) as an SE3."""
    Rz = _rot("z", theta)
    return pin.SE3(Rz @ _rot("x", alpha), np.array([0.0, 0.0, d]) + Rz @ np.array([a, 0.0, 0.0]))


def _parse_row(row, i: int) -> tuple[float, float, float, float, str]:
    if not isinstance(row, (dict, list, tuple, np.ndarray)):
        raise DimensionError(f"DH row {i} must be (a, alpha, d, theta_offset[, 'R'|'P']) or a dict, got {row!r}")
    if isinstance(row, dict):
        vals = [row.get(k, 0.0) for k in ("a", "alpha", "d", "theta")] + [row.get("type", "R")]
    else:
        vals = list(row) + (["R"] if len(row) == 4 else [])
    if len(vals) != 5:
        raise DimensionError(f"DH row {i} must be (a, alpha, d, theta_offset[, 'R'|'P']), got {row!r}")
    *nums, kind = vals
    try:
        nums = [float(x) for x in nums]
    except (TypeError, ValueError) as exc:
        raise DimensionError(f"DH row {i} has a non-numeric entry: {row!r}") from exc
    if not np.all(np.isfinite(nums)):
        raise InvalidSettingError(f"DH row {i} contains NaN or inf: {row!r}")
    kind = str(kind).upper()
    if kind not in ("R", "P"):
        raise InvalidSettingError(f"DH row {i}: joint type must be 'R' (revolute) or 'P' (prismatic), got {kind!r}")
    return (*nums, kind)


def build_dh_model(rows: Sequence, lower=None, upper=None, velocity=None, link_radius: float = 0.03):
    """Pinocchio model of the DH arm and a geometry callback (one capsule per link).

    Args:
        rows: N rows ``(a, alpha, d, theta_offset)`` or ``(a, alpha, d, theta_offset, 'R'|'P')``
            or dicts with those keys and ``type``.
        lower, upper: joint limits (N,), default ±π for revolute and ±1 m for prismatic.
        velocity: velocity limits (N,), default 3 rad/s or 1 m/s.
        link_radius: capsule radius (m) for the collision / visual geometry.
    """
    parsed = [_parse_row(r, i) for i, r in enumerate(as_list(rows, "DH rows", "(a, alpha, d, theta_offset) rows"))]
    n = len(parsed)
    if n == 0:
        raise DimensionError("a DH arm needs at least one row")
    kinds = [p[4] for p in parsed]
    lower = np.array([-np.pi if k == "R" else -1.0 for k in kinds]) if lower is None else as_vector(lower, n, "DH lower limits")
    upper = np.array([np.pi if k == "R" else 1.0 for k in kinds]) if upper is None else as_vector(upper, n, "DH upper limits")
    velocity = np.array([3.0 if k == "R" else 1.0 for k in kinds]) if velocity is None else as_vector(velocity, n, "DH velocity limits")
    if np.any(lower >= upper):
        raise InvalidSettingError(f"DH joint limits need lower < upper, got lower {lower}, upper {upper}")
    if np.any(velocity <= 0):
        raise InvalidSettingError(f"DH velocity limits must be > 0, got {velocity}")
    link_radius = check_positive(link_radius, "DH link_radius (m)")

    model = pin.Model()
    model.name = "dh_arm"
    parent, placement = 0, pin.SE3.Identity()
    links = []
    for i, (a, alpha, d, theta, kind) in enumerate(parsed):
        joint_model = pin.JointModelRZ() if kind == "R" else pin.JointModelPZ()
        jid = model.addJoint(parent, joint_model, placement, f"joint{i + 1}",
                             np.array([1e3]), np.array([velocity[i]]), np.array([lower[i]]), np.array([upper[i]]))
        fixed = dh_transform(a, alpha, d, theta)
        # 1 kg at the middle of the link, so that the CoM is meaningful.
        model.appendBodyToJoint(jid, pin.Inertia.FromSphere(1.0, 0.05).se3Action(pin.SE3(np.eye(3), 0.5 * fixed.translation)),
                                pin.SE3.Identity())
        model.addFrame(pin.Frame(f"link{i + 1}_body", jid, pin.SE3.Identity(), pin.FrameType.BODY))
        model.addFrame(pin.Frame(f"link{i + 1}", jid, fixed, pin.FrameType.OP_FRAME))
        links.append((jid, fixed))
        parent, placement = jid, fixed
    model.addFrame(pin.Frame("ee", parent, placement, pin.FrameType.OP_FRAME))

    def geometry():
        import coal

        collision = pin.GeometryModel()
        for i, (jid, fixed) in enumerate(links):
            p = fixed.translation
            length = float(np.linalg.norm(p))
            if length < 1e-9:
                continue
            z = p / length
            x = np.cross(z, [1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.cross(z, [0.0, 1.0, 0.0])
            x /= np.linalg.norm(x)
            R = np.column_stack((x, np.cross(z, x), z))
            geom = pin.GeometryObject(f"link{i + 1}_capsule", jid, pin.SE3(R, 0.5 * p), coal.Capsule(link_radius, length))
            geom.meshColor = np.array([0.8, 0.5, 0.2, 1.0])
            collision.addGeometryObject(geom)
        visual = collision.copy()
        collision.addAllCollisionPairs()
        return collision, visual

    return model, geometry
