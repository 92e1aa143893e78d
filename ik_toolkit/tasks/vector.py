"""Vector and alignment maps (from Toussaint's list of task variables): a direction attached to a link.

``VectorTask``: φ = R v (3 rows, dimensionless), in world axes or in `reference` axes.
``AlignmentTask``: φ = v*ᵀ R v (1 row): 1 aligned, −1 anti-aligned, 0 orthogonal.
``RelativeAlignmentTask``: φ = (R_j w)ᵀ (R_i v) between two links.
"""

from __future__ import annotations

import numpy as np

from ..errors import InvalidSettingError, as_vector
from ._geometry import skew
from .base import TaskValue
from .frame import _FrameBased


def _unit(v, what: str) -> np.ndarray:
    v = as_vector(v, 3, what)
    n = np.linalg.norm(v)
    if n < 1e-12:
        raise InvalidSettingError(f"{what} must be a non-zero vector")
    return v / n


def _alignment(target, what: str) -> float:
    """A target cosine in [-1, 1]."""
    value = float(as_vector([target], 1, what)[0])
    if abs(value) > 1:
        raise InvalidSettingError(f"{what} must lie in [-1, 1], got {target}")
    return value


class VectorTask(_FrameBased):
    """Direction `vector` (frame axes) of `frame`, compared with `target` (world or `reference` axes).

    r = R v − v* (3 rows, dimensionless); J = −S(R v) J_ω.
    """

    dim = 3

    def __init__(self, frame: str, vector=(0.0, 0.0, 1.0), target=None, reference: str | None = None, **kwargs):
        self.vector = _unit(vector, "VectorTask vector")
        self.target = None
        super().__init__(frame, reference, **kwargs)
        if target is not None:
            self.set_target(target)

    def set_target(self, target) -> None:
        self.target = _unit(target, f"{self.name} target")

    def _current_value(self, robot) -> np.ndarray:
        return self._kinematics(robot)[0].rotation @ self.vector

    def _compute(self, robot) -> TaskValue:
        self._require_target()
        pose, J6 = self._kinematics(robot)
        w = pose.rotation @ self.vector
        return TaskValue(w - self.target, -skew(w) @ J6[3:])


class RelativeVectorTask(VectorTask):
    """Direction of `frame` expressed in `reference` axes: R_ref^T R v (Toussaint)."""

    def __init__(self, frame: str, reference: str, vector=(0.0, 0.0, 1.0), target=None, **kwargs):
        super().__init__(frame, vector, target, reference=reference, **kwargs)


class AlignmentTask(_FrameBased):
    """Alignment of `axis` (frame axes) with a fixed world direction: r = v*ᵀ R v − target.

    target = 1 aligns, −1 anti-aligns, 0 makes orthogonal. One row, dimensionless.
    """

    dim = 1

    def __init__(self, frame: str, axis=(0.0, 0.0, 1.0), direction=(0.0, 0.0, 1.0), target: float = 1.0,
                 reference: str | None = None, **kwargs):
        self.axis = _unit(axis, "AlignmentTask axis")
        self.direction = _unit(direction, "AlignmentTask direction")
        self.target = _alignment(target, "AlignmentTask target")
        super().__init__(frame, reference, **kwargs)

    def set_target(self, target: float) -> None:
        """Target cosine in [-1, 1]."""
        self.target = _alignment(target, f"{self.name} target")

    def _current_value(self, robot) -> float:
        return float(self.direction @ (self._kinematics(robot)[0].rotation @ self.axis))

    def _compute(self, robot) -> TaskValue:
        pose, J6 = self._kinematics(robot)
        w = pose.rotation @ self.axis
        J_vec = -skew(w) @ J6[3:]
        return TaskValue(np.array([self.direction @ w - self.target]), (self.direction @ J_vec)[None, :])


class RelativeAlignmentTask(_FrameBased):
    """Alignment between `axis` of `frame` and `other_axis` of `other`: r = (R_j w)ᵀ(R_i v) − target."""

    dim = 1

    def __init__(self, frame: str, other: str, axis=(0.0, 0.0, 1.0), other_axis=(0.0, 0.0, 1.0), target: float = 1.0, **kwargs):
        self.axis = _unit(axis, "RelativeAlignmentTask axis")
        self.other_axis = _unit(other_axis, "RelativeAlignmentTask other_axis")
        self.target = _alignment(target, "RelativeAlignmentTask target")
        super().__init__(frame, other, **kwargs)

    def set_target(self, target: float) -> None:
        """Target cosine in [-1, 1]."""
        self.target = _alignment(target, f"{self.name} target")

    def _current_value(self, robot) -> float:
        wi = robot.frame_placement(self._fid).rotation @ self.axis
        wj = robot.frame_placement(self._rid).rotation @ self.other_axis
        return float(wj @ wi)

    def _compute(self, robot) -> TaskValue:
        wi = robot.frame_placement(self._fid).rotation @ self.axis
        wj = robot.frame_placement(self._rid).rotation @ self.other_axis
        Ji = -skew(wi) @ robot.frame_jacobian(self._fid)[3:]
        Jj = -skew(wj) @ robot.frame_jacobian(self._rid)[3:]
        return TaskValue(np.array([wj @ wi - self.target]), (wj @ Ji + wi @ Jj)[None, :])
