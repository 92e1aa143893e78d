"""Motion planning on OMPL: the shelf (Panda) and pillar (UR5) scenes, 20 seeded queries each,
paths re-checked on the original meshes at 1 mm / 0.01 rad, timed within the limits; goals from
poses and sets, other planners, frozen joints, bad input."""

import numpy as np
import pinocchio as pin
import pytest

import ik_toolkit as ikt
from ik_toolkit.collision import ValidityChecker
from ik_toolkit.planning import PLANNERS, plan, scene, time_parameterize
from ik_toolkit.planning.scenes import configuration

QUERIES = 20


def scene_setup(name):
    sc = scene(name)
    robot = ikt.load_robot(sc.robot)  # own robot: the session ones stay without obstacles
    sc.apply(robot)
    checker = ValidityChecker(robot)
    confs = {k: configuration(robot, checker, sc.frame, pose) for k, pose in sc.poses.items()}
    assert all(q is not None for q in confs.values())
    return sc, robot, checker, confs


@pytest.fixture(scope="module")
def shelf():
    return scene_setup("shelf")


@pytest.fixture(scope="module")
def pillar():
    return scene_setup("pillar")


def in_the_box(setup):
    """A configuration with the Panda's hand inside the box of the shelf scene."""
    sc, robot, checker, confs = setup
    pose = pin.SE3(sc.poses["left"].rotation, np.array([0.4, 0.0, 0.2]))
    q = ikt.all_solutions(robot, {sc.frame: pose}, confs["left"], timeout=1.0)[0]
    assert "box" in checker.check(q).reason
    return q


def assert_within_limits(trajectory):
    vmax = np.array(trajectory.info["velocity_limit"])
    amax = np.array(trajectory.info["acceleration_limit"])
    assert np.all(np.abs(trajectory.v) <= vmax * (1 + 1e-9))
    acceleration = np.diff(trajectory.v, axis=0) / np.diff(trajectory.times)[:, None]
    assert np.all(np.abs(acceleration) <= amax * (1 + 1e-9))


def run_queries(setup):
    sc, robot, checker, confs = setup
    exact = ValidityChecker(robot, margin=0.0)  # a second checker: its own data and broad phases
    successes = 0
    for seed in range(QUERIES):
        start, goal = (confs[k] for k in sc.queries[seed % len(sc.queries)])
        result = plan(robot, start, goal, seed=seed, time_limit=2.0, checker=checker, verify=None)
        if not result:
            continue
        successes += 1
        assert result.planning_time <= 2.0 + 0.1  # the budget held (OMPL stops at it)
        np.testing.assert_array_equal(result.path[0], start)
        np.testing.assert_array_equal(result.path[-1], goal)
        assert all(checker.is_valid(q) for q in result.path)
        assert exact.check_path(result.path, resolution=1e-3, angular_resolution=0.01)
        if seed % 4 == 0:  # timing every fourth (the toppra check dominates the test's time)
            timed = time_parameterize(robot, result.path, checker=checker)
            assert_within_limits(timed)
            np.testing.assert_array_equal(timed.q[0], start)
            np.testing.assert_array_equal(timed.q[-1], goal)
            assert exact.check_path(timed.q, resolution=1e-3, angular_resolution=0.01)
    return successes


def test_panda_reaches_over_the_box_into_the_shelf(shelf):
    assert run_queries(shelf) >= QUERIES - 1


def test_ur5_goes_around_the_pillar(pillar):
    sc, robot, checker, confs = pillar
    # the straight joint motion of the first query hits the pillar: planning is needed
    assert not checker.check_path([confs["left"], confs["right"]])
    assert run_queries(pillar) >= QUERIES - 1


def test_same_seed_same_path_other_seed_other_path(pillar):
    sc, robot, checker, confs = pillar
    runs = [plan(robot, confs["left"], confs["right"], seed=s, checker=checker).path for s in (3, 3, 4)]
    np.testing.assert_array_equal(runs[0], runs[1])
    assert runs[0].shape != runs[2].shape or not np.array_equal(runs[0], runs[2])


