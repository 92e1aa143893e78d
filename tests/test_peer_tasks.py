"""What Pink and mink users find there: targets from a configuration, configurations from joint
names, joint velocity / low acceleration / coupling / manipulability tasks, a distance between two
frames, and the refusal of a start outside the limits."""

import numpy as np
import pinocchio as pin
import pytest

import ik_toolkit as ikt
from conftest import fd_jacobian
from ik_toolkit.errors import DimensionError, InvalidSettingError, OutsideLimitsError, UnknownNameError
from ik_toolkit.tasks.manipulability import ManipulabilityTask


# ------------------------------------------------------------------ set_target_from_configuration
def target_tasks(frame, other):
    return [
        ikt.FrameTask(frame), ikt.FrameTask(frame, pose_error="se3"), ikt.RelativeFrameTask(frame, other),
        ikt.PositionTask(frame, offset=[0.05, 0.0, 0.1]), ikt.RelativePositionTask(frame, other),
        ikt.OrientationTask(frame), ikt.OrientationTask(frame, orientation_error="euler"),
        ikt.VectorTask(frame, [1.0, 0.0, 0.0]), ikt.RelativeVectorTask(frame, other),
        ikt.AlignmentTask(frame, [1.0, 0.0, 0.0]), ikt.RelativeAlignmentTask(frame, other),
        ikt.CoMTask(), ikt.PostureTask(), ikt.PostureTask(include_floating_base=True),
        ikt.DualArmAbsoluteTask(frame, other), ikt.DualArmRelativeTask(frame, other),
        ManipulabilityTask(frame), ikt.JointCouplingTask({"arm_right_4_joint": 1.0, "arm_left_4_joint": -2.0}),
    ]


def test_every_task_with_a_target_takes_it_from_a_configuration(talos, rng):
    q0, q1 = talos.random_configuration(rng), talos.random_configuration(rng)
    for task in target_tasks("gripper_right_base_link", "gripper_left_base_link"):
        task.set_target_from_configuration(talos, q1)
        talos.update(q1)
        assert np.abs(task.residual(talos)).max() < 1e-9, task.name
        talos.update(q0)  # elsewhere the task is not met: the target is q1's, not the last update's
        assert np.abs(task.residual(talos)).max() > 1e-3, task.name


def test_a_task_without_a_target_says_so(ur5):
    with pytest.raises(InvalidSettingError, match="no target"):
        ikt.JointLimitPenetrationTask().set_target_from_configuration(ur5, ur5.home)
    with pytest.raises(DimensionError):
        ikt.CoMTask().set_target_from_configuration(ur5, np.zeros(3))


# ------------------------------------------------------------------ robot.configuration
def test_configuration_from_joint_names(ur5):
    q = ur5.configuration({"elbow_joint": 1.2, "wrist_3_joint": -0.5})
    expected = ur5.home
    expected[[2, 5]] = 1.2, -0.5
    assert np.array_equal(q, expected)
    base = ur5.random_configuration(np.random.default_rng(3))
    q = ur5.configuration({"shoulder_pan_joint": 0.25}, base=base)
    assert q[0] == 0.25 and np.array_equal(q[1:], base[1:])
    with pytest.raises(UnknownNameError, match="closest: elbow_joint"):
        ur5.configuration({"elbo_joint": 1.0})
    with pytest.raises(DimensionError, match="takes 1"):
        ur5.configuration({"elbow_joint": [1.0, 2.0]})
    with pytest.raises(InvalidSettingError, match="dict joint name"):
        ur5.configuration([("elbow_joint", 1.0)])


def test_configuration_by_joint_type(talos):
    M = pin.SE3(pin.exp3(np.array([0.1, -0.2, 0.3])), np.array([0.5, -0.1, 1.0]))
    q = talos.configuration({"root_joint": M, "arm_left_4_joint": -0.7})
    assert np.allclose(q[:7], pin.SE3ToXYZQUAT(M)) and q[talos.model.idx_qs[talos.joint_id("arm_left_4_joint")]] == -0.7
    q = talos.configuration({"root_joint": [0, 0, 1.0, 0, 0, 0, 1]})  # Pinocchio's coordinates
    assert np.allclose(q[:7], [0, 0, 1, 0, 0, 0, 1])
    # A continuous joint (angle -> cos, sin) and a planar root (x, y, θ), built here
    model = pin.Model()
    base = model.addJoint(0, pin.JointModelPlanar(), pin.SE3.Identity(), "base")
    wheel = model.addJoint(base, pin.JointModelRUBZ(), pin.SE3.Identity(), "wheel")
    for j in (base, wheel):
        model.appendBodyToJoint(j, pin.Inertia.FromSphere(1.0, 0.1), pin.SE3.Identity())
    robot = ikt.Robot(model)
    q = robot.configuration({"wheel": 2.5, "base": [1.0, -2.0, 0.5]})
    assert np.allclose(q[4:], [np.cos(2.5), np.sin(2.5)])
    assert np.allclose(q[:4], [1.0, -2.0, np.cos(0.5), np.sin(0.5)])
    assert np.allclose(robot.configuration({"wheel": [0.0, 1.0]})[4:], [0.0, 1.0])
    with pytest.raises(DimensionError, match="2 \\(coordinates\\) or 1 \\(with angles\\)"):
        robot.configuration({"wheel": [1.0, 2.0, 3.0]})
    with pytest.raises(DimensionError, match="not a free flyer"):
        robot.configuration({"base": pin.SE3.Identity()})


