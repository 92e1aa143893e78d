"""The weighted differential-IK step: limits as invariants, reachability, singularities, backends."""

import numpy as np
import pinocchio as pin
import pytest

import ik_toolkit as ikt

pytestmark = pytest.mark.usefixtures("both_paths")  # each test on the compiled and the Python step (conftest.py)

FRAMES = {"ur5": "tool0", "panda": "panda_hand_tcp"}


def reach_stack(robot, frame, target, backend="daqp", accel=None):
    task = ikt.FrameTask(frame, target)
    constraints = [ikt.JointLimits(), ikt.VelocityLimits()]
    if accel is not None:
        constraints.append(ikt.AccelerationLimits(accel))
    ik = ikt.DifferentialIK(robot, [task, ikt.PostureTask(robot.home, weight=1e-6)], constraints, backend=backend)
    return task, ik


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_random_reaches_never_leave_limits(name, request, rng):
    robot = request.getfixturevalue(name)
    frame = FRAMES[name]
    lim, vmax = robot.limits, robot.velocity_limit
    reached = 0
    for _ in range(6):
        target = robot.frame_pose(robot.random_configuration(rng), frame)  # no margin: limits get hit
        task, ik = reach_stack(robot, frame, target)
        q = robot.random_configuration(rng, margin=0.02)
        first = None
        for _ in range(250):
            step = ik.step(q, 0.01)
            assert step.ok
            assert np.all(np.abs(step.v) <= vmax + 1e-12)
            x = step.q[lim.q_index]
            assert np.all(x >= lim.lower - 1e-9) and np.all(x <= lim.upper + 1e-9)
            q = step.q
            first = first or step.errors[task.name]["position"]
        final = step.errors[task.name]["position"]
        assert final < first  # progress on every target
        reached += final < 1e-3
    assert reached >= 2


def test_limits_hold_with_acceleration_limits(panda, rng):
    target = panda.frame_pose(panda.random_configuration(rng), "panda_hand_tcp")
    _, ik = reach_stack(panda, "panda_hand_tcp", target, accel=5.0)
    q, v_prev = panda.home, np.zeros(panda.nv)
    for _ in range(200):
        step = ik.step(q, 0.01)
        if step.status == ikt.StepStatus.OK:
            assert np.all(np.abs(step.v - v_prev) <= 5.0 * 0.01 + 1e-9)
        assert panda.within_limits(step.q, tol=1e-9)
        q, v_prev = step.q, step.v


@pytest.mark.parametrize("backend", ["daqp", "proxsuite", "osqp"])
def test_start_slightly_outside_limits_is_feasible(panda, backend):
    """ProxQP under Pink calls this infeasible; here the box always contains v = 0."""
    q = panda.home.copy()
    q[3] = panda.model.lowerPositionLimit[3] - 1e-6  # joint 4 just past its lower limit
    target = panda.frame_pose(panda.home, "panda_hand_tcp")
    target.translation[2] -= 0.3
    _, ik = reach_stack(panda, "panda_hand_tcp", target, backend=backend)
    start = q[3]
    for _ in range(20):
        step = ik.step(q, 0.01)
        assert step.status == ikt.StepStatus.OK, step.backend_status
        assert step.q[3] >= start - 1e-12  # moves back or stays, never further out
        q = step.q


def test_backends_agree_with_active_bounds(ur5, rng):
    target = ur5.frame_pose(ur5.random_configuration(rng), "tool0")
    vs = []
    for backend in ("daqp", "proxsuite", "osqp", "qpsolvers:proxqp"):
        _, ik = reach_stack(ur5, "tool0", target, backend=backend)
        step = ik.step(ur5.home, 0.01)
        assert step.ok
        vs.append(step.v)
    active = np.isclose(np.abs(vs[0]), ur5.velocity_limit).sum()
    assert active >= 1  # the comparison exercises the bounds
    for v in vs[1:]:
        assert np.allclose(v, vs[0], atol=1e-5)


