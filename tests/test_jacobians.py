"""Finite-difference checks of every kinematic map's Jacobian, on UR5, Panda and Talos."""

import numpy as np
import pinocchio as pin
import pytest

import ik_toolkit as ikt
from conftest import fd_jacobian

ROBOTS = {
    "ur5": ("tool0", "wrist_1_link"),
    "panda": ("panda_hand_tcp", "panda_link3"),
    "talos": ("gripper_right_base_link", "gripper_left_base_link"),
}


def random_pose(rng):
    return pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3) * 0.3)


def make_tasks(robot, frame, other, rng):
    unit = lambda: (lambda v: v / np.linalg.norm(v))(rng.normal(size=3))
    tasks = [
        ikt.PositionTask(frame, rng.normal(size=3), offset=rng.normal(size=3) * 0.1),
        ikt.RelativePositionTask(frame, other, rng.normal(size=3), offset=rng.normal(size=3) * 0.1),
        ikt.VectorTask(frame, unit(), unit()),
        ikt.RelativeVectorTask(frame, other, unit(), unit()),
        ikt.AlignmentTask(frame, unit(), unit(), target=0.3),
        ikt.RelativeAlignmentTask(frame, other, unit(), unit(), target=-0.5),
        ikt.CoMTask(rng.normal(size=3)),
        ikt.PostureTask(robot.random_configuration(rng)),
        ikt.PostureTask(robot.random_configuration(rng), include_floating_base=True),
        ikt.JointLimitPenetrationTask(margin=0.4),
        ikt.DualArmAbsoluteTask(frame, other, random_pose(rng)),
        ikt.DualArmRelativeTask(frame, other, random_pose(rng)),
        ikt.FrameTask(frame, random_pose(rng), pose_error="se3"),
        ikt.RelativeFrameTask(frame, other, random_pose(rng), pose_error="se3"),
    ]
    for kind in ("log", "quaternion", "angle_axis", "euler"):
        tasks.append(ikt.FrameTask(frame, random_pose(rng), orientation_error=kind))
        tasks.append(ikt.OrientationTask(frame, random_pose(rng), orientation_error=kind))
        tasks.append(ikt.RelativeFrameTask(frame, other, random_pose(rng), orientation_error=kind))
    return tasks


@pytest.mark.parametrize("name", list(ROBOTS))
def test_every_map_matches_finite_differences(name, request, rng):
    robot = request.getfixturevalue(name)
    frame, other = ROBOTS[name]
    for trial in range(3):
        q = robot.random_configuration(rng)
        for task in make_tasks(robot, frame, other, rng):
            robot.update(q)
            value = task.compute(robot)
            assert value.residual.shape == (task.dim,)
            assert value.jacobian.shape == (task.dim, robot.nv)
            J_fd = fd_jacobian(robot, task, q)
            err = np.abs(value.jacobian - J_fd).max() / max(1.0, np.abs(J_fd).max())
            assert err <= 1e-6, f"{task.name} on {name}: relative Jacobian error {err:.2e}"


@pytest.mark.parametrize("name", list(ROBOTS))
def test_residual_from_placements_only_matches_the_full_evaluation(name, request, rng):
    """Task.residual after Robot.update(q, jacobians=False) (the projection's chord steps) is
    compute().residual after a full update, for every map; the Jacobians come back with the
    next full update."""
    robot = request.getfixturevalue(name)
    frame, other = ROBOTS[name]
    q0, q1 = robot.random_configuration(rng), robot.random_configuration(rng)
    for task in make_tasks(robot, frame, other, rng):
        robot.update(q1)
        full = task.compute(robot)
        robot.update(q0)
        robot.update(q1, jacobians=False)
        assert np.allclose(robot.q, q1)
        assert np.abs(task.residual(robot) - full.residual).max() <= 1e-12, task.name
        robot.update(q1)  # full again: not served from the placements-only cache
        assert np.abs(task.compute(robot).jacobian - full.jacobian).max() <= 1e-12, task.name


def test_residual_vanishes_at_target(panda, rng):
    q = panda.random_configuration(rng)
    T = panda.frame_pose(q, "panda_hand_tcp")
    for kind in ("log", "quaternion", "angle_axis", "euler"):
        task = ikt.FrameTask("panda_hand_tcp", T, orientation_error=kind)
        panda.update(q)
        assert np.abs(task.compute(panda).residual).max() < 1e-12
    task = ikt.FrameTask("panda_hand_tcp", T, pose_error="se3")
    assert np.abs(task.compute(panda).residual).max() < 1e-12


def test_se3_error_summary_matches_the_pose_difference(panda, rng):
    q = panda.random_configuration(rng)
    T = random_pose(rng)
    panda.update(q)
    M = panda.frame_placement(panda.frame_id("panda_hand_tcp"))
    task = ikt.FrameTask("panda_hand_tcp", T, pose_error="se3")
    err = task.errors(panda, task.compute(panda))
    assert err["position"] == pytest.approx(np.linalg.norm(M.translation - T.translation), rel=1e-9)
    assert err["orientation"] == pytest.approx(np.linalg.norm(pin.log3(M.rotation @ T.rotation.T)), rel=1e-9)


def test_continuous_joints_nq_differs_from_nv(tmp_path, rng):
    urdf = tmp_path / "continuous.urdf"
    urdf.write_text(CONTINUOUS_URDF)
    robot = ikt.Robot.from_urdf(urdf)
    assert robot.nq == 5 and robot.nv == 3
    q = robot.random_configuration(rng)
    for task in (ikt.FrameTask("tip", random_pose(rng)), ikt.PostureTask(robot.random_configuration(rng))):
        robot.update(q)
        J = task.compute(robot).jacobian
        assert np.abs(J - fd_jacobian(robot, task, q)).max() < 1e-6


CONTINUOUS_URDF = """<?xml version="1.0"?>
<robot name="continuous">
  <link name="base"/>
  <link name="l1"><inertial><mass value="1"/><origin xyz="0 0 0.25"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="l2"><inertial><mass value="1"/><origin xyz="0 0 0.25"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="l3"><inertial><mass value="0.5"/><origin xyz="0 0 0.1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="tip"/>
  <joint name="j1" type="continuous"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.5"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="10" velocity="2"/></joint>
  <joint name="j3" type="continuous"><parent link="l2"/><child link="l3"/><origin xyz="0 0 0.5"/><axis xyz="1 0 0"/></joint>
  <joint name="tip_joint" type="fixed"><parent link="l3"/><child link="tip"/><origin xyz="0.1 0 0.2"/></joint>
</robot>
"""
