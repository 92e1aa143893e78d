"""Manipulability analysis: Mellodge's 3-link planar arm and UR5 singularities."""

import numpy as np
import pytest

import ik_toolkit as ikt
from ik_toolkit import analysis

L = (1.0, 1.5, 0.5)


def planar_arm():
    return ikt.Robot.from_dh([(L[0], 0, 0, 0), (L[1], 0, 0, 0), (L[2], 0, 0, 0)])


def planar_jacobian(theta):
    """The 3-link planar arm's 2x3 position Jacobian, written out by hand."""
    c = np.cumsum(theta)
    J = np.zeros((2, 3))
    for j in range(3):
        J[0, j] = -sum(L[i] * np.sin(c[i]) for i in range(j, 3))
        J[1, j] = sum(L[i] * np.cos(c[i]) for i in range(j, 3))
    return J


def test_planar_jacobian_matches_hand_derivation():
    robot = planar_arm()
    theta = np.radians([45.0, 60.0, -20.0])
    J = analysis.frame_jacobian(robot, theta, "ee", rows=[0, 1])
    assert np.allclose(J, planar_jacobian(theta), atol=1e-12)


def test_ellipse_axes_are_the_singular_values():
    robot = planar_arm()
    theta = np.radians([45.0, 60.0, -20.0])
    res = analysis.analyse(robot, theta, "ee", rows=[0, 1])
    sigma = np.linalg.svd(planar_jacobian(theta), compute_uv=False)
    assert np.allclose(res.ellipsoid.radii, sigma, atol=1e-12)
    assert np.allclose(res.singular_values, sigma, atol=1e-12)
    # The axes are the images of the right singular vectors: J v_i = σ_i u_i.
    _, _, Vt = np.linalg.svd(res.jacobian)
    for i in range(2):
        assert np.allclose(res.jacobian @ Vt[i], sigma[i] * res.ellipsoid.axes[:, i], atol=1e-12)
    assert res.manipulability == pytest.approx(np.prod(sigma), rel=1e-12)
    assert res.condition_number == pytest.approx(sigma[0] / sigma[1], rel=1e-12)


def test_stretched_arm_is_singular():
    robot = planar_arm()
    res = analysis.analyse(robot, np.zeros(3), "ee", rows=[0, 1])
    assert res.singular_values[-1] < 1e-12
    assert res.manipulability < 1e-12
    assert res.condition_number == np.inf
    # Near the singularity the smallest singular value shrinks towards 0.
    s = [analysis.analyse(robot, np.full(3, eps), "ee", rows=[0, 1]).singular_values[-1] for eps in (0.3, 0.1, 0.01)]
    assert s[0] > s[1] > s[2] > 0


def test_ur5_wrist_singularity(ur5):
    q = ur5.home.copy()
    assert analysis.analyse(ur5, q, "tool0").manipulability > 1e-3
    q[4] = 0.0  # wrist 2 at zero aligns wrist 1 and wrist 3 axes
    res = analysis.analyse(ur5, q, "tool0")
    assert res.singular_values[-1] < 1e-9 and res.condition_number == np.inf


def test_bad_rows(ur5):
    with pytest.raises(ikt.InvalidSettingError, match="rows"):
        analysis.frame_jacobian(ur5, ur5.home, "tool0", rows="diagonal")
    with pytest.raises(ikt.UnknownNameError, match="tool0"):
        analysis.frame_jacobian(ur5, ur5.home, "tool_0")
