"""ik_toolkit: task-space control of robots on Pinocchio.

Quick start::

    import ik_toolkit as ikt
    robot = ikt.load_robot("panda")
    task = ikt.FrameTask("panda_hand_tcp", target=T)
    ik = ikt.DifferentialIK(robot, [task, ikt.PostureTask(robot.home, weight=1e-3)],
                            constraints=[ikt.JointLimits(), ikt.VelocityLimits()])
    step = ik.step(q, dt=0.01)
"""

from .errors import (ConventionWarning, DimensionError, FileFormatError, IKToolkitError, InvalidSettingError,
                     NoAnalyticFamilyError, NonFiniteError, OutsideLimitsError, UnknownNameError, WorkersLostError)
from . import analysis
from .robot import Robot, load_robot
from .constraints import *  # noqa: F401,F403
from .constraints import __all__ as _constraint_names
from .solvers import *  # noqa: F401,F403
from .solvers import __all__ as _solver_names
from .tasks import *  # noqa: F401,F403
from .tasks import __all__ as _task_names
from .collision import CollisionAvoidance, CollisionModel, CollisionPenetrationTask, ObstacleSet, PairDistances
from . import profiles
from .interpolation import PosePath, final_configuration, interpolate_joints, interpolate_poses, pose_path
from .trajectory import Trajectory, joint_trajectory, segment_durations, time_scale, track

__version__ = "0.1.0"
__all__ = ["Robot", "load_robot", "IKToolkitError", "UnknownNameError", "DimensionError", "NonFiniteError",
           "InvalidSettingError", "FileFormatError", "WorkersLostError", "OutsideLimitsError", "ConventionWarning",
           "NoAnalyticFamilyError", *_task_names, *_constraint_names, *_solver_names,
           "profiles", "PosePath", "final_configuration", "interpolate_joints", "interpolate_poses", "pose_path",
           "Trajectory", "joint_trajectory", "segment_durations", "time_scale", "track"]
__all__ += ["CollisionAvoidance", "CollisionPenetrationTask", "CollisionModel", "PairDistances", "ObstacleSet"]
__all__ += ["Viewer"]
from .global_ik import IKResult, ReachabilityMap, all_solutions, analytic_ik, reachability_map, solve_ik, solve_many

__all__ += ["solve_ik", "IKResult", "all_solutions", "analytic_ik", "solve_many", "reachability_map", "ReachabilityMap"]


# Motion planning imports OMPL (and toppra when timing): loaded on first use, not with the package.
_PLANNING = ("plan", "PlanResult", "time_parameterize", "check_cartesian_path", "CartesianCheck")
__all__ += list(_PLANNING)


def __getattr__(name: str):
    # The viewer imports meshcat (zmq, IPython, PIL): loaded on first use, not with the package.
    if name == "Viewer":
        from .viz import Viewer

        return Viewer
    if name in _PLANNING:
        from . import planning

        return getattr(planning, name)
    raise AttributeError(f"module 'ik_toolkit' has no attribute '{name}'")