def talos_balance_stack(talos):
    """Soles (1e4), a CoM 3 cm off (100) and the posture (1e-4): weights over eight decades and the
    legs at their velocity limits for the first steps (H's condition number is 1e9)."""
    q0 = talos.home
    talos.update(q0)
    com = talos.com() + [0.02, 0.01, -0.02]
    tasks = [ikt.FrameTask(f, talos.frame_pose(q0, f), weight=1e4, name=f) for f in ("left_sole_link", "right_sole_link")]
    return tasks + [ikt.CoMTask(com, weight=100.0), ikt.PostureTask(talos.home, weight=1e-4)]


@pytest.mark.parametrize("backend", ["proxsuite", "osqp", "qpsolvers:osqp", "qpsolvers:proxqp", "qpsolvers:clarabel"])
def test_every_backend_settles_as_fast_as_daqp(talos, backend):
    """Steps to rest (|v| < 1e-6) from the same start: each backend takes DAQP's count and DAQP's v
    at every step (ProxQP took 27 steps and drifted at 1e-5 rad/s, stopping 1e-2 rad/s short
    at its iteration limit; qpsolvers' OSQP, given no tolerance, never came to rest)."""
    def run(name):
        ik = ikt.DifferentialIK(talos, talos_balance_stack(talos), [ikt.JointLimits(), ikt.VelocityLimits()], backend=name)
        q, vs = talos.home, []
        for i in range(60):
            step = ik.step(q, 0.01)
            assert step.status == ikt.StepStatus.OK, (name, i, step.backend_status)
            q = step.q
            vs.append(step.v)
            if np.abs(step.v).max() < 1e-6:
                return i + 1, vs
        return None, vs

    settled, reference = run("daqp")
    assert settled is not None and settled > 5  # not at rest at once: the comparison means something
    steps, vs = run(backend)
    assert steps == settled
    assert max(np.abs(v - r).max() for v, r in zip(vs, reference)) < 1e-6


def test_polish_gives_the_kkt_point_of_a_backend_answer(rng):
    """Random strictly convex QPs with bounds, inequalities and equalities: from OSQP's answer at a
    loose 1e-3, the polish lands on DAQP's optimum (an independent active-set solver)."""
    from ik_toolkit.solvers.polish import polish
    from ik_toolkit.solvers.qp import DaqpBackend, OsqpBackend, QProblem

    loose = OsqpBackend(tolerance=1e-3)
    loose.exact = True  # (its raw answer)
    for _ in range(20):
        n = 12
        M = rng.normal(size=(n, n))
        qp = QProblem(M @ M.T * 10.0 ** rng.uniform(-3, 3) + 1e-6 * np.eye(n), rng.normal(size=n) * 10,
                      -rng.uniform(0.1, 1, n), rng.uniform(0.1, 1, n), rng.normal(size=(4, n)), rng.uniform(0, 1, 4),
                      rng.normal(size=(2, n)), rng.normal(scale=0.1, size=2))
        exact = DaqpBackend(tolerance=1e-12).solve(qp).x
        rough = loose.solve(qp).x
        x = polish(qp, rough)
        assert x is not None and qp.violation(x) < 1e-9
        assert np.abs(x - exact).max() < 1e-7 * (1.0 + np.abs(exact).max())


def test_unreachable_target_converges_to_closest_reachable_point(ur5, rng):
    base = ur5.frame_pose(ur5.home, "base_link").translation
    goal = base + np.array([3.0, 1.0, 1.5])  # far beyond the ~0.95 m reach
    task = ikt.PositionTask("tool0", goal)
    ik = ikt.DifferentialIK(ur5, [task, ikt.PostureTask(ur5.home, weight=1e-6)], [ikt.JointLimits(), ikt.VelocityLimits()])
    q = ur5.home
    errors = []
    for _ in range(400):
        step = ik.step(q, 0.01)
        assert step.ok
        q = step.q
        errors.append(step.errors[task.name]["norm"])
    assert np.all(np.diff(errors[:40]) <= 1e-9)  # monotone approach
    # At the stretched (singular) boundary the arm comes to rest (the gain-ratio damping, test_gain_ratio.py).
    assert np.ptp(errors[-50:]) < 1e-9
    # Independent estimate of the closest reachable distance: best of many random configurations.
    best = min(np.linalg.norm(ur5.frame_pose(ur5.random_configuration(rng), "tool0").translation - goal) for _ in range(3000))
    assert errors[-1] <= best + 1e-3


