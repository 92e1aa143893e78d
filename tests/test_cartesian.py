"""Cartesian paths checked before they run: the first sample that collides or is not reached,
and the tracked motion of a path that passes."""

import numpy as np
import pinocchio as pin
import pytest

import ik_toolkit as ikt
from ik_toolkit.collision import ValidityChecker
from ik_toolkit.planning import check_cartesian_path, scene, straight_line
from ik_toolkit.planning.scenes import configuration


@pytest.fixture(scope="module")
def tabletop():
    sc = scene("tabletop", robot="ur5")
    robot = ikt.load_robot("ur5")
    sc.apply(robot)
    checker = ValidityChecker(robot, margin=0.0)
    q0 = configuration(robot, checker, sc.frame, sc.poses["pick"])
    return sc, robot, checker, q0


def test_a_line_through_the_crate_fails_at_its_first_contact(tabletop):
    sc, robot, checker, q0 = tabletop
    T0 = robot.frame_pose(q0, sc.frame)
    path = straight_line(T0, sc.poses["place"], 2.0, 0.02)
    check = check_cartesian_path(robot, q0, sc.frame, path, checker=checker)
    k = check.first_failure
    assert not check and 0 < k < len(path) - 1 and "crate" in check.reason
    # every motion before it is free on the meshes, the one into sample k is not
    assert checker.check_path(check.trajectory.q[:k])
    assert not checker.check_path(check.trajectory.q[k - 1:k + 1])
    assert check.position_error[k] < 1e-3  # reachable: it is the crate that stops it


def test_an_unreachable_pose_fails_where_the_arm_falls_short(tabletop):
    sc, robot, checker, q0 = tabletop
    T0 = robot.frame_pose(q0, sc.frame)
    far = pin.SE3(T0.rotation, np.array([1.5, 0.3, 0.12]))
    check = check_cartesian_path(robot, q0, sc.frame, straight_line(T0, far, 2.0, 0.02), checker=checker)
    k = check.first_failure
    assert not check and "not reached" in check.reason
    assert check.position_error[k] > 1e-3 and np.all(check.position_error[:k] <= 1e-3)
    reach = np.linalg.norm(check.trajectory.targets[k, :3, 3] - robot.frame_pose(robot.home, "shoulder_link").translation)
    assert reach > 0.8  # beyond what a UR5 (0.85 m) reaches around its shoulder, give or take the wrist


def test_a_free_path_is_what_track_then_runs(tabletop):
    sc, robot, checker, q0 = tabletop
    T0 = robot.frame_pose(q0, sc.frame)
    up = pin.SE3(T0.rotation, T0.translation + np.array([0.0, 0.0, 0.25]))
    path = straight_line(T0, up, 1.5, 0.02)
    check = check_cartesian_path(robot, q0, sc.frame, path, checker=checker, iterations=2)
    assert check and check.first_failure == -1 and check.reason == ""
    ran = ikt.track(robot, q0, sc.frame, path, iterations=2)
    np.testing.assert_allclose(ran.q, check.trajectory.q, atol=1e-12)
    assert checker.check_path(ran.q)
    assert np.max(check.position_error) < 1e-3


def test_bad_input(tabletop):
    sc, robot, checker, q0 = tabletop
    T0 = robot.frame_pose(q0, sc.frame)
    path = straight_line(T0, T0, 1.0, 0.1)
    with pytest.raises(ikt.NonFiniteError):
        check_cartesian_path(robot, np.full(robot.nq, np.nan), sc.frame, path)
    with pytest.raises(ikt.UnknownNameError):
        check_cartesian_path(robot, q0, "tool9", path)
    with pytest.raises(ikt.InvalidSettingError):
        check_cartesian_path(robot, q0, sc.frame, path, position_tolerance=-1.0)
    with pytest.raises(ikt.InvalidSettingError):
        straight_line(T0, T0, 0.0, 0.1)
