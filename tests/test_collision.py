"""Collision avoidance: coal conventions, simplified geometry, distance Jacobians, the
velocity damper on Panda and Talos (checked on the ORIGINAL meshes; the runs that must never
penetrate on both paths: the compiled core's rows and the Python reference), the penetration task,
obstacles and bad input."""

import coal
import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial import ConvexHull

import ik_toolkit as ikt
from conftest import fd_jacobian
from ik_toolkit.collision import CollisionModel, convex_hull, fit_capsule
from ik_toolkit.collision.geometry import mesh_vertices


def se3(xyz, rpy=(0.0, 0.0, 0.0)):
    return pin.SE3(pin.rpy.rpyToMatrix(*rpy), np.asarray(xyz, dtype=float))


def tf(M):
    return coal.Transform3s(M.rotation, M.translation)


@pytest.fixture
def panda_world(panda):
    """The session Panda with a clean obstacle registry before and after the test."""
    for name in panda.obstacles.names:
        panda.remove_obstacle(name)
    yield panda
    for name in panda.obstacles.names:
        panda.remove_obstacle(name)


def fd_distance_jacobian(robot, model, q, pair_index, h=1e-6):
    """Central differences of the signed distance of the given pairs (by pair index)."""
    J = np.zeros((len(pair_index), robot.nv))
    for i in range(robot.nv):
        dq = np.zeros(robot.nv)
        dq[i] = h
        values = []
        for sign in (1, -1):
            robot.update(robot.integrate(q, sign * dq))
            every = model.distances(robot)
            by_pair = dict(zip(every.pair_index.tolist(), every.distance))
            values.append(np.array([by_pair[k] for k in pair_index]))
        J[:, i] = (values[0] - values[1]) / (2 * h)
    robot.update(q)
    return J


def mesh_touch_check(robot):
    """q -> does any SRDF-enabled pair of the ORIGINAL meshes touch? (own Pinocchio data)"""
    meshes = robot.collision_model
    data, geometry_data = robot.model.createData(), meshes.createData()
    return lambda q: bool(pin.computeCollisions(robot.model, data, meshes, geometry_data, q, True))


# ---------------------------------------------------------------- coal conventions
def test_coal_signed_distance_and_normal_conventions():
    """d = n·(p2 − p1) is signed (< 0 in penetration), n points from object 1 to object 2."""
    small, big = coal.Sphere(0.1), coal.Sphere(0.2)
    for gap in (0.2, -0.05, -0.25):  # apart, shallow and deep penetration
        res = coal.DistanceResult()
        d = coal.distance(small, tf(se3([0, 0, 0])), big, tf(se3([0.3 + gap, 0, 0])), coal.DistanceRequest(), res)
        assert d == pytest.approx(gap, abs=1e-9)
        np.testing.assert_allclose(res.normal, [1, 0, 0], atol=1e-9)
        np.testing.assert_allclose(res.getNearestPoint2(), res.getNearestPoint1() + d * res.normal, atol=1e-9)
        np.testing.assert_allclose(res.getNearestPoint1(), [0.1, 0, 0], atol=1e-9)  # on sphere 1's surface
    # box below a sphere, penetrating by 5 cm: the normal still points from the box to the sphere
    res = coal.DistanceResult()
    d = coal.distance(coal.Box(0.2, 0.2, 0.2), tf(se3([0, 0, 0])), small, tf(se3([0, 0, 0.15])), coal.DistanceRequest(), res)
    assert d == pytest.approx(-0.05, abs=1e-9)
    np.testing.assert_allclose(res.normal, [0, 0, 1], atol=1e-9)


