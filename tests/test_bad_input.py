"""Bad input is refused with a message that names the problem, before any state changes."""

import coal
import numpy as np
import pinocchio as pin
import pytest

import ik_toolkit as ikt


@pytest.fixture
def stack(panda):
    task = ikt.FrameTask("panda_hand_tcp", panda.frame_pose(panda.home, "panda_hand_tcp"))
    ik = ikt.DifferentialIK(panda, [task, ikt.PostureTask(panda.home, weight=1e-3)], [ikt.JointLimits(), ikt.VelocityLimits()])
    return task, ik


def test_unknown_frame_names_it_and_suggests(panda):
    with pytest.raises(ikt.UnknownNameError) as err:
        ikt.DifferentialIK(panda, [ikt.FrameTask("panda_hand_tpc", pin.SE3.Identity())])
    assert "panda_hand_tpc" in str(err.value) and "panda_hand_tcp" in str(err.value)
    with pytest.raises(ikt.UnknownNameError, match="panda_link7"):
        panda.frame_pose(panda.home, "panda_link_7")


def test_unknown_robot_suggests(tmp_path):
    with pytest.raises(ikt.UnknownNameError, match="panda"):
        ikt.load_robot("pnda")
    with pytest.raises(FileNotFoundError, match="nothing.urdf"):
        ikt.Robot.from_urdf(tmp_path / "nothing.urdf")


def test_wrong_size_q_states_nq(stack, panda):
    _, ik = stack
    with pytest.raises(ikt.DimensionError, match=r"\(9,\)"):
        ik.step(np.zeros(7), 0.01)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_q_and_targets(stack, panda, bad):
    task, ik = stack
    q = panda.home.copy()
    q[2] = bad
    with pytest.raises(ikt.NonFiniteError, match="NaN or inf"):
        ik.step(q, 0.01)
    T = pin.SE3.Identity()
    T.translation[0] = bad
    before = pin.SE3(task.target)
    with pytest.raises(ikt.NonFiniteError):
        task.set_target(T)
    assert task.target.isApprox(before)  # unchanged
    with pytest.raises(ikt.NonFiniteError):
        ikt.PositionTask("panda_hand_tcp", [0.0, bad, 0.0])


@pytest.mark.parametrize("dt", [0.0, -0.01, np.nan])
def test_bad_dt(stack, panda, dt):
    _, ik = stack
    v_before = ik.v_prev.copy()
    with pytest.raises(ikt.InvalidSettingError, match="dt"):
        ik.step(panda.home, dt)
    assert np.array_equal(ik.v_prev, v_before)


def test_negative_weights_and_bad_settings():
    with pytest.raises(ikt.InvalidSettingError, match="weight"):
        ikt.FrameTask("tool0", position_weight=-1.0)
    with pytest.raises(ikt.InvalidSettingError, match="weight"):
        ikt.PostureTask(weight=-1e-3)
    with pytest.raises(ikt.InvalidSettingError, match="gain"):
        ikt.PositionTask("tool0", gain=-1.0)
    with pytest.raises(ikt.InvalidSettingError, match="priority"):
        ikt.CoMTask(priority=-1)
    with pytest.raises(ikt.InvalidSettingError, match="orientation error"):
        ikt.OrientationTask("tool0", orientation_error="rodrigues")
    with pytest.raises(ikt.InvalidSettingError, match="pose error 'screw'"):
        ikt.FrameTask("tool0", pose_error="screw")
    with pytest.raises(ikt.InvalidSettingError, match="orientation_error must be 'log'"):
        ikt.FrameTask("tool0", pose_error="se3", orientation_error="euler")
    with pytest.raises(ikt.InvalidSettingError, match="JointLimits gain"):
        ikt.JointLimits(gain=2.0)


def test_bad_backend_and_missing_target(ur5):
    with pytest.raises(ikt.InvalidSettingError, match="backend 'cplex'"):
        ikt.DifferentialIK(ur5, [ikt.PostureTask()], backend="cplex")
    ik = ikt.DifferentialIK(ur5, [ikt.FrameTask("tool0")])
    with pytest.raises(ikt.InvalidSettingError, match="no target"):
        ik.step(ur5.home, 0.01)


