"""Solvers: the weighted differential-IK QP, QP backends, closed-form methods."""

from .differential import DifferentialIK
from .convergence import Convergence
from .result import HierarchicalStepResult, LevelReport, StepResult, StepStatus
from .qp import Backend, QProblem, QPSolution, make_backend
from .metric import base_arm_metric, joint_metric
from .closed_form import (ClosedFormIK, adaptive_damping, damped_pseudo_inverse, dls_step, nested_priority_step,
                          null_space_projector, null_space_step, pseudo_inverse, recursive_priority_step, transpose_step,
                          weighted_pseudo_inverse)

__all__ = ["DifferentialIK", "Convergence", "StepResult", "StepStatus", "Backend", "QProblem", "QPSolution", "make_backend",
           "HierarchicalStepResult", "LevelReport", "joint_metric", "base_arm_metric",
           "ClosedFormIK", "pseudo_inverse", "damped_pseudo_inverse", "adaptive_damping", "dls_step",
           "weighted_pseudo_inverse", "transpose_step", "null_space_projector", "null_space_step",
           "recursive_priority_step", "nested_priority_step"]