def test_pair_distances_follow_the_conventions(panda_world):
    robot = panda_world
    q = robot.home
    hand = robot.frame_pose(q, "panda_hand")
    for offset in (0.15, 0.03):  # apart, then overlapping the hand's hull
        centre = hand.translation + np.array([0.0, 0.0, offset])
        if "ball" in robot.obstacles:
            robot.move_obstacle("ball", se3(centre))
        else:
            robot.add_obstacle("ball", coal.Sphere(0.05), se3(centre))
        near = ikt.CollisionModel.of(robot).distances(robot, q, pairs="environment")
        k = int(np.argmin(near.distance))
        d, pa, pb, n = near.distance[k], near.point_a[k], near.point_b[k], near.normal[k]
        assert near.name_b[k] == "ball" and near.environment[k]
        np.testing.assert_allclose(pb, pa + d * n, atol=1e-9)
        # n points from the robot body towards the obstacle: p_b is the sphere's point facing a, apart or not
        np.testing.assert_allclose(pb, centre - 0.05 * n, atol=1e-7)
        if offset < 0.05:
            assert d < 0
        # an independent coal call on the same shapes agrees
        obj = ikt.CollisionModel.of(robot).geometry_model.geometryObjects[ikt.CollisionModel.of(robot).geometry_model.getGeometryId(near.name_a[k])]
        placement = robot.data.oMi[obj.parentJoint] * obj.placement
        ref = coal.distance(obj.geometry, tf(placement), coal.Sphere(0.05), tf(se3(centre)), coal.DistanceRequest(), coal.DistanceResult())
        assert d == pytest.approx(ref, abs=1e-6)


# ---------------------------------------------------------------- simplified geometry
def joint_frame_vertices(obj):
    """Vertices of a mesh or box object in its parent joint's frame (None for curved shapes)."""
    geometry = obj.geometry
    if isinstance(geometry, coal.Box):
        pts = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * geometry.halfSide
    else:
        pts = mesh_vertices(geometry)
    return None if pts is None else pts @ obj.placement.rotation.T + obj.placement.translation


@pytest.mark.parametrize("name", ["ur5", "panda", "talos"])
def test_convex_hulls_enclose_and_match_the_meshes(request, name):
    """Each hull contains every vertex of the meshes (and boxes) it replaces and has the
    volume of scipy's hull of those vertices: enclosing and tight."""
    robot = request.getfixturevalue(name)
    simplified, members = ikt.CollisionModel.of(robot).robot_geometry, ikt.CollisionModel.of(robot).members
    originals = robot.collision_model.geometryObjects
    checked = 0
    for hull, group in zip(simplified.geometryObjects, members):
        assert all(originals[i].parentJoint == hull.parentJoint for i in group)
        vertices = [joint_frame_vertices(originals[i]) for i in group]
        if any(v is None for v in vertices) or not isinstance(hull.geometry, coal.ConvexBase):
            continue  # a kept primitive (cylinder)
        vertices = np.vstack(vertices)
        points = joint_frame_vertices(hull)
        facets = ConvexHull(points).equations  # a·x + b ≤ 0 inside
        assert (vertices @ facets[:, :3].T + facets[:, 3]).max() < 1e-9
        assert ConvexHull(points).volume == pytest.approx(ConvexHull(vertices).volume, rel=1e-9)
        checked += 1
    assert checked >= 7


def test_capsules_enclose_the_meshes(panda):
    for obj in panda.collision_model.geometryObjects:
        vertices = mesh_vertices(obj.geometry)
        if vertices is None:
            continue
        capsule, offset = fit_capsule(vertices)
        local = (vertices - offset.translation) @ offset.rotation
        axial = np.clip(local[:, 2], -capsule.halfLength, capsule.halfLength)
        radial = np.linalg.norm(local - np.column_stack((np.zeros((len(local), 2)), axial)), axis=1)
        assert radial.max() <= capsule.radius + 1e-12
        # not grossly oversized: the capsule is within 3x the hull's volume
        volume = np.pi * capsule.radius**2 * 2 * capsule.halfLength + 4 / 3 * np.pi * capsule.radius**3
        assert volume < 3.0 * ConvexHull(vertices).volume


def test_self_pairs_are_the_srdf_enabled_pairs(panda, talos):
    """The pairs of ikt.CollisionModel.of(robot) are those of robot.collision_model (SRDF-disabled ones
    removed) mapped onto the per-link simplified objects."""
    for robot, count in ((panda, 20), (talos, 887)):
        model = ikt.CollisionModel.of(robot)
        owner = {i: k for k, group in enumerate(model.members) for i in group}
        names = [o.name for o in model.robot_geometry.geometryObjects]
        expected = {tuple(sorted((names[owner[p.first]], names[owner[p.second]]))) for p in robot.collision_model.collisionPairs}
        got = [tuple(sorted(p)) for p in model.pair_names[: model.n_self_pairs]]
        assert set(got) == expected and len(got) == model.n_self_pairs == count
    assert ikt.CollisionModel.of(panda).members[9] == [9, 10, 11, 12]  # the four boxes of the left finger: one hull
    names = ikt.CollisionModel.of(panda).pair_names
    assert ("panda_link0_0", "panda_link1_0") not in names  # "Adjacent" in the SRDF
    assert ("panda_link1_0", "panda_link7_0") in names


