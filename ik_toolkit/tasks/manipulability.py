"""Yoshikawa's manipulability of a frame as a task: r = w(q) − w_t, with w = √det(J Jᵀ).

J is the frame Jacobian restricted to `rows` (linear, angular or all six). w does not depend
on the axes J is written in, so J is taken in the frame's own axes (Pinocchio's LOCAL),
``J = Ad(f⁻¹) S`` with S the spatial (WORLD) Jacobian. Its gradient, the task's 1 x nv Jacobian:

    ∂w/∂q_k = w · tr((J Jᵀ)⁻¹ J (∂J/∂q_k)ᵀ),

with the exact derivative of the frame Jacobian along each tangent coordinate: for a column j
and a coordinate k of a joint strictly below j's on the frame's chain,
``∂J_j/∂q_k = Ad(f⁻¹) ad(S_j) S_k`` (ad the Lie bracket of twists), and 0 otherwise (k above j:
the frame and column j move together; the same joint: its columns move with it).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..errors import InvalidSettingError, as_vector
from .base import TaskValue
from .frame import _FrameBased

_ROWS = {"linear": slice(0, 3), "angular": slice(3, 6), "all": slice(0, 6)}


def manipulability_gradient(robot, frame: int, rows: slice = _ROWS["all"], descendants: np.ndarray | None = None,
                            gradient: bool = True) -> tuple[float, np.ndarray | None]:
    """(w, ∂w/∂q (nv,)) of frame `frame` at the robot's last update (joint Jacobians valid).

    descendants: :func:`dof_descendants` of the model (computed if None); gradient=False: w only.
    """
    model, data = robot.model, robot.data
    S = pin.getFrameJacobian(model, data, frame, pin.ReferenceFrame.WORLD)
    oMf = pin.updateFramePlacement(model, data, frame)
    Ad = oMf.inverse().action  # 6 x 6, spatial -> the frame's axes at its origin
    J = (Ad @ S)[rows]
    JJt = J @ J.T
    det = float(np.linalg.det(JJt))
    if det <= 1e-300:  # w = 0 at a singularity, where √det is not differentiable
        return 0.0, np.zeros(model.nv)
    w = np.sqrt(det)
    if not gradient:
        return w, None
    A = np.zeros((6, model.nv))
    A[rows] = np.linalg.solve(JJt, J)
    B = Ad.T @ A  # Σ_rj A_rj (Ad X)_rj = Σ_j B_j · X_j
    v, om = S[:3].T, S[3:].T  # (nv, 3)
    b_lin, b_ang = B[:3].T, B[3:].T
    # B_j · ad(S_j) S_k = v_k · (b_lin,j × ω_j) + ω_k · (b_lin,j × v_j + b_ang,j × ω_j)
    P = np.cross(b_lin, om)
    Q = np.cross(b_lin, v) + np.cross(b_ang, om)
    below = dof_descendants(model) if descendants is None else descendants
    grad = np.einsum("kc,kc->k", below.T @ P, v) + np.einsum("kc,kc->k", below.T @ Q, om)
    return w, w * grad


def dof_descendants(model: pin.Model) -> np.ndarray:
    """(nv, nv) mask: [j, k] = 1 when coordinate k belongs to a joint strictly below j's joint."""
    joint_of = np.zeros(model.nv, dtype=int)
    for j in range(1, model.njoints):
        joint_of[model.idx_vs[j]:model.idx_vs[j] + model.nvs[j]] = j
    ancestors = np.zeros((model.njoints, model.njoints), dtype=bool)  # [a, b]: a supports b, a != b
    for b in range(1, model.njoints):
        for a in model.supports[b]:
            if a != b:
                ancestors[a, b] = True
    return ancestors[np.ix_(joint_of, joint_of)].astype(float)


class ManipulabilityTask(_FrameBased):
    """Yoshikawa's measure of `frame` to a target: r = w(q) − w_t (1 row), J = ∂w/∂q.

    To raise the manipulability, give a target above the current value (the task climbs the
    gradient at the rate K (w_t − w)) with a small weight or a low priority; the current value
    is ``task.measure(robot, q)``.

    Args:
        frame: frame name.
        target: w_t; units m³ for ``rows="linear"`` or ``"all"`` on revolute joints (J's
            linear rows are in m/rad), 1 for ``"angular"``.
        rows: ``"all"`` (default), ``"linear"`` or ``"angular"`` rows of the frame Jacobian.
        weight: (unit of w)⁻² · s².
    """

    dim = 1

    def __init__(self, frame: str, target: float | None = None, rows: str = "all", **kwargs):
        if rows not in _ROWS:
            raise InvalidSettingError(f"unknown rows '{rows}'; choose one of {', '.join(_ROWS)}")
        self.rows = rows
        self._rows = _ROWS[rows]
        self.target: float | None = None
        super().__init__(frame, None, **kwargs)
        if target is not None:
            self.set_target(target)

    def _bind(self, robot) -> None:
        super()._bind(robot)
        m = self._rows.stop - self._rows.start
        if robot.nv < m:
            raise InvalidSettingError(f"{self.name}: {m} Jacobian rows need at least {m} joint coordinates "
                                      f"(robot '{robot.name}' has nv = {robot.nv}): w would be 0 everywhere")
        self._descendants = dof_descendants(robot.model)

    def set_target(self, target: float) -> None:
        """w_t ≥ 0."""
        value = float(as_vector([target], 1, f"{self.name} target")[0])
        if value < 0:
            raise InvalidSettingError(f"{self.name} target must be >= 0 (a manipulability), got {target}")
        self.target = value

    def measure(self, robot, q) -> float:
        """w at configuration q."""
        self.bind(robot)
        robot.update(robot.check_q(q))
        return self._current_value(robot)

    def _current_value(self, robot) -> float:
        return manipulability_gradient(robot, self._fid, self._rows, self._descendants, gradient=False)[0]

    def _compute(self, robot) -> TaskValue:
        self._require_target()
        w, grad = manipulability_gradient(robot, self._fid, self._rows, self._descendants)
        return TaskValue(np.array([w - self.target]), grad[None, :])
