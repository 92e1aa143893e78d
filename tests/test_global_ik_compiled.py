"""Global IK's descent in the compiled core (ik_toolkit._core.LMSolver) against the pure-Python reference.

Both paths run the same solves on budgets of iterations (deterministic: a time budget makes the
number of restarts depend on the machine's load) and must give the same iterates: the same q to
1e-9, the same number of iterations and restarts, the same success. Every solution is checked
independently (Robot.frame_pose, the URDF limits).
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin
import pytest

import ik_toolkit as ikt
from ik_toolkit import catalog
from ik_toolkit.global_ik import compiled as global_compiled
from ik_toolkit.global_ik.problem import IKProblem
from ik_toolkit.global_ik.solver import LMSettings
from ik_toolkit.solvers import compiled

TOL = 1e-5
needs_core = pytest.mark.skipif(compiled.core() is None or compiled.pure_python_forced(),
                                reason="the compiled core is not built, or IKT_PURE_PYTHON is set")
pytestmark = needs_core


def protocol(robot, frame: str, n: int, seed: int):
    """TRAC-IK protocol: mid-range seed, FK poses of configurations uniform within the limits."""
    lim = robot.limits
    mid = robot.neutral()
    mid[lim.q_index] = 0.5 * (lim.lower + lim.upper)
    samples = np.repeat(mid[None], n, axis=0)
    samples[:, lim.q_index] = np.random.default_rng(seed).uniform(lim.lower, lim.upper, size=(n, len(lim.lower)))
    return mid, [robot.frame_pose(q, frame) for q in samples]


def on_both_paths(monkeypatch, solve):
    """(Python-path result, compiled-path result) of solve(); the first ran no descent on the core,
    the second all of them."""
    taken = []
    solver_for = global_compiled.solver_for
    monkeypatch.setattr(global_compiled, "solver_for", lambda *args: taken.append(solver_for(*args)) or taken[-1])
    monkeypatch.setenv("IKT_PURE_PYTHON", "1")
    python = solve()
    assert taken and all(core is None for core in taken)
    taken.clear()
    monkeypatch.delenv("IKT_PURE_PYTHON")
    compiled_result = solve()
    assert taken and all(core is not None for core in taken)
    return python, compiled_result


def assert_same(a, b):
    assert b.success == a.success
    assert b.iterations == a.iterations and b.restarts == a.restarts
    np.testing.assert_allclose(b.q, a.q, rtol=0, atol=1e-9)


def assert_meets(robot, q, frame, target):
    """TRAC-IK's test, independently of the solver: every component within 1e-5, within the URDF limits."""
    M = robot.frame_pose(q, frame)
    if isinstance(target, pin.SE3):
        err = np.concatenate((M.translation - target.translation, pin.log3(M.rotation @ target.rotation.T)))
    else:
        err = M.translation - target
    assert np.max(np.abs(err)) <= TOL, err
    lo, hi, idx = robot.model.lowerPositionLimit, robot.model.upperPositionLimit, robot.limits.q_index
    assert np.all(q[idx] >= lo[idx]) and np.all(q[idx] <= hi[idx])


def test_the_clock_is_time_perf_counter():
    """The core reads deadlines that Python computed with time.perf_counter."""
    before = time.perf_counter()
    core_now = compiled.core().monotonic_seconds()
    after = time.perf_counter()
    assert before - 1e-6 <= core_now <= after + 1e-6


