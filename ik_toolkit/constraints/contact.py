"""Contacts as hard equality constraints: the contact frame does not move.

``FrameContact`` (6-D, e.g. a flat sole): ``J v = −K r`` with J the frame Jacobian and r the
pose error to the contact's anchor, exactly as :class:`FrameTask` defines them
([p − p_a (m); log(R R_aᵀ) (rad)], world axes). ``PointContact`` (a point foot or a
fingertip that may roll): the 3 linear rows only. The anchor is the frame's pose at the
first step (or the one given); K (default 1/dt) removes in one step the second-order
drift that integrating v leaves, so the contact holds at the position level too.
"""

from __future__ import annotations

import pinocchio as pin

from ..tasks.frame import FrameTask, PositionTask
from .base import Constraint, Equality


class FrameContact(Constraint):
    """6-D contact of `frame`: its velocity (linear and angular) is zero, drift corrected.

    Args:
        frame: contact frame name.
        anchor: pose (SE3, world ← frame) to hold; None takes the pose at the first step.
        gain: K in 1/s on the drift; None = 1/dt, 0 asks J v = 0 exactly.
    """

    rank = 0

    def __init__(self, frame: str, anchor: pin.SE3 | None = None, gain: float | None = None):
        self.frame = frame
        self.task = self._make_task(frame, gain)
        self._needs_anchor = True
        #: the contact task's TaskValue (residual, Jacobian) at the last compute, or None
        self.value = None
        if anchor is not None:
            self.reset(anchor)

    @staticmethod
    def _make_task(frame: str, gain):
        return FrameTask(frame, gain=gain, name=f"contact({frame})")

    @property
    def name(self) -> str:
        return f"{type(self).__name__}({self.frame})"

    @property
    def anchor(self):
        """The held pose (position for a point contact); None until the first step."""
        return None if self._needs_anchor else self.task.target

    def reset(self, anchor=None) -> None:
        """Hold `anchor` from now on; None: hold the pose found at the next step."""
        self._needs_anchor = anchor is None
        if anchor is not None:
            self.task.set_target(anchor)

    def bind(self, robot):
        self.task.bind(robot)
        return self

    def compute(self, robot, q, dt, v_prev):
        if self._needs_anchor:
            self.task.set_target(pin.SE3(robot.frame_placement(self.task._fid)))  # a copy: oMf is live
            self._needs_anchor = False
        value = self.value = self.task.compute(robot)  # (kept: the cascade's projection reads it)
        return Equality(value.jacobian, self.task.desired_rate(value.residual, dt))

    def residual(self, robot):
        """Position-level error of the contact at the robot's last update (m, rad)."""
        return self.task.residual(robot)


class PointContact(FrameContact):
    """Point contact of `frame`: the frame origin does not move (3 rows); it may rotate.

    anchor: (3,) world position, or an SE3 whose translation is used.
    """

    @staticmethod
    def _make_task(frame: str, gain):
        return PositionTask(frame, gain=gain, name=f"contact({frame})")
