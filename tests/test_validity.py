"""Configuration, motion and path validity: the real-time geometry against coal distances and
the original meshes, the sampling bound, obstacles followed, bad input."""

import coal
import numpy as np
import pinocchio as pin
import pytest

import ik_toolkit as ikt
from ik_toolkit.collision import ValidityChecker
from ik_toolkit.collision.geometry import mesh_vertices


@pytest.fixture
def panda_box(panda):
    """The session Panda with one box in front of it (removed afterwards)."""
    for name in panda.obstacles.names:
        panda.remove_obstacle(name)
    panda.add_obstacle("box", coal.Box(0.2, 0.2, 0.2), pin.SE3(np.eye(3), np.array([0.45, 0.0, 0.4])))
    yield panda
    for name in panda.obstacles.names:
        panda.remove_obstacle(name)


def test_valid_means_margin_kept_on_hulls_and_free_on_meshes(panda_box, rng):
    checker = ValidityChecker(panda_box, margin=0.005)
    meshes = ValidityChecker(panda_box, margin=0.0)
    outcomes = set()
    for _ in range(150):
        q = panda_box.random_configuration(rng)
        valid = checker.is_valid(q)
        outcomes.add(valid)
        clearance = checker.clearance(q)  # GJK distances, an independent computation
        if abs(clearance - checker.margin) > 1e-6:
            assert valid == (clearance > checker.margin), (clearance, valid)
        if valid:  # the hulls enclose the meshes
            assert meshes.mesh_collision(q) is None
            assert meshes.mesh_clearance(q) >= clearance - 1e-6
    assert outcomes == {True, False}


def test_configurations_inside_the_margin_are_invalid(panda_box):
    """The broad phase keeps the margin: near the box, valid exactly when every GJK distance exceeds it."""
    checker = ValidityChecker(panda_box, margin=0.01)
    q0 = panda_box.home
    q1 = q0.copy()
    q1[1], q1[3] = 1.0, -1.2  # forearm down into the box
    near = 0
    for t in np.linspace(0.0, 1.0, 400):
        q = pin.interpolate(panda_box.model, q0, q1, t)
        clearance = checker.clearance(q)
        if abs(clearance - checker.margin) > 1e-6:
            assert checker.is_valid(q) == (clearance > checker.margin), (t, clearance)
        near += 0.0 < clearance < checker.margin
    assert near >= 3


def test_verdict_names_the_pair_and_the_limit(panda_box):
    checker = ValidityChecker(panda_box)
    q = panda_box.home
    assert checker.check(q) and checker.check(q).reason == ""
    q_box = q.copy()
    q_box[1], q_box[3] = 1.0, -1.2  # forearm down into the box
    verdict = checker.check(q_box)
    assert not verdict and "box" in verdict.pair and "box" in verdict.reason
    high = q.copy()
    high[3] = panda_box.model.upperPositionLimit[3] + 0.1
    verdict = checker.check(high)
    assert not verdict and "outside its limits" in verdict.reason and verdict.pair is None


def test_samples_move_no_mesh_vertex_more_than_the_resolution(panda, rng):
    checker = ValidityChecker(panda, resolution=0.01, angular_resolution=1.0)
    meshes = panda.collision_model
    data = panda.model.createData()

    def vertices(q):
        pin.framesForwardKinematics(panda.model, data, q)
        pin.updateGeometryPlacements(panda.model, data, meshes, meshes.createData())
        out = []
        for obj in meshes.geometryObjects:
            pts = mesh_vertices(obj.geometry)
            if pts is not None:
                M = data.oMi[obj.parentJoint] * obj.placement
                out.append(pts @ M.rotation.T + M.translation)
        return np.vstack(out)

    worst = 0.0
    for _ in range(5):
        q0, q1 = panda.random_configuration(rng), panda.random_configuration(rng)
        n = checker.sample_count(q0, q1)
        previous = vertices(q0)
        for k in range(1, n + 1):
            current = vertices(pin.interpolate(panda.model, q0, q1, k / n))
            worst = max(worst, float(np.max(np.linalg.norm(current - previous, axis=1))))
            previous = current
    assert 0.003 < worst <= 0.01  # bounded by the resolution, and not uselessly small


def test_valid_motions_are_free_at_a_much_finer_sampling(panda_box, rng):
    checker = ValidityChecker(panda_box, margin=0.01)
    reference = ValidityChecker(panda_box, margin=0.0)
    valid_motions = blocked = 0
    while valid_motions < 4 or blocked < 2:
        q0 = panda_box.random_configuration(rng)
        q1 = q0 + rng.uniform(-0.6, 0.6, panda_box.nq)
        panda_box.clip_to_limits(q1)
        if not checker.is_valid(q0):
            continue
        if checker.motion_valid(q0, q1):
            valid_motions += 1
            assert reference.check_path([q0, q1], resolution=1e-3, angular_resolution=0.005)
            fine = np.linspace(0, 1, 400)
            assert min(reference.clearance(pin.interpolate(panda_box.model, q0, q1, t)) for t in fine) > 0
        else:
            blocked += 1


def test_path_check_reports_the_first_sample_in_contact(panda_box):
    checker = ValidityChecker(panda_box)
    q0 = panda_box.home
    q1 = q0.copy()
    q1[1], q1[3] = 1.0, -1.2
    q2 = q0.copy()
    result = checker.check_path([q0, q0, q1, q2])
    assert not result and result.segment == 1 and "box" in result.reason
    assert checker.mesh_collision(result.q) is not None
    # the sample before it is free: the report is the first contact to within one sample
    n = checker.sample_count(q0, q1, 1e-3, 0.01)
    t = np.linalg.norm(result.q - q0) / np.linalg.norm(q1 - q0)
    assert checker.mesh_collision(pin.interpolate(panda_box.model, q0, q1, t - 1.0 / n)) is None
    assert result.samples > 2
    assert checker.check_path([q0, q2])


def test_checker_follows_obstacles_and_leaves_the_robot_alone(panda_box):
    panda_box.update(panda_box.home)
    q_before = panda_box.q.copy()
    checker = ValidityChecker(panda_box)
    q = panda_box.home
    assert checker.is_valid(q)
    hand = panda_box.frame_pose(q, "panda_hand_tcp").translation
    panda_box.update(q_before)
    panda_box.add_obstacle("ball", coal.Sphere(0.03), pin.SE3(np.eye(3), hand))
    assert not checker.is_valid(q) and not checker.check_path([q])
    panda_box.move_obstacle("ball", pin.SE3(np.eye(3), hand + np.array([0.0, 0.0, 0.5])))
    assert checker.is_valid(q) and checker.check_path([q])
    np.testing.assert_array_equal(panda_box.q, q_before)


def test_bad_input_is_refused(panda_box):
    checker = ValidityChecker(panda_box)
    with pytest.raises(ikt.NonFiniteError):
        checker.is_valid(np.full(panda_box.nq, np.nan))
    with pytest.raises(ikt.DimensionError):
        checker.check(np.zeros(3))
    with pytest.raises(ikt.NonFiniteError, match="path\\[1\\]"):
        checker.check_path([panda_box.home, np.full(panda_box.nq, np.inf)])
    for kwargs in ({"margin": -0.01}, {"resolution": 0.0}, {"angular_resolution": np.nan}):
        with pytest.raises(ikt.InvalidSettingError):
            ValidityChecker(panda_box, **kwargs)
    with pytest.raises(ikt.InvalidSettingError):
        checker.check_path([panda_box.home], resolution=-1)