# ------------------------------------------------------------------ the new tasks' Jacobians
def new_tasks(frame):
    return [ManipulabilityTask(frame, 0.0), ManipulabilityTask(frame, 0.0, rows="linear"),
            ManipulabilityTask(frame, 0.0, rows="angular")]


@pytest.mark.parametrize("name,frame", [("ur5", "tool0"), ("panda", "panda_hand_tcp"), ("talos", "gripper_right_base_link")])
def test_manipulability_gradient_matches_finite_differences(name, frame, request, rng):
    robot = request.getfixturevalue(name)
    for _ in range(3):
        q = robot.random_configuration(rng)
        for task in new_tasks(frame):
            robot.update(q)
            value = task.compute(robot)
            J = robot.frame_jacobian(frame)[{"all": slice(0, 6), "linear": slice(0, 3), "angular": slice(3, 6)}[task.rows]]
            assert value.residual[0] == pytest.approx(np.sqrt(np.linalg.det(J @ J.T)), rel=1e-9)  # Yoshikawa's w
            J_fd = fd_jacobian(robot, task, q)
            err = np.abs(value.jacobian - J_fd).max() / max(1e-3, np.abs(J_fd).max())
            assert err <= 1e-6, f"{task.name} ({task.rows}) on {name}: {err:.2e}"


def test_manipulability_task_climbs(ur5):
    task = ManipulabilityTask("tool0", rows="linear")
    q = ur5.configuration({"elbow_joint": 0.3})  # nearly stretched: low manipulability
    w0 = task.measure(ur5, q)
    task.set_target(2 * w0)
    ik = ikt.DifferentialIK(ur5, [task], [ikt.JointLimits(), ikt.VelocityLimits()], damping=1e-4)
    for _ in range(100):
        q = ik.step(q, 0.01).q
    assert task.measure(ur5, q) == pytest.approx(2 * w0, rel=1e-3)
    with pytest.raises(InvalidSettingError, match="rows"):
        ManipulabilityTask("tool0", rows="position")


def test_joint_coupling_task(panda, rng):
    coupling = {"panda_joint2": 1.0, "panda_joint4": 0.5}
    task = ikt.JointCouplingTask(coupling, target=-0.6)
    q = panda.random_configuration(rng)
    panda.update(q)
    value = task.compute(panda)
    assert value.residual[0] == pytest.approx(q[1] + 0.5 * q[3] + 0.6)
    assert np.abs(value.jacobian - fd_jacobian(panda, task, q)).max() < 1e-8
    # Held exactly at priority 0 while the hand reaches
    task.set_target_from_configuration(panda, panda.home)
    b = task.target
    goal = panda.frame_pose(panda.home, "panda_hand_tcp")
    goal.translation += [0.1, 0.1, -0.1]
    hand = ikt.FrameTask("panda_hand_tcp", goal, priority=1)
    ik = ikt.DifferentialIK(panda, [task, hand, ikt.PostureTask(weight=1e-6, priority=2)],
                            [ikt.JointLimits(), ikt.VelocityLimits()], hierarchy="strict")
    q = panda.home
    for _ in range(200):
        q = ik.step(q, 0.01).q
        assert abs(q[1] + 0.5 * q[3] - b) < 1e-9
    assert np.linalg.norm(panda.frame_pose(q, "panda_hand_tcp").translation - goal.translation) < 1e-3
    with pytest.raises(DimensionError, match="1-dof"):
        ikt.DifferentialIK(ikt.load_robot("talos"), [ikt.JointCouplingTask({"root_joint": 1.0})])


