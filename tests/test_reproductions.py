"""The sources' experiments (ik_toolkit.experiments) against the figures the sources report."""

import numpy as np
import pinocchio as pin
import pytest

from ik_toolkit import experiments as ex
from ik_toolkit.errors import InvalidSettingError


@pytest.fixture(scope="module")
def arm():
    return ex.tzafestas_arm()


def test_tzafestas_arm_geometry(arm):
    """d1 = a2 = a3 = d4 = 1 m, d5 = a6 = a7 = 0: the wrist centre ignores joints 5-7."""
    assert arm.nq == 7
    q = np.array([0.3, -0.4, 0.5, 0.6, 0.0, 0.0, 0.0])
    p = arm.frame_pose(q, "ee").translation
    np.testing.assert_allclose(arm.frame_pose(q, "link1").translation, [0, 0, 1])  # d1 along the base axis
    for wrist in ([1.0, -2.0, 0.5], [-0.7, 0.3, 2.0]):
        q[4:] = wrist
        np.testing.assert_allclose(arm.frame_pose(q, "ee").translation, p, atol=1e-12)
    # stretched (q = 0): the shoulder-to-wrist distance is a2 + a3 + d4 combined at right angles
    reach = arm.frame_pose(np.zeros(7), "ee").translation - np.array([0, 0, 1.0])
    assert np.linalg.norm(reach) == pytest.approx(np.sqrt(2.0 ** 2 + 1.0))
    for q0 in (np.full(7, 0.2), np.array([0.4, 0.4, 0.4, 0.2, 0.2, 0.2, 0.2])):
        arm.update(q0)
        assert np.linalg.svd(arm.frame_jacobian("ee"), compute_uv=False)[-1] > 0.1  # non-degenerate twists


@pytest.mark.parametrize("direction", ["counterclockwise", "clockwise"])
def test_tzafestas_triangle(arm, direction):
    """Tzafestas et al.: the tip returns to the start within 0.5 mm, 1-2 iterations per 25 ms sample."""
    rep = ex.tzafestas_triangle(direction, robot=arm)
    s = rep.summary
    assert s["samples"] == 241 and np.allclose(np.diff(rep.trajectory.times), 0.025)
    assert s["max_position_error"] <= 5e-4
    assert s["max_orientation_error"] <= 5e-4
    assert s["closing_error"] <= 5e-4
    assert 1 <= rep.trajectory.iterations[1:].min() and s["max_iterations"] <= 2
    assert 1.0 < s["mean_iterations"] < 2.0
    np.testing.assert_allclose(rep.trajectory.q[0], 0.2)
    # the direction: signed area of the traced polygon about +z
    xy = rep.path.positions[:, :2]
    area = 0.5 * np.sum(xy[:-1, 0] * xy[1:, 1] - xy[1:, 0] * xy[:-1, 1])
    assert area == pytest.approx((1 if direction == "counterclockwise" else -1) * np.sqrt(3) / 4 * 0.3 ** 2, rel=1e-9)
    # the actual tip positions trace the same triangle
    tip = ex.frame_positions(arm, rep.trajectory.q, "ee")
    assert np.abs(tip - rep.path.positions).max() <= 5e-4
    # as the paper notes: back at the start point, but in another arm configuration
    assert s["joint_return"] > 1e-3


def test_tzafestas_triangle_direction_is_checked(arm):
    with pytest.raises(InvalidSettingError, match="clockwise"):
        ex.tzafestas_triangle("anticlockwise", robot=arm)


