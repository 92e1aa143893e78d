"""Solvers: the weighted differential-IK QP, QP backends, closed-form methods."""

from .differential import DifferentialIK, StepResult, StepStatus
from .qp import Backend, QProblem, QPSolution, make_backend

__all__ = ["DifferentialIK", "StepResult", "StepStatus", "Backend", "QProblem", "QPSolution", "make_backend"]
