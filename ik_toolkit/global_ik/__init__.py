"""Global, position-level IK: solve from any seed, all solution branches, many targets, reachability."""

from .problem import IKProblem
from .solver import IKResult, LMSettings, solve_ik

__all__ = ["solve_ik", "IKResult", "LMSettings", "IKProblem"]
