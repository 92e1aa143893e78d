"""Singularity and manipulability analysis of a frame Jacobian (Mellodge, Chiaverini et al., §3).

For J (m x nv) at a frame with SVD J = U Σ Vᵀ:
- singular values σ_1 ≥ … ≥ σ_m (units of the task per rad);
- Yoshikawa manipulability w = √det(J Jᵀ) = Π σ_i;
- the manipulability ellipsoid {J v : ‖v‖ ≤ 1} has semi-axes σ_i along the columns of U;
- condition number σ_1 / σ_m (inf at a singularity).

``rows`` selects ``"all"`` (6 rows), ``"linear"`` (3 position rows) or ``"angular"``; for a
planar arm pass ``rows=[0, 1]`` (x, y).
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np
import pinocchio as pin

from .errors import InvalidSettingError, as_array, as_matrix

_ROWS = {"all": slice(0, 6), "linear": slice(0, 3), "angular": slice(3, 6)}


class Ellipsoid(NamedTuple):
    """Manipulability ellipsoid: semi-axis lengths (descending) and their unit directions (columns)."""

    radii: np.ndarray
    axes: np.ndarray


def frame_jacobian(robot, q, frame: str, rows: str | Sequence[int] = "all",
                   reference: pin.ReferenceFrame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED) -> np.ndarray:
    """Rows of the frame Jacobian at q (default: world-aligned axes at the frame origin)."""
    q = robot.check_q(q)
    fid = robot.frame_id(frame)
    robot.update(q)
    J = robot.frame_jacobian(fid, reference)
    if isinstance(rows, str):
        if rows not in _ROWS:
            raise InvalidSettingError(f"rows must be one of {', '.join(_ROWS)} or a list of row indices, got {rows!r}")
        return J[_ROWS[rows]]
    idx = as_array(rows, "rows")
    if np.any(idx != np.round(idx)):
        raise InvalidSettingError(f"row indices must be integers in 0..5, got {rows!r}")
    idx = idx.astype(int)
    if idx.ndim != 1 or idx.size == 0 or idx.min() < 0 or idx.max() > 5:
        raise InvalidSettingError(f"row indices must lie in 0..5, got {rows!r}")
    return J[idx]


def singular_values(J: np.ndarray) -> np.ndarray:
    """σ_1 ≥ … ≥ σ_min(m, n) of J."""
    return np.linalg.svd(as_matrix(J, "J"), compute_uv=False)


def manipulability(J: np.ndarray) -> float:
    """Yoshikawa's w = √det(J Jᵀ) (0 at a singularity)."""
    J = as_matrix(J, "J")
    return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))


def ellipsoid(J: np.ndarray) -> Ellipsoid:
    """Velocity manipulability ellipsoid of J: radii σ_i, axes = left singular vectors."""
    U, s, _ = np.linalg.svd(as_matrix(J, "J"))
    radii = np.zeros(U.shape[0])
    radii[: s.size] = s
    return Ellipsoid(radii, U)


def condition_number(J: np.ndarray) -> float:
    """σ_max / σ_min (inf when J loses rank)."""
    s = singular_values(J)
    return float(np.inf) if s[-1] <= 1e-12 * max(s[0], 1.0) else float(s[0] / s[-1])


class Analysis(NamedTuple):
    """Everything at once for one frame at one configuration."""

    jacobian: np.ndarray
    singular_values: np.ndarray
    manipulability: float
    condition_number: float
    ellipsoid: Ellipsoid


def analyse(robot, q, frame: str, rows: str | Sequence[int] = "all") -> Analysis:
    """Singular values, manipulability, condition number and ellipsoid of `frame` at q."""
    J = frame_jacobian(robot, q, frame, rows)
    return Analysis(J, singular_values(J), manipulability(J), condition_number(J), ellipsoid(J))
