"""Collision-free joint paths with OMPL's geometric planners.

``plan(robot, start, goal)`` searches the planned joints (:mod:`.space`) with an OMPL
planner (RRT-Connect by default, any geometric planner by name). A state is valid when
:class:`~ik_toolkit.collision.ValidityChecker` says so on the real-time geometry (margin
kept); a motion when all its samples are, at the checker's resolution (with resolution =
margin, free all along). The path found is simplified (OMPL's rope shortcut and vertex
reduction: fixed work, so that a seed fixes the result), its ends set to the exact start and goal, and
re-checked densely on the original meshes (1 mm / 0.01 rad by default). Failures are a
:class:`PlanResult` with a status and a reason, never an exception for a valid query.

A floating base is planned when the checker has ``base_bounds`` (``plan(..., base_bounds=(lower,
upper))`` builds such a checker): its position within the box, a free flyer's orientation
anywhere on SO(3), every segment Pinocchio's geodesic (:mod:`.space`); the box is checked at
every sample like the joint limits. Without bounds the base stays at the start's pose.

Reproducibility: OMPL draws every random number from one process-wide generator, which
``seed`` resets before the planner is made; the same query with the same seed gives the
same path as long as the planner stops on success (not on the time budget).
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from ..collision.validity import BaseBounds, ValidityChecker
from ..errors import InvalidSettingError, check_positive, unknown_name
from .constraints import AxisConstraint, OmplAxisConstraint, check_constraint_method
from .goals import goal_configurations
from .space import PlanningSpace

# OMPL's geometric planners, by class name ("RRTConnect", "PRM", "BITstar", ...).
PLANNERS = sorted(name for name in dir(og) if isinstance(getattr(og, name), type)
                  and issubclass(getattr(og, name), ob.Planner))
SIMPLIFY = ("shortcut", "max", None)
_RETRY_SEED = 1_000_003  # the seed of a retry after a failed projection: seed + this
STATUSES = ("success", "start_invalid", "goal_invalid", "no_path", "path_invalid")


@dataclass
class PlanResult:
    """The outcome of a planning query.

    Attributes:
        success: a valid path from start to goal was found.
        status: one of ``"success"``, ``"start_invalid"``, ``"goal_invalid"`` (no goal
            configuration valid, or an IK goal unreachable), ``"no_path"`` (budget spent),
            ``"path_invalid"`` (the dense check on the meshes failed).
        reason: what went wrong, in words ("" on success).
        path: (K, nq) waypoints, straight segments in between; path[0] is the start and
            path[-1] the goal, exactly (empty when failed, except for path_invalid).
        goal: the goal configuration reached (one of ``goals``), or None.
        goals: the valid goal configurations the planner was given.
        planner: OMPL planner name; planning_time and simplify_time in s.
        checks: configurations checked on the real-time geometry.
        dense_samples: samples of the final check on the meshes.
        tree: (configurations (V, nq), edges (E, 2)) of the planner's graph, if asked for.
        constraint_error: largest angle θ (rad) of the path constraint over the waypoints
            (they are at most 0.02 rad apart on a constrained path), or None.
    """

    success: bool
    status: str
    reason: str = ""
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    goal: np.ndarray | None = None
    goals: list = field(default_factory=list)
    planner: str = ""
    planning_time: float = 0.0
    simplify_time: float = 0.0
    checks: int = 0
    dense_samples: int = 0
    tree: tuple[np.ndarray, np.ndarray] | None = None
    constraint_error: float | None = None

    def __bool__(self) -> bool:
        return self.success

    @property
    def length(self) -> float:
        """Σ ‖q_k+1 ⊖ q_k‖ over the waypoints (rad, m in the tangent space)."""
        if len(self.path) < 2:
            return 0.0
        return float(np.sum(np.linalg.norm(np.diff(self.path, axis=0), axis=1)))


class _Motions(ob.MotionValidator):
    """OMPL's motion check delegated to the ValidityChecker's sampled segments."""

    def __init__(self, si, space: PlanningSpace, checker: ValidityChecker, resolution: float | None):
        super().__init__(si)
        self._space, self._checker, self._resolution = space, checker, resolution

    def checkMotion(self, s1, s2, *last_valid):
        space = self._space
        return self._checker.segment_free(space.to_q(space.read(s1)), space.to_q(space.read(s2)), self._resolution)


def check_planner(name: str) -> type:
    if name not in PLANNERS:
        raise unknown_name("OMPL geometric planner", str(name), PLANNERS)
    return getattr(og, name)


@contextmanager
def ompl_log(level):
    """OMPL's console messages at `level` (``ompl.util.LOG_WARN``, ...) inside the block."""
    before = ou.getLogLevel()
    ou.setLogLevel(level)
    try:
        yield
    finally:
        ou.setLogLevel(before)


