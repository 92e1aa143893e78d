"""The Levenberg–Marquardt damping of the weighted step (solvers/gain_ratio.py).

Without it, an arm stuck at a singular boundary facing a target it cannot reach swings between
its velocity limits at every step; with it, it comes to rest, closer to the target. Where every
step lowers the tasks' merit it leaves the damping and the steps as they were.
"""

import numpy as np
import pytest

import ik_toolkit as ikt

pytestmark = pytest.mark.usefixtures("both_paths")  # each test on the compiled and the Python step (conftest.py)

DT = 0.01


def run(robot, tasks, steps, adapt, q=None, constraints=None):
    """(configurations, velocities, largest λ) of `steps` steps from q (default home)."""
    constraints = constraints if constraints is not None else [ikt.JointLimits(), ikt.VelocityLimits()]
    ik = ikt.DifferentialIK(robot, tasks, constraints, adapt_damping=adapt)
    q = robot.home if q is None else q
    qs, vs, lam = [], [], ik.damping
    for _ in range(steps):
        step = ik.step(q, DT)
        assert step.ok
        q = step.q
        qs.append(q)
        vs.append(step.v)
        if adapt:
            lam = max(lam, ik.damping_control.value)
    return np.array(qs), np.array(vs), lam


def position_error(robot, q, frame, goal):
    return float(np.linalg.norm(robot.frame_pose(q, frame).translation - goal))


def test_an_unreachable_target_at_the_stretched_boundary_comes_to_rest(ur5):
    goal = ur5.frame_pose(ur5.home, "base_link").translation + np.array([3.0, 1.0, 1.5])  # 3.5 m away, reach 0.95 m
    stack = lambda: [ikt.PositionTask("tool0", goal), ikt.PostureTask(ur5.home, weight=1e-6)]
    qs_fixed, vs_fixed, _ = run(ur5, stack(), 400, adapt=False)
    qs, vs, lam = run(ur5, stack(), 400, adapt=True)
    # fixed damping: the elbow swings through 0 between the velocity limits, step after step
    assert (np.abs(vs_fixed[-50:]) >= 0.99 * ur5.velocity_limit).any(axis=1).all()  # some joint at its limit
    assert (np.sign(vs_fixed[-50:-1, 2]) == -np.sign(vs_fixed[-49:, 2])).all()
    # adaptive: at rest, and nearer the target than anywhere the swinging arm went
    assert np.abs(vs[-50:]).max() < 1e-6
    errors_fixed = [position_error(ur5, q, "tool0", goal) for q in qs_fixed[-50:]]
    assert position_error(ur5, qs[-1], "tool0", goal) < min(errors_fixed) - 1e-4
    assert lam > 1.0  # it took λ far above the default 1e-6


def test_a_random_target_with_the_elbow_stuck_straight_comes_to_rest(ur5):
    """A target drawn from a configuration (so reachable), approached from home: the arm
    stretches its elbow and stops there, a local minimum, swinging without the adaptation."""
    rng = np.random.default_rng(1)
    goal = [ur5.frame_pose(ur5.random_configuration(rng), "tool0") for _ in range(13)][12]
    stack = lambda: [ikt.FrameTask("tool0", goal), ikt.PostureTask(ur5.home, weight=1e-6)]
    qs_fixed, vs_fixed, _ = run(ur5, stack(), 300, adapt=False)
    qs, vs, _ = run(ur5, stack(), 300, adapt=True)
    assert abs(qs_fixed[-1][2]) < 0.05  # elbow straight
    assert (np.abs(vs_fixed[-20:]) >= 0.99 * ur5.velocity_limit).any(axis=1).all()
    assert np.abs(vs[-20:]).max() < 1e-6
    errors_fixed = [position_error(ur5, q, "tool0", goal.translation) for q in qs_fixed[-20:]]
    assert position_error(ur5, qs[-1], "tool0", goal.translation) <= min(errors_fixed)


@pytest.mark.parametrize("name, frame", [("ur5", "tool0"), ("panda", "panda_hand_tcp")])
def test_reachable_targets_keep_the_damping_and_their_steps(name, frame, request):
    """On most random reaches no step raises the merit: λ stays the damping and the trajectory is
    the fixed-damping one, bit for bit; on every reach the final errors agree to 1e-6 m."""
    robot = request.getfixturevalue(name)
    rng = np.random.default_rng(3)
    unchanged = 0
    for _ in range(12):
        goal = robot.frame_pose(robot.random_configuration(rng), frame)
        stack = lambda: [ikt.FrameTask(frame, goal), ikt.PostureTask(robot.home, weight=1e-6)]
        qs_fixed, _, _ = run(robot, stack(), 150, adapt=False)
        qs, _, lam = run(robot, stack(), 150, adapt=True)
        if lam == 1e-6:
            unchanged += 1
            assert np.array_equal(qs, qs_fixed)
        final = [position_error(robot, x[-1], frame, goal.translation) for x in (qs, qs_fixed)]
        assert final[0] <= final[1] + 1e-6
    assert unchanged >= 9