def test_posture_target_of_wrong_size(ur5):
    with pytest.raises(ikt.DimensionError, match=r"\(6,\)"):
        ikt.DifferentialIK(ur5, [ikt.PostureTask(np.zeros(5))])


def test_unnormalised_quaternion_is_refused(talos):
    q = talos.home.copy()
    q[3:7] = [0.0, 0.0, 0.0, 2.0]
    with pytest.raises(ikt.NonFiniteError, match="quaternion"):
        talos.check_q(q)


@pytest.mark.parametrize("name", ["kinova", "talos"])
def test_check_q_normalises_unit_blocks_and_refuses_norms_off_by_more_than_1e_3(name, talos):
    """(cos, sin) pairs of continuous joints (the Kinova's three) and a free flyer's quaternion:
    accepted where |‖b‖² − 1| ≤ 2e-3, returned as b / ‖b‖ (computed here with numpy) in a copy;
    refused beyond, naming the joint. The factors straddle both the fast path's threshold (Pinocchio's
    isNormalized) and the exact one (the per-block loop)."""
    robot = talos if name == "talos" else ikt.Robot.from_urdf(catalog.example_robot_data_dir() / "kinova_description/robots/kinova.urdf")
    assert robot._pin_normalizes and robot._unit_blocks
    rng = np.random.default_rng(1)
    accepted = [1.0, 1.0 + 1e-12, 1.0 - 5e-4, 1.0 + 9.98e-4, 1.0 + 9.994e-4, 1.0 - 1.0e-3]
    refused = [1.0 + 9.996e-4, 1.0 - 1.002e-3, 1.01, 0.0]
    for factor in accepted + refused:
        q = robot.random_configuration(rng)
        j, block = robot._unit_blocks[int(rng.integers(len(robot._unit_blocks)))]
        q[block] *= factor
        given = q.copy()
        if factor in refused:
            with pytest.raises(ikt.NonFiniteError, match=robot.model.names[j]):
                robot.check_q(q)
            continue
        out = robot.check_q(q)
        expected = q.copy()
        for _, b in robot._unit_blocks:
            expected[b] /= np.linalg.norm(expected[b])
        np.testing.assert_allclose(out, expected, rtol=0, atol=1e-15)
        assert out is not q and np.array_equal(q, given)  # (the input untouched)


def test_euler_error_warns_near_gimbal_lock(ur5):
    R = pin.rpy.rpyToMatrix(0.1, np.pi / 2 - 1e-4, 0.2)
    task = ikt.OrientationTask("tool0", np.eye(3), orientation_error="euler")
    ur5.update(ur5.home)
    task.bind(ur5)
    from ik_toolkit.tasks._geometry import orientation_error
    with pytest.warns(RuntimeWarning, match="singular"):
        orientation_error(R, np.eye(3), "euler")


def test_targets_are_copied_not_views(panda):
    """A target taken from the robot's live placement must not follow the robot."""
    panda.update(panda.home)
    live = panda.frame_placement(panda.frame_id("panda_hand_tcp")).translation
    task = ikt.PositionTask("panda_hand_tcp", live)
    before = task.target.copy()
    q = panda.home.copy()
    q[0] += 0.5
    panda.update(q)
    assert np.array_equal(task.target, before)


# ---------------------------------------------------------------------------- every entry point, hostile input
# Each case: (id, call on the fixtures (ur5, T = tool pose at home), error class, what the message must name).
from ik_toolkit import analysis, catalog, cli, experiments, global_ik  # noqa: E402
from ik_toolkit.global_ik import LMSettings  # noqa: E402

ROWS = [(0.0, np.pi / 2, 0.1, 0.0), (0.4, 0.0, 0.0, 0.0)]
E = ikt.errors


def _ur5_urdf():
    return catalog.example_robot_data_dir() / catalog.get_spec("ur5").urdf


def _ik(robot, T, **kwargs):
    return ikt.DifferentialIK(robot, [ikt.FrameTask("tool0", T), ikt.PostureTask(weight=1e-3)], [ikt.JointLimits()], **kwargs)


