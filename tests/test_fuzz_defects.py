"""The step under hostile input, defect by defect (issue 19 items 1–7, issue 17 items 2–3).

Each test is a case the fuzzer (benchmarks/fuzz.py, tests/test_fuzz.py) found, reduced."""

import warnings

import coal
import numpy as np
import pinocchio as pin
import pytest

import ik_toolkit as ikt
from ik_toolkit.constraints.joint import BASE_VELOCITY_LIMITS, base_coordinates
from ik_toolkit.errors import IKToolkitError
from ik_toolkit.solvers import qp as qp_module

FEET = ["left_sole_link", "right_sole_link"]


def _rates(robot, q, q_next, dt):
    return pin.difference(robot.model, q, q_next) / dt


# ---------------------------------------------------------------- 1, 17.3: inf in the limits
@pytest.mark.parametrize("hierarchy", ["weighted", "strict"])
def test_infinite_acceleration_limit_at_a_position_limit_is_finite(talos, hierarchy):
    """Talos's home has both grippers at their upper limit: √(2·∞·0) was NaN, with status ok."""
    q = talos.home
    lim = talos.limits
    assert np.any(q[lim.q_index] >= lim.upper)  # (the case: a coordinate at its limit)
    reach = ikt.PositionTask("gripper_right_base_link", target=talos.frame_pose(q, "gripper_right_base_link").translation + 0.1)
    for accel in (np.inf, np.where(np.arange(talos.nv) % 2 == 0, np.inf, 50.0)):
        ik = ikt.DifferentialIK(talos, [reach, ikt.PostureTask(q, weight=1e-3)],
                                [ikt.JointLimits(), ikt.AccelerationLimits(accel)], hierarchy=hierarchy)
        x = q
        for _ in range(3):
            step = ik.step(x, 0.01)
            assert step.ok and np.all(np.isfinite(step.q)) and np.all(np.isfinite(step.v))
            x = step.q
        assert np.all(x[lim.q_index] <= lim.upper + 1e-12)


def test_acceleration_limits_bound_only_the_finite_coordinates(ur5):
    a = np.array([np.inf, 2.0, np.inf, 2.0, np.inf, 2.0])
    q = ur5.home
    ik = ikt.DifferentialIK(ur5, [ikt.PostureTask(ur5.integrate(q, np.full(6, 0.5)))], [ikt.AccelerationLimits(a)])
    step = ik.step(q, 0.01, v_prev=np.zeros(6))
    assert np.all(np.abs(step.v[1::2]) <= 2.0 * 0.01 + 1e-12)  # |v − 0| ≤ a·dt
    assert np.all(np.abs(step.v[0::2]) > 1.0)  # unbounded: the posture's 50 rad/s pull in one step


def test_velocity_limits_accept_inf_per_coordinate(talos):
    """Bound only some joints (inf for the others); the base alone, through base_limits."""
    q = talos.home
    limits = np.full(talos.nv, np.inf)
    limits[6:12] = 0.1  # the left leg only
    target = talos.integrate(q, np.full(talos.nv, 0.3))
    ik = ikt.DifferentialIK(talos, [ikt.PostureTask(target, include_floating_base=True)], [ikt.VelocityLimits(limits)])
    step = ik.step(q, 0.01)
    assert step.ok and np.all(np.abs(step.v[6:12]) <= 0.1 + 1e-9)
    assert np.abs(step.v[12:]).max() > 1.0  # the others move at the posture's rate
    base = ikt.DifferentialIK(talos, [ikt.PostureTask(target, include_floating_base=True)],
                              [ikt.VelocityLimits(base_limits=(0.2, 0.3))]).step(q, 0.01)
    linear, angular = base_coordinates(talos)
    assert np.abs(base.v[linear]).max() == pytest.approx(0.2) and np.abs(base.v[angular]).max() <= 0.3 + 1e-9
    for bad in (np.nan, 0.0, -1.0, [1.0, 2.0]):
        with pytest.raises(IKToolkitError):
            ikt.DifferentialIK(talos, [], [ikt.VelocityLimits(bad)])
        with pytest.raises(IKToolkitError):
            ikt.DifferentialIK(talos, [], [ikt.AccelerationLimits(bad)])


# ---------------------------------------------------------------- 17.2: a URDF velocity limit of 0
URDF = """<robot name="zero_limit">
<link name="base"/><link name="l1"/><link name="l2"/><link name="l3"/>
<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
  <limit lower="-1" upper="1" velocity="0" effort="1"/></joint>
<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.5"/><axis xyz="0 1 0"/>
  <limit lower="-1" upper="1" velocity="2" effort="1"/></joint>
<joint name="j3" type="continuous"><parent link="l2"/><child link="l3"/><origin xyz="0 0 0.5"/><axis xyz="0 1 0"/></joint>
</robot>"""


