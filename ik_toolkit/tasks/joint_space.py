"""Joint-space maps: posture (homing), joint coupling, joint-limit penetration (Toussaint), CoM."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..errors import DimensionError, InvalidSettingError, as_vector, check_positive
from .base import Task, TaskValue


def joint_names(joints, what: str) -> list[str] | None:
    """None, or a non-empty list of joint names (a single string would be read letter by letter)."""
    if joints is not None and (isinstance(joints, str) or not hasattr(joints, "__iter__")
                               or not all(isinstance(n, str) for n in joints) or not list(joints)):
        raise InvalidSettingError(f"{what} must be a non-empty list of joint names, got {joints!r}")
    return None if joints is None else list(joints)


def joint_ids(robot, joints: list[str] | None, include_floating_base: bool) -> list[int]:
    """Joint indices of `joints` (unknown names answered with close ones); None: every joint,
    without the floating base unless `include_floating_base` (found by joint type)."""
    if joints is None:
        return [j for j in range(1, robot.model.njoints) if include_floating_base or j not in robot.floating_base_joints]
    return [robot.joint_id(n) for n in joints]


def dof_indices(model, ids: list[int]) -> np.ndarray:
    """Indices in v (size nv) of the coordinates of the joints `ids`."""
    if not ids:
        return np.zeros(0, int)
    return np.concatenate([np.arange(model.idx_vs[j], model.idx_vs[j] + model.nvs[j]) for j in ids]).astype(int)


class PostureTask(Task):
    """Homing: r = (q ⊖ q_t)[selected] (rad or m per dof), J = ∂r/∂q (identity rows for 1-dof joints).

    Args:
        target: configuration q_t (size nq); None takes the robot's home at bind time.
        joints: joint names to include; default all joints except the floating base (root
            free-flyer, planar or translation joints, found by type, not name: Robot.floating_base_joints).
        weight: scalar or per selected dof, 1/rad² · s².
    """

    def __init__(self, target=None, weight=1.0, joints: list[str] | None = None, include_floating_base: bool = False, **kwargs):
        self._target_arg = None if target is None else as_vector(target, None, "PostureTask target")
        self.target: np.ndarray | None = None
        self.joints = joint_names(joints, "PostureTask joints")
        self._check_q = None  # the bound robot's check_q
        self.include_floating_base = include_floating_base
        self.dim = 0
        super().__init__(weight=weight, **kwargs)

    def _bind(self, robot) -> None:
        model = robot.model
        ids = joint_ids(robot, self.joints, self.include_floating_base)
        self._idx = dof_indices(model, ids)
        # Joints whose difference is not the identity in the tangent space (free flyer, spherical)
        self._lie = any(model.nvs[j] > 1 and model.nqs[j] != model.nvs[j] for j in ids)
        self.dim = len(self._idx)
        self._all = bool(np.array_equal(self._idx, np.arange(model.nv)))
        self._J = np.zeros((self.dim, model.nv))
        self._J[np.arange(self.dim), self._idx] = 1.0
        self.target = robot.check_q(robot.home if self._target_arg is None else self._target_arg, f"{self.name} target")
        self._check_q = robot.check_q

    def set_target(self, q) -> None:
        """New posture target (size nq), checked now against the bound robot (else at bind)."""
        if self._check_q is not None:
            self.target = self._target_arg = self._check_q(q, f"{self.name} target")
        else:
            self._target_arg = as_vector(q, None, f"{self.name} target")
            self._bound_model = None  # checked against the robot at the next bind

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_check_q"] = None  # a bound method of the robot: the task travels without it
        return state

    def _current_value(self, robot) -> np.ndarray:
        return robot.q.copy()

    def _compute(self, robot) -> TaskValue:
        diff = pin.difference(robot.model, self.target, robot.q)
        if self._lie:
            J = pin.dDifference(robot.model, self.target, robot.q, pin.ArgumentPosition.ARG1)[self._idx]
        else:
            J = self._J
        return TaskValue(diff if self._all else diff[self._idx], J)


class JointLimitPenetrationTask(Task):
    """Toussaint's joint-limit map: φ = (1/m) Σ_i [m − q_i + q_low]⁺ + [m + q_i − q_hi]⁺ (1 row).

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

    def _current_value(self, robot) -> np.ndarray:
        return robot.com().copy()

    def _compute(self, robot) -> TaskValue:
        if self.target is None:
            raise ValueError(f"{self.name} has no target: call set_target(...) first")
        return TaskValue(robot.com() - self.target, robot.com_jacobian())


class JointCouplingTask(Task):
    """A linear holonomic coupling of 1-dof joints: r = Σ_i a_i q_i − b (1 row), J_1,v(i) = a_i.

    E.g. ``JointCouplingTask({"finger_1": 1.0, "finger_2": -1.0})`` keeps two fingers equal;
    ``{"a": 1.0, "b": -0.5}`` with b = 0 makes q_a = 0.5 q_b (a gear ratio). As a task of
    priority 0 in a strict hierarchy it holds like the mimic joints of a URDF.

    Args:
        coefficients: joint name -> a_i (units of b per rad or m); revolute or prismatic joints
            (nq = nv = 1; continuous joints have no linear coordinate).
        target: b (rad or m when the a_i are unitless); set_target_from_configuration takes
            the current Σ a_i q_i.
        weight: 1/rad² · s².
    """

    dim = 1

    def __init__(self, coefficients: dict[str, float], target: float = 0.0, **kwargs):
        if not isinstance(coefficients, dict) or not coefficients:
            raise InvalidSettingError("JointCouplingTask needs a non-empty dict joint name -> coefficient")
        self.coefficients = dict(coefficients)
        self._a = as_vector(list(self.coefficients.values()), len(self.coefficients), "JointCouplingTask coefficients")
        if not np.any(self._a):
            raise InvalidSettingError("JointCouplingTask coefficients are all zero")
        self.target = None
        super().__init__(**kwargs)
        self.set_target(target)

    def _default_name(self) -> str:
        return f"JointCouplingTask({','.join(self.coefficients)})"

    def set_target(self, target: float) -> None:
        """b, the value of Σ a_i q_i to hold."""
        self.target = float(as_vector([target], 1, f"{self.name} target")[0])

    def _bind(self, robot) -> None:
        model = robot.model
        iq, iv = [], []
        for name in self.coefficients:
            jm = model.joints[robot.joint_id(name)]
            if jm.nq != 1 or jm.nv != 1:
                raise DimensionError(f"{self.name}: joint '{name}' ({jm.shortname()}) is not a 1-dof revolute or "
                                     "prismatic joint: a linear coupling needs one linear coordinate")
            iq.append(jm.idx_q)
            iv.append(jm.idx_v)
        self._iq = np.array(iq, dtype=int)
        self._J = np.zeros((1, model.nv))
        np.add.at(self._J[0], np.array(iv, dtype=int), self._a)

    def _current_value(self, robot) -> float:
        return float(self._a @ robot.q[self._iq])

    def _compute(self, robot) -> TaskValue:
        return TaskValue(np.array([self._a @ robot.q[self._iq] - self.target]), self._J)