def test_evaluate_and_start_scores_match_the_problem(panda):
    """The core's residual, weighted residual and Jacobian, and restart scores, equal IKProblem's
    for a pose, a position, a point off a frame and two frames at once."""
    rng = np.random.default_rng(3)
    q = panda.random_configuration(rng)
    pose = panda.frame_pose(panda.random_configuration(rng), "panda_hand_tcp")
    cases = [
        {"panda_hand_tcp": pose},
        {"panda_hand_tcp": pose.translation},
        {"panda_hand_tcp": pose, "panda_link4": np.array([0.2, 0.1, 0.5])},
        [ikt.PositionTask("panda_link7", pose.translation, offset=[0.0, 0.05, 0.1]),
         ikt.FrameTask("panda_hand_tcp", pose, weight=[2.0, 2.0, 2.0, 0.5, 0.5, 0.0])],
    ]
    for targets in cases:
        problem = IKProblem(panda, targets)
        assert problem.frames is not None
        solver = global_compiled.solver_for(problem, LMSettings())
        for mine, theirs in zip(solver.evaluate(q), problem.evaluate(q)):
            np.testing.assert_allclose(mine, theirs, rtol=0, atol=1e-13)
        Q = problem.joints.sample(rng, q, 0.8, count=16)
        np.testing.assert_allclose(solver.start_scores(Q), problem.start_scores(Q), rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("name, frame", [("ur5", "tool0"), ("panda", "panda_hand_tcp")])
def test_trac_ik_solves_are_the_same_on_both_paths(monkeypatch, name, frame):
    """150 TRAC-IK targets with 300 iterations each: the same q, iterations and restarts on both
    paths; every success meets the protocol. Short descents (attempt_iterations 8) force restarts,
    revisits and unfolds on the same targets."""
    robot = ikt.load_robot(name)
    mid, targets = protocol(robot, frame, 150, seed=5)
    for settings in (LMSettings(), LMSettings(attempt_iterations=8)):
        solved = restarts = 0
        for i, target in enumerate(targets):
            python, core = on_both_paths(monkeypatch, lambda: ikt.solve_ik(
                robot, {frame: target}, seed=mid, timeout=None, max_iterations=300, rng=i, method="numeric",
                settings=settings))
            assert_same(python, core)
            if core.success:
                assert_meets(robot, core.q, frame, target)
                assert core.errors[frame]["max"] <= TOL
                solved += 1
            restarts += core.restarts
        assert solved >= 148, (name, settings, solved)
        assert restarts >= 10  # the restarts' random draws are covered


def test_positions_points_and_several_frames_are_the_same(monkeypatch, panda):
    """Task lists of frame goals (weights, a zero-weight row, a point off a frame) and dict targets
    with two frames take the core, with the Python path's iterates."""
    rng = np.random.default_rng(8)
    for i in range(12):
        q = panda.random_configuration(rng)
        pose, elbow = panda.frame_pose(q, "panda_hand_tcp"), panda.frame_pose(q, "panda_link4").translation
        point = panda.frame_pose(q, "panda_link7").act(np.array([0.0, 0.05, 0.1]))
        for targets in ({"panda_hand_tcp": pose.translation}, {"panda_hand_tcp": pose, "panda_link4": elbow},
                        [ikt.PositionTask("panda_link7", point, offset=[0.0, 0.05, 0.1]),
                         ikt.FrameTask("panda_hand_tcp", pose, weight=[1.0, 1.0, 1.0, 0.5, 0.5, 0.0])]):
            python, core = on_both_paths(monkeypatch, lambda: ikt.solve_ik(
                panda, targets, timeout=None, max_iterations=400, rng=i))
            assert_same(python, core)
            assert core.success
            if isinstance(targets, dict):
                for frame, target in targets.items():
                    assert_meets(panda, core.q, frame, target)
            else:
                assert np.max(np.abs(panda.frame_pose(core.q, "panda_link7").act(np.array([0.0, 0.05, 0.1])) - point)) <= TOL
                assert_meets(panda, core.q, "panda_hand_tcp", pose.translation)  # (weight 0 on one rotation row only)


def test_continuous_joints_are_the_same():
    """Kinova Jaco (three continuous joints: q ⊕ dq on the manifold, restarts at uniform angles)."""
    robot = ikt.Robot.from_urdf(catalog.example_robot_data_dir() / "kinova_description/robots/kinova.urdf")
    frame = "j2s6s200_end_effector"
    rng = np.random.default_rng(11)
    monkeypatch = pytest.MonkeyPatch()
    try:
        for i in range(10):
            target = robot.frame_pose(robot.random_configuration(rng), frame)
            python, core = on_both_paths(monkeypatch, lambda: ikt.solve_ik(
                robot, {frame: target}, timeout=None, max_iterations=600, rng=i, method="numeric"))
            assert_same(python, core)
            if core.success:
                assert_meets(robot, core.q, frame, target)
                pairs = [robot.model.idx_qs[j] for j in range(1, robot.model.njoints) if robot.model.nqs[j] == 2]
                assert len(pairs) == 3
                np.testing.assert_allclose([np.hypot(*core.q[k:k + 2]) for k in pairs], 1.0, rtol=0, atol=1e-12)
    finally:
        monkeypatch.undo()


def test_unreachable_target_on_the_core(monkeypatch, ur5):
    """Out of reach: both paths end with the same best configuration, within the limits, on the
    whole iteration budget; with a time budget only, the core returns in about that time."""
    far = pin.SE3(np.eye(3), np.array([3.0, 0.0, 0.5]))
    python, core = on_both_paths(monkeypatch, lambda: ikt.solve_ik(
        ur5, {"tool0": far}, timeout=None, max_iterations=200, method="numeric"))
    assert_same(python, core)
    assert not core.success and core.iterations == 200 and core.restarts >= 1
    lim = ur5.limits
    assert np.all(core.q[lim.q_index] >= lim.lower) and np.all(core.q[lim.q_index] <= lim.upper)
    timed = ikt.solve_ik(ur5, {"tool0": far}, timeout=0.01, method="numeric")
    assert not timed.success and timed.iterations > 0


def test_all_solutions_are_the_same(monkeypatch, ur5):
    """The descents of all_solutions (method="numeric") on the core: the same branches."""
    q = np.array([0.3, -1.0, 1.2, -0.5, 0.8, 0.1])
    target = ur5.frame_pose(q, "tool0")
    python, core = on_both_paths(monkeypatch, lambda: ikt.all_solutions(
        ur5, {"tool0": target}, attempts=60, timeout=None, method="numeric", rng=2))
    assert len(core) == len(python) >= 4
    for a, b in zip(python, core):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-9)
        assert_meets(ur5, b, "tool0", target)