# ---------------------------------------------------------------- distance Jacobian
def test_distance_jacobian_matches_finite_differences_on_panda(panda_world, rng):
    robot = panda_world
    robot.add_obstacle("ball", coal.Sphere(0.1), se3([0.4, 0.1, 0.5]))
    robot.add_obstacle("box", coal.Box(0.2, 0.1, 0.3), se3([0.3, -0.3, 0.4], (0.3, 0.2, 0.1)))
    robot.add_obstacle("pole", coal.Capsule(0.04, 0.6), se3([-0.3, 0.3, 0.4], (0.4, 0.0, 0.0)))
    robot.add_obstacle("can", coal.Cylinder(0.05, 0.2), se3([0.5, 0.4, 0.2]))
    robot.add_obstacle("rock", convex_hull(rng.normal(size=(40, 3)) * 0.06), se3([0.2, 0.5, 0.6]))
    checked, penetrating = 0, 0
    for _ in range(6):
        q = robot.random_configuration(rng, margin=0.05)
        robot.update(q)
        near = ikt.CollisionModel.of(robot).compute(robot, "both", 0.3)
        J_fd = fd_distance_jacobian(robot, ikt.CollisionModel.of(robot), q, near.pair_index.tolist())
        # GJK ends exactly on polytopes, spheres and capsules (points, segments + radius); on a
        # cylinder's curved side it stops at the distance tolerance, leaving the witness points
        # (hence J) accurate to ~1e-5 only.
        curved = np.array([b == "can" for b in near.name_b])
        np.testing.assert_allclose(near.jacobian[~curved], J_fd[~curved], atol=1e-6)
        np.testing.assert_allclose(near.jacobian[curved], J_fd[curved], atol=2e-4)
        checked += len(near)
        penetrating += int(np.sum(near.distance < 0))
    assert checked > 50 and penetrating > 0


def test_distance_jacobian_with_capsules_and_on_talos(panda_world, talos, rng):
    capsules = CollisionModel(panda_world.model, panda_world.collision_model, "capsule")
    q = panda_world.random_configuration(rng, margin=0.05)
    panda_world.update(q)
    near = capsules.compute(panda_world, "self", 0.2)
    assert len(near) > 3
    np.testing.assert_allclose(near.jacobian, fd_distance_jacobian(panda_world, capsules, q, near.pair_index.tolist()), atol=1e-6)
    # Talos: floating base and both arms; hull faces can switch within ±h, hence the looser bound
    q = talos.random_configuration(rng, margin=0.1)
    talos.update(q)
    near = ikt.CollisionModel.of(talos).compute(talos, "self", 0.05)
    assert len(near) > 5
    J_fd = fd_distance_jacobian(talos, ikt.CollisionModel.of(talos), q, near.pair_index.tolist())
    assert np.max(np.abs(near.jacobian - J_fd)) < 1e-4


# ---------------------------------------------------------------- pair filtering
def test_motion_bounds_never_miss_a_pair(panda_world, talos, rng):
    """Along a random walk with a moving obstacle, the pairs reported within the activation
    distance are exactly those an exhaustive computation finds there."""
    for robot in (panda_world, talos):
        robot.add_obstacle("ball", coal.Sphere(0.1), se3([0.4, 0.1, 0.5]))
        exhaustive = CollisionModel(robot.model, robot.collision_model, robot.collision_geometry)
        q = robot.home
        for k in range(60):
            if k % 20 == 0:
                v = rng.normal(size=robot.nv) * 0.8
            q = robot.integrate(q, v * 0.01)
            robot.move_obstacle("ball", se3([0.4, 0.1 + 0.3 * np.sin(0.05 * k), 0.5], (0.0, 0.0, 0.02 * k)))
            robot.update(q)
            near = ikt.CollisionModel.of(robot).compute(robot, "both", 0.05)
            every = exhaustive.compute(robot, "both", np.inf)
            expected = every.pair_index[every.distance < 0.05 - 1e-9]
            assert set(expected.tolist()) <= set(near.pair_index.tolist())
            assert np.all(near.distance < 0.05)
        robot.remove_obstacle("ball")