def test_singular_configuration_step_is_bounded(ur5):
    q = np.zeros(6)  # shoulder lift and elbow at 0: the UR5 arm is stretched
    assert ikt.analysis.analyse(ur5, q, "tool0").singular_values[-1] < 1e-6
    target = ur5.frame_pose(q, "tool0")
    target.translation += np.array([0.5, 0.0, 0.0])  # further along the stretched direction
    damping = 1e-6
    task = ikt.PositionTask("tool0", target.translation)
    ik = ikt.DifferentialIK(ur5, [task], [ikt.JointLimits()], damping=damping)
    step = ik.step(q, 0.01)
    rate = task.desired_rate(step.values[task.name].residual, 0.01)
    # DLS bound: ‖v‖ ≤ ‖ẋ*‖ / (2 √λ), whatever the singular values.
    assert np.all(np.isfinite(step.v))
    assert np.linalg.norm(step.v) <= np.linalg.norm(rate) / (2 * np.sqrt(damping)) + 1e-9
    limited = ikt.DifferentialIK(ur5, [task], [ikt.JointLimits(), ikt.VelocityLimits()], damping=damping)
    assert np.all(np.abs(limited.step(q, 0.01).v) <= ur5.velocity_limit + 1e-12)


def test_weighted_qp_matches_normal_equations(panda, rng):
    """Unconstrained, the step solves (Σ JᵀWJ + λI) v = Σ JᵀW ẋ* exactly."""
    q = panda.random_configuration(rng, margin=0.2)
    tasks = [ikt.FrameTask("panda_hand_tcp", panda.frame_pose(panda.random_configuration(rng), "panda_hand_tcp"),
                           position_weight=2.0, orientation_weight=0.5, gain=10.0),
             ikt.CoMTask(np.array([0.1, 0.0, 0.3]), weight=[1.0, 1.0, 0.0], gain=5.0),
             ikt.PostureTask(panda.home, weight=1e-3)]
    ik = ikt.DifferentialIK(panda, tasks, damping=1e-4)
    step = ik.step(q, 0.01)
    panda.update(q)
    H, b = 1e-4 * np.eye(panda.nv), np.zeros(panda.nv)
    for t in tasks:
        value = t.compute(panda)
        W = np.diag(t.weights)
        H += value.jacobian.T @ W @ value.jacobian
        b += value.jacobian.T @ W @ t.desired_rate(value.residual, 0.01)
    assert np.allclose(step.v, np.linalg.solve(H, b), atol=1e-8)
    assert np.allclose(step.q, pin.integrate(panda.model, q, step.v * 0.01))


def test_feedforward_is_tracked_exactly(ur5):
    q = ur5.home
    task = ikt.FrameTask("tool0", ur5.frame_pose(q, "tool0"), feedforward=[0.05, 0.0, 0.0, 0.0, 0.0, 0.1])
    ik = ikt.DifferentialIK(ur5, [task], damping=1e-12)
    step = ik.step(q, 0.01)
    ur5.update(q)
    J = ur5.frame_jacobian(ur5.frame_id("tool0"))
    assert np.allclose(J @ step.v, task.feedforward, atol=1e-8)  # zero residual: pure feed-forward