def test_collision_filter_runs_through_the_core(monkeypatch, panda):
    """collision=True: the filter's verdicts come back into the core's loop; the same answer as Python's."""
    rng = np.random.default_rng(4)
    target = panda.frame_pose(panda.random_configuration(rng), "panda_hand_tcp")
    python, core = on_both_paths(monkeypatch, lambda: ikt.solve_ik(
        panda, {"panda_hand_tcp": target}, timeout=None, max_iterations=300, rng=1, method="numeric", collision=True))
    assert_same(python, core)
    assert core.reason == python.reason


def test_goals_with_a_posture_preference_are_the_same(monkeypatch, panda):
    """A hand goal with a PostureTask at priority 1: the descents on the core (the task's own
    orientation Jacobian, Jlog3ᵀ J_ω), then the null-space refinement in Python; the same answer."""
    rng = np.random.default_rng(6)
    for i in range(6):
        target = panda.frame_pose(panda.random_configuration(rng), "panda_hand_tcp")
        tasks = [ikt.FrameTask("panda_hand_tcp", target), ikt.PostureTask(panda.home, priority=1)]
        problem = IKProblem(panda, tasks)
        assert problem.frames is None and problem.task_frames is not None
        solver = global_compiled.solver_for(problem, LMSettings())
        q = panda.random_configuration(rng)
        for mine, theirs in zip(solver.evaluate(q), problem.evaluate(q)):
            np.testing.assert_allclose(mine, theirs, rtol=0, atol=1e-12)
        Q = problem.joints.sample(rng, q, 0.8, count=4)
        np.testing.assert_allclose(solver.start_scores(Q), problem.start_scores(Q), rtol=1e-12)
        python, core = on_both_paths(monkeypatch, lambda: ikt.solve_ik(
            panda, tasks, timeout=None, max_iterations=300, rng=i))
        assert_same(python, core)
        assert core.success
        assert_meets(panda, core.q, "panda_hand_tcp", target)