def test_far_pairs_cost_no_narrow_phase(panda_world, monkeypatch):
    robot = panda_world
    robot.add_obstacle("far", coal.Box(0.5, 0.5, 0.5), se3([10.0, 0.0, 0.0]))
    robot.update(robot.home)
    ikt.CollisionModel.of(robot).compute(robot, "both", 0.05)
    narrow = []
    original = pin.computeDistance
    monkeypatch.setattr(pin, "computeDistance", lambda gm, gd, k: narrow.append(k) or original(gm, gd, k))
    q = robot.integrate(robot.home, np.full(robot.nv, 1e-3))
    robot.update(q)
    near = ikt.CollisionModel.of(robot).compute(robot, "both", 0.05)
    assert len(near) == 0 and narrow == []  # every pair of the home posture is > 0.13 m apart
    robot.move_obstacle("far", se3([0.3, 0.0, 0.75]))  # right above the hand: its pairs come back
    near = ikt.CollisionModel.of(robot).compute(robot, "both", 0.05)
    assert "far" in near.name_b and 0 < len(narrow) < len(ikt.CollisionModel.of(robot).pair_names) / 2


# ---------------------------------------------------------------- the constraint
def _panda_reach(robot, target_xyz, avoid: bool, steps=400):
    q = robot.home
    hand = robot.frame_pose(q, "panda_hand_tcp")
    task = ikt.FrameTask("panda_hand_tcp", target=pin.SE3(hand.rotation, target_xyz))
    constraints = [ikt.JointLimits(), ikt.VelocityLimits()]
    if avoid:
        constraints.append(ikt.CollisionAvoidance(safety_distance=0.01, influence_distance=0.05, pairs="both"))
    ik = ikt.DifferentialIK(robot, [task, ikt.PostureTask(robot.home, weight=1e-6)], constraints)
    for _ in range(steps):
        step = ik.step(q, 0.01)
        assert np.all(np.isfinite(step.v))
        q = step.q
        yield q, step


def test_panda_gets_around_a_sphere_without_touching_it_with_its_meshes(panda_world, both_paths):
    robot = panda_world
    start = robot.frame_pose(robot.home, "panda_hand_tcp").translation
    target = start + np.array([0.1, 0.4, -0.1])
    centre = (start + target) / 2 + np.array([0.0, 0.0, 0.02])  # on the straight path
    robot.add_obstacle("ball", coal.Sphere(0.08), se3(centre))
    # the original meshes, independent of ik_toolkit.collision: mesh-vs-sphere collision checks
    meshes = pin.GeometryModel(robot.collision_model)
    ball = meshes.addGeometryObject(pin.GeometryObject("ball", 0, 0, se3(centre), coal.Sphere(0.08)))
    pairs = []
    for g in range(ball):
        if meshes.geometryObjects[g].parentJoint > 0:
            pairs.append(len(meshes.collisionPairs))
            meshes.addCollisionPair(pin.CollisionPair(g, ball))
    data = meshes.createData()

    def touches(q):
        robot.update(q)
        pin.updateGeometryPlacements(robot.model, robot.data, meshes, data)
        return any(pin.computeCollision(meshes, data, k) for k in pairs)

    assert any(touches(q) for q, _ in _panda_reach(robot, target, avoid=False, steps=60))  # the path does cross it
    last = None
    for q, last in _panda_reach(robot, target, avoid=True):
        assert not touches(q)
    robot.update(q)
    assert np.linalg.norm(robot.frame_placement("panda_hand_tcp").translation - target) < 1e-4


def self_colliding_hand_poses(panda, rng, count):
    """Hand poses of random configurations whose SRDF-enabled mesh pairs touch."""
    touches = mesh_touch_check(panda)
    poses = []
    while len(poses) < count:
        q = panda.random_configuration(rng, margin=0.02)
        if touches(q):
            poses.append(panda.frame_pose(q, "panda_hand_tcp"))
    return poses


