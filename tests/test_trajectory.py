"""Interpolation, time scaling, CLIK tracking and the Trajectory record."""

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pinocchio as pin
import pytest

import ik_toolkit as ikt
from ik_toolkit.errors import DimensionError, InvalidSettingError, UnknownNameError

UR5_HOME = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])


def _pose(rpy, p):
    return pin.SE3(pin.rpy.rpyToMatrix(np.asarray(rpy, float)), np.asarray(p, float))


# ---------------------------------------------------------------------------- task space
def test_drive_transformation_is_a_line_and_a_fixed_axis_rotation():
    T0, T1 = _pose([0.1, -0.2, 0.3], [0.4, 0.1, 0.5]), _pose([1.0, 0.4, -0.6], [0.1, -0.3, 0.9])
    poses = ikt.interpolate_poses(T0, T1, 11, profile="sine")
    assert len(poses) == 11
    assert poses[0].isApprox(T0, 1e-12) and poses[-1].isApprox(T1, 1e-12)
    axis_angle = pin.log3(T0.rotation.T @ T1.rotation)
    m = ikt.profiles.sine(np.linspace(0, 1, 11))
    for mk, P in zip(m, poses):
        np.testing.assert_allclose(P.translation, T0.translation + mk * (T1.translation - T0.translation), atol=1e-12)
        # rotation about the one axis of R0ᵀR1, by the fraction MP(s) of its angle
        np.testing.assert_allclose(pin.log3(T0.rotation.T @ P.rotation), mk * axis_angle, atol=1e-12)


def test_screw_interpolation_differs_from_the_drive_but_shares_the_ends():
    T0, T1 = _pose([0, 0, 0], [0, 0, 0]), _pose([0, 0, 1.5], [1.0, 0, 0])
    drive = ikt.interpolate_poses(T0, T1, 5, profile="linear")
    screw = ikt.interpolate_poses(T0, T1, 5, profile="linear", method="screw")
    assert screw[-1].isApprox(T1, 1e-12)
    # same orientations, but the screw's origin leaves the straight line (a helix about z)
    for a, b in zip(drive, screw):
        np.testing.assert_allclose(a.rotation, b.rotation, atol=1e-12)
    assert abs(screw[2].translation[1]) > 0.1
    assert drive[2].translation[1] == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(InvalidSettingError, match="drive, screw"):
        ikt.interpolate_poses(T0, T1, 5, method="slerp")


def test_interpolation_at_given_times():
    T0, T1 = _pose([0, 0, 0], [0, 0, 0]), _pose([0, 0, 0], [2.0, 0, 0])
    poses = ikt.interpolate_poses(T0, T1, [1.0, 1.5, 3.0], profile="linear")
    np.testing.assert_allclose([P.translation[0] for P in poses], [0.0, 0.5, 2.0])
    with pytest.raises(InvalidSettingError, match="strictly increasing"):
        ikt.interpolate_poses(T0, T1, [0.0, 0.5, 0.5, 1.0])
    with pytest.raises(InvalidSettingError, match="at least 2"):
        ikt.interpolate_poses(T0, T1, 1)
    with pytest.raises(DimensionError):
        ikt.interpolate_poses(T0, T1, [])


def test_pose_path_through_waypoints():
    W = [_pose([0, 0, 0], [0, 0, 0]), _pose([0, 0, 0.5], [0.3, 0, 0]), _pose([0.2, 0, 0.5], [0.3, 0.2, 0.1])]
    path = ikt.pose_path(W, [1.0, 0.55], dt=0.1)
    assert path.times[-1] == pytest.approx(1.55)
    assert np.diff(path.times).max() <= 0.1 + 1e-12
    k = int(np.argmin(np.abs(path.times - 1.0)))
    assert path.times[k] == pytest.approx(1.0)  # every waypoint is a sample
    assert path.poses[k].isApprox(W[1], 1e-12) and path.poses[-1].isApprox(W[2], 1e-12)
    # the second segment (0.55 s) gets 6 steps of 0.0917 s; it leaves W1 along MP_sin(1/6)
    assert np.diff(path.times)[-1] == pytest.approx(0.55 / 6)
    step = np.linalg.norm(path.positions[k + 1] - path.positions[k])
    assert step == pytest.approx(0.5 * (1 - np.cos(np.pi / 6)) * np.linalg.norm(W[2].translation - W[1].translation))
    assert path.matrices.shape == (len(path), 4, 4)
    with pytest.raises(InvalidSettingError, match="at least 2 waypoints"):
        ikt.pose_path(W[:1], 1.0, 0.1)
    with pytest.raises(DimensionError, match="segments"):
        ikt.pose_path(W, [1.0, 1.0, 1.0], 0.1)
    with pytest.raises(InvalidSettingError, match="> 0 s"):
        ikt.pose_path(W, [1.0, -1.0], 0.1)


