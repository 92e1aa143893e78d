"""Bad input is refused with a message that names the problem, before any state changes."""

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