def test_a_new_target_or_another_start_is_not_read_as_a_failed_prediction(ur5):
    goal = ur5.frame_pose(ur5.home, "tool0").translation + np.array([0.05, 0.0, 0.0])
    far = goal + np.array([0.0, 0.3, 0.0])

    def first_step():
        task = ikt.PositionTask("tool0", goal)
        ik = ikt.DifferentialIK(ur5, [task], [ikt.JointLimits(), ikt.VelocityLimits()])
        return task, ik, ik.step(ur5.home, DT).q

    task, ik, q1 = first_step()  # a new target: the merit jumps, nothing was mispredicted
    task.set_target(far)
    ik.step(q1, DT)
    assert ik.damping_control.value == ik.damping
    task, ik, q1 = first_step()  # another start than the step returned
    task.set_target(goal)  # (the same values in a new object: also a new target)
    ik.step(ur5.home, DT)
    assert ik.damping_control.value == ik.damping
    task, ik, q1 = first_step()  # an in-place edit of the target is not seen: read as a failed prediction
    task.target[:] = far
    ik.step(q1, DT)
    assert ik.damping_control.value > ik.damping
    ik.reset()
    assert ik.damping_control.value == ik.damping


def test_talos_hand_out_of_reach_weighted_stack_settles(talos):
    q0 = talos.home
    hand = talos.frame_pose(q0, "gripper_right_base_link").translation
    talos.update(q0)
    com = talos.com().copy()

    def stack():
        tasks = [ikt.FrameTask(f, talos.frame_pose(q0, f), weight=1e4, name=f) for f in ("left_sole_link", "right_sole_link")]
        return tasks + [ikt.CoMTask(com, weight=100.0), ikt.PositionTask("gripper_right_base_link", hand + [2.0, -1.0, 0.5]),
                        ikt.PostureTask(q0, weight=1e-4)]

    _, vs_fixed, _ = run(talos, stack(), 400, adapt=False)
    qs, vs, _ = run(talos, stack(), 400, adapt=True)
    assert np.abs(vs_fixed[-50:]).max() > 5.0  # legs and torso swing at their velocity limits
    assert np.abs(vs[-50:]).max() < 0.1
    for f in ("left_sole_link", "right_sole_link"):  # (the feet stay where the weights hold them)
        assert np.linalg.norm(talos.frame_pose(qs[-1], f).translation - talos.frame_pose(q0, f).translation) < 5e-3


@pytest.mark.parametrize("backend", ["daqp", "proxsuite"])
def test_strict_stack_with_the_hand_last_settles_and_keeps_the_feet(talos, backend):
    """Soles at priority 0, CoM at 1, a hand out of reach last: the last level's damping adapts,
    the levels above stay exact (their damping 0), and the swing stops."""
    q0 = talos.home
    hand = talos.frame_pose(q0, "gripper_right_base_link").translation
    talos.update(q0)
    com = talos.com().copy()
    feet = {f: talos.frame_pose(q0, f) for f in ("left_sole_link", "right_sole_link")}

    def run_strict(adapt):
        tasks = [ikt.FrameTask(f, feet[f], priority=0, name=f) for f in feet]
        tasks += [ikt.CoMTask(com, priority=1), ikt.PositionTask("gripper_right_base_link", hand + [2.0, -1.0, 0.5], priority=2)]
        ik = ikt.DifferentialIK(talos, tasks, [ikt.JointLimits(), ikt.VelocityLimits()], backend=backend,
                                hierarchy="strict", adapt_damping=adapt)
        q, vs, drift = q0, [], 0.0
        for _ in range(400):
            step = ik.step(q, DT)
            q = step.q
            vs.append(step.v)
            drift = max(drift, *(np.linalg.norm(talos.frame_pose(q, f).translation - feet[f].translation) for f in feet))
        return np.array(vs), drift, ik

    vs_fixed, _, _ = run_strict(False)
    vs, drift, ik = run_strict(True)
    assert np.abs(vs_fixed[-50:]).max() > 5.0
    assert np.abs(vs[-50:]).max() < 0.05
    assert drift < 1e-6  # the soles' level is untouched
    assert ik.cascade.damping_control.value > ik.damping


def test_a_robot_that_follows_with_measurement_noise_still_comes_to_rest(ur5):
    """The step starts from a 'measured' configuration: the returned one plus 1e-6 rad of noise."""
    goal = ur5.frame_pose(ur5.home, "base_link").translation + np.array([3.0, 1.0, 1.5])
    rng = np.random.default_rng(0)
    speeds = {}
    for adapt in (False, True):
        ik = ikt.DifferentialIK(ur5, [ikt.PositionTask("tool0", goal), ikt.PostureTask(ur5.home, weight=1e-6)],
                                [ikt.JointLimits(), ikt.VelocityLimits()], adapt_damping=adapt)
        q, vs = ur5.home, []
        for _ in range(400):
            step = ik.step(q, DT)
            q = step.q + rng.normal(0.0, 1e-6, ur5.nq)
            vs.append(step.v)
        speeds[adapt] = np.abs(np.array(vs[-50:])).max()
    assert speeds[False] > 3.0
    assert speeds[True] < 1e-2


def test_a_new_target_starts_the_damping_over(ur5):
    goal = ur5.frame_pose(ur5.home, "base_link").translation + np.array([3.0, 1.0, 1.5])
    task = ikt.PositionTask("tool0", goal)
    ik = ikt.DifferentialIK(ur5, [task, ikt.PostureTask(ur5.home, weight=1e-6)], [ikt.JointLimits(), ikt.VelocityLimits()])
    q = ur5.home
    for _ in range(200):
        q = ik.step(q, DT).q
    assert ik.damping_control.value > 1.0
    reachable = ur5.frame_pose(ur5.home, "tool0").translation + np.array([0.1, 0.05, -0.05])
    task.set_target(reachable)
    ik.step(q, DT)
    assert ik.damping_control.value == ik.damping  # not the damping of the old, unreachable target
    for _ in range(150):
        q = ik.step(q, DT).q
    assert position_error(ur5, q, "tool0", reachable) < 1e-4