# ---------------------------------------------------------------------------- joint space
def test_interpolate_joints_between_configurations(ur5, talos, rng):
    q1 = ur5.random_configuration(rng)
    Q = ikt.interpolate_joints(ur5, UR5_HOME, q1, 5, profile="sine")
    assert Q.shape == (5, 6)
    np.testing.assert_allclose(Q[0], UR5_HOME)
    np.testing.assert_allclose(Q[-1], q1, atol=1e-12)
    np.testing.assert_allclose(Q[2], 0.5 * (UR5_HOME + q1), atol=1e-12)  # MP_sin(½) = ½
    # on a free-flyer robot the base quaternion stays unit and the ends are exact
    qa, qb = talos.home, talos.random_configuration(rng)
    Q = ikt.interpolate_joints(talos, qa, qb, [0.0, 0.2, 1.0])
    np.testing.assert_allclose(np.linalg.norm(Q[:, 3:7], axis=1), 1.0, atol=1e-12)
    assert np.linalg.norm(talos.difference(Q[-1], qb)) < 1e-9


def test_interpolate_joints_optimises_the_final_configuration(panda, rng):
    """Toussaint, slide 44: q_T = argmin ‖q − q0‖²_{W/T} + ‖y_T − φ(q)‖²_C, then a profile."""
    q0 = panda.home
    q_other = panda.random_configuration(rng, margin=0.2)
    frame = "panda_hand_tcp"
    target = panda.frame_pose(q_other, frame)
    task = ikt.FrameTask(frame, target)
    Q = ikt.interpolate_joints(panda, q0, task, 21, profile="quintic")
    reached = panda.frame_pose(Q[-1], frame)
    assert np.linalg.norm(reached.translation - target.translation) < 1e-6
    assert np.linalg.norm(pin.log3(reached.rotation.T @ target.rotation)) < 1e-6
    assert panda.within_limits(Q[-1], 1e-9)
    # the metric W/T: with a heavy joint weight, a longer horizon lets q_T get closer to y_T
    err = {}
    for T in (1, 100):
        qT = ikt.final_configuration(panda, q0, task, horizon=T, joint_weight=1.0)
        err[T] = np.linalg.norm(panda.frame_pose(qT, frame).translation - target.translation)
    assert err[100] < 0.2 * err[1]
    assert task.gain is None and task.feedforward is None  # the task is left as it was
    with pytest.raises(InvalidSettingError, match="only apply when target is a Task"):
        ikt.interpolate_joints(panda, q0, q_other, 5, joint_weight=1.0)


def test_time_scaling_respects_velocity_and_acceleration_limits(ur5, rng):
    waypoints = [UR5_HOME, ur5.random_configuration(rng, margin=0.1), ur5.random_configuration(rng, margin=0.1)]
    vmax = np.array([1.0, 1.0, 1.5, 2.0, 2.0, 2.0])
    amax = 4.0
    dt = 0.005
    for profile in (None, "sine", "quintic"):
        traj = ikt.time_scale(ur5, waypoints, dt, velocity_limit=vmax, acceleration_limit=amax, profile=profile)
        ratio = np.abs(traj.v) / vmax
        assert ratio.max() <= 1.0 + 1e-9
        accel = np.abs(np.diff(traj.v, axis=0)) / np.diff(traj.times)[:, None]
        assert accel.max() <= amax * (1 + 1e-9)
        # time optimal for its shape: some joint reaches one of its bounds
        assert max(ratio.max(), accel.max() / amax) > 0.97
        for w in waypoints:  # passes through every waypoint, at rest
            k = int(np.argmin(np.linalg.norm(traj.q - w, axis=1)))
            assert np.linalg.norm(traj.q[k] - w) < 1e-12
            assert np.abs(traj.v[k]).max() < 1e-12
    fastest = ikt.segment_durations(ur5, waypoints, vmax, amax)[0]
    sine = ikt.segment_durations(ur5, waypoints, vmax, amax, "sine")[0]
    assert np.all(fastest < sine)


