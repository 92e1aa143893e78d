"""Collision-free motion: OMPL planning, time parameterization, checked Cartesian paths.

- :mod:`.space`: the planned joints as an OMPL state space;
- :mod:`.goals`: goal configurations from configurations or frame poses (global IK);
- :mod:`.planner`: ``plan(robot, start, goal)`` and its ``PlanResult``;
- :mod:`.timing`: time parameterization with toppra or ruckig into a ``Trajectory``;
- :mod:`.cartesian`: Cartesian paths checked (reachability, collisions) before ``track`` runs them;
- :mod:`.scenes`: shared scenes (shelf, pillar, tabletop) for tests, notebook, benchmark.
"""

from .cartesian import CartesianCheck, check_cartesian_path, straight_line
from .planner import PLANNERS, PlanResult, plan
from .scenes import Scene, scene
from .timing import time_parameterize

__all__ = ["plan", "PlanResult", "PLANNERS", "Scene", "scene", "time_parameterize", "check_cartesian_path",
           "CartesianCheck", "straight_line"]