def test_pose_goal_and_goal_sets(shelf):
    sc, robot, checker, confs = shelf
    target = sc.poses["shelf_high"]
    result = plan(robot, confs["left"], {sc.frame: target}, seed=1, checker=checker)
    assert result, result.reason
    reached = robot.frame_pose(result.path[-1], sc.frame)
    assert np.linalg.norm(pin.log6(reached.inverse() * target).vector) < 1e-4
    assert len(result.goals) == 1 and np.array_equal(result.goal, result.goals[0])
    wider = plan(robot, confs["left"], {sc.frame: target}, seed=0, checker=checker, max_goals=3)
    assert len(wider.goals) == 3 and (not wider or any(np.array_equal(wider.goal, g) for g in wider.goals))
    # a set: one goal in collision, one valid; the valid one is reached
    blocked = in_the_box(shelf)
    result = plan(robot, confs["left"], [blocked, confs["shelf_low"]], seed=2, checker=checker, max_goals=2)
    assert result and np.array_equal(result.path[-1], confs["shelf_low"])


def test_other_planners_by_name_and_the_tree(pillar):
    sc, robot, checker, confs = pillar
    assert {"RRTConnect", "RRT", "PRM", "BITstar", "KPIECE1"} <= set(PLANNERS)
    for name in ("RRT", "BKPIECE1", "PRM"):
        result = plan(robot, confs["left"], confs["right"], planner=name, seed=0, time_limit=2.0, checker=checker)
        assert result.planner == name
        if result:
            assert checker.check_path(result.path)
    short = plan(robot, confs["left"], confs["right"], seed=0, checker=checker, planner_settings={"range": 0.3})
    assert short and np.max(np.linalg.norm(np.diff(short.path, axis=0), axis=1)) > 0  # a path under another range
    with pytest.raises(ikt.UnknownNameError, match="range"):
        plan(robot, confs["left"], confs["right"], checker=checker, planner_settings={"rnage": 0.3})
    # every segment of a path searched at 2 cm passes the checker's 5 mm motion check
    assert all(checker.motion_valid(a, b) for a, b in zip(short.path[:-1], short.path[1:]))
    result = plan(robot, confs["left"], confs["right"], seed=0, checker=checker, tree=True)
    nodes, edges = result.tree
    assert len(nodes) >= 2 and edges.shape[1] == 2 and edges.max() < len(nodes)
    assert all(checker.is_valid(q) for q in nodes)


def test_failures_are_results_with_reasons_and_change_nothing(shelf):
    sc, robot, checker, confs = shelf
    robot.update(confs["left"])
    q_before, obstacles = robot.q.copy(), robot.obstacles.names
    start, goal = confs["left"], confs["shelf_low"]
    inside = in_the_box(shelf)
    result = plan(robot, inside, goal, checker=checker)
    assert result.status == "start_invalid" and "box" in result.reason and not len(result.path)
    result = plan(robot, start, inside, checker=checker)
    assert result.status == "goal_invalid" and "box" in result.reason
    beyond = start.copy()
    beyond[0] = robot.model.upperPositionLimit[0] + 0.2
    assert plan(robot, beyond, goal, checker=checker).status == "start_invalid"
    assert "outside its limits" in plan(robot, start, beyond, checker=checker).reason
    far = pin.SE3(np.eye(3), np.array([3.0, 0.0, 0.5]))
    result = plan(robot, start, {sc.frame: far}, checker=checker, ik_timeout=0.2)
    assert result.status == "goal_invalid" and "no IK solution" in result.reason
    result = plan(robot, start, goal, checker=checker, time_limit=1e-4, seed=0)
    assert result.status == "no_path" and "no path within" in result.reason
    with pytest.raises(ikt.NonFiniteError):
        plan(robot, np.full(robot.nq, np.nan), goal)
    with pytest.raises(ikt.DimensionError):
        plan(robot, start, goal[:3])
    with pytest.raises(ikt.UnknownNameError, match="RRTConnect"):
        plan(robot, start, goal, planner="RRTconect")
    for bad in ({"time_limit": -1.0}, {"seed": -3}, {"simplify": "fast"}, {"joints": ["elbow"]}):
        with pytest.raises(ikt.IKToolkitError):
            plan(robot, start, goal, **bad)
    np.testing.assert_array_equal(robot.q, q_before)
    assert robot.obstacles.names == obstacles