HOSTILE = [
    # robots
    ("load_robot(None)", lambda r, T: ikt.load_robot(None), E.InvalidSettingError, "robot name"),
    ("load_robot(5)", lambda r, T: ikt.load_robot(5), E.InvalidSettingError, "robot name"),
    ("Robot(None)", lambda r, T: ikt.Robot(None), E.InvalidSettingError, "Robot model must be a Model"),
    ("from_urdf(None)", lambda r, T: ikt.Robot.from_urdf(None), E.InvalidSettingError, "urdf must be a file name"),
    ("from_urdf(home=nonexistent)", lambda r, T: ikt.Robot.from_urdf(_ur5_urdf(), home="nonexistent"), E.UnknownNameError,
     "nonexistent"),
    ("from_urdf(package_dirs=5)", lambda r, T: ikt.Robot.from_urdf(_ur5_urdf(), package_dirs=5), E.InvalidSettingError,
     "package_dirs"),
    ("from_dh(lower=[nan])", lambda r, T: ikt.Robot.from_dh(ROWS, lower=[np.nan, -1.0]), E.NonFiniteError, "DH lower limits"),
    ("from_dh(lower=strings)", lambda r, T: ikt.Robot.from_dh(ROWS, lower=["a", "b"]), E.DimensionError, "strings"),
    ("from_dh(velocity<0)", lambda r, T: ikt.Robot.from_dh(ROWS, velocity=[-1.0, 1.0]), E.InvalidSettingError,
     "velocity limits must be > 0"),
    ("from_dh(link_radius<0)", lambda r, T: ikt.Robot.from_dh(ROWS, link_radius=-0.1), E.InvalidSettingError, "link_radius"),
    ("from_dh(None)", lambda r, T: ikt.Robot.from_dh(None), E.InvalidSettingError, "DH rows"),
    ("from_dh([5])", lambda r, T: ikt.Robot.from_dh([5]), E.DimensionError, "DH row 0"),
    ("check_q(complex)", lambda r, T: r.check_q(r.home + 1e-3j), E.DimensionError, "complex"),
    ("check_q(strings)", lambda r, T: r.check_q(["a"] * 6), E.DimensionError, "strings"),
    ("check_q(booleans)", lambda r, T: r.check_q([True] * 6), E.DimensionError, "booleans"),
    ("check_q(None)", lambda r, T: r.check_q(None), E.DimensionError, "NoneType"),
    ("joint_id(5)", lambda r, T: r.joint_id(5), E.UnknownNameError, "unknown joint"),
    ("random_configuration(rng='abc')", lambda r, T: r.random_configuration("abc"), E.InvalidSettingError, "rng"),
    ("random_configuration(margin=0.7)", lambda r, T: r.random_configuration(margin=0.7), E.InvalidSettingError, "margin"),
    ("integrate(short dq)", lambda r, T: r.integrate(r.home, np.zeros(3)), E.DimensionError, r"dq has shape \(3,\)"),
    ("difference(short q1)", lambda r, T: r.difference(r.home, np.zeros(3)), E.DimensionError, r"q1 has shape \(3,\)"),
    ("within_limits(short)", lambda r, T: r.within_limits(np.zeros(3)), E.DimensionError, r"\(3,\)"),
    ("clip_to_limits(list)", lambda r, T: r.clip_to_limits([0.0] * 6), E.DimensionError, "in place"),
    ("add_obstacle(Sphere(-1))", lambda r, T: r.copy().add_obstacle("s", coal.Sphere(-1.0), pin.SE3.Identity()),
     E.InvalidSettingError, "radius=-1"),
    ("add_obstacle(Box(-1, 1, 1))", lambda r, T: r.copy().add_obstacle("b", coal.Box(-1.0, 1.0, 1.0), pin.SE3.Identity()),
     E.InvalidSettingError, "halfSide"),
    ("add_obstacle(Capsule(0.1, -1))", lambda r, T: r.copy().add_obstacle("c", coal.Capsule(0.1, -1.0), pin.SE3.Identity()),
     E.InvalidSettingError, "halfLength=-0.5"),
    # tasks
    ("FrameTask(position_weight=[1, 2])", lambda r, T: ikt.FrameTask("tool0", T, position_weight=[1, 2]), E.DimensionError,
     r"position_weight has shape \(2,\)"),
    ("FrameTask(position_weight='a')", lambda r, T: ikt.FrameTask("tool0", T, position_weight="a"), E.DimensionError,
     "position_weight must be numbers"),
    ("FrameTask(weight='a')", lambda r, T: ikt.FrameTask("tool0", T, weight="a"), E.DimensionError, "weight"),
    ("FrameTask(gain=True)", lambda r, T: ikt.FrameTask("tool0", T, gain=True), E.InvalidSettingError, "gain"),
    ("FrameTask(gain='1')", lambda r, T: ikt.FrameTask("tool0", T, gain="1"), E.InvalidSettingError, "gain"),
    ("FrameTask(priority=True)", lambda r, T: ikt.FrameTask("tool0", T, priority=True), E.InvalidSettingError, "priority"),
    ("FrameTask(name=5)", lambda r, T: ikt.FrameTask("tool0", T, name=5), E.InvalidSettingError, "task name"),
    ("OrientationTask(zero quaternion)", lambda r, T: ikt.OrientationTask("tool0", pin.Quaternion(0.0, 0.0, 0.0, 0.0)),
     E.InvalidSettingError, "norm 0"),
    ("OrientationTask(non-unit quaternion)", lambda r, T: ikt.OrientationTask("tool0", pin.Quaternion(2.0, 0.0, 0.0, 0.0)),
     E.InvalidSettingError, "norm 2"),
    ("OrientationTask('abc')", lambda r, T: ikt.OrientationTask("tool0", "abc"), E.DimensionError, "target"),
    ("PostureTask('abc')", lambda r, T: ikt.PostureTask("abc"), E.DimensionError, "PostureTask target"),
    ("PostureTask(joints='a name')", lambda r, T: ikt.PostureTask(joints="shoulder_pan_joint"), E.InvalidSettingError,
     "list of joint names"),
    ("PostureTask(joints=[5])", lambda r, T: ikt.PostureTask(joints=[5]), E.InvalidSettingError, "list of joint names"),
    ("set_target_from_configuration(None, q)", lambda r, T: ikt.FrameTask("tool0").set_target_from_configuration(None, r.home),
     E.InvalidSettingError, "Robot"),
    ("JointVelocityTask(velocity='a')", lambda r, T: ikt.JointVelocityTask(velocity="a"), E.DimensionError, "velocity"),
    ("JointVelocityTask(joints='a name')", lambda r, T: ikt.JointVelocityTask(joints="elbow_joint"), E.InvalidSettingError,
     "list of joint names"),
    ("PositionRangeTask(lower='abc')", lambda r, T: ikt.PositionRangeTask("tool0", lower="abc"), E.DimensionError, "lower"),
    # constraints
    ("VelocityLimits(scale=2)", lambda r, T: ikt.VelocityLimits(scale=2), E.InvalidSettingError, r"\(0, 1\]"),
    ("VelocityLimits('a')", lambda r, T: ikt.DifferentialIK(r, [], [ikt.VelocityLimits("a")]), E.DimensionError,
     "VelocityLimits limits"),
    ("VelocityLimits(['a'] * 6)", lambda r, T: ikt.DifferentialIK(r, [], [ikt.VelocityLimits(["a"] * 6)]), E.DimensionError,
     "strings"),
    ("AccelerationLimits('a')", lambda r, T: ikt.DifferentialIK(r, [], [ikt.AccelerationLimits("a")]), E.DimensionError,
     "AccelerationLimits limits"),
    # the differential solvers
    ("DifferentialIK(robot=None)", lambda r, T: ikt.DifferentialIK(None, [ikt.PostureTask()]), E.InvalidSettingError,
     "robot must be an ik_toolkit Robot"),
    ("DifferentialIK(robot='ur5')", lambda r, T: ikt.DifferentialIK("ur5", [ikt.PostureTask()]), E.InvalidSettingError,
     "load_robot"),
    ("DifferentialIK(tasks=None)", lambda r, T: ikt.DifferentialIK(r, None), E.InvalidSettingError, "tasks must be a list"),
    ("DifferentialIK(tasks=one task)", lambda r, T: ikt.DifferentialIK(r, ikt.PostureTask()), E.InvalidSettingError,
     "tasks must be a list"),
    ("DifferentialIK(constraints=one)", lambda r, T: ikt.DifferentialIK(r, [ikt.PostureTask()], ikt.JointLimits()),
     E.InvalidSettingError, "constraints must be a list"),
    ("DifferentialIK(tolerance=-1)", lambda r, T: _ik(r, T, tolerance=-1), E.InvalidSettingError, "tolerance"),
    ("DifferentialIK(tolerance=nan)", lambda r, T: _ik(r, T, tolerance=np.nan), E.InvalidSettingError, "tolerance"),
    ("DifferentialIK(tolerance='a')", lambda r, T: _ik(r, T, tolerance="a"), E.InvalidSettingError, "tolerance"),
    ("DifferentialIK(projection_iterations=True)", lambda r, T: _ik(r, T, projection_iterations=True), E.InvalidSettingError,
     "projection_iterations"),
    ("DifferentialIK(adapt_damping='no')", lambda r, T: _ik(r, T, adapt_damping="no"), E.InvalidSettingError, "adapt_damping"),
    ("ClosedFormIK(None)", lambda r, T: ikt.ClosedFormIK(None, [ikt.PostureTask()]), E.InvalidSettingError, "Robot"),
    ("ClosedFormIK(epsilon=-1)", lambda r, T: ikt.ClosedFormIK(r, [ikt.PostureTask()], epsilon=-1), E.InvalidSettingError,
     "epsilon"),
    ("pseudo_inverse(None)", lambda r, T: ikt.pseudo_inverse(None), E.DimensionError, "J must be numbers"),
    ("pseudo_inverse('abc')", lambda r, T: ikt.pseudo_inverse("abc"), E.DimensionError, "J must be numbers"),
    ("null_space_step(short e)", lambda r, T: ikt.null_space_step(np.eye(2, 3), np.zeros(3), np.zeros(3)), E.DimensionError,
     r"e has shape \(3,\)"),
    ("recursive_priority_step([])", lambda r, T: ikt.recursive_priority_step([]), E.InvalidSettingError, "levels is empty"),
    # global IK
    ("solve_ik(robot=None)", lambda r, T: ikt.solve_ik(None, {"tool0": T}), E.InvalidSettingError, "Robot"),
    ("solve_ik(targets=None)", lambda r, T: ikt.solve_ik(r, None), E.InvalidSettingError, "targets"),
    ("solve_ik(rng='abc')", lambda r, T: ikt.solve_ik(r, {"tool0": T}, rng="abc"), E.InvalidSettingError, "rng"),
    ("solve_ik(rng=-1)", lambda r, T: ikt.solve_ik(r, {"tool0": T}, rng=-1), E.InvalidSettingError, "rng"),
    ("solve_ik(seed='abc')", lambda r, T: ikt.solve_ik(r, {"tool0": T}, seed="abc"), E.DimensionError, "seed"),
    ("solve_ik(settings=None)", lambda r, T: ikt.solve_ik(r, {"tool0": T}, settings=None), E.InvalidSettingError,
     "LMSettings"),
    ("LMSettings(damping=-1)", lambda r, T: LMSettings(damping=-1), E.InvalidSettingError, "LMSettings.damping"),
    ("LMSettings(attempt_iterations=0)", lambda r, T: LMSettings(attempt_iterations=0), E.InvalidSettingError,
     "LMSettings.attempt_iterations"),
    ("LMSettings(increase=0.5)", lambda r, T: LMSettings(increase=0.5), E.InvalidSettingError, "LMSettings.increase"),
    ("LMSettings(restart_spread=2)", lambda r, T: LMSettings(restart_spread=2), E.InvalidSettingError, "restart_spread"),
    ("LMSettings(stall_window=1.5)", lambda r, T: LMSettings(stall_window=1.5), E.InvalidSettingError, "stall_window"),
    ("all_solutions(reference='abc')", lambda r, T: ikt.all_solutions(r, {"tool0": T}, reference="abc"), E.DimensionError,
     "reference"),
    ("solve_many(targets=None)", lambda r, T: ikt.solve_many(r, None, workers=1, progress=False), E.InvalidSettingError,
     "targets must be a list"),
    ("solve_many(targets=5)", lambda r, T: ikt.solve_many(r, 5, workers=1, progress=False), E.InvalidSettingError,
     "targets must be a list"),
    ("solve_many(chunk_size=-1)", lambda r, T: ikt.solve_many(r, [{"tool0": T}] * 3, workers=2, chunk_size=-1, progress=False),
     E.InvalidSettingError, "chunk_size must be an integer >= 1"),
    ("solve_many(chunk_size=0)", lambda r, T: ikt.solve_many(r, [{"tool0": T}] * 3, workers=2, chunk_size=0, progress=False),
     E.InvalidSettingError, "chunk_size"),
    ("solve_many(chunk_size=1.5)", lambda r, T: ikt.solve_many(r, [{"tool0": T}] * 3, workers=2, chunk_size=1.5,
                                                               progress=False), E.InvalidSettingError, "chunk_size"),
    ("solve_many(workers=True)", lambda r, T: ikt.solve_many(r, [{"tool0": T}], workers=True, progress=False),
     E.InvalidSettingError, "workers"),
    ("solve_many(progress='no')", lambda r, T: ikt.solve_many(r, [{"tool0": T}], workers=1, progress="no"),
     E.InvalidSettingError, "progress"),
    ("solve_many(rng='abc')", lambda r, T: ikt.solve_many(r, [{"tool0": T}], workers=1, progress=False, rng="abc"),
     E.InvalidSettingError, "rng"),
    ("solve_many(bogus=1)", lambda r, T: ikt.solve_many(r, [{"tool0": T}], workers=1, progress=False, bogus=1),
     E.InvalidSettingError, "unknown option bogus"),
    ("grid(resolution='a')", lambda r, T: global_ik.grid([0, 0, 0], [1, 1, 1], "a"), E.InvalidSettingError, "resolution"),
    ("grid(resolution=1e-5)", lambda r, T: global_ik.grid([0, 0, 0], [1, 1, 1], 1e-5), E.InvalidSettingError, "coarser"),
    ("random_rotations(-1)", lambda r, T: global_ik.random_rotations(-1), E.InvalidSettingError, "count"),
    # trajectories and paths
    ("Trajectory(q='abc')", lambda r, T: ikt.Trajectory([0.0], "abc", np.zeros((1, 6))), E.DimensionError, "Trajectory q"),
    ("Trajectory(q=nan)", lambda r, T: ikt.Trajectory([0.0], np.full((1, 6), np.nan), np.zeros((1, 6))), E.NonFiniteError,
     "Trajectory q"),
    ("track(poses=None)", lambda r, T: ikt.track(r, r.home, "tool0", None, 0.01), E.InvalidSettingError, "poses"),
    ("track(dt=True)", lambda r, T: ikt.track(r, r.home, "tool0", [T, T], True), E.InvalidSettingError, "dt"),
    ("track(iterations=True)", lambda r, T: ikt.track(r, r.home, "tool0", [T, T], 0.01, iterations=True),
     E.InvalidSettingError, "iterations"),
    ("joint_trajectory(waypoints=None)", lambda r, T: ikt.joint_trajectory(r, None, 1.0, 0.01), E.InvalidSettingError,
     "waypoints"),
    ("time_scale(velocity_limit='a')", lambda r, T: ikt.time_scale(r, [r.home, r.home + 0.1], 0.01, velocity_limit="a"),
     E.DimensionError, "velocity_limit"),
    ("pose_path(None)", lambda r, T: ikt.pose_path(None, 1.0, 0.01), E.InvalidSettingError, "waypoints"),
    ("PosePath(poses='ab')", lambda r, T: ikt.PosePath([0.0, 1.0], "ab"), E.InvalidSettingError, "PosePath poses"),
    # analysis and geometry
    ("manipulability(None)", lambda r, T: analysis.manipulability(None), E.DimensionError, "J must be numbers"),
    ("analyse(rows=[1.5])", lambda r, T: analysis.analyse(r, r.home, "tool0", rows=[1.5]), E.InvalidSettingError, "row"),
    ("fit_capsule(None)", lambda r, T: ikt.collision.fit_capsule(None), E.DimensionError, "fit_capsule points"),
    ("convex_hull(nan)", lambda r, T: ikt.collision.convex_hull(np.full((5, 3), np.nan)), E.InvalidSettingError, "finite"),
    ("CollisionModel.of(None)", lambda r, T: ikt.CollisionModel.of(None), E.InvalidSettingError, "Robot"),
    ("SupportPolygon('abc')", lambda r, T: ikt.SupportPolygon("abc"), E.DimensionError, "support points"),
    ("joint_metric(weights='abc')", lambda r, T: ikt.joint_metric(r, "abc"), E.InvalidSettingError, "dict joint name"),
    ("base_arm_metric(beta='a')", lambda r, T: ikt.base_arm_metric(r, "a"), E.InvalidSettingError, "beta"),
    ("final_configuration(horizon=True)", lambda r, T: ikt.final_configuration(r, r.home, ikt.FrameTask("tool0", T),
                                                                               horizon=True), E.InvalidSettingError, "horizon"),
    ("Trajectory(status of 2 x 2)", lambda r, T: ikt.Trajectory([0.0, 1.0], np.zeros((2, 6)), np.zeros((2, 6)),
                                                                status=[["", ""], ["", ""]]), E.DimensionError, "status"),
    ("solve_many(max_iterations=True)", lambda r, T: ikt.solve_many(r, [{"tool0": T}], max_iterations=True, workers=1,
                                                                    progress=False), E.InvalidSettingError, "max_iterations"),
    ("tzafestas_triangle(side=-1)", lambda r, T: experiments.tzafestas_triangle(side=-1), E.InvalidSettingError, "side"),
    ("iterating_ik(target='abc')", lambda r, T: experiments.iterating_ik(target="abc"), E.DimensionError, "target"),
]


