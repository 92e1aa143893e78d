"""Global, position-level IK: solve from any seed, all solution branches, many targets, reachability."""

from .branches import all_solutions
from .parallel import solve_many
from .problem import IKProblem
from .reachability import ReachabilityMap, grid, random_rotations, reachability_map
from .solver import IKResult, LMSettings, solve_ik

__all__ = ["solve_ik", "IKResult", "LMSettings", "IKProblem", "all_solutions", "solve_many", "reachability_map",
           "ReachabilityMap", "grid", "random_rotations"]