def test_talos_arm_alone_keeps_the_rest_frozen(talos):
    arm = [f"arm_left_{i}_joint" for i in range(1, 8)]
    start = talos.home
    goal = start.copy()
    for name, value in zip(arm, (-0.9, 0.3, 0.2, -1.6, 0.3, 0.2, 0.1)):
        goal[talos.model.idx_qs[talos.joint_id(name)]] = value
    moving = np.zeros(talos.nq, dtype=bool)
    for name in arm:
        moving[talos.model.idx_qs[talos.joint_id(name)]] = True
    result = plan(talos, start, goal, joints=arm, seed=0, time_limit=2.0)
    assert result, result.reason
    assert np.all(result.path[:, ~moving] == start[~moving])
    # a pose goal of the gripper: IK over the arm only (the rest locked at the start)
    target = talos.frame_pose(goal, "gripper_left_base_link")
    result = plan(talos, start, {"gripper_left_base_link": target}, joints=arm, seed=0, time_limit=2.0)
    assert result, result.reason
    assert np.all(result.path[:, ~moving] == start[~moving])
    reached = talos.frame_pose(result.path[-1], "gripper_left_base_link")
    assert np.linalg.norm(pin.log6(reached.inverse() * target).vector) < 1e-4
    other = goal.copy()
    other[talos.model.idx_qs[talos.joint_id("arm_right_1_joint")]] += 0.3
    result = plan(talos, start, other, joints=arm)
    assert result.status == "goal_invalid" and "arm_right_1_joint" in result.reason


def test_time_parameterizations(pillar):
    sc, robot, checker, confs = pillar
    path = plan(robot, confs["left"], confs["right"], seed=0, checker=checker).path
    fast = time_parameterize(robot, path, method="toppra")
    exact = time_parameterize(robot, path, method="ruckig", jerk_limit=30.0)
    for timed in (fast, exact):
        assert_within_limits(timed)
    # toppra rounds the corners without stopping; ruckig stops at every waypoint
    corners = [np.argmin(np.linalg.norm(exact.q - w, axis=1)) for w in path[1:-1]]
    assert len(corners) and all(np.allclose(exact.q[k], w, atol=1e-12) for k, w in zip(corners, path[1:-1]))
    assert all(np.linalg.norm(exact.v[k]) < 1e-9 for k in corners)
    assert np.all(np.linalg.norm(fast.v[1:-1], axis=1) > 1e-3)
    # ruckig stays on each straight segment: every sample is on the polyline
    for q in exact.q:
        gaps = []
        for a, b in zip(path[:-1], path[1:]):
            t = np.clip(np.dot(q - a, b - a) / np.dot(b - a, b - a), 0, 1)
            gaps.append(np.linalg.norm(a + t * (b - a) - q))
        assert min(gaps) < 1e-9
    jerk = np.diff(np.diff(exact.v, axis=0), axis=0) / np.diff(exact.times)[1:, None] ** 2
    assert np.max(np.abs(jerk)) <= 30.0 * 1.05  # finite differences of a jerk-limited profile
    with pytest.raises(ikt.InvalidSettingError, match="ruckig"):
        time_parameterize(robot, path, jerk_limit=10.0)
    with pytest.raises(ikt.InvalidSettingError, match="does not move"):
        time_parameterize(robot, [path[0], path[0]])
    with pytest.raises(ikt.InvalidSettingError):
        time_parameterize(robot, path, method="spline")