@pytest.mark.parametrize("call, error, message", [c[1:] for c in HOSTILE], ids=[c[0] for c in HOSTILE])
def test_hostile_input_is_refused_with_our_error_naming_the_problem(ur5, call, error, message):
    with pytest.raises(error, match=message):
        call(ur5, ur5.frame_pose(ur5.home, "tool0"))


def test_a_corrupt_srdf_names_the_file(tmp_path):
    srdf = tmp_path / "broken.srdf"
    srdf.write_text("<robot name='ur5'><group_state name='home' group='arm'><joint name='elbow_joint' value='1'/>")
    with pytest.raises(ikt.FileFormatError, match="broken.srdf"):
        ikt.Robot.from_urdf(_ur5_urdf(), srdf=srdf)


@pytest.mark.parametrize("dt", [True, "0.01", None, [0.01], 1j])
def test_step_refuses_non_numeric_dt_and_changes_nothing(ur5, dt):
    ik = _ik(ur5, ur5.frame_pose(ur5.home, "tool0"))
    ik.step(ur5.home, 0.01)
    v_prev, warm = ik.v_prev.copy(), ik._warm.copy()
    with pytest.raises(ikt.InvalidSettingError, match="dt"):
        ik.step(ur5.home, dt)
    assert np.array_equal(ik.v_prev, v_prev) and np.array_equal(ik._warm, warm)