def test_random_reaches_never_touch_an_enabled_pair_of_the_meshes(panda, rng):
    """Targets are hand poses of configurations in self-collision: without avoidance the
    arm gets there and touches; with it no SRDF-enabled mesh pair ever touches."""
    touches = mesh_touch_check(panda)
    targets = self_colliding_hand_poses(panda, rng, 4)
    touched_without = 0
    for target in targets:
        for avoid in (False, True):
            q = panda.home
            task = ikt.FrameTask("panda_hand_tcp", target=target)
            constraints = [ikt.JointLimits(), ikt.VelocityLimits()]
            if avoid:
                constraints.append(ikt.CollisionAvoidance(pairs="self"))
            ik = ikt.DifferentialIK(panda, [task, ikt.PostureTask(panda.home, weight=1e-6)], constraints)
            touched = False
            for _ in range(150):
                q = ik.step(q, 0.01).q
                touched |= touches(q)
            if avoid:
                assert not touched
            else:
                touched_without += touched
    assert touched_without >= 2


def test_talos_arms_never_pass_through_its_torso(talos, both_paths):
    """Both hands are sent to points inside the torso (feet and torso held): without
    avoidance the arm meshes enter the torso meshes, with it they never touch."""
    q = talos.home
    torso = talos.frame_pose(q, "torso_2_link").translation
    meshes = talos.collision_model
    data = meshes.createData()
    names = [g.name for g in meshes.geometryObjects]
    body = {names.index(n) for n in ("torso_1_link_0", "torso_2_link_0", "base_link_0")}
    arms = {i for i, n in enumerate(names) if n.startswith(("arm_", "wrist_", "gripper_"))}
    pairs = [k for k, p in enumerate(meshes.collisionPairs) if {p.first, p.second} & body and {p.first, p.second} & arms]
    assert len(pairs) > 40

    def reach(avoid):
        tasks = [ikt.FrameTask(f, target=talos.frame_pose(talos.home, f), name=f) for f in ("left_sole_link", "right_sole_link", "torso_2_link")]
        tasks += [ikt.PositionTask(f"gripper_{side}_base_link", target=torso + np.array([-0.05, y, 0.15]), name=side)
                  for side, y in (("right", 0.05), ("left", -0.05))]
        tasks.append(ikt.PostureTask(talos.home, weight=1e-4))
        constraints = [ikt.JointLimits(), ikt.VelocityLimits()] + ([ikt.CollisionAvoidance(pairs="self")] if avoid else [])
        ik = ikt.DifferentialIK(talos, tasks, constraints)
        q, closest = talos.home, np.inf
        for _ in range(120):
            q = ik.step(q, 0.01).q
            talos.update(q)
            pin.updateGeometryPlacements(talos.model, talos.data, meshes, data)
            closest = min(closest, min(pin.computeDistance(meshes, data, k).min_distance for k in pairs))
        return closest

    assert reach(avoid=False) < 0
    assert reach(avoid=True) > 0


def test_start_in_penetration_is_pushed_apart_without_nan(panda_world, both_paths):
    robot = panda_world
    q = robot.home
    hand = robot.frame_pose(q, "panda_hand")
    robot.add_obstacle("ball", coal.Sphere(0.04), se3(hand.translation + hand.rotation @ np.array([0.0, 0.09, 0.0])))
    avoid = ikt.CollisionAvoidance(safety_distance=0.01, influence_distance=0.05, pairs="environment")
    ik = ikt.DifferentialIK(robot, [ikt.PostureTask(robot.home, weight=1e-6)], [ikt.JointLimits(), ikt.VelocityLimits(), avoid])
    distances = []
    for _ in range(60):
        step = ik.step(q, 0.01)
        assert step.ok and np.all(np.isfinite(step.v))
        distances.append(avoid.last.min_distance)
        q = step.q
    assert distances[0] < -0.01
    out = int(np.argmax(np.array(distances) >= 0.01))  # the first step at d_s or beyond
    assert out > 0 and np.all(np.diff(distances[: out + 1]) > -1e-6)  # only ever apart until then
    # then never below d_s, on the simplified geometry and on the original meshes
    assert min(distances[out:]) >= 0.01 - 1e-9
    assert ikt.CollisionModel.of(robot).distances(robot, q, pairs="environment").min_distance >= 0.01 - 1e-9