def closed_form_step(robot, q, frame_task, velocity_rows, dt, damping):
    """argmin ‖J v − ẋ*‖²_W + Σ W_v ‖v_sel − v_d‖² + λ‖v‖², from the normal equations."""
    robot.update(q)
    value = frame_task.compute(robot)
    W = frame_task.weights
    H = value.jacobian.T @ (W[:, None] * value.jacobian) + damping * np.eye(robot.nv)
    g = value.jacobian.T @ (W * frame_task.desired_rate(value.residual, dt))
    for idx, w, v_d in velocity_rows:
        H[idx, idx] += w
        g[idx] += w * v_d
    return np.linalg.solve(H, g)


def test_joint_velocity_and_low_acceleration_tasks(ur5):
    q = ur5.home
    goal = ur5.frame_pose(q, "tool0")
    goal.translation += [0.1, -0.1, 0.05]
    hand = ikt.FrameTask("tool0", goal)
    # Damping of the wrist's velocity (weight 0.5 s²/rad²), towards 0.2 rad/s
    damp = ikt.JointVelocityTask(["wrist_1_joint", "wrist_2_joint"], velocity=0.2, weight=0.5)
    ik = ikt.DifferentialIK(ur5, [hand, damp], damping=1e-6, adapt_damping=False)
    step = ik.step(q, 0.01)
    expected = closed_form_step(ur5, q, hand, [(np.array([3, 4]), 0.5, 0.2)], 0.01, 1e-6)
    assert np.allclose(step.v, expected, atol=1e-7)
    # Its Jacobian is the derivative of the step's displacement q ⊖ q_step at q_step
    ur5.update(q)
    J = damp.compute(ur5).jacobian
    for k in range(ur5.nv):
        dv = np.zeros(ur5.nv)
        dv[k] = 1e-6
        assert np.allclose(ur5.difference(q, ur5.integrate(q, dv))[[3, 4]] / 1e-6, J[:, k], atol=1e-9)
    # Low acceleration: the second step pays W ‖v − v_prev‖²
    smooth = ikt.LowAccelerationTask(weight=2.0)
    ik = ikt.DifferentialIK(ur5, [hand, smooth], damping=1e-6, adapt_damping=False)
    first = ik.step(q, 0.01)
    assert np.allclose(first.v, closed_form_step(ur5, q, hand, [(np.arange(6), 2.0, 0.0)], 0.01, 1e-6), atol=1e-7)
    second = ik.step(first.q, 0.01)
    expected = closed_form_step(ur5, first.q, hand, [(np.arange(6), 2.0, first.v)], 0.01, 1e-6)
    assert np.allclose(second.v, expected, atol=1e-7)
    # ... and the one given to step(v_prev=...)
    v_prev = np.full(6, 0.1)
    third = ik.step(first.q, 0.01, v_prev=v_prev)
    assert np.allclose(third.v, closed_form_step(ur5, first.q, hand, [(np.arange(6), 2.0, v_prev)], 0.01, 1e-6), atol=1e-7)


def test_velocity_tasks_at_the_top_of_a_strict_hierarchy_leave_the_step_alone(ur5):
    """The projection after integration corrects position-level drift: a velocity task has none."""
    hold = ikt.JointVelocityTask(["shoulder_pan_joint"], velocity=0.3, priority=0)
    goal = ur5.frame_pose(ur5.home, "tool0")
    goal.translation += [0.0, 0.0, 0.1]
    ik = ikt.DifferentialIK(ur5, [hold, ikt.PositionTask("tool0", goal.translation, priority=1)],
                            [ikt.JointLimits(), ikt.VelocityLimits()], hierarchy="strict")
    q = ur5.home
    for _ in range(5):
        step = ik.step(q, 0.01)
        assert step.v[0] == pytest.approx(0.3, abs=1e-9)
        assert ur5.difference(q, step.q)[0] == pytest.approx(0.003, abs=1e-12)
        q = step.q