def check_seed(seed) -> int:
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise InvalidSettingError(f"seed must be an integer >= 0, got {seed!r}")
    return int(seed)


def seed_ompl(seed: int) -> None:
    """Reset OMPL's process-wide random generator to `seed` (an int ≥ 0)."""
    with ompl_log(ou.LOG_NONE):  # OMPL reports a reseed after first use as an error: here it is the point
        ou.RNG.setSeed(check_seed(seed) + 1)  # OMPL reads seed 0 as "random"


def plan(robot, start, goal, *, planner: str = "RRTConnect", time_limit: float = 2.0, seed: int = 0,
         simplify: str | None = "shortcut", joints=None, margin: float = 0.005, resolution: float | None = None,
         checker: ValidityChecker | None = None, verify: tuple[float, float] | None = (1e-3, 0.01),
         ik_timeout: float = 0.5, max_goals: int = 1, tree: bool = False, planner_settings: dict | None = None,
         constraint: AxisConstraint | None = None, constraint_method: str = "projection", cone: float = 0.5,
         search_resolution: float | None = 0.02, base_bounds=None) -> PlanResult:
    """A collision-free joint path from `start` to `goal`.

    Args:
        robot: the Robot; its obstacles are the environment.
        start: (nq,) start configuration.
        goal: a configuration, a pose goal ``{frame: pose}`` (SE3 or 4x4, world ← frame;
            the goal set is the valid branches of :func:`ik_toolkit.all_solutions`), or a
            list of either (any of them will do).
        planner: an OMPL geometric planner's class name (see ``PLANNERS``).
        time_limit: planning budget (s).
        seed: resets OMPL's random generator (and seeds the IK of pose goals).
        simplify: ``"shortcut"`` (OMPL's rope shortcut, then vertex reduction), ``"max"``
            (PathSimplifier.simplifyMax: every method until no change) or None.
        joints: names of the joints to plan; default all but a floating base (and the
            floating base too with base bounds). The others keep the start's values; a goal
            configuration must agree with them.
        margin, resolution: of the ValidityChecker built when `checker` is None (m).
        checker: a ValidityChecker to use instead (its margin, resolutions and base bounds).
        base_bounds: (lower, upper) corners (m) of the box the floating base's position stays
            in: the base is then planned too (a free flyer's orientation over all of SO(3)).
            Given with a `checker`, it must be the checker's own.
        verify: (m, rad) sampling of the final check on the original meshes; None skips it.
        ik_timeout: budget (s) of the IK of each pose goal.
        max_goals: how many valid goal configurations are kept (IK branches nearest the
            robot's home first; given configurations in their order). One by default: on the
            shelf, RRT-Connect with 4 or 8 Panda branches as goal roots failed a seed in 4
            that the nearest branch alone solved in 0.2 s.
        tree: keep the planner's graph in the result (for display).
        planner_settings: OMPL planner settings by name, e.g. ``{"range": 0.5}`` (calls setRange).
        constraint: an :class:`~ik_toolkit.planning.constraints.AxisConstraint` kept along
            the path (start and goals must meet it); planned joints must be vector-space ones.
        constraint_method: ``"projection"`` (a path planned within `cone` rad then projected
            by IK; planned again, on another seed's random stream, while the budget lasts if
            the projection fails) or ``"ompl"`` (OMPL's ProjectedStateSpace), see
            :mod:`.constraints`. Chosen by measurement on the tray query of the shelf scene
            (5 seeds, 2 s each): the projection solved 5 of 5 in 0.4-0.9 s, OMPL's constrained
            planning 0 of 5 (its Newton projections call back into Python for r and ∂r/∂q).
        cone: the loose cone (rad) of the projection method.
        search_resolution: point displacement (m) between the motion samples checked during
            the search; the path found is then checked at the checker's resolution, and
            planned again at that resolution (in the time left) if it fails there. None:
            the checker's resolution throughout. Measured on the shelf's 20 queries (CPU
            time): 2 cm during the search took a median 0.07 s a query (max 0.16 s), against
            0.17-0.20 s (max 0.54-0.78 s) searching at 5 mm; all 20 solved either way.

    Raises:
        IKToolkitError subclasses for bad input: NaN or wrongly sized configurations, an
        unknown planner or joint name, settings out of range. Nothing is changed.
    """
    began = time.perf_counter()
    settings = dict(planner=planner, simplify=simplify, joints=joints, checker=checker, margin=margin,
                    resolution=resolution, verify=verify, max_goals=max_goals, tree=tree, base_bounds=base_bounds,
                    planner_settings=planner_settings, constraint=constraint,
                    constraint_method=constraint_method, cone=cone, search_resolution=search_resolution)
    planner_class = check_planner(planner)
    if simplify not in SIMPLIFY:
        raise InvalidSettingError(f"simplify must be one of {', '.join(map(repr, SIMPLIFY))}, got {simplify!r}")
    time_limit = check_positive(time_limit, "time_limit (s)")
    ik_timeout = check_positive(ik_timeout, "ik_timeout (s)")
    if search_resolution is not None:
        search_resolution = check_positive(search_resolution, "search_resolution (m)")
    if not isinstance(max_goals, (int, np.integer)) or max_goals < 1:
        raise InvalidSettingError(f"max_goals must be an integer >= 1, got {max_goals!r}")
    if verify is not None:
        verify = (check_positive(verify[0], "verify resolution (m)"), check_positive(verify[1], "verify resolution (rad)"))
    seed = check_seed(seed)
    if constraint is not None:
        if not isinstance(constraint, AxisConstraint):
            raise InvalidSettingError(f"constraint must be an AxisConstraint, got {type(constraint).__name__}")
        check_constraint_method(constraint_method)
        check_positive(cone, "cone (rad)")
        robot.frame_id(constraint.frame)
    start = robot.check_q(start, "start")
    if checker is None:
        checker = settings["checker"] = ValidityChecker(robot, margin=margin, resolution=resolution,
                                                        base_bounds=base_bounds)
    elif base_bounds is not None and BaseBounds.of(robot, base_bounds) != checker.base_bounds:
        raise InvalidSettingError("base_bounds differ from the checker's: build the ValidityChecker with them")
    space = PlanningSpace(robot, start, joints, checker.base_bounds)
    if constraint is not None and space.dim != space.n_real:
        raise InvalidSettingError("constrained planning covers vector-space joints only: leave continuous joints "
                                  "and a free-flying or planar base out")
    seed_ompl(seed)
    name = planner
    scratch = robot.copy()  # the constraint's kinematics: the caller's robot is never updated

    def reject(q: np.ndarray) -> str:
        reason = checker.check(q).reason
        if not reason and constraint is not None and constraint.angle(scratch, q) > constraint.tolerance:
            reason = (f"'{constraint.frame}' is {constraint.angle(scratch, q):.3g} rad off the constraint "
                      f"(tolerance {constraint.tolerance:g})")
        return reason

    reason = reject(start)
    if reason:
        return PlanResult(False, "start_invalid", f"start: {reason}", planner=name)
    goals = goal_configurations(space, reject, goal, ik_timeout, seed, max_goals)
    if not goals.configurations:
        return PlanResult(False, "goal_invalid", "no valid goal configuration: " + "; ".join(goals.rejected), planner=name)

    on_manifold = constraint is not None and constraint_method == "ompl"
    if on_manifold:  # OMPL samples and moves on r = 0; its own motion check, at the space's delta
        state_space = ob.ProjectedStateSpace(space.space, OmplAxisConstraint(constraint, scratch, space))
        si = ob.ConstrainedSpaceInformation(state_space)
        setup = og.SimpleSetup(si)

        def new_state(x):
            state = state_space.allocState()
            state.copy([float(v) for v in x])
            return state
    else:
        setup = og.SimpleSetup(space.space)
        si = setup.getSpaceInformation()
        si.setMotionValidator(_Motions(si, space, checker, search_resolution))
        new_state = space.state
    if constraint is not None and not on_manifold:  # the loose cone, by rejection
        inside = constraint.cone_test(scratch, max(cone, constraint.tolerance))
        setup.setStateValidityChecker(lambda s: inside(q := space.to_q(space.read(s))) and checker.collision_free(q))
    else:
        setup.setStateValidityChecker(lambda s: checker.collision_free(space.to_q(space.read(s))))
    setup.setStartState(new_state(space.to_x(start)))
    goal_x = [space.to_x(q) for q in goals.configurations]
    if len(goal_x) == 1:
        setup.setGoalState(new_state(goal_x[0]), 1e-6)
    else:
        states = ob.GoalStates(si)
        for x in goal_x:
            states.addState(new_state(x))
        setup.setGoal(states)
    ompl_planner = planner_class(si)
    for key, value in (planner_settings or {}).items():
        setter = getattr(ompl_planner, "set" + str(key)[:1].upper() + str(key)[1:], None)
        if setter is None:
            known = sorted(n[3].lower() + n[4:] for n in dir(ompl_planner) if n.startswith("set") and len(n) > 3)
            raise unknown_name(f"setting of planner {name}", str(key), known)
        setter(value)
    setup.setPlanner(ompl_planner)
    checks_before = checker.checks
    clock = time.perf_counter()
    with ompl_log(ou.LOG_WARN):
        status = setup.solve(time_limit)
    planning_time = time.perf_counter() - clock
    graph = _planner_graph(setup, si, space) if tree else None
    common = dict(goals=goals.configurations, planner=name, planning_time=planning_time, tree=graph)
    if not setup.haveExactSolutionPath():
        return PlanResult(False, "no_path", f"no path within {time_limit:g} s ({status.asString()})",
                          checks=checker.checks - checks_before, **common)
    path = setup.getSolutionPath()
    clock = time.perf_counter()
    simplifier = setup.getPathSimplifier()
    with ompl_log(ou.LOG_WARN):
        if space.base_kind is not None and simplify is not None:
            # OMPL's shortcuts put new vertices on its own interpolation of a segment (R3 x SO(3):
            # a line and a slerp), not on Pinocchio's SE(3) geodesic the segment was checked on:
            # only vertices are removed, each shortcut checked as one of our segments
            while simplifier.reduceVertices(path) and simplify == "max":
                pass
        elif simplify == "shortcut":
            simplifier.ropeShortcutPath(path)  # 8x faster than simplifyMax on the shelf, and shorter paths
            simplifier.reduceVertices(path)
        elif simplify == "max":
            simplifier.simplifyMax(path)
        if on_manifold:
            path.interpolate()  # the geodesic's states: straight lines between far ones leave r = 0
    simplify_time = time.perf_counter() - clock
    xs = space.unwrap([space.read(path.getState(i)) for i in range(path.getStateCount())])
    if constraint is not None and not on_manifold:
        xs = _project_path(constraint, scratch, space, xs)
        if xs is None:
            remaining = time_limit - (time.perf_counter() - began)
            if remaining > 0:  # another path, from the random stream of another seed, in the time left
                return plan(robot, start, goals.configurations, **{**settings, "seed": seed + _RETRY_SEED,
                                                                    "time_limit": remaining})
            return PlanResult(False, "path_invalid", "the IK projection of the path onto the constraint failed",
                              checks=checker.checks - checks_before, **common)
    reached = int(np.argmin([np.linalg.norm(space.tangent(space.to_q(xs[-1]), q)) for q in goals.configurations]))
    q_goal = goals.configurations[reached]
    waypoints = space.q_path(xs)
    waypoints[0], waypoints[-1] = start, q_goal  # exact ends (frozen coordinates and all)
    common.update(path=waypoints, goal=q_goal, simplify_time=simplify_time, checks=checker.checks - checks_before)
    coarse = search_resolution is not None and not on_manifold and search_resolution > checker.resolution
    if coarse and not all(checker.segment_free(a, b) for a, b in zip(waypoints[:-1], waypoints[1:])):
        remaining = time_limit - (time.perf_counter() - began)
        if remaining > 0:  # found between coarse samples: search again at the checker's resolution
            return plan(robot, start, goals.configurations, **{**settings, "search_resolution": None,
                                                                "time_limit": remaining})
        return PlanResult(False, "path_invalid", f"the path fails at the checker's resolution ({checker.resolution:g} m)",
                          **common)
    if constraint is not None:
        common["constraint_error"] = max(constraint.angle(scratch, q) for q in waypoints)
        if common["constraint_error"] > constraint.tolerance:
            return PlanResult(False, "path_invalid", f"{constraint.frame} leaves the constraint by "
                              f"{common['constraint_error']:.3g} rad along the path", **common)
        if not on_manifold and not all(checker.collision_free(q) for q in waypoints):
            return PlanResult(False, "path_invalid", "the projected path collides on the real-time geometry", **common)
    if verify is None:
        return PlanResult(True, "success", **common)
    dense = checker.check_path(waypoints, *verify)
    if not dense:
        return PlanResult(False, "path_invalid", f"dense check on the meshes, segment {dense.segment}: {dense.reason}",
                          dense_samples=dense.samples, **common)
    return PlanResult(True, "success", dense_samples=dense.samples, **common)