def test_talos_free_flyer_step(talos):
    q = talos.home
    lf = ikt.FrameTask("left_sole_link", talos.frame_pose(q, "left_sole_link"), position_weight=100, orientation_weight=100)
    rf = ikt.FrameTask("right_sole_link", talos.frame_pose(q, "right_sole_link"), position_weight=100, orientation_weight=100)
    target = talos.frame_pose(q, "gripper_right_base_link")
    target.translation += np.array([0.1, -0.1, 0.1])
    hand = ikt.FrameTask("gripper_right_base_link", target, orientation_weight=0.1)
    ik = ikt.DifferentialIK(talos, [lf, rf, hand, ikt.PostureTask(q, weight=1e-4)], [ikt.JointLimits(), ikt.VelocityLimits()])
    for _ in range(100):
        step = ik.step(q, 0.01)
        assert step.ok and talos.within_limits(step.q, tol=1e-9)
        q = step.q
    assert abs(np.linalg.norm(q[3:7]) - 1.0) < 1e-12  # the base quaternion stays on the manifold
    assert step.errors[hand.name]["position"] < 2e-3


PLANAR_BASE_URDF = """<?xml version="1.0"?>
<robot name="planar_base_arm">
  <link name="world"/>
  <link name="base"><inertial><mass value="5"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="upper"><inertial><mass value="1"/><origin xyz="0 0 0.2"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="fore"><inertial><mass value="1"/><origin xyz="0 0 0.15"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="tool"/>
  <joint name="mobile" type="planar"><parent link="world"/><child link="base"/><axis xyz="0 0 1"/></joint>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/><origin xyz="0.1 0 0.3"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="10" velocity="2"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="fore"/><origin xyz="0 0 0.4"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="10" velocity="2"/></joint>
  <joint name="tool_joint" type="fixed"><parent link="fore"/><child link="tool"/><origin xyz="0 0 0.3"/></joint>
</robot>
"""


def test_planar_root_joint_is_a_floating_base(tmp_path, rng):
    """A URDF whose root joint is planar (x, y, heading; a mobile base): the base is found by its
    joint type, PostureTask leaves it free, and a target 1.5 m away is reached by driving there
    with the arm at its posture (the posture pulled the base back: the weighted step left the tool
    0.65 m short, the strict one bent the arm)."""
    urdf = tmp_path / "planar_base.urdf"
    urdf.write_text(PLANAR_BASE_URDF)
    robot = ikt.Robot.from_urdf(urdf)
    assert (robot.nq, robot.nv) == (6, 5) and robot.has_floating_base
    assert robot.floating_base_joints == [robot.joint_id("mobile")]
    assert list(robot.floating_base_v_index) == [0, 1, 2]
    q = robot.random_configuration(rng)
    assert np.linalg.norm(q[2:4]) == pytest.approx(1.0) and robot.within_limits(q)
    posture = ikt.PostureTask(robot.neutral(), weight=1.0)
    start = robot.frame_pose(robot.neutral(), "tool")
    goal = start.translation + [1.5, 0.5, 0.0]  # out of the arm's reach: the base must move
    task = ikt.PositionTask("tool", goal)
    for hierarchy in ("weighted", "strict"):
        posture.priority = 0 if hierarchy == "weighted" else 1
        ik = ikt.DifferentialIK(robot, [task, posture], [ikt.JointLimits(), ikt.VelocityLimits()], hierarchy=hierarchy)
        assert posture.dim == 2 and not posture.jacobian(robot.update(robot.neutral()))[:, :3].any()
        q = robot.neutral()
        for _ in range(300):
            q = ik.step(q, 0.01).q
        assert np.linalg.norm(robot.frame_pose(q, "tool").translation - goal) < 1e-6, hierarchy
        assert np.abs(q[4:]).max() < 1e-6  # the arm at its posture: the base drove there
    # the metric's "floating_base" group is the planar joint's three coordinates
    M = ikt.joint_metric(robot, {"floating_base": 4.0})
    assert list(M) == [4.0, 4.0, 4.0, 1.0, 1.0]