def test_time_scaling_velocity_only_and_bad_input(ur5):
    q1 = UR5_HOME + np.array([0.5, 0, 0, 0, 0, -1.0])
    durations, _ = ikt.segment_durations(ur5, [UR5_HOME, q1], velocity_limit=0.5, profile="linear")
    assert durations[0] == pytest.approx(2.0)  # 1 rad at 0.5 rad/s
    traj = ikt.joint_trajectory(ur5, [UR5_HOME, q1], durations, 0.1, profile="linear")
    np.testing.assert_allclose(traj.v[1:-1, 5], -0.5)
    with pytest.raises(InvalidSettingError, match="acceleration limits"):
        ikt.time_scale(ur5, [UR5_HOME, q1], 0.01)
    with pytest.raises(InvalidSettingError, match="infinite acceleration"):
        ikt.time_scale(ur5, [UR5_HOME, q1], 0.01, acceleration_limit=1.0, profile="linear")
    with pytest.raises(InvalidSettingError, match="are equal"):
        ikt.time_scale(ur5, [UR5_HOME, UR5_HOME], 0.01, acceleration_limit=1.0)
    with pytest.raises(InvalidSettingError, match="at least 2 waypoints"):
        ikt.time_scale(ur5, [], 0.01, acceleration_limit=1.0)
    with pytest.raises(DimensionError):
        ikt.time_scale(ur5, [UR5_HOME, q1[:5]], 0.01, acceleration_limit=1.0)


# ---------------------------------------------------------------------------- tracking
def _line(robot, q0, frame, offset, n, dt):
    T0 = robot.frame_pose(q0, frame)
    T1 = pin.SE3(pin.exp3(np.array([0.0, 0.0, 0.3])) @ T0.rotation, T0.translation + np.asarray(offset))
    return ikt.pose_path([T0, T1], (n - 1) * dt, dt, profile="sine")


def test_clik_feedforward_removes_the_lag(ur5):
    """Chiaverini et al., eq. 5: with K < 1/dt, the feed-forward ẋ_d is what keeps the error small."""
    path = _line(ur5, UR5_HOME, "tool0", [0.1, 0.1, -0.1], 101, 0.01)
    with_ff = ikt.track(ur5, UR5_HOME, "tool0", path, gain=20.0)
    without = ikt.track(ur5, UR5_HOME, "tool0", path, gain=20.0, feedforward=False)
    e_ff, e_no = with_ff.error("position").max(), without.error("position").max()
    assert e_ff < 1e-3
    # without it the error obeys e_k+1 = (1 − K dt) e_k + Δ_k: it lags by speed / K,
    # at the peak speed (π/2)·|Δp|/(1 s) of the sine profile about 13.6 mm
    lag = np.pi / 2 * np.sqrt(3) * 0.1 / 20.0
    assert e_no == pytest.approx(lag, rel=0.05)
    assert e_no > 10 * e_ff
    assert with_ff.iterations[1:].max() == 1


def test_clik_feedback_decays_at_the_gain(ur5):
    """A hold target 1 cm away: the error shrinks by (1 − K dt) per step (first order)."""
    T = ur5.frame_pose(UR5_HOME, "tool0")
    target = pin.SE3(T.rotation, T.translation + np.array([0.01, 0.0, 0.0]))
    K, dt, n = 10.0, 0.01, 30
    traj = ikt.track(ur5, UR5_HOME, "tool0", [target] * n, dt, gain=K)
    e = traj.error("position")
    assert e[0] == pytest.approx(0.01)
    expected = 0.01 * (1 - K * dt) ** np.arange(n)
    np.testing.assert_allclose(e, expected, rtol=0.02)


def test_corrective_iterations_reach_the_tolerance(ur5):
    path = _line(ur5, UR5_HOME, "tool0", [0.2, -0.2, 0.1], 21, 0.05)  # big steps: ~2 cm per sample
    one = ikt.track(ur5, UR5_HOME, "tool0", path)
    many = ikt.track(ur5, UR5_HOME, "tool0", path, iterations=5, tolerance=1e-8)
    assert one.error("position")[1:].max() > 1e-6
    r = np.hypot(many.error("position"), many.error("orientation"))
    assert r[1:].max() <= 1e-8
    assert many.iterations[0] == 0 and 2 <= many.iterations[1:].max() <= 5
    assert set(many.status[1:]) == {"ok"}
    np.testing.assert_allclose(many.targets[-1], path.poses[-1].homogeneous)
    # v is the net velocity over each sample: integrating it replays the configurations
    for k in range(len(many) - 1):
        q_next = ur5.integrate(many.q[k], many.v[k] * (many.times[k + 1] - many.times[k]))
        np.testing.assert_allclose(q_next, many.q[k + 1], atol=1e-12)
    np.testing.assert_array_equal(many.v[-1], 0.0)


