"""The Task abstraction: a residual r(q) and its Jacobian J = ∂r/∂q.

One sign convention for every task (the whole toolkit's): ``r = current ⊖ target`` (zero at the
goal) and ``J`` is its derivative along the tangent space, ``r(q ⊕ δ) ≈ r(q) + J δ``.
A task asks the velocity ``v`` (size nv) to satisfy ``J v = ẋ_d − K r``, with ``ẋ_d`` an
optional feed-forward rate (units of r per second) and ``K`` a gain in 1/s. The weighted
QP minimises ``Σ_tasks ‖J v − (ẋ_d − K r)‖²_W``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import InvalidSettingError, as_vector, check_int, check_name, check_positive, check_weight


def pose_weight(position_weight, orientation_weight, what: str) -> np.ndarray:
    """Row weights [position (3); orientation (3)] of a pose task, each a scalar, (1,) or (3,)."""
    return np.concatenate((check_weight(position_weight, 3, f"{what} position_weight"),
                           check_weight(orientation_weight, 3, f"{what} orientation_weight")))


class TaskValue(NamedTuple):
    """A task evaluated at the robot's last update: residual r (m,) and Jacobian J (m, nv)."""

    residual: np.ndarray
    jacobian: np.ndarray


class Task:
    """Base class: subclasses implement ``_bind(robot)`` and ``_compute(robot)``.

    Args:
        weight: scalar or per-row weight W >= 0 on the squared velocity error
            ``‖J v − ẋ*‖²``; units (unit of r)^-2 · s², so that the cost is dimensionless.
        gain: K in 1/s. None means 1/dt: the whole residual is asked for in one step (the
            Newton step; Pink's gain 1.0).
        feedforward: ẋ_d, the rate of the target (units of r per second), size dim.
        priority: level for strict hierarchies, 0 is the highest.
        name: label in step reports; defaults to the class name and frame.
    """

    dim: int = 0
    #: errors() reads the robot's kinematics, not only the residual (so it is taken at step time)
    errors_need_robot: bool = False
    #: a cost on v with no position-level map (r ≡ 0): nothing for a projection after integration to correct
    velocity_level: bool = False

    def __init__(self, *, weight=1.0, gain: float | None = None, feedforward=None, priority: int = 0, name: str | None = None):
        self._weight_arg = weight
        self.gain = None if gain is None else check_positive(gain, f"{type(self).__name__} gain (1/s)", allow_zero=True)
        self.feedforward = None
        self.set_feedforward(feedforward)
        self.priority = check_int(priority, "priority (0 is the highest)", minimum=0)
        self.name = self._default_name() if name is None else check_name(name, "task name")
        self._bound_model = None
        if self.dim:
            self._row_weights = check_weight(weight, self.dim, f"{self.name} weight")
        else:  # size known at bind time; check signs and finiteness now
            self._row_weights = None
            check_weight(np.ravel(weight), np.size(weight), f"{self.name} weight")

    # -------------------------------------------------------------- to override
    def _default_name(self) -> str:
        return type(self).__name__

    def _bind(self, robot) -> None:
        """Resolve names to indices for `robot`; raise on unknown names."""

    def _compute(self, robot) -> TaskValue:
        raise NotImplementedError

    # -------------------------------------------------------------- public
    def bind(self, robot) -> "Task":
        """Check the task against `robot` (frame names, sizes). Called by the solvers."""
        if self._bound_model is not robot.model:
            self._bind(robot)
            if self._row_weights is None or self._row_weights.shape != (self.dim,):
                self._row_weights = check_weight(self._weight_arg, self.dim, f"{self.name} weight")
            self._bound_model = robot.model
        return self

    def compute(self, robot) -> TaskValue:
        """Residual and Jacobian at the robot's last ``update(q)``."""
        if self._bound_model is not robot.model:
            self.bind(robot)
        return self._compute(robot)

    def residual(self, robot) -> np.ndarray:
        """Residual r at the robot's last update. Residuals depend on placements only, so
        ``robot.update(q, jacobians=False)`` suffices; tasks override ``_residual`` to skip
        their Jacobian (the default evaluates ``_compute``)."""
        if self._bound_model is not robot.model:
            self.bind(robot)
        return self._residual(robot)

    def _residual(self, robot) -> np.ndarray:
        return self._compute(robot).residual

    def jacobian(self, robot) -> np.ndarray:
        return self.compute(robot).jacobian

    # -------------------------------------------------------------- targets
    def _current_value(self, robot):
        """What the task's map is at the robot's last update, in the form ``set_target`` takes.

        Tasks with a target override it; the default says the task has none."""
        raise InvalidSettingError(f"{self.name} has no target to set from a configuration")

    def set_target_from_configuration(self, robot, q) -> None:
        """Target = the task's own value at configuration `q` (size nq), so that r(q) = 0.

        For example the pose of a frame, the CoM, or q itself for a posture task.
        """
        from ..robot import as_robot

        q = as_robot(robot).check_q(q, f"{self.name}: q")
        self.bind(robot)
        robot.update(q)
        value = self._current_value(robot)
        self.set_target(value)

    @property
    def weights(self) -> np.ndarray:
        """Per-row weights W (dim,)."""
        if self._row_weights is None:
            raise RuntimeError(f"{self.name}: bind the task to a robot first")
        return self._row_weights

    def set_weight(self, weight) -> None:
        self._row_weights = check_weight(weight, self.dim, f"{self.name} weight")
        self._weight_arg = weight

    def set_feedforward(self, feedforward) -> None:
        """ẋ_d in units of r per second (None for none)."""
        if feedforward is None:
            self.feedforward = None
        else:
            self.feedforward = as_vector(feedforward, self.dim or None, f"{type(self).__name__} feedforward")

    def desired_rate(self, residual: np.ndarray, dt: float) -> np.ndarray:
        """ẋ* = ẋ_d − K r (units of r per second)."""
        rate = residual * (-1.0 / dt if self.gain is None else -self.gain)
        return rate if self.feedforward is None else rate + self.feedforward

    def errors(self, robot, value: TaskValue) -> dict[str, float]:
        """Scalar error summary of an evaluated task: ``{"norm": ‖r‖}`` by default.

        `robot` (at the configuration of `value`) is only used when ``errors_need_robot``.
        """
        r = value.residual
        return {"norm": float(np.sqrt(r @ r))}

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, priority={self.priority})"