# ------------------------------------------------------------------ distance between two frames
def test_frame_distance_constraint(talos):
    limit = ikt.FrameDistance("gripper_right_base_link", "gripper_left_base_link", min_distance=0.25,
                              offset_a=[0.0, 0.0, -0.05])
    limit.bind(talos)
    q = talos.home
    # ∂d/∂q against finite differences
    talos.update(q)
    d, J = limit.distance(talos)
    fd = np.zeros(talos.nv)
    for k in range(talos.nv):
        dv = np.zeros(talos.nv)
        dv[k] = 1e-6
        talos.update(talos.integrate(q, dv))
        plus = limit.distance(talos)[0]
        talos.update(talos.integrate(q, -dv))
        fd[k] = (plus - limit.distance(talos)[0]) / 2e-6
    assert np.abs(J - fd).max() < 1e-8
    # Both hands sent to the same point: the distance stops at 0.25 m
    meet = 0.5 * (talos.frame_pose(q, "gripper_right_base_link").translation + talos.frame_pose(q, "gripper_left_base_link").translation)
    tasks = [ikt.FrameTask("left_sole_link", talos.frame_pose(q, "left_sole_link"), weight=100.0, name="lf"),
             ikt.FrameTask("right_sole_link", talos.frame_pose(q, "right_sole_link"), weight=100.0, name="rf"),
             ikt.PositionTask("gripper_right_base_link", meet), ikt.PositionTask("gripper_left_base_link", meet),
             ikt.PostureTask(weight=1e-4)]
    ik = ikt.DifferentialIK(talos, tasks, [ikt.JointLimits(), ikt.VelocityLimits(), limit])
    free = ikt.DifferentialIK(talos, tasks, [ikt.JointLimits(), ikt.VelocityLimits()])
    q_free = q
    for _ in range(150):
        step = ik.step(q, 0.01)
        assert step.ok
        q = step.q
        q_free = free.step(q_free, 0.01).q
        talos.update(q)
        assert limit.distance(talos)[0] >= 0.25 - 2e-4  # first order: the second-order error of a step
    talos.update(q)
    assert limit.distance(talos)[0] == pytest.approx(0.25, abs=2e-3)  # it was the limit that stopped them
    talos.update(q_free)
    assert limit.distance(talos)[0] < 0.2
    with pytest.raises(InvalidSettingError):
        ikt.FrameDistance("a", "b", min_distance=0.5, max_distance=0.2)
    with pytest.raises(InvalidSettingError):
        ikt.FrameDistance("a", "b")


def test_frame_distance_max(panda):
    limit = ikt.FrameDistance("panda_hand_tcp", "panda_link0", max_distance=0.6)
    q = panda.home
    goal = panda.frame_pose(q, "panda_hand_tcp").translation * 3.0  # far out of that sphere
    ik = ikt.DifferentialIK(panda, [ikt.PositionTask("panda_hand_tcp", goal)], [ikt.JointLimits(), ikt.VelocityLimits(), limit])
    limit.bind(panda)
    for _ in range(200):
        q = ik.step(q, 0.01).q
        panda.update(q)
        assert limit.distance(panda)[0] <= 0.6 + 2e-4
    assert limit.distance(panda)[0] == pytest.approx(0.6, abs=1e-3)


# ------------------------------------------------------------------ a start outside the limits
def test_start_outside_limits_raise_or_recover(ur5):
    goal = ur5.frame_pose(ur5.home, "tool0")
    q = ur5.home
    q[2] = ur5.limits.upper[2] + 0.05
    strict = ikt.DifferentialIK(ur5, [ikt.FrameTask("tool0", goal)], [ikt.JointLimits()], start_outside_limits="raise")
    with pytest.raises(OutsideLimitsError, match="elbow_joint"):
        strict.step(q, 0.01)
    assert np.array_equal(strict.v_prev, np.zeros(6))  # refused before any state changed
    ik = ikt.DifferentialIK(ur5, [ikt.FrameTask("tool0", goal)], [ikt.JointLimits()])  # "recover", the default
    start = q[2]
    for _ in range(20):
        q = ik.step(q, 0.01).q
        assert q[2] <= start  # never further out
    assert ur5.within_limits(q)
    assert strict.step(ur5.home, 0.01).ok  # inside: steps as usual
    with pytest.raises(InvalidSettingError, match="start_outside_limits"):
        ikt.DifferentialIK(ur5, [], start_outside_limits="clip")


@pytest.mark.parametrize("hierarchy", ["weighted", "strict"])
def test_velocity_rows_stay_out_of_the_gain_ratio(ur5, hierarchy):
    """Their residual is 0 at every step: the damping's merit and its prediction leave them out."""
    goal = ur5.frame_pose(ur5.home, "tool0")
    goal.translation += [0.05, 0.0, 0.0]
    smooth = ikt.LowAccelerationTask(weight=0.1, priority=1)
    ik = ikt.DifferentialIK(ur5, [ikt.FrameTask("tool0", goal, priority=1), smooth], hierarchy=hierarchy)
    step = ik.step(ur5.home, 0.01)
    control = ik.damping_control or ik.cascade.damping_control
    w = control._expected[4]  # the row weights of the recorded prediction
    assert np.array_equal(w[:6], np.ones(6)) and np.array_equal(w[6:], np.zeros(6))
    assert step.ok
