"""Kinematic maps φ(q) as tasks: residual r = current ⊖ target and Jacobian J = ∂r/∂q."""

from .base import Task, TaskValue
from .dual_arm import DualArmAbsoluteTask, DualArmRelativeTask, dual_arm_kinematics
from .inequality import CoMRegionTask, InequalityTask, InequalityValue, PositionRangeTask
from .frame import FrameTask, OrientationTask, PositionTask, RelativeFrameTask, RelativePositionTask
from .joint_space import CoMTask, JointCouplingTask, JointLimitPenetrationTask, PostureTask
from .manipulability import ManipulabilityTask
from .velocity import JointVelocityTask, LowAccelerationTask
from .vector import AlignmentTask, RelativeAlignmentTask, RelativeVectorTask, VectorTask

__all__ = [
    "Task", "TaskValue", "FrameTask", "PositionTask", "OrientationTask", "RelativeFrameTask",
    "RelativePositionTask", "VectorTask", "RelativeVectorTask", "AlignmentTask", "RelativeAlignmentTask",
    "CoMTask", "PostureTask", "JointLimitPenetrationTask", "DualArmAbsoluteTask", "DualArmRelativeTask",
    "dual_arm_kinematics", "InequalityTask", "InequalityValue", "CoMRegionTask", "PositionRangeTask",
    "JointCouplingTask", "ManipulabilityTask", "JointVelocityTask", "LowAccelerationTask",
]