def test_squeezed_and_deep_penetration_stay_finite_and_get_no_deeper(panda_world, both_paths):
    """A sphere between link 6 and the hand (their normals oppose: no v separates both) and
    a box around link 4's origin (coal's EPA worst case): finite numbers, feasible steps,
    and no pair goes deeper."""
    robot = panda_world
    q = robot.home
    hand = robot.frame_pose(q, "panda_hand")
    robot.add_obstacle("squeezed", coal.Sphere(0.04), se3(hand.translation + np.array([0.0, 0.0, 0.05])))
    robot.add_obstacle("deep", coal.Box(0.05, 0.05, 0.05), robot.frame_pose(q, "panda_link4"))
    avoid = ikt.CollisionAvoidance(pairs="environment")
    task = ikt.PositionTask("panda_hand_tcp", target=hand.translation + np.array([0.0, 0.0, -0.2]))
    ik = ikt.DifferentialIK(robot, [task, ikt.PostureTask(robot.home, weight=1e-6)], [ikt.JointLimits(), ikt.VelocityLimits(), avoid])
    first, previous = None, {}
    for _ in range(50):
        step = ik.step(q, 0.01)
        assert step.ok and np.all(np.isfinite(step.v)) and np.all(np.isfinite(step.q))
        near = avoid.last
        assert np.all(np.isfinite(near.jacobian)) and np.all(np.isfinite(near.distance))
        now = dict(zip(near.pair_index.tolist(), near.distance))
        for k, d in previous.items():
            if d < 0 and k in now:
                assert now[k] > d - 1e-3  # no deeper (EPA's depth on curved shapes is good to ~1 mm)
        first = near.min_distance if first is None else first
        previous = now
        q = step.q
    assert first < -0.04


def test_velocity_damper_rows(panda_world):
    """G = −J_d, h = ξ (d − d_s)/(d_i − d_s) with the rate capped at 1/dt; a lone pair below d_s
    is asked to separate at min((d_s − d)/dt, ξ) (90 % of it, see avoidance.py), one just below
    d_s too (no band where it is only held)."""
    robot = panda_world
    q = robot.home
    hand = robot.frame_pose(q, "panda_hand")
    robot.add_obstacle("ball", coal.Sphere(0.04), se3(hand.translation + hand.rotation @ np.array([0.084, 0.0, 0.0])))
    robot.update(q)
    for dt, rate in ((0.01, 0.3 / 0.09), (0.5, 2.0)):  # 1/dt = 2/s < ξ/(d_i − d_s) caps the rate
        avoid = ikt.CollisionAvoidance(safety_distance=0.01, influence_distance=0.1, pairs="environment", approach_speed=0.3)
        res = avoid.compute(robot, q, dt, np.zeros(robot.nv))  # (a first call: no margin yet)
        near = avoid.last
        inside = near.distance < 0.01
        assert inside.sum() == 1 and near.distance[inside][0] < 0.01 - 0.05 * 0.09 and (~inside).sum() >= 2
        np.testing.assert_allclose(res.G, -near.jacobian)
        np.testing.assert_allclose(res.h[~inside], rate * (near.distance[~inside] - 0.01))
        wanted = min((0.01 - near.distance[inside][0]) / dt, 0.3)
        assert -res.h[inside][0] == pytest.approx(0.9 * wanted, rel=1e-4)
    robot.move_obstacle("ball", se3(hand.translation + hand.rotation @ np.array([0.09, 0.0, 0.0])))
    avoid = ikt.CollisionAvoidance(safety_distance=0.01, influence_distance=0.1, pairs="environment", approach_speed=0.3)
    res = avoid.compute(robot, q, 0.01, np.zeros(robot.nv))
    below = (avoid.last.distance < 0.01) & (avoid.last.distance > 0.01 - 0.05 * 0.09)
    assert below.sum() == 1
    assert -res.h[below][0] == pytest.approx(0.9 * (0.01 - avoid.last.distance[below][0]) / 0.01, rel=1e-4)


def mesh_distance_check(robot, obstacles=()):
    """q -> the smallest distance (m) between the ORIGINAL meshes of the SRDF-enabled self pairs,
    or, with `obstacles` ((name, shape, placement), ...), between the meshes of moving links and
    those obstacles; on a copy of the geometry and its own Pinocchio data."""
    meshes = pin.GeometryModel(robot.collision_model)
    if obstacles:
        meshes.removeAllCollisionPairs()
        links = [g for g in range(meshes.ngeoms) if meshes.geometryObjects[g].parentJoint > 0]
        for name, shape, placement in obstacles:
            o = meshes.addGeometryObject(pin.GeometryObject(name, 0, 0, placement, shape))
            for g in links:
                meshes.addCollisionPair(pin.CollisionPair(g, o))
    data, geometry_data = robot.model.createData(), meshes.createData()

    def closest(q):
        pin.computeDistances(robot.model, data, meshes, geometry_data, q)
        return min(r.min_distance for r in geometry_data.distanceResults)

    return closest