@pytest.mark.parametrize("q", [["a"] * 6, "abcdef", None, np.zeros(6) + 1e-3j, [True] * 6], ids=["strings", "str", "None",
                                                                                                   "complex", "booleans"])
def test_step_refuses_non_real_q_and_changes_nothing(ur5, q):
    ik = _ik(ur5, ur5.frame_pose(ur5.home, "tool0"))
    ik.step(ur5.home, 0.01)
    v_prev, robot_q = ik.v_prev.copy(), ur5.q.copy()
    with pytest.raises(ikt.DimensionError, match="q must be"):
        ik.step(q, 0.01)
    with pytest.raises(ikt.DimensionError, match="v_prev must be"):
        ik.step(ur5.home, 0.01, v_prev=np.zeros(6) + 1j)
    assert np.array_equal(ik.v_prev, v_prev) and np.array_equal(ur5.q, robot_q)


def test_posture_set_target_is_checked_at_once_and_keeps_the_old_target(ur5):
    posture = ikt.PostureTask(ur5.home)
    ik = ikt.DifferentialIK(ur5, [posture])
    before = posture.target.copy()
    with pytest.raises(ikt.NonFiniteError, match="target"):
        posture.set_target([np.nan] * 6)
    with pytest.raises(ikt.DimensionError, match=r"\(6,\)"):
        posture.set_target([0.0] * 5)
    assert np.array_equal(posture.target, before)
    ik.step(ur5.home, 0.01)  # the stack still steps
    q = ur5.home + 0.1
    posture.set_target(q)
    np.testing.assert_array_equal(posture.target, q)