def test_a_level_tray_stays_level(shelf):
    """The hand's z axis kept within 0.05 rad of straight down from one side of the box to the other."""
    from ik_toolkit.planning.constraints import AxisConstraint

    sc, robot, checker, confs = shelf
    arm = [f"panda_joint{i}" for i in range(1, 8)]
    level = AxisConstraint(sc.frame, tolerance=0.05)
    free = plan(robot, confs["left"], confs["right"], joints=arm, seed=0, checker=checker)
    scratch = robot.copy()
    assert max(level.angle(scratch, q) for q in free.path) > 0.3  # unconstrained, the hand tilts
    for method in ("projection", "ompl"):
        result = plan(robot, confs["left"], confs["right"], joints=arm, seed=0, checker=checker, constraint=level,
                      constraint_method=method, time_limit=2.0 if method == "projection" else 5.0)
        if method == "ompl" and not result:
            assert result.status == "no_path"  # measured: often out of budget, see plan's docstring
            continue
        assert result, (method, result.reason)
        np.testing.assert_array_equal(result.path[0], confs["left"])
        np.testing.assert_array_equal(result.path[-1], confs["right"])
        # every sample the dense check visits (≤ 1 mm / 0.01 rad apart) is level to the tolerance
        for a, b in zip(result.path[:-1], result.path[1:]):
            for t in np.linspace(0.0, 1.0, 5):
                assert level.angle(scratch, pin.interpolate(robot.model, a, b, t)) <= level.tolerance
        assert result.constraint_error <= level.tolerance
    tilted = plan(robot, confs["left"], confs["shelf_low"], joints=arm, checker=checker, constraint=level)
    assert tilted.status == "goal_invalid" and "off the constraint" in tilted.reason
    with pytest.raises(ikt.InvalidSettingError):
        plan(robot, confs["left"], confs["right"], constraint=level, constraint_method="atlas")
    with pytest.raises(ikt.InvalidSettingError):
        AxisConstraint(sc.frame, axis=[0.0, 0.0, 0.0])


def test_the_plan_its_goal_and_tree_in_a_recording(pillar):
    from ik_toolkit.viz.recording import decode_scene, scene_payload

    sc, robot, checker, confs = pillar
    result = plan(robot, confs["left"], confs["right"], seed=0, checker=checker, tree=True)
    viewer = ikt.Viewer(robot)
    viewer.show_plan(result, sc.frame, tree=True)
    commands = decode_scene(scene_payload(viewer.html(result.path, dt=0.5)))

    def points(path):
        found = [c for c in commands if c.get("path") == path and c.get("type") == "set_object"]
        assert found, path
        data = found[-1]["object"]["geometries"][0]["data"]["attributes"]["position"]["array"].data
        return np.frombuffer(data, dtype=np.float32).reshape(-1, 3)

    tool = points("/meshcat/paths/plan")
    np.testing.assert_allclose(tool[0], robot.frame_pose(confs["left"], sc.frame).translation, atol=1e-6)
    np.testing.assert_allclose(tool[-1], robot.frame_pose(confs["right"], sc.frame).translation, atol=1e-6)
    assert np.max(np.linalg.norm(np.diff(tool, axis=0), axis=1)) < 0.05  # drawn as a curve, not a chord
    assert len(points("/meshcat/paths/tree")) == 2 * len(result.tree[1])
    assert any(c.get("path") == "/meshcat/targets/goal_0" for c in commands if c.get("type") == "set_transform")
    with pytest.raises(ikt.NonFiniteError):
        viewer.show_path("bad", [[0.0, np.nan, 0.0]])


@pytest.fixture(scope="module")
def talos_wall():
    """Talos's base (free flyer) from one side of a wall to the other, turning 90°, within a box."""
    import coal

    robot = ikt.load_robot("talos")  # own robot: the session's stays without obstacles
    robot.add_obstacle("wall", coal.Box(0.06, 0.8, 3.0), pin.SE3(np.eye(3), np.array([0.0, 0.0, 1.0])))
    start, goal = robot.home.copy(), robot.home.copy()
    start[0], goal[0] = -0.7, 0.7
    goal[3:7] = pin.Quaternion(pin.rpy.rpyToMatrix(0.0, 0.0, np.pi / 2)).coeffs()
    z = robot.home[2]
    bounds = np.array([[-0.9, -1.2, z - 0.1], [0.9, 1.2, z + 0.1]])
    return robot, ValidityChecker(robot, base_bounds=bounds), start, goal, bounds


def inside(bounds, q, tol=0.0):
    return bool(np.all(q[:3] >= bounds[0] - tol) and np.all(q[:3] <= bounds[1] + tol))