def test_ur5_wrist_sweeping_over_a_floor_keeps_the_safety_distance_on_its_meshes(ur5, rng, both_paths):
    """The tool is sent 0.6 m down, through a floor, then swept sideways under it with new
    orientations, at the velocity limits: the links slide along the floor, and the wrist's
    meshes stay at least d_s = 10 mm above it at every step (the first-order damper alone
    let them sink to 2.5 mm)."""
    robot = ur5
    floor = ("floor", coal.Box(3.0, 3.0, 0.1), se3([0.0, 0.0, -0.05]))
    robot.add_obstacle(*floor)
    try:
        closest = mesh_distance_check(robot, [floor])
        hand = robot.frame_pose(robot.home, "tool0")
        lowest = np.inf
        for trial in range(3):
            q = robot.home
            avoid = ikt.CollisionAvoidance(safety_distance=0.01, influence_distance=0.05, pairs="environment")
            task = ikt.FrameTask("tool0", hand, orientation_weight=0.01)
            ik = ikt.DifferentialIK(robot, [task, ikt.PostureTask(robot.home, weight=1e-6)],
                                    [ikt.JointLimits(), ikt.VelocityLimits(), avoid])
            for goal in ([0.0, 0.0, -0.6], np.r_[rng.uniform(-0.6, 0.6, 2), -0.6]):
                task.set_target(pin.SE3(pin.exp3(rng.normal(size=3)) @ hand.rotation, hand.translation + goal))
                for _ in range(120):
                    q = ik.step(q, 0.01).q
                    lowest = min(lowest, closest(q))
        assert 0.01 - 1e-9 <= lowest < 0.012  # the floor was reached, never crossed
    finally:
        robot.remove_obstacle("floor")


def test_panda_self_avoidance_keeps_the_safety_distance_on_its_meshes(panda, rng, both_paths):
    """Hand poses of self-colliding configurations as targets: the SRDF-enabled pairs of the
    original meshes never come closer than d_s = 10 mm (9.5 mm before the damper kept a margin
    for what its first-order prediction misses)."""
    closest = mesh_distance_check(panda)
    targets = self_colliding_hand_poses(panda, rng, 5)
    lowest = np.inf
    for target in targets:
        q = panda.home
        ik = ikt.DifferentialIK(panda, [ikt.FrameTask("panda_hand_tcp", target), ikt.PostureTask(panda.home, weight=1e-6)],
                                [ikt.JointLimits(), ikt.VelocityLimits(), ikt.CollisionAvoidance(pairs="self")])
        for _ in range(150):
            q = ik.step(q, 0.01).q
            lowest = min(lowest, closest(q))
    assert 0.01 - 1e-9 <= lowest < 0.015