def test_weights_of_shape_one_broadcast_like_mink(ur5):
    T = ur5.frame_pose(ur5.home, "tool0")
    np.testing.assert_array_equal(ikt.FrameTask("tool0", T, weight=[2.0]).bind(ur5).weights, np.full(6, 2.0))
    np.testing.assert_array_equal(ikt.FrameTask("tool0", T, position_weight=[3.0], orientation_weight=0.5).weights,
                                  [3.0, 3.0, 3.0, 0.5, 0.5, 0.5])
    np.testing.assert_array_equal(ikt.PostureTask(weight=[4.0]).bind(ur5).weights, np.full(6, 4.0))
    task = ikt.PositionTask("tool0", T.translation)
    task.set_weight([5.0])
    np.testing.assert_array_equal(task.weights, np.full(3, 5.0))
    with pytest.raises(ikt.DimensionError, match=r"weight has shape \(2,\)"):
        task.set_weight([1.0, 2.0])
    np.testing.assert_array_equal(task.weights, np.full(3, 5.0))  # a refused weight leaves the old one


def test_refused_obstacle_leaves_the_registry_as_it_was(ur5):
    robot = ur5.copy()
    version = robot.obstacles.structure_version
    with pytest.raises(ikt.InvalidSettingError):
        robot.add_obstacle("ball", coal.Sphere(-0.1), pin.SE3.Identity())
    assert "ball" not in robot.obstacles and robot.obstacles.structure_version == version