def _project_path(constraint: AxisConstraint, robot, space: PlanningSpace, xs: np.ndarray, spacing: float = 0.02):
    """The path densified to `spacing` (rad) with every sample projected onto the constraint, or None.

    Each sample is projected from itself (minimum-norm Gauss-Newton steps: nearby samples land
    nearby, and the ends, which meet the constraint, stay). Projecting each from the previous
    projection instead drifted along the self-motion: 0.1-0.4 rad off the goal on the tray query.
    None when a projection fails or two consecutive ones are more than 4 spacings apart.
    """
    dense = [xs[0]]
    for a, b in zip(xs[:-1], xs[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing)))
        dense += [a + k / n * (b - a) for k in range(1, n + 1)]
    projected = [dense[0]]
    for x in dense[1:-1]:
        x = constraint.project(robot, space, x)
        if x is None or np.linalg.norm(x - projected[-1]) > 4 * spacing:
            return None
        projected.append(x)
    if np.linalg.norm(dense[-1] - projected[-1]) > 4 * spacing:
        return None
    projected.append(dense[-1])
    return np.array(projected)


def _planner_graph(setup, si, space: PlanningSpace) -> tuple[np.ndarray, np.ndarray]:
    data = ob.PlannerData(si)
    setup.getPlannerData(data)
    configurations = np.array([space.to_q(space.read(data.getVertex(i).getState())) for i in range(data.numVertices())])
    edges = []
    for i in range(data.numVertices()):
        edges += [(i, j) for j in data.getEdges(i)]
    return configurations.reshape(-1, space.robot.nq), np.array(edges, dtype=int).reshape(-1, 2)