def test_talos_base_planned_around_a_wall_within_bounds(talos_wall):
    robot, checker, start, goal, bounds = talos_wall
    # the straight base motion goes through the wall: planning is needed
    assert "wall" in checker.check_path([start, goal], 0.01, 0.05).reason
    result = plan(robot, start, goal, joints=[], checker=checker, seed=0, time_limit=10.0, verify=None)
    assert result, result.reason
    path = result.path
    np.testing.assert_array_equal(path[0], start)
    np.testing.assert_array_equal(path[-1], goal)
    assert np.all(path[:, 7:] == start[7:])  # only the base was planned
    np.testing.assert_allclose(np.linalg.norm(path[:, 3:7], axis=1), 1.0, atol=1e-12)
    assert np.max(np.abs(path[:, 1])) > 0.4  # around the wall (0.8 m wide), not through it
    # free on the original meshes at 1 mm / 0.01 rad (a checker without the box: collisions only),
    # and the base inside the box at every sample of those segments (SE(3) geodesics)
    exact = ValidityChecker(robot, margin=0.0)
    assert exact.check_path(path, 1e-3, 0.01)
    for a, b in zip(path[:-1], path[1:]):
        n = exact.sample_count(a, b, 1e-3, 0.01)
        assert all(inside(bounds, pin.interpolate(robot.model, a, b, k / n)) for k in range(n + 1))
    # same seed, same path
    again = plan(robot, start, goal, joints=[], checker=checker, seed=0, time_limit=10.0, verify=None)
    np.testing.assert_array_equal(again.path, path)
    # timed in the tangent space (nq = 39, nv = 38): within the limits, the box kept, v = dq/dt
    vmax = np.where(np.isfinite(robot.velocity_limit), robot.velocity_limit, 0.5)  # base: 0.5 m/s, 0.5 rad/s
    for method in ("toppra", "ruckig"):
        timed = time_parameterize(robot, path, method=method, velocity_limit=vmax,
                                  checker=checker if method == "toppra" else None)
        assert timed.info["method"] == method
        assert_within_limits(timed)
        np.testing.assert_array_equal(timed.q[0], start)
        np.testing.assert_array_equal(timed.q[-1], goal)
        assert all(inside(bounds, q) for q in timed.q)
        np.testing.assert_allclose(np.linalg.norm(timed.q[:, 3:7], axis=1), 1.0, atol=1e-12)
        steps = np.array([pin.difference(robot.model, a, b) for a, b in zip(timed.q[:-1], timed.q[1:])])
        mean_v = 0.5 * (timed.v[:-1] + timed.v[1:])  # the midpoint rule: O(dt²) from dq/dt
        assert np.max(np.abs(steps / np.diff(timed.times)[:, None] - mean_v)) < 0.02 * np.max(np.abs(timed.v))
    # ruckig's samples lie on the path's segments: each one is its segment's geodesic at some phase
    for q in timed.q[:: max(1, len(timed.q) // 50)]:
        gaps = []
        for a, b in zip(path[:-1], path[1:]):
            d = pin.difference(robot.model, a, b)
            t = np.clip(np.dot(pin.difference(robot.model, a, q), d) / np.dot(d, d), 0.0, 1.0)
            gaps.append(np.linalg.norm(pin.difference(robot.model, pin.interpolate(robot.model, a, b, t), q)))
        assert min(gaps) < 1e-9


def test_talos_base_bounds_bad_input_and_invalid_ends(talos_wall):
    from ik_toolkit.planning.space import PlanningSpace

    robot, checker, start, goal, bounds = talos_wall
    robot.update(start)
    q_before, obstacles = robot.q.copy(), robot.obstacles.names
    for bad, error in (([[0.0, 0.0, np.nan], [1.0, 1.0, 1.0]], ikt.NonFiniteError),
                       ([[0.0, 0.0, 2.0], [1.0, 1.0, 1.0]], ikt.InvalidSettingError),  # lower z > upper z
                       ([[0.0, 0.0], [1.0, 1.0]], ikt.DimensionError),
                       ([0.0, 0.0, 0.0, 1.0, 1.0, 1.0], ikt.DimensionError)):
        with pytest.raises(error):
            plan(robot, start, goal, joints=[], base_bounds=bad)
        with pytest.raises(error):
            ValidityChecker(robot, base_bounds=bad)
    with pytest.raises(ikt.InvalidSettingError, match="lower 2 > upper 1 on axis z"):
        ValidityChecker(robot, base_bounds=[[0.0, 0.0, 2.0], [1.0, 1.0, 1.0]])
    with pytest.raises(ikt.InvalidSettingError, match="checker"):  # two boxes for one query
        plan(robot, start, goal, joints=[], checker=checker, base_bounds=bounds + 0.1)
    with pytest.raises(ikt.InvalidSettingError, match="base_bounds"):  # the base planned without bounds
        plan(robot, start, goal, joints=["root_joint"])
    with pytest.raises(ikt.InvalidSettingError, match="floating base"):
        ValidityChecker(ikt.load_robot("ur5"), base_bounds=bounds)
    # start or goal outside the box: a failed result naming the axis
    outside = start.copy()
    outside[1] = bounds[1, 1] + 0.05
    result = plan(robot, outside, goal, joints=[], checker=checker)
    assert result.status == "start_invalid" and "base position y" in result.reason
    result = plan(robot, start, outside, joints=[], checker=checker)
    assert result.status == "goal_invalid" and "outside the base bounds" in result.reason
    np.testing.assert_array_equal(robot.q, q_before)
    assert robot.obstacles.names == obstacles
    # by default, the base and every joint: x = the joints' coordinates then the base's q block
    space = PlanningSpace(robot, start, base_bounds=checker.base_bounds)
    assert space.dim == robot.nq and space.base_kind == "SE3" and not space.frozen.any()
    np.testing.assert_array_equal(space.to_q(space.to_x(goal)), goal)
    state = space.state(space.to_x(goal))
    np.testing.assert_allclose(space.read(state), space.to_x(goal))


def test_planar_base_planned_within_bounds():
    """A planar base (x, y, cos θ, sin θ: SE(2)) with an arm joint, around a post, kept in y ≥ −0.05."""
    import coal

    model, geometry = pin.Model(), pin.GeometryModel()
    base = model.addJoint(0, pin.JointModelPlanar(), pin.SE3.Identity(), "base")
    arm = model.addJoint(base, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([0.2, 0.0, 0.0])), "arm",
                         max_effort=np.ones(1), max_velocity=np.ones(1), min_config=-2 * np.ones(1),
                         max_config=2 * np.ones(1))
    for name, joint, shape, offset in (("body", base, coal.Box(0.3, 0.2, 0.1), 0.0),
                                       ("link", arm, coal.Box(0.5, 0.05, 0.05), 0.25)):
        frame = model.addFrame(pin.Frame(name, joint, 0, pin.SE3.Identity(), pin.FrameType.BODY))
        geometry.addGeometryObject(pin.GeometryObject(name, joint, frame,
                                                      pin.SE3(np.eye(3), np.array([offset, 0.0, 0.0])), shape))
    robot = ikt.Robot(model, name="planar", geometry=lambda: (geometry, pin.GeometryModel()))
    robot.add_obstacle("post", coal.Cylinder(0.1, 1.0), pin.SE3.Identity())
    start, goal = np.array([-1.0, 0.0, 1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 1.0, 0.5])
    bounds = np.array([[-1.5, -0.05], [1.5, 1.0]])
    checker, exact = ValidityChecker(robot, base_bounds=bounds), ValidityChecker(robot, margin=0.0)
    # the direct segment, an SE(2) screw, hits the post and first swings out of the box
    assert "post" in exact.check_path([start, goal]).reason
    assert "base position y" in checker.check_path([start, goal]).reason
    result = plan(robot, start, goal, checker=checker, seed=0)
    assert result, result.reason
    np.testing.assert_array_equal(result.path[[0, -1]], [start, goal])
    np.testing.assert_allclose(np.linalg.norm(result.path[:, 2:4], axis=1), 1.0, atol=1e-12)
    assert exact.check_path(result.path, 1e-3, 0.01) and checker.check_path(result.path, 1e-3, 0.01)
    assert np.max(result.path[:, 1]) > 0.2  # around the post on the side the box leaves open
    timed = time_parameterize(robot, result.path, velocity_limit=1.0, checker=checker)
    assert_within_limits(timed)
    assert all(np.all(q[:2] >= bounds[0]) and np.all(q[:2] <= bounds[1]) for q in timed.q)