def test_viewer_refuses_bad_input_before_changing_its_scene(ur5, tmp_path):
    from ik_toolkit.viz import Viewer

    viewer = Viewer(ur5)
    with pytest.raises(ikt.DimensionError, match="support polygon"):
        viewer.show_com(True, support="abc")
    assert viewer._support is None and viewer._com is False  # nothing was kept from the refused call
    with pytest.raises(ikt.InvalidSettingError, match="path"):
        viewer.record(ur5.home, None)
    with pytest.raises(ikt.DimensionError, match="trajectory must be"):
        viewer.record("abc", tmp_path / "a.html")
    with pytest.raises(ikt.NonFiniteError, match="camera target"):
        viewer.set_camera([np.nan] * 3, [1.0, 1.0, 1.0])
    with pytest.raises(ikt.InvalidSettingError, match="targets must be"):
        viewer.show_targets(None)
    with pytest.raises(ikt.InvalidSettingError, match="fps"):
        viewer.follow(ur5.home, fps=-1)
    with pytest.raises(ikt.InvalidSettingError, match="title"):
        viewer.html(ur5.home, title=5)
    with pytest.raises(ikt.InvalidSettingError, match="True or False"):
        viewer.show_collisions("no")
    with pytest.raises(ikt.InvalidSettingError, match="target name"):
        viewer.show_targets({5: pin.SE3.Identity()})
    assert viewer._groups == {"visuals": True, "collisions": False} and viewer._targets == {}
    assert viewer._camera is None and viewer._live is None and not list(tmp_path.iterdir())


@pytest.mark.parametrize("argv, message", [
    (["demo", "reach", "--targets", "-1"], "number of targets must be an integer >= 1"),
    (["demo", "reach", "--targets", "0"], "number of targets"),
    (["demo", "whole_body", "--targets", "-1"], "number of targets"),
    (["ik", "ur5", "tool0", "0.3", "0.2", "0.5", "0", "0", "0", "2"], "norm 1, got 2"),
    (["ik", "ur5", "tool0", "0.3", "0.2", "0.5", "0", "0", "0", "0.5"], "norm 1, got 0.5"),
])
def test_cli_exits_non_zero_on_bad_input(argv, message, capsys):
    assert cli.main(argv, out=lambda *a: None) == 2
    assert message in capsys.readouterr().err


def test_a_refused_joint_velocity_keeps_the_old_one(ur5):
    task = ikt.JointVelocityTask(velocity=0.5)
    ikt.DifferentialIK(ur5, [task])
    with pytest.raises(ikt.DimensionError, match=r"\(6,\)"):
        task.set_velocity([1.0, 2.0])
    np.testing.assert_array_equal(task.feedforward, np.full(6, 0.5))