def test_urdf_velocity_limit_zero_or_absent_is_no_limit_said_once(tmp_path):
    """j1 says velocity="0", the continuous j3 has no limit: neither is frozen, one warning names both."""
    path = tmp_path / "zero_limit.urdf"
    path.write_text(URDF)
    robot = ikt.Robot.from_urdf(path)
    assert np.isinf(robot.velocity_limit[[0, 2]]).all() and robot.velocity_limit[1] == 2.0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        target = robot.integrate(robot.neutral(), np.full(3, 0.8))
        ik = ikt.DifferentialIK(robot, [ikt.PostureTask(target)], [ikt.VelocityLimits()])
        ikt.DifferentialIK(robot, [], [ikt.VelocityLimits()])  # the same robot: not said again
    said = [str(w.message) for w in caught]
    assert len(said) == 1 and "j1, j3" in said[0] and "j2" not in said[0]
    step = ik.step(robot.neutral(), 0.01)
    assert step.ok and step.v[0] == pytest.approx(80.0) and step.v[2] == pytest.approx(80.0)  # K = 1/dt, unlimited
    assert step.v[1] == pytest.approx(2.0)


# ---------------------------------------------------------------- 4: bounded time
def test_proxsuite_stops_at_its_iteration_caps_near_infeasibility():
    """A QP 1e-7 from feasible: ProxQP ran its 1000 outer × 1500 inner iterations (seconds on
    larger ones); now at most iteration_cap outer × PROXQP_INNER_ITERATIONS inner."""
    rng = np.random.default_rng(0)
    n, m = 20, 10
    J = rng.normal(size=(n, n))
    G = rng.normal(size=(m, n))
    h = rng.normal(size=m)
    qp = qp_module.QProblem(J.T @ J * 1e6, rng.normal(size=n) * 1e6, -np.ones(n), np.ones(n),
                            np.vstack([G, -G]), np.concatenate([h, -h - 1e-7]))
    backend = qp_module.make_backend("proxsuite")
    sol = backend.solve(qp)
    assert not sol.success
    solver = next(iter(backend._cache.values()))
    assert solver.results.info.iter_ext <= qp_module.iteration_cap(n, 2 * m)
    assert solver.settings.max_iter_in == qp_module.PROXQP_INNER_ITERATIONS
    assert sol.iterations <= qp_module.iteration_cap(n, 2 * m) * qp_module.PROXQP_INNER_ITERATIONS


# ---------------------------------------------------------------- 5: bounded fallback
@pytest.mark.parametrize("backend", ["daqp", "proxsuite", "osqp"])
def test_infeasible_floating_base_step_is_bounded(talos, backend):
    """Both soles held 30 cm apart from where they are (no v meets the contacts within the
    velocity limits), CoM in the support polygon, a far hand target at weight 1e6: the base
    reached 2e7 m on OSQP in one step. The fallback is bounded by the velocity limits, the base
    by BASE_VELOCITY_LIMITS."""
    q = talos.home
    hand = talos.frame_pose(q, "gripper_right_base_link")
    anchors = [talos.frame_pose(q, f) for f in FEET]
    anchors[0] = pin.SE3(anchors[0].rotation, anchors[0].translation + np.array([0.0, 0.3, 0.0]))
    tasks = [ikt.FrameTask("gripper_right_base_link", target=pin.SE3(hand.rotation, hand.translation + [3.0, 0.0, 1.0]), weight=1e6),
             ikt.PostureTask(q, weight=1e-3)]
    limits = ikt.VelocityLimits()
    ik = ikt.DifferentialIK(talos, tasks, [ikt.JointLimits(), limits, *[ikt.FrameContact(f, anchor=a) for f, a in zip(FEET, anchors)],
                                           ikt.CoMInSupport(FEET, corners=ikt.sole_rectangle(0.1, 0.1, 0.05, 0.05))], backend=backend)
    linear, angular = base_coordinates(talos)
    x, dt = q, 0.01
    for _ in range(5):
        step = ik.step(x, dt)
        assert step.status == ikt.StepStatus.INFEASIBLE
        rate = _rates(talos, x, step.q, dt)
        assert np.all(np.abs(rate[6:]) <= limits.limits[6:] * (1 + 1e-9))
        assert np.abs(rate[linear]).max() <= BASE_VELOCITY_LIMITS[0] * (1 + 1e-9)
        assert np.abs(rate[angular]).max() <= BASE_VELOCITY_LIMITS[1] * (1 + 1e-9)
        x = step.q
    assert np.linalg.norm(x[:3] - q[:3]) <= 5 * dt * BASE_VELOCITY_LIMITS[0] * np.sqrt(3) * (1 + 1e-9)


