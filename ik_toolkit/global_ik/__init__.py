"""Global, position-level IK: solve from any seed, all solution branches, many targets, reachability.

::

    import ik_toolkit as ikt
    ur5 = ikt.load_robot("ur5")
    T = ur5.frame_pose([0.3, -1.0, 1.2, -0.5, 0.8, 0.1], "tool0")

    result = ikt.solve_ik(ur5, {"tool0": T})              # IKResult: q, success, errors, ...
    branches = ikt.all_solutions(ur5, {"tool0": T})       # the 8 UR5 branches, nearest first (closed form)
    branches.branches[0].label                            # "shoulder left, elbow up, wrist flip"
    ikt.analytic_ik(ur5, "tool0").family                  # "6R-THREE_INNER_PARALLEL"
    results = ikt.solve_many(ur5, [{"tool0": T}] * 1000)  # local processes, or client=dask Client
    reach = ikt.reachability_map(ur5, "tool0", ikt.global_ik.grid([-1, -1, 0], [1, 1, 1], 0.1), orientations=20)
    reach.save("ur5_reach.npz"); reach.plot("ur5_reach.png")

Modules: ``problem`` (targets -> goals, the success test), ``joints`` (limits, 2π wrap,
restarts), ``solver`` (Levenberg-Marquardt with restarts; ``compiled``: its descents in the
compiled core for frame goals), ``analytic`` (closed forms from
EAIK where the chain decomposes), ``branches``, ``parallel``, ``reachability``.
"""

from .analytic import AnalyticIK, Branch, Solutions, analytic_ik
from .branches import all_solutions
from .parallel import solve_many
from .problem import IKProblem
from .reachability import ReachabilityMap, grid, random_rotations, reachability_map
from .solver import IKResult, LMSettings, solve_ik

__all__ = ["AnalyticIK", "Branch", "Solutions", "analytic_ik", "solve_ik", "IKResult", "LMSettings", "IKProblem", "all_solutions", "solve_many", "reachability_map",
           "ReachabilityMap", "grid", "random_rotations"]
