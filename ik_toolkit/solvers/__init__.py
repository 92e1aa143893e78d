"""Solvers: the weighted differential-IK QP, QP backends, closed-form methods."""

from .differential import DifferentialIK, StepResult, StepStatus
from .qp import Backend, QProblem, QPSolution, make_backend
from .hierarchy import HierarchicalStepResult, LevelReport
from .metric import base_arm_metric, joint_metric

__all__ = ["DifferentialIK", "StepResult", "StepStatus", "Backend", "QProblem", "QPSolution", "make_backend",
           "HierarchicalStepResult", "LevelReport", "joint_metric", "base_arm_metric"]