# ---------------------------------------------------------------- 7: false statuses (the weighted QP)
def test_a_feasible_qp_the_backend_fails_on_is_solved(panda):
    """A box-only QP (v = 0 meets it) that DAQP called infeasible: a VectorTask (rank 2, so H is
    singular but for the damping) at damping 1.13e-11 (1e-11 and 0 are solved). The step now
    retries on DAQP with a unit-scaled Hessian and proximal iterations, and reaches the optimum."""
    q, dt = panda.home, 0.000425
    task = ikt.VectorTask("panda_hand_tcp", target=[0.94525295, 0.16737803, 0.2801454])
    steps = {}
    for damping in (1.13e-11, 1e-11):
        ik = ikt.DifferentialIK(panda, [task], [ikt.JointLimits(gain=0.9457), ikt.VelocityLimits()], damping=damping)
        steps[damping] = ik.step(q, dt)
    step, near = steps[1.13e-11], steps[1e-11]
    assert step.ok, step.backend_status
    assert np.all(step.v >= step.qp.lower) and np.all(step.v <= step.qp.upper)
    # the optimum: as good as the neighbouring problem's (whose objective differs by 1.3e-12 ‖v‖²)
    assert step.qp.objective(step.v) <= step.qp.objective(near.v) + 1e-9 * abs(step.qp.objective(near.v))


# ---------------------------------------------------------------- 2: NaN from the strict cascade
@pytest.mark.parametrize("backend", ["proxsuite", "osqp"])
def test_one_sided_range_with_collision_rows_stays_finite(backend):
    """z1, strict: a one-sided PositionRangeTask (the others open) above a reach, with collision rows.
    The previous step's active rows were held at an open side (±inf) after the kept inequality rows
    changed: every entry NaN, status ok (7 of 15 episodes per backend)."""
    from ik_toolkit.catalog import example_robot_data_dir

    z1 = ikt.Robot.from_urdf(example_robot_data_dir() / "z1_description/urdf/z1.urdf")
    rng = np.random.default_rng(0)
    for trial in range(16):
        q = z1.random_configuration(rng)
        p = z1.frame_pose(q, "link06").translation
        for name in list(z1.obstacles.names):
            z1.remove_obstacle(name)
        z1.add_obstacle("ball", coal.Sphere(0.05), pin.SE3(np.eye(3), p + rng.normal(scale=0.05, size=3)))
        upper = p + np.array([np.inf, np.inf, -0.02])
        reach = p + rng.normal(scale=0.2, size=3)
        tasks = [ikt.PositionRangeTask("link06", upper=upper, priority=0), ikt.PositionTask("link06", reach, priority=1),
                 ikt.PostureTask(z1.neutral(), weight=1e-3, priority=2)]
        ik = ikt.DifferentialIK(z1, tasks, [ikt.JointLimits(), ikt.VelocityLimits(),
                                            ikt.CollisionAvoidance(pairs="environment", influence_distance=0.1)],
                                backend=backend, hierarchy="strict")
        x = q
        for _ in range(20):
            step = ik.step(x, 0.01)
            assert np.all(np.isfinite(step.v)) and np.all(np.isfinite(step.q)), (trial, step.status)
            x = step.q


# ---------------------------------------------------------------- 3: a correction that breaks a hard constraint
def _strict_reach(robot, tool, constraints):
    q = robot.home
    target = robot.frame_pose(q, tool).translation + np.array([0.05, 0.0, 0.0])
    return q, ikt.DifferentialIK(robot, [ikt.PositionTask(tool, target), ikt.PostureTask(q, weight=1e-3, priority=1)],
                                 constraints, hierarchy="strict")


def test_a_projection_that_breaks_the_velocity_limits_is_undone(panda, monkeypatch):
    """The projection's corrections, clipped at the position limits, no longer cancel: here a
    projection that moves joint 2 at three times its limit. The step moves within the limits."""
    q, ik = _strict_reach(panda, "panda_hand_tcp", [ikt.JointLimits(), ikt.VelocityLimits()])
    dt, vmax = 0.01, panda.velocity_limit
    project = ik.cascade.projection.project

    def overshoot(q_next, v, *args, **kwargs):
        moved = project(q_next, v, *args, **kwargs).copy()
        moved[1] += 3 * dt * vmax[1]
        return moved

    monkeypatch.setattr(ik.cascade.projection, "project", overshoot)
    step = ik.step(q, dt)
    assert step.ok
    rate = _rates(panda, q, step.q, dt)
    assert np.all(np.abs(rate) <= vmax * (1 + 1e-9))
    np.testing.assert_allclose(step.q, panda.integrate(q, step.v * dt), atol=1e-12)  # the plain step


