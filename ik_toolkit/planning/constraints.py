"""Constraints along a path: keep an axis of a frame along a world direction (a tray kept level).

The constraint is ``R(q) a ∥ d`` for the frame's rotation R (world ← frame), a unit axis a
in the frame and a unit world direction d; its angle θ(q) = arccos(dᵀ R a) must stay within a
tolerance along the path. As an equation for a projection, r(q) = B R a = 0 with B (2 × 3)
an orthonormal basis of the plane ⊥ d (zero for R a = ±d; planning starts on the + side),
and since d(R a)/dt = ω × R a,

    ∂r/∂q = −B [R a]× J_ω        (J_ω: the frame's angular Jacobian in world axes).

Two ways to plan with it (``plan(..., constraint=..., constraint_method=...)``):

- ``"ompl"``: OMPL's constrained planning, a ``ProjectedStateSpace`` whose samples and
  motions are Newton-projected onto r = 0 (so θ stays at the projection tolerance);
- ``"projection"``: a path planned in a loose cone (θ ≤ ``cone``, by rejection: the
  axis never turns far) densified and each sample projected onto r = 0 by Gauss-Newton on
  the planned joints (the IK projection), then re-checked.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from ompl import base as ob

from ..errors import InvalidSettingError, check_positive
from ..tasks._geometry import skew
from ..tasks.vector import _unit

CONSTRAINT_METHODS = ("ompl", "projection")
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class AxisConstraint:
    """Keep axis `axis` of `frame` (frame axes) within `tolerance` rad of the world `direction`.

    The default is a level tray held by a tool whose z axis points down: z of the frame
    along −z of the world.
    """

    frame: str
    axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    direction: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))
    tolerance: float = 0.05

    def __post_init__(self) -> None:
        object.__setattr__(self, "axis", _unit(self.axis, "constraint axis"))
        object.__setattr__(self, "direction", _unit(self.direction, "constraint direction"))
        object.__setattr__(self, "tolerance", check_positive(self.tolerance, "constraint tolerance (rad)"))
        helper = np.array([1.0, 0.0, 0.0]) if abs(self.direction[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = np.cross(self.direction, helper)
        e1 /= np.linalg.norm(e1)
        object.__setattr__(self, "_basis", np.vstack((e1, np.cross(self.direction, e1))))

    def cone_test(self, robot, cone: float):
        """q -> θ(q) ≤ cone, from the frame's chain alone on data of its own (a few µs)."""
        model, data, fid = robot.model, robot.model.createData(), robot.frame_id(self.frame)
        parent, cos_cone = model.frames[fid].parentJoint, np.cos(cone)
        local_axis = model.frames[fid].placement.rotation @ self.axis  # in the parent joint's frame

        def inside(q: np.ndarray) -> bool:
            pin.forwardKinematics(model, data, q)
            return bool(self.direction @ (data.oMi[parent].rotation @ local_axis) >= cos_cone)

        return inside

    def world_axis(self, robot, q: np.ndarray) -> np.ndarray:
        """R(q) a in world axes (updates `robot`, a private copy)."""
        robot.update(q)
        return robot.frame_placement(self.frame).rotation @ self.axis

    def angle(self, robot, q: np.ndarray) -> float:
        """θ(q) = arccos(dᵀ R a) (rad)."""
        return float(np.arccos(np.clip(self.direction @ self.world_axis(robot, q), -1.0, 1.0)))

    def residual_jacobian(self, robot, q: np.ndarray, v_index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """r = B R a (2,) and ∂r/∂x on the planned velocity coordinates `v_index` (2 × n)."""
        u = self.world_axis(robot, q)
        J_omega = robot.frame_jacobian(self.frame, LWA)[3:, v_index]
        return self._basis @ u, -self._basis @ skew(u) @ J_omega

    def project(self, robot, space, x: np.ndarray, iterations: int = 30) -> np.ndarray | None:
        """x moved onto r = 0 by Gauss-Newton within the bounds (None when it does not converge to 1e-6 rad)."""
        x = np.array(x, dtype=float)
        for _ in range(iterations):
            r, J = self.residual_jacobian(robot, space.to_q(x), space.v_index)
            if np.linalg.norm(r) < 1e-6 and self.direction @ self.world_axis(robot, space.to_q(x)) > 0:
                return x
            x -= np.linalg.lstsq(J, r, rcond=None)[0]
            x[:space.n_real] = np.clip(x[:space.n_real], space.lower, space.upper)
        return None


class OmplAxisConstraint(ob.Constraint):
    """The constraint r(x) = 0 for OMPL's constrained state spaces (x: the planned coordinates).

    ‖r‖ = sin θ, and OMPL's projection stops once ‖r‖ is below its tolerance: half of
    sin(tolerance), so that the states OMPL keeps are within half the angle and the short
    straight pieces between them (its delta, 0.05 rad apart) within the whole. Projecting to
    1e-6 instead cost a full Newton convergence for every state: 10 s for one tray query.
    Both r and ∂r/∂x come from one ``computeFrameJacobian`` (the frame's chain only) on data
    of its own, kept for the last x.
    """

    def __init__(self, constraint: AxisConstraint, robot, space):
        super().__init__(space.dim, 2, 0.5 * np.sin(constraint.tolerance))
        self._constraint, self._model, self._space = constraint, robot.model, space
        self._data, self._fid = robot.model.createData(), robot.frame_id(constraint.frame)
        self._key, self._value = None, None
        self.evaluations = 0

    def _evaluate(self, x) -> tuple[np.ndarray, np.ndarray]:
        key = bytes(np.asarray(x, dtype=float))
        if key != self._key:
            c, space = self._constraint, self._space
            J = pin.computeFrameJacobian(self._model, self._data, space.to_q(np.asarray(x, dtype=float)), self._fid, LWA)
            u = self._data.oMf[self._fid].rotation @ c.axis
            self._key, self._value = key, (c._basis @ u, -c._basis @ skew(u) @ J[3:, space.v_index])
            self.evaluations += 1
        return self._value

    def function(self, x, out):
        out[:] = self._evaluate(x)[0]

    def jacobian(self, x, out):
        out[:, :] = self._evaluate(x)[1]


def check_constraint_method(method: str) -> str:
    if method not in CONSTRAINT_METHODS:
        raise InvalidSettingError(f"unknown constraint method '{method}'; choose one of {', '.join(CONSTRAINT_METHODS)}")
    return method
