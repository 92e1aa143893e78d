"""The collision constraint in the compiled core (src/core/collision_*.cpp) against the pure-Python
reference (collision/distance.py, collision/avoidance.py): the same rows G v <= h and the same steps
along the Python path's trajectory, obstacles moved, added and removed between steps, the core's
distance Jacobians against finite differences of its own distances, and its broad phase.
(No penetration along a run, on both paths: tests/test_collision.py with the both_paths fixture.)
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

import ik_toolkit as ikt
from ik_toolkit.solvers import compiled
from test_compiled import TOL, gap, needs_core

DT = 0.01

pytestmark = needs_core


def se3(xyz):
    return pin.SE3(np.eye(3), np.asarray(xyz, dtype=float))


@pytest.fixture
def panda_scene(panda):
    """The session Panda among a ball, a table top and a post (benchmarks/collision.py's scene)."""
    for name in panda.obstacles.names:
        panda.remove_obstacle(name)
    panda.add_obstacle("ball", coal.Sphere(0.08), se3([0.45, 0.25, 0.45]))
    panda.add_obstacle("table", coal.Box(1.2, 1.2, 0.04), se3([0.45, 0.0, -0.03]))
    panda.add_obstacle("post", coal.Capsule(0.04, 0.8), se3([-0.35, -0.35, 0.4]))
    yield panda
    for name in panda.obstacles.names:
        panda.remove_obstacle(name)


def twins(robot, make_stack):
    """[(ik, tasks, avoidance)] on the Python path, then on the compiled path, for the same stack."""
    out = []
    for path in ("python", "compiled"):
        tasks, constraints = make_stack()
        ik = ikt.DifferentialIK(robot, tasks, constraints)
        ik.compiled = None if path == "python" else compiled.CompiledStep(ik, compiled.core())
        out.append((ik, tasks, next(c for c in constraints if isinstance(c, ikt.CollisionAvoidance))))
    assert out[1][0].compiled is not None and compiled.unsupported(out[1][0]) is None
    return out


def assert_same_rows_and_step(a, b, avoid_a, avoid_b):
    """The compiled step b and its rows equal the Python step a and its rows.

    v to 1e-9, or, where the QP leaves a coordinate next to free, to 1e-9 in the QP's own metric
    (‖Δv‖_H relative to 1 + ‖v‖_H), and q_next to 1e-9 plus v's gap: the Panda's fingers weigh 2e-6 in H (posture 1e-6 + damping 1e-6), and an active
    collision row whose Jacobian holds 1e-15 of round-off in their columns moves them by 1e-8
    between two exact solvers (DAQP, the core's), at 1e-22 of cost."""
    assert b.status == a.status
    dv = b.v - a.v
    in_metric = float(np.sqrt(max(dv @ a.qp.H @ dv, 0.0) / (1.0 + max(a.v @ a.qp.H @ a.v, 0.0))))
    # q_next = q ⊕ v·dt (dt ≤ 1 s): q follows v's gap, no further (Talos: 1.4e-7 rad/s on a coordinate
    # next to free moved q by 1.4e-9 over dt = 0.01 s)
    assert (gap(b.v, a.v) <= TOL or in_metric <= TOL) and gap(b.q, a.q) <= TOL + gap(b.v, a.v), (gap(b.v, a.v), in_metric, gap(b.q, a.q))
    near_a, near_b = avoid_a.last, avoid_b.last
    assert near_b.pair_index.tolist() == near_a.pair_index.tolist()
    assert list(near_b.name_a) == list(near_a.name_a) and list(near_b.name_b) == list(near_a.name_b)
    assert gap(near_b.distance, near_a.distance) <= TOL and gap(near_b.normal, near_a.normal) <= 1e-6
    # Witness points: the same to 1e-9 where coal lands on the same ones. It may not where two faces
    # are parallel (Talos's feet side by side: any point of the common patch is one) or within its
    # tolerance (1e-10 on d leaves ~1e-6 on the points of rounded hulls), for kinematics that differ
    # by round-off (the floating base's quaternion, renormalised by Robot.check_q): there the
    # distance and the normal stay, and the row's angular part follows the point by at most its shift
    # times the Jacobian's scale.
    shift = np.max(np.abs(near_b.point_a - near_a.point_a), axis=1, initial=0.0)
    same = shift <= TOL
    assert gap(near_b.point_b[same], near_a.point_b[same]) <= TOL
    allowed = np.where(same, TOL, 10.0 * shift)[:, None]
    assert np.all(np.abs(near_b.jacobian - near_a.jacobian) <= allowed)
    assert (a.qp.G is None) == (b.qp.G is None)
    if a.qp.G is not None:
        assert b.qp.G.shape == a.qp.G.shape
        assert np.all(np.abs(b.qp.G - a.qp.G) <= allowed) and gap(b.qp.h, a.qp.h) <= TOL, (gap(b.qp.G, a.qp.G), gap(b.qp.h, a.qp.h))
    return int((~same).sum())


def run_both(pair, q, steps, targets=(None,), before_step=None):
    """Step both paths from the Python path's configurations; returns (steps with rows, steps
    with a separating row (h < 0), the Python path's last q)."""
    (py, tasks_py, avoid_py), (co, tasks_co, avoid_co) = pair
    with_rows = separating = 0
    seen = run_both.seen = set()  # the obstacles and bodies the compiled path's pairs named
    for target in targets:
        if target is not None:
            tasks_py[0].set_target(target)
            tasks_co[0].set_target(target)
        for i in range(steps):
            if before_step is not None:
                before_step(i, q)
            a, b = py.step(q, DT), co.step(q, DT)
            assert_same_rows_and_step(a, b, avoid_py, avoid_co)
            seen.update(avoid_co.last.name_b)
            if a.qp.G is not None:
                with_rows += 1
                separating += bool(np.any(a.qp.h < 0))
            q = a.q
    return with_rows, separating, q


def hand_targets(robot, rng, count, frame="panda_hand_tcp"):
    return [robot.frame_pose(robot.random_configuration(rng, margin=0.1), frame) for _ in range(count)]


def test_panda_rows_and_steps_equal_on_both_paths(panda_scene, rng):
    """Self pairs and the three obstacles, reaching random hand poses: the same pairs, distances,
    witness points, Jacobians, rows and steps (including the steps whose QP has collision rows)."""
    robot = panda_scene

    def stack():
        hand = ikt.FrameTask("panda_hand_tcp", pin.SE3.Identity())
        return [hand, ikt.PostureTask(robot.home, weight=1e-6)], [
            ikt.JointLimits(), ikt.VelocityLimits(), ikt.CollisionAvoidance(0.01, 0.05, pairs="both")]

    with_rows, _, _ = run_both(twins(robot, stack), robot.home, 120, hand_targets(robot, rng, 4))
    assert with_rows > 100


def test_panda_separation_and_the_check_after_the_step_equal_on_both_paths(panda_scene):
    """A start inside a ball: the separating rows (the shared-separation QP), their margins and the
    steps pushed apart equal on both paths."""
    robot = panda_scene
    hand = robot.frame_pose(robot.home, "panda_hand")
    robot.add_obstacle("inside", coal.Sphere(0.04), se3(hand.translation + hand.rotation @ np.array([0.0, 0.09, 0.0])))

    def stack():
        return [ikt.PostureTask(robot.home, weight=1e-6)], [
            ikt.JointLimits(), ikt.VelocityLimits(), ikt.CollisionAvoidance(0.01, 0.05, pairs="both")]

    pair = twins(robot, stack)
    with_rows, separating, q = run_both(pair, robot.home, 60)
    assert with_rows == 60 and separating >= 5
    assert pair[1][2].last.min_distance > 0.0  # pushed out


def test_moved_added_and_removed_obstacles_reach_the_core(panda_scene):
    """The ball sweeps across the hand's path (robot.move_obstacle before every step), then a box is
    added and removed: both paths see the same obstacles at every step."""
    robot = panda_scene
    hand = robot.frame_pose(robot.home, "panda_hand_tcp")
    centre = hand.translation + np.array([0.15, -0.2, 0.0])

    def stack():
        task = ikt.FrameTask("panda_hand_tcp", pin.SE3(hand.rotation, hand.translation + np.array([0.0, 0.0, -0.15])))
        return [task, ikt.PostureTask(robot.home, weight=1e-6)], [
            ikt.JointLimits(), ikt.VelocityLimits(), ikt.CollisionAvoidance(0.01, 0.05, pairs="environment")]

    def move(i, q):
        robot.move_obstacle("ball", se3(centre + np.array([0.0, 0.004 * i, 0.0])))
        if i == 40:
            robot.add_obstacle("box", coal.Box(0.1, 0.1, 0.1), se3(robot.frame_pose(q, "panda_hand_tcp").translation + np.array([0.0, 0.0, -0.1])))
        if i == 70:
            robot.remove_obstacle("box")

    pair = twins(robot, stack)
    with_rows, _, _ = run_both(pair, robot.home, 100, before_step=move)
    assert with_rows > 30
    assert {"ball", "box"} <= run_both.seen


def test_talos_self_collision_rows_and_steps_equal_on_both_paths(talos):
    """Talos's 887 self pairs (its grippers' fingers at d_s by design: separating rows), soles,
    CoM and a hand target."""
    robot = talos
    feet = {f: robot.frame_pose(robot.home, f) for f in ("left_sole_link", "right_sole_link")}
    hand = robot.frame_pose(robot.home, "gripper_right_base_link")
    target = pin.SE3(hand.rotation, hand.translation + np.array([0.1, 0.15, 0.1]))
    robot.update(robot.home)
    com = robot.com().copy()

    def stack():
        tasks = [ikt.FrameTask("gripper_right_base_link", target, orientation_weight=0.01)]
        tasks += [ikt.FrameTask(f, M, weight=1e4, name=f) for f, M in feet.items()]
        tasks += [ikt.CoMTask(com, weight=100.0), ikt.PostureTask(robot.home, weight=1e-4)]
        return tasks, [ikt.JointLimits(), ikt.VelocityLimits(), ikt.CollisionAvoidance(0.01, 0.05, pairs="self")]

    with_rows, separating, _ = run_both(twins(robot, stack), robot.home, 40)
    assert with_rows == 40 and separating > 0


@pytest.mark.parametrize("pairs", ["both", "self"])
def test_core_distance_jacobians_match_finite_differences(panda_scene, talos, pairs):
    """J_d of every pair the core keeps against central differences of the core's own distances
    (h = 1e-6), and against collision/distance.py's J_d at the same q."""
    robot = panda_scene if pairs == "both" else talos
    rng = np.random.default_rng(7)
    avoid = ikt.CollisionAvoidance(0.01, 0.08, pairs=pairs).bind(robot)
    core = avoid.compiled_rows(robot, compiled.core())
    checked = tried = 0
    while checked < 8 and tried < 60:
        tried += 1
        q = robot.random_configuration(rng, margin=0.05) if pairs == "both" else robot.integrate(robot.home, 0.05 * rng.normal(size=robot.nv))
        core.rows(q, DT)
        near = avoid.last
        keep = (near.distance > 1e-4) & (near.distance < 0.07)  # apart, inside on both sides of h
        if pairs == "self":  # (not the feet: parallel faces, their witness points are not unique)
            keep &= ~np.char.startswith(near.name_a.astype(str), "leg_")
        if not keep.any():
            continue
        fd = np.zeros((len(near), robot.nv))
        for i in range(robot.nv):
            side = []
            for sign in (1.0, -1.0):
                dq = np.zeros(robot.nv)
                dq[i] = sign * 1e-6
                core.rows(robot.integrate(q, dq), DT)
                moved = avoid.last
                by_pair = dict(zip(moved.pair_index.tolist(), moved.distance))
                side.append(np.array([by_pair.get(k, np.nan) for k in near.pair_index.tolist()]))
            fd[:, i] = (side[0] - side[1]) / 2e-6
        np.testing.assert_allclose(near.jacobian[keep], fd[keep], atol=2e-5)
        robot.update(q)
        reference = ikt.CollisionModel.of(robot).distances(robot, q, pairs=pairs, max_distance=0.08)
        assert reference.pair_index.tolist() == near.pair_index.tolist()
        assert gap(near.jacobian, reference.jacobian) <= TOL and gap(near.distance, reference.distance) <= TOL
        checked += int(keep.sum())
    assert checked >= 8


def test_core_far_pairs_cost_no_narrow_phase(panda_scene):
    """Small motions far from everything: after the first call, the core's broad phase (motion
    bound, spheres, obstacle boxes, last exact distance) leaves coal next to nothing to compute."""
    robot = panda_scene
    for name in ("ball", "post"):
        robot.remove_obstacle(name)
    avoid = ikt.CollisionAvoidance(0.01, 0.05, pairs="both").bind(robot)
    rows = avoid.compiled_rows(robot, compiled.core())
    core = rows.core
    q = robot.home.copy()
    rows.rows(q, DT)
    first = core.distance_calls
    for i in range(200):
        q = robot.integrate(q, 0.2 * np.sin(0.05 * i + np.arange(robot.nv)) * DT)
        rows.rows(q, DT)
    assert len(avoid.last) == 0 or avoid.last.min_distance > 0.0
    assert core.distance_calls - first < 0.05 * 200 * ikt.CollisionModel.of(robot).n_pairs