def test_a_projection_into_an_obstacle_is_undone(panda, monkeypatch):
    """A projection that moves the hand into a ball (real-time distance < 0): undone, the step's
    distances stay ≥ 0."""
    from ik_toolkit.collision import CollisionModel

    q = panda.home
    inside = panda.integrate(q, np.array([0.0, 0.25, 0.0, 0.25, 0.0, 0.0, 0.0, 0.0, 0.0]))
    panda.add_obstacle("ball", coal.Sphere(0.02), pin.SE3(np.eye(3), panda.frame_pose(inside, "panda_hand_tcp").translation))
    try:
        avoid = ikt.CollisionAvoidance(pairs="environment")
        q, ik = _strict_reach(panda, "panda_hand_tcp", [ikt.JointLimits(), ikt.VelocityLimits(), avoid])
        model = CollisionModel.of(panda)
        for where, sign in ((q, 1), (inside, -1)):  # (the case: clear at q, inside the ball at `inside`)
            panda.update(where)
            near = model.compute(panda, "environment", 0.05)
            assert sign * near.distance.min(initial=np.inf) > 0
        monkeypatch.setattr(ik.cascade.projection, "project", lambda *args, **kwargs: inside.copy())
        step = ik.step(q, 0.01)
        panda.update(step.q)
        after = model.compute(panda, "environment", 0.05)
        assert after.distance.min(initial=np.inf) >= 0.0
        assert not np.allclose(step.q, inside)
    finally:
        panda.remove_obstacle("ball")


# ---------------------------------------------------------------- 6: polishing with no moving row
def test_polishing_a_level_whose_freedom_moves_no_bounded_row():
    """The levels above fixed every bounded coordinate (here: the freedom left is two unbounded
    coordinates) and left v0 a tolerance outside a bound, so the closed form fails its check and
    the level goes to the active set with no row: `argmax of an empty sequence`. Now its least
    squares, exactly."""
    from ik_toolkit.solvers.cascade.least_squares import LevelLS
    from ik_toolkit.solvers.cascade.level_qp import LevelSolver
    from ik_toolkit.solvers.cascade.rows import HardRows

    rng = np.random.default_rng(0)
    lower, upper = np.array([-1.0, -1.0, -np.inf, -np.inf]), np.array([1.0, 1.0, np.inf, np.inf])
    v0 = np.array([1.0 + 1e-6, 0.0, 0.0, 0.0])  # (a level QP's tolerance past the bound)
    Z = np.eye(4)[:, 2:]
    Jh, eh = rng.normal(size=(2, 4)), rng.normal(size=2)
    ls = LevelLS(Jh, eh, v0, Z, 0.0, True)
    solver = LevelSolver(qp_module.make_backend("osqp"))
    method, z, free, failure = solver.equality_level(1, ls, HardRows(lower, upper, None, None), v0, Z)
    assert failure is None and z is not None
    np.testing.assert_allclose(Jh @ (v0 + Z @ z), eh, atol=1e-12)  # 2 rows, 2 free coordinates: met exactly


# ---------------------------------------------------------------- 7: OSQP, strict, self-collision
def test_osqp_strict_with_self_collision_does_not_freeze(panda):
    """Hand targets of random configurations, self-collision avoidance, OSQP, strict: the level QPs
    OSQP called failed (solver_failed, v = 0: the robot froze) are feasible; every step is solved,
    within the velocity limits, and the real-time distances stay ≥ 0."""
    from ik_toolkit.collision import CollisionModel

    rng = np.random.default_rng(1234)
    model, dt = CollisionModel.of(panda), 0.01
    statuses = []
    for _ in range(4):
        q = panda.home
        target = panda.frame_pose(panda.random_configuration(rng, margin=0.02), "panda_hand_tcp")
        ik = ikt.DifferentialIK(panda, [ikt.FrameTask("panda_hand_tcp", target), ikt.PostureTask(panda.home, weight=1e-6, priority=1)],
                                [ikt.JointLimits(), ikt.VelocityLimits(), ikt.CollisionAvoidance(pairs="self")],
                                backend="osqp", hierarchy="strict")
        for _ in range(150):
            step = ik.step(q, dt)
            statuses.append(step.status)
            assert np.all(np.abs(_rates(panda, q, step.q, dt)) <= panda.velocity_limit * (1 + 1e-9))
            panda.update(step.q)
            assert model.compute(panda, "self", 0.05).distance.min(initial=np.inf) >= 0.0
            q = step.q
    assert statuses.count(ikt.StepStatus.OK) == len(statuses)
