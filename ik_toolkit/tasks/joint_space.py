"""Joint-space maps: posture (homing) and joint-limit penetration (seed 000)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..errors import check_positive, unknown_name
from .base import Task, TaskValue


class PostureTask(Task):
    """Homing: r = (q ⊖ q_t)[selected] (rad or m per dof), J = ∂r/∂q (identity rows for 1-dof joints).

    Args:
        target: configuration q_t (size nq); None takes the robot's home at bind time.
        joints: joint names to include; default all joints except free-flyer roots
            (found by joint type, not name).
        weight: scalar or per selected dof, 1/rad² · s².
    """

    def __init__(self, target=None, weight=1.0, joints: list[str] | None = None, include_floating_base: bool = False, **kwargs):
        self._target_arg = None if target is None else np.array(target, dtype=float)
        self.target: np.ndarray | None = None
        self.joints = joints
        self.include_floating_base = include_floating_base
        self.dim = 0
        super().__init__(weight=weight, **kwargs)

    def _bind(self, robot) -> None:
        model = robot.model
        if self.joints is None:
            ids = [j for j in range(1, model.njoints) if self.include_floating_base or j not in robot.floating_base_joints]
        else:
            names = list(model.names)
            ids = []
            for n in self.joints:
                if n not in names[1:]:
                    raise unknown_name(f"joint of robot '{robot.name}'", n, names[1:])
                ids.append(names.index(n))
        self._idx = np.concatenate([np.arange(model.idx_vs[j], model.idx_vs[j] + model.nvs[j]) for j in ids]).astype(int) if ids else np.zeros(0, int)
        # Joints whose difference is not the identity in the tangent space (free flyer, spherical)
        self._lie = any(model.nvs[j] > 1 and model.nqs[j] != model.nvs[j] for j in ids)
        self.dim = len(self._idx)
        self._all = bool(np.array_equal(self._idx, np.arange(model.nv)))
        self._J = np.zeros((self.dim, model.nv))
        self._J[np.arange(self.dim), self._idx] = 1.0
        self.target = robot.check_q(robot.home if self._target_arg is None else self._target_arg, f"{self.name} target")

    def set_target(self, q) -> None:
        """New posture target (size nq); checked against the bound robot at the next bind."""
        self._target_arg = np.array(q, dtype=float)
        self._bound_model = None

    def _compute(self, robot) -> TaskValue:
        diff = pin.difference(robot.model, self.target, robot.q)
        if self._lie:
            J = pin.dDifference(robot.model, self.target, robot.q, pin.ArgumentPosition.ARG1)[self._idx]
        else:
            J = self._J
        return TaskValue(diff if self._all else diff[self._idx], J)


class JointLimitPenetrationTask(Task):
    """Seed 000's joint-limit map: φ = (1/m) Σ_i [m − q_i + q_low]⁺ + [m + q_i − q_hi]⁺ (1 row).

    Zero while every bounded joint is more than the margin m (rad or m) inside its limits;
    J_1i = −[m − q_i + q_low > 0]/m + [m + q_i − q_hi > 0]/m.
    """

    dim = 1

    def __init__(self, margin: float = 0.1, **kwargs):
        self.margin = check_positive(margin, "JointLimitPenetrationTask margin")
        super().__init__(**kwargs)

    def _bind(self, robot) -> None:
        self._limits = robot.limits

    def _compute(self, robot) -> TaskValue:
        lim, m = self._limits, self.margin
        x = robot.q[lim.q_index]
        low = m - x + lim.lower
        high = m + x - lim.upper
        J = np.zeros((1, robot.nv))
        J[0, lim.v_index] = (-(low > 0).astype(float) + (high > 0).astype(float)) / m
        return TaskValue(np.array([(np.maximum(low, 0).sum() + np.maximum(high, 0).sum()) / m]), J)


class CoMTask(Task):
    """Centre of mass: r = c − c_t (m, world axes), J = J_com (3 x nv).

    weight: scalar or per axis (1/m² · s²); a zero weight frees that axis.
    """

    dim = 3

    def __init__(self, target=None, **kwargs):
        self.target = None
        super().__init__(**kwargs)
        if target is not None:
            self.set_target(target)

    def set_target(self, target) -> None:
        from ..errors import as_vector

        self.target = as_vector(target, 3, "CoMTask target")

    def _compute(self, robot) -> TaskValue:
        if self.target is None:
            raise ValueError(f"{self.name} has no target: call set_target(...) first")
        return TaskValue(robot.com() - self.target, robot.com_jacobian())