def test_tzafestas_circle(arm):
    """Tzafestas et al.: 0.1 m circle, wrist orientation constant, error ≤ 0.5 mm, back within 0.05 rad."""
    rep = ex.tzafestas_circle(robot=arm)
    s = rep.summary
    centre = np.array([s["centre_x"], s["centre_y"], s["centre_z"]])
    radius = np.linalg.norm(rep.path.positions - centre, axis=1)
    np.testing.assert_allclose(radius, 0.1, atol=1e-12)
    np.testing.assert_allclose(rep.path.positions[:, 2], centre[2], atol=1e-12)  # horizontal
    assert s["samples"] == 121
    assert s["max_position_error"] <= 5e-4 and s["max_orientation_error"] <= 5e-4
    assert s["max_iterations"] <= 2
    np.testing.assert_allclose(rep.trajectory.q[0], [0.4, 0.4, 0.4, 0.2, 0.2, 0.2, 0.2])
    assert s["joint_return"] <= 0.05
    R0 = rep.path.poses[0].rotation
    for qk in rep.trajectory.q:
        assert np.linalg.norm(pin.log3(arm.frame_pose(qk, "ee").rotation.T @ R0)) <= 5e-4
    # without the posture task the redundancy drifts, as the paper's (0.40, 0.38, 0.42, ...)
    free = ex.tzafestas_circle(robot=arm, posture_weight=None)
    assert free.summary["max_position_error"] <= 5e-4
    assert 0.005 < free.summary["joint_return"] <= 0.05
    assert free.summary["joint_return"] > 100 * s["joint_return"]


def test_iterating_ik_does_not_follow_the_line_exactly():
    """Toussaint, slide 30: one linearised step per sample leaves a second-order error."""
    res = ex.iterating_ik()
    s = res.summary
    for T in (1, 2, 5, 10, 100):
        dev = res.deviation(T)
        assert len(dev) == T + 1 and dev[0] == pytest.approx(0.0, abs=1e-12)
        assert dev[1:].min() > 0  # never exactly on y_t
    # second order: ten times more (smaller) steps, about a hundred times less deviation
    assert 50 < s["max_deviation_T10"] / s["max_deviation_T100"] < 200
    assert s["max_deviation_T100"] < 1e-3
    # the feedback (y_t − φ(q_t−1)) keeps errors from accumulating along the way
    assert s["final_error_T100"] <= s["max_deviation_T100"]
    # T = 1 and y* far (2 m): the single linear step misses by most of the distance
    assert s["distance"] == pytest.approx(2.0075, abs=1e-3)
    assert s["final_error_T1"] > 0.5 * s["distance"]
    # iterating the step (Gauss-Newton, slide 32) reaches y*
    assert s["gauss_newton_error"] < 1e-9
    assert 2 <= s["gauss_newton_iterations"] <= 20
    tip = ex.frame_positions(res.robot, res.gauss_newton.q, "ee")
    np.testing.assert_allclose(tip[-1], res.target, atol=1e-9)


def test_dual_arm_coordinated_motion(talos):
    """Chiaverini et al., §5: the absolute frame moves while the relative pose is held (≤ 1e-4 m)."""
    rep = ex.dual_arm_coordinated_motion(robot=ex.talos_arms(talos))
    s = rep.summary
    assert rep.robot.nq == 14 and not rep.robot.has_floating_base
    assert s["relative_position_error"] <= 1e-4
    assert s["relative_orientation_error"] <= 1e-3
    assert s["absolute_position_error"] <= 1e-3 and s["absolute_orientation_error"] <= 1e-3
    assert s["absolute_travel"] == pytest.approx(np.sqrt(0.02))
    assert s["within_limits"]
    # an independent check from the configurations: the hands keep their distance and relative rotation
    left, right = rep.robot.end_effectors["left_hand"], rep.robot.end_effectors["right_hand"]
    L = [rep.robot.frame_pose(q, left) for q in rep.trajectory.q]
    R = [rep.robot.frame_pose(q, right) for q in rep.trajectory.q]
    gap = np.array([np.linalg.norm(r.translation - l.translation) for l, r in zip(L, R)])
    assert np.abs(gap - gap[0]).max() <= 1e-4
    rel0 = L[0].rotation.T @ R[0].rotation
    assert max(np.linalg.norm(pin.log3(rel0.T @ l.rotation.T @ r.rotation)) for l, r in zip(L, R)) <= 1e-3
    # while the midpoint of the hands really travelled (0.1 m up, then 0.1 m forward)
    mid = np.array([0.5 * (l.translation + r.translation) for l, r in zip(L, R)])
    assert np.linalg.norm(mid - mid[0], axis=1).max() == pytest.approx(np.sqrt(0.02), abs=1e-3)