def test_penetration_task_is_seed_000_map_with_its_jacobian(panda_world, rng):
    robot = panda_world
    robot.add_obstacle("ball", coal.Sphere(0.15), se3([0.35, 0.0, 0.45]))
    task = ikt.CollisionPenetrationTask(margin=0.1, pairs="both")
    for _ in range(5):
        q = robot.random_configuration(rng, margin=0.1)
        robot.update(q)
        value = task.compute(robot)
        d = ikt.CollisionModel.of(robot).distances(robot, pairs="both").distance
        assert value.residual[0] == pytest.approx(np.sum(np.maximum(0.1 - d, 0.0)) / 0.1, rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(value.jacobian, fd_jacobian(robot, task, q), atol=1e-5)
    # as the only task it moves the arm out of the ball
    ik = ikt.DifferentialIK(robot, [task, ikt.PostureTask(robot.home, weight=1e-6)], [ikt.JointLimits(), ikt.VelocityLimits()])
    q = robot.home
    robot.update(q)
    phi0 = task.compute(robot).residual[0]
    for _ in range(100):
        q = ik.step(q, 0.01).q
    robot.update(q)
    assert phi0 > 1 and task.compute(robot).residual[0] < 0.1 * phi0


def test_closest_pairs_are_available_after_each_step(panda_world):
    robot = panda_world
    robot.add_obstacle("ball", coal.Sphere(0.05), se3([0.3, 0.0, 0.65]))
    avoid = ikt.CollisionAvoidance(influence_distance=0.2)
    ik = ikt.DifferentialIK(robot, [ikt.PostureTask(robot.home)], [avoid])
    ik.step(robot.home, 0.01)
    near = avoid.last
    assert len(near) == len(near.name_a) == near.jacobian.shape[0] and near.jacobian.shape[1] == robot.nv
    closest = near.closest(3)
    assert [c[2] for c in closest] == sorted(near.distance)[:3] and closest[0][2] == near.min_distance
    assert {"ball"} <= set(near.name_b)


# ---------------------------------------------------------------- obstacles and bad input
def test_obstacle_registry(panda_world):
    robot = panda_world
    n_self = ikt.CollisionModel.of(robot).n_self_pairs
    robot.add_obstacle("ball", coal.Sphere(0.1), se3([0.5, 0.0, 0.5]))
    movable = sum(1 for g in ikt.CollisionModel.of(robot).robot_geometry.geometryObjects if g.parentJoint > 0)
    robot.update(robot.home)
    d0 = ikt.CollisionModel.of(robot).distances(robot, pairs="environment", max_distance=1.0)
    assert len(ikt.CollisionModel.of(robot).pair_names) == n_self + movable
    k = int(np.argmin(d0.distance))
    shift = 0.02 * d0.normal[k]  # moving the ball along the normal adds exactly its length
    robot.move_obstacle("ball", se3(np.array([0.5, 0.0, 0.5]) + shift))
    d1 = ikt.CollisionModel.of(robot).distances(robot, pairs="environment", max_distance=1.0)
    assert d1.distance[list(d1.pair_index).index(d0.pair_index[k])] == pytest.approx(d0.distance[k] + 0.02, abs=1e-6)
    robot.remove_obstacle("ball")
    assert len(robot.obstacles) == 0
    assert len(ikt.CollisionModel.of(robot).distances(robot, pairs="environment")) == 0


def test_bad_input_is_refused_before_any_change(panda_world):
    robot = panda_world
    robot.add_obstacle("ball", coal.Sphere(0.1), se3([0.5, 0.0, 0.5]))
    with pytest.raises(ikt.UnknownNameError, match="ball"):
        robot.move_obstacle("bal", se3([0, 0, 0]))
    with pytest.raises(ikt.UnknownNameError, match="unknown obstacle 'box'"):
        robot.remove_obstacle("box")
    bad = se3([0.5, 0.0, 0.5])
    bad.translation = np.array([np.nan, 0.0, 0.0])
    version = robot.obstacles.pose_version
    with pytest.raises(ikt.NonFiniteError):
        robot.move_obstacle("ball", bad)
    with pytest.raises(ikt.NonFiniteError):
        robot.add_obstacle("other", coal.Sphere(0.1), bad)
    assert robot.obstacles.pose_version == version and robot.obstacles.names == ["ball"]
    np.testing.assert_allclose(robot.obstacles["ball"].placement.translation, [0.5, 0.0, 0.5])
    with pytest.raises(ikt.InvalidSettingError, match="already exists"):
        robot.add_obstacle("ball", coal.Sphere(0.1), se3([0, 0, 0]))
    with pytest.raises(ikt.InvalidSettingError, match="convex"):
        robot.add_obstacle("mesh", robot.collision_model.geometryObjects[1].geometry, se3([0, 0, 0]))
    with pytest.raises(ikt.InvalidSettingError, match="smaller than"):
        ikt.CollisionAvoidance(safety_distance=0.05, influence_distance=0.05)
    with pytest.raises(ikt.InvalidSettingError):
        ikt.CollisionAvoidance(safety_distance=-0.01)
    with pytest.raises(ikt.InvalidSettingError, match="pair selection"):
        ikt.CollisionAvoidance(pairs="all")
    with pytest.raises(ikt.InvalidSettingError):
        ikt.CollisionPenetrationTask(margin=np.nan)
    with pytest.raises(ikt.InvalidSettingError, match="collision geometry"):
        ikt.Robot(panda_world.model, collision_geometry="hulls")