def test_track_through_a_user_stack(panda):
    q0 = panda.home
    frame = "panda_hand_tcp"
    task = ikt.PositionTask(frame, gain=50.0)
    posture = ikt.PostureTask(q0, weight=1e-6)
    ik = ikt.DifferentialIK(panda, [task, posture], [ikt.JointLimits(), ikt.VelocityLimits()])
    p0 = panda.frame_pose(q0, frame).translation
    circle = [pin.SE3(np.eye(3), p0 + 0.05 * np.array([np.cos(a) - 1, np.sin(a), 0])) for a in np.linspace(0, 2 * np.pi, 201)]
    traj = ikt.track(ik, q0, frame, circle, 0.01)
    assert set(traj.errors) == {task.name, posture.name}
    assert traj.error("norm").max() < 2e-4
    assert traj.info["task"] == task.name
    assert task.gain == 50.0 and task.feedforward is None  # restored
    assert np.all(np.abs(traj.v) <= panda.velocity_limit + 1e-9)  # one step per sample: within the limits
    with pytest.raises(InvalidSettingError, match="configure the stack"):
        ikt.track(ik, q0, frame, circle, 0.01, gain=1.0)


def test_trajectory_save_load_and_plot(ur5, tmp_path):
    path = _line(ur5, UR5_HOME, "tool0", [0.05, 0, 0], 11, 0.02)
    traj = ikt.track(ur5, UR5_HOME, "tool0", path, posture_weight=1e-6, iterations=2, tolerance=1e-9)
    file = traj.save(tmp_path / "run")
    assert file.suffix == ".npz"
    back = ikt.Trajectory.load(file)
    np.testing.assert_array_equal(back.times, traj.times)
    np.testing.assert_array_equal(back.q, traj.q)
    np.testing.assert_array_equal(back.v, traj.v)
    np.testing.assert_array_equal(back.iterations, traj.iterations)
    np.testing.assert_array_equal(back.status, traj.status)
    np.testing.assert_array_equal(back.targets, traj.targets)
    assert back.info == traj.info
    assert set(back.errors) == set(traj.errors)
    for t in traj.errors:
        for m in traj.errors[t]:
            np.testing.assert_array_equal(back.errors[t][m], traj.errors[t][m])
    fig = back.plot()
    axes = fig.get_axes()
    assert len(axes) == 3
    assert len(axes[0].get_lines()) == 3  # frame position, frame orientation, posture norm
    assert len(axes[1].get_lines()) == ur5.nq
    assert axes[1].get_lines()[0].get_label() == "shoulder_pan_joint"
    np.testing.assert_allclose(axes[1].get_lines()[0].get_ydata(), traj.q[:, 0])
    # a time-scaled trajectory has no errors: two panels
    scaled = ikt.time_scale(ur5, [UR5_HOME, traj.q[-1]], 0.01, acceleration_limit=2.0)
    assert len(scaled.plot().get_axes()) == 2
    import matplotlib.pyplot as plt

    plt.close("all")


def test_track_bad_input(ur5):
    T = ur5.frame_pose(UR5_HOME, "tool0")
    with pytest.raises(UnknownNameError, match="closest: tool0"):
        ikt.track(ur5, UR5_HOME, "tool9", [T, T], 0.01)  # ("tool" is the UR5's role for tool0: a frame name)
    with pytest.raises(InvalidSettingError, match="empty path"):
        ikt.track(ur5, UR5_HOME, "tool0", [], 0.01)
    with pytest.raises(InvalidSettingError, match="strictly increasing"):
        ikt.track(ur5, UR5_HOME, "tool0", [T, T, T], [0.0, 0.02, 0.01])
    with pytest.raises(DimensionError, match="2 times for 3 poses"):
        ikt.track(ur5, UR5_HOME, "tool0", [T, T, T], [0.0, 0.02])
    with pytest.raises(InvalidSettingError, match="dt"):
        ikt.track(ur5, UR5_HOME, "tool0", [T, T], -0.01)
    with pytest.raises(InvalidSettingError, match="iterations"):
        ikt.track(ur5, UR5_HOME, "tool0", [T, T], 0.01, iterations=0)
    with pytest.raises(DimensionError, match="q0"):
        ikt.track(ur5, UR5_HOME[:5], "tool0", [T, T], 0.01)
    with pytest.raises(DimensionError, match="pose 1"):
        ikt.track(ur5, UR5_HOME, "tool0", [T, "pose"], 0.01)
    ik = ikt.DifferentialIK(ur5, [ikt.FrameTask("tool0", T)])
    with pytest.raises(InvalidSettingError, match="no task of the stack track frame 'wrist_1_link'"):
        ikt.track(ik, UR5_HOME, "wrist_1_link", [T, T], 0.01)
    with pytest.raises(InvalidSettingError, match="not in the DifferentialIK stack"):
        ikt.track(ik, UR5_HOME, ikt.FrameTask("tool0"), [T, T], 0.01)
    path = ikt.pose_path([T, T], 0.1, 0.01)
    with pytest.raises(InvalidSettingError, match="own times"):
        ikt.track(ur5, UR5_HOME, "tool0", path, 0.01)
    with pytest.raises(InvalidSettingError, match="no errors recorded"):
        ikt.track(ur5, UR5_HOME, "tool0", path).error("position", task="nope")
