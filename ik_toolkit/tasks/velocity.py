"""Velocity-level tasks: costs on the joint velocity v itself, not on a map of q.

Their map is the displacement of the step, φ(q) = q ⊖ q_step (q_step the step's input
configuration), selected to some coordinates: r = 0 where the step starts and J = ∂φ/∂q = I on
the selected rows (Pinocchio's tangent space). The task row ``J v = ẋ_d − K r`` then reads
``v_sel = ẋ_d``: with weight W (s²/rad², or s²/m² for prismatic coordinates) the QP pays
``W ‖v_sel − ẋ_d‖²``.

- :class:`JointVelocityTask`: ẋ_d = a velocity to keep (default 0: damping of v, per joint and
  at a priority level of its own, unlike the solver's global damping λ).
- :class:`LowAccelerationTask`: ẋ_d = the previous step's velocity, so the cost is
  ``W ‖v − v_prev‖² = W dt² ‖a‖²`` with a the finite-difference acceleration; the solver hands
  it v_prev at every step (the one acceleration limits use).
"""

from __future__ import annotations

import numpy as np

from ..errors import as_array
from .base import Task, TaskValue
from .joint_space import dof_indices, joint_ids, joint_names


class JointVelocityTask(Task):
    """Keep the selected joint velocities at `velocity` (default 0): cost W ‖v_sel − v_d‖².

    Args:
        joints: joint names; default every coordinate of v, the floating base's included.
        velocity: v_d (rad/s or m/s), scalar or one per selected coordinate; the task's
            feed-forward ẋ_d.
        weight: scalar or per selected coordinate, s²/rad² (s²/m² for prismatic joints).
    """

    velocity_level = True

    def __init__(self, joints: list[str] | None = None, velocity=None, weight=1.0, **kwargs):
        self.joints = joint_names(joints, f"{type(self).__name__} joints")
        self._velocity_arg = None if velocity is None else as_array(velocity, f"{type(self).__name__} velocity")
        self.dim = 0
        super().__init__(weight=weight, **kwargs)

    def _bind(self, robot) -> None:
        self._idx = dof_indices(robot.model, joint_ids(robot, self.joints, include_floating_base=True))
        self.dim = len(self._idx)
        self._J = np.zeros((self.dim, robot.nv))
        self._J[np.arange(self.dim), self._idx] = 1.0
        self._zero = np.zeros(self.dim)
        self._apply_velocity(self._velocity_arg)

    def set_velocity(self, velocity) -> None:
        """v_d (rad/s or m/s): scalar or one per selected coordinate (checked once bound)."""
        v = None if velocity is None else as_array(velocity, f"{self.name} velocity")
        if self._bound_model is not None:
            self._apply_velocity(v)  # refuses a wrong size before anything changes
        self._velocity_arg = v

    def _apply_velocity(self, v: np.ndarray | None) -> None:
        if v is None:
            self.feedforward = None
            return
        self.set_feedforward(np.full(self.dim, float(v)) if v.ndim == 0 else v)

    def _compute(self, robot) -> TaskValue:
        # r = q ⊖ q_step is zero at the step's start; J = ∂(q ⊖ q_step)/∂q there is the selection.
        return TaskValue(self._zero, self._J)


class LowAccelerationTask(JointVelocityTask):
    """Penalise the change of velocity between steps: cost W ‖v_sel − v_prev,sel‖² (W s²/rad²).

    ``W ‖v − v_prev‖² = W dt² ‖a‖²``: for a weight per acceleration (s⁴/rad²), divide it by dt².
    The solver sets v_prev before each step (its previous velocity, or ``step(v_prev=...)``).

    Args:
        joints: joint names; default every coordinate of v.
        weight: scalar or per selected coordinate, s²/rad².
    """

    #: DifferentialIK calls set_previous_velocity before every step
    uses_previous_velocity = True

    def __init__(self, joints: list[str] | None = None, weight=1.0, **kwargs):
        super().__init__(joints, None, weight, **kwargs)

    def set_previous_velocity(self, v_prev: np.ndarray) -> None:
        """The previous step's velocity (size nv)."""
        self.feedforward = v_prev[self._idx]
