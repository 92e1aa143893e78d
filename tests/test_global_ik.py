"""Global IK: solve_ik (TRAC-IK protocol), all_solutions (DeMers & Kreutz-Delgado's branches), bad input.

The TRAC-IK protocol (docs/benchmarks.md §3) is run with an iteration budget instead of its
5 ms timeout so that the test does not depend on the machine's load; the timed figures
are in benchmarks/global_ik.py.
"""

import numpy as np
import pinocchio as pin
import pytest

import ik_toolkit as ikt
from ik_toolkit import catalog
from ik_toolkit.dh import dh_transform
from ik_toolkit.global_ik.problem import IKProblem

TOL = 1e-5


def components(robot, q, frame, target: pin.SE3) -> np.ndarray:
    """TRAC-IK's six Cartesian errors: position difference (m) and error rotation vector (rad), world axes."""
    M = robot.frame_pose(q, frame)
    return np.concatenate((M.translation - target.translation, pin.log3(M.rotation @ target.rotation.T)))


def within_urdf_limits(robot, q) -> bool:
    lo, hi = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    lim = robot.limits
    return bool(np.all(q[lim.q_index] >= lo[lim.q_index]) and np.all(q[lim.q_index] <= hi[lim.q_index]))


def assert_solution(robot, q, frame, target):
    err = components(robot, q, frame, target) if isinstance(target, pin.SE3) else robot.frame_pose(q, frame).translation - target
    assert np.max(np.abs(err)) <= TOL, err
    assert within_urdf_limits(robot, q)


def xarm7():
    return ikt.Robot.from_urdf(catalog.example_robot_data_dir() / "xarm_description/urdf/xarm7.urdf", name="xarm7")


# ---------------------------------------------------------------------- TRAC-IK protocol
@pytest.mark.parametrize("name, frame", [("ur5", "tool0"), ("panda", "panda_hand_tcp"), ("xarm7", "link_eef")])
def test_trac_ik_protocol(name, frame):
    """The descent (method="numeric"; the closed form is tested in test_analytic_ik.py). Uniform joint samples within the URDF limits, target = FK pose, start at mid-range: ≥ 99.8 %
    within 300 iterations and ≥ 99.95 % within 200 (5 ms hold about 200 iterations on a quiet
    2-core machine, 75-170 with another process on the second core). Here 2000 of the 2000 within 200 iterations for each robot, UR5 and Panda 1998
    within 150; the former descent (λ = μ‖e‖², 8 restart candidates, no revisit rule) left the
    Panda at 1998 within 200."""
    robot = xarm7() if name == "xarm7" else ikt.load_robot(name)
    lim = robot.limits
    mid = robot.neutral()
    mid[lim.q_index] = 0.5 * (lim.lower + lim.upper)
    rng = np.random.default_rng(7)
    n, solved, within_200 = 2000, 0, 0
    for i in range(n):
        q_sample = mid.copy()
        q_sample[lim.q_index] = rng.uniform(lim.lower, lim.upper)
        target = robot.frame_pose(q_sample, frame)
        result = ikt.solve_ik(robot, {frame: target}, seed=mid, timeout=None, max_iterations=300, rng=i, method="numeric")
        if result.success:
            assert_solution(robot, result.q, frame, target)  # success is never claimed falsely
            assert result.errors[frame]["max"] <= TOL
            solved += 1
            within_200 += result.iterations <= 200  # the same solve with max_iterations=200 succeeds: deterministic
    assert solved / n >= 0.998, f"{name}: {solved}/{n}"
    assert within_200 / n >= 0.9995, f"{name}: {within_200}/{n} within 200 iterations"


def test_steps_stop_at_limits_or_turn_by_two_pi(panda):
    """A step past a limit is clamped there and reported; a revolute coordinate far enough past
    turns by 2π into its range instead (same angle); a step inside needs nothing."""
    joints = IKProblem(panda, {"panda_hand_tcp": panda.frame_pose(panda.home, "panda_hand_tcp")}).joints
    q = panda.home.copy()
    q[3] = -0.1  # elbow 0.03 rad from its upper limit −0.0698
    dq = np.zeros(7)
    assert joints.move(q, dq + 0.01)[1] == ()
    dq[3] = 0.2
    q_new, blocked = joints.move(q, dq)
    assert blocked == (3,) and q_new[3] == panda.model.upperPositionLimit[3]
    dq[:] = 0.0
    q[0] = 2.8
    dq[0] = 1.0  # 0.9 rad past the upper limit 2.8973: 3.8 − 2π lies inside
    q_new, blocked = joints.move(q, dq)
    assert blocked == () and q_new[0] == pytest.approx(3.8 - 2 * np.pi)
    assert joints.within_limits(q_new) and not joints.within_limits(q + np.r_[dq, 0.0, 0.0])


def test_restarts_sample_the_middle_of_limited_ranges(panda, ur5):
    rng = np.random.default_rng(0)
    panda_joints = IKProblem(panda, {"panda_hand_tcp": panda.frame_pose(panda.home, "panda_hand_tcp")}).joints
    q = panda_joints.sample(rng, panda.home, 0.5, count=500)
    assert q.shape == (500, 9)
    quarter = 0.25 * (panda_joints.upper - panda_joints.lower)
    assert np.all(np.abs(q[:, :7] - panda_joints.middle) <= quarter)
    np.testing.assert_array_equal(q[:, 7:], np.tile(panda.home[7:], (500, 1)))  # fingers: inactive, at the seed
    # UR5 ranges of ±2π hold every angle twice: restarts draw them over the whole range.
    ur5_joints = IKProblem(ur5, {"tool0": ur5.frame_pose(ur5.home, "tool0")}).joints
    assert ur5_joints.full_turn.all()
    x = ur5_joints.sample(rng, ur5.home, 0.5, count=500)
    assert ur5_joints.sample(rng, ur5.home, 0.5).shape == (6,)
    assert np.any(np.abs(x - ur5_joints.middle) > 0.3 * (ur5_joints.upper - ur5_joints.lower), axis=0).all()


def test_restarts_descend_from_the_candidate_nearest_the_target(panda):
    from ik_toolkit.global_ik.solver import Budget, LMSettings, restart

    frame = "panda_hand_tcp"
    target = panda.frame_pose(panda.random_configuration(np.random.default_rng(2)), frame)
    problem = IKProblem(panda, {frame: target})
    settings = LMSettings()
    candidates = problem.joints.sample(np.random.default_rng(1), panda.home, settings.restart_spread,
                                       count=settings.restart_candidates)
    distances = [np.sum((panda.frame_pose(q, frame).translation - target.translation) ** 2) for q in candidates]
    np.testing.assert_allclose(problem.start_scores(candidates), distances, rtol=1e-12)
    budget = Budget(None, 10)
    q, (r, e, J) = restart(problem, np.random.default_rng(1), panda.home, budget, settings)
    np.testing.assert_array_equal(q, candidates[np.argmin(distances)])
    np.testing.assert_array_equal(r, problem.evaluate(q)[0])
    assert budget.iterations == 1  # the screening counts as one iteration
    assert restart(problem, np.random.default_rng(1), panda.home, Budget(None, 1), settings) is not None
    spent = Budget(None, 1)
    spent.spend()
    assert restart(problem, np.random.default_rng(1), panda.home, spent, settings) is None


def test_a_stall_at_a_singularity_unfolds():
    """A stretched planar arm with the target just inside its reach, along the arm: the residual
    is radial, Jᵀe = 0, and no damped step helps; moving along the weakest singular direction
    of J (bending the elbow) lets the descent converge."""
    from ik_toolkit.global_ik.solver import Budget, LMSettings, descend

    arm = ikt.Robot.from_dh([(1.0, 0.0, 0.0, 0.0), (0.8, 0.0, 0.0, 0.0)])
    target = np.array([1.799, 0.0, 0.0])
    problem = IKProblem(arm, {"ee": target})
    stuck = descend(problem, np.zeros(2), Budget(None, 200), LMSettings(unfold_step=0.0))
    assert not stuck.converged
    np.testing.assert_array_equal(stuck.q, 0.0)
    freed = descend(problem, np.zeros(2), Budget(None, 200), LMSettings())
    assert freed.converged
    assert_solution(arm, freed.q, "ee", target)


def test_a_restart_stops_where_an_earlier_descent_ended():
    """A planar arm reaching for a point out of reach: the descent stalls stretched towards it
    after 9 iterations. The same descent told to avoid that end stops at the first stall window
    within ``revisit_radius`` (0.3 rad) of it: iteration 6, 0.12 rad away; an end elsewhere
    changes nothing."""
    from ik_toolkit.global_ik.solver import Budget, LMSettings, descend

    arm = ikt.Robot.from_dh([(1.0, 0.0, 0.0, 0.0), (0.8, 0.0, 0.0, 0.0)])
    problem = IKProblem(arm, {"ee": np.array([2.5, 0.5, 0.0])})
    start, settings = np.array([0.3, 0.9]), LMSettings()
    runs = {}
    for label, avoid in (("free", None), ("again", "end"), ("elsewhere", "shifted")):
        budget = Budget(None, 200)
        if avoid is not None:
            end = runs["free"][0].q
            avoid = (end if avoid == "end" else end + 1.0)[None]
        runs[label] = descend(problem, start, budget, settings, avoid=avoid), budget.iterations
    (free, k_free), (again, k_again), (elsewhere, k_elsewhere) = runs["free"], runs["again"], runs["elsewhere"]
    assert not free.converged and k_free == 9
    assert k_again == 6 and not again.converged
    assert 0.1 < np.max(np.abs(again.q - free.q)) < settings.revisit_radius
    assert k_elsewhere == 9
    np.testing.assert_array_equal(elsewhere.q, free.q)


def test_panda_fingers_stay_at_the_seed(panda):
    """The TCP does not depend on the fingers (zero Jacobian columns): they keep their seed values."""
    seed = panda.home.copy()
    seed[7:] = [0.013, 0.031]
    target = panda.frame_pose(panda.random_configuration(np.random.default_rng(3)), "panda_hand_tcp")
    result = ikt.solve_ik(panda, {"panda_hand_tcp": target}, seed=seed, timeout=None, max_iterations=400)
    assert result.success
    assert_solution(panda, result.q, "panda_hand_tcp", target)
    np.testing.assert_array_equal(result.q[7:], [0.013, 0.031])


def test_result_reports_iterations_restarts_and_errors(ur5):
    target = ur5.frame_pose([0.3, -1.0, 1.2, -0.5, 0.8, 0.1], "tool0")
    result = ikt.solve_ik(ur5, {"tool0": target}, seed=ur5.home, timeout=None, max_iterations=300)
    assert result.success and result.iterations >= 1 and result.restarts >= 0 and result.time > 0
    err = components(ur5, result.q, "tool0", target)
    assert result.errors["tool0"]["position"] == pytest.approx(np.linalg.norm(err[:3]), abs=1e-12)
    assert result.errors["tool0"]["orientation"] == pytest.approx(np.linalg.norm(err[3:]), abs=1e-12)
    assert result.errors["tool0"]["max"] == pytest.approx(np.max(np.abs(err)), abs=1e-12)


def test_fast_frame_path_matches_the_tasks(panda):
    """The dict fast path: FrameTask / PositionTask residuals; Jacobian rows [J_v; J_ω] (J_ω: the
    log3 derivative at the goal)."""
    rng = np.random.default_rng(5)
    target = panda.frame_pose(panda.random_configuration(rng), "panda_hand_tcp")
    point = np.array([0.3, -0.2, 0.5])
    q = panda.random_configuration(rng)
    fast = IKProblem(panda, {"panda_hand_tcp": target, "panda_link5": point}, length_scale=0.5)
    r, e, J = fast.evaluate(q)
    # Position rows are weighted by 1/L = 2 in the descent, orientation rows by 1.
    w = np.array([2.0] * 3 + [1.0] * 3 + [2.0] * 3)
    np.testing.assert_allclose(e, w * r, atol=1e-15)
    J = J / w[:, None]
    panda.update(q)
    pose = ikt.FrameTask("panda_hand_tcp", target).compute(panda)
    position = ikt.PositionTask("panda_link5", point).compute(panda)
    np.testing.assert_allclose(r, np.concatenate((pose.residual, position.residual)), atol=1e-12)
    cols = fast.joints.active
    J_omega = panda.frame_jacobian("panda_hand_tcp")[3:]
    np.testing.assert_allclose(J, np.vstack((pose.jacobian[:3], J_omega, position.jacobian))[:, cols], atol=1e-12)
    # At the goal the exact orientation Jacobian of FrameTask is J_ω.
    panda.update(q)
    at_goal = ikt.FrameTask("panda_hand_tcp", panda.frame_pose(q, "panda_hand_tcp")).compute(panda)
    np.testing.assert_allclose(at_goal.jacobian[3:], panda.frame_jacobian("panda_hand_tcp")[3:], atol=1e-12)
    # An offset PositionTask given as a task takes the same fast path.
    task = ikt.PositionTask("panda_link7", point, offset=[0.0, 0.05, 0.1])
    r, _, J = IKProblem(panda, [task]).evaluate(q)
    value = task.compute(panda)
    np.testing.assert_allclose(r, value.residual, atol=1e-12)
    np.testing.assert_allclose(J, value.jacobian[:, IKProblem(panda, [task]).joints.active], atol=1e-12)


def test_position_only_target(panda):
    point = np.array([0.4, 0.2, 0.5])
    result = ikt.solve_ik(panda, {"panda_hand_tcp": point}, timeout=None, max_iterations=300)
    assert result.success
    assert_solution(panda, result.q, "panda_hand_tcp", point)
    assert set(result.errors["panda_hand_tcp"]) == {"position", "max"}


def test_weighted_tasks_and_zero_weight_rows(ur5):
    """A FrameTask with zero orientation weight is a position goal: only its position rows are tested."""
    target = pin.SE3(pin.rpy.rpyToMatrix(0.3, 2.0, -1.0), np.array([0.3, 0.2, 0.4]))
    task = ikt.FrameTask("tool0", target, position_weight=4.0, orientation_weight=0.0)
    result = ikt.solve_ik(ur5, [task], timeout=None, max_iterations=300)
    assert result.success
    p = ur5.frame_pose(result.q, "tool0").translation
    assert np.max(np.abs(p - target.translation)) <= TOL
    assert result.errors[task.name]["max"] <= TOL


def test_hand_goal_with_posture_preference(panda):
    """A PostureTask at priority 1 is minimised in the null space of the hand goal."""
    target = panda.frame_pose(np.array([0.5, -0.3, 0.2, -1.8, 0.4, 1.9, 0.3, 0.02, 0.02]), "panda_hand_tcp")
    hand = ikt.FrameTask("panda_hand_tcp", target)
    plain = ikt.solve_ik(panda, [hand], timeout=None, max_iterations=400)
    posture = ikt.PostureTask(panda.home, priority=1)
    preferred = ikt.solve_ik(panda, [hand, posture], timeout=None, max_iterations=400)
    assert plain.success and preferred.success
    assert_solution(panda, preferred.q, "panda_hand_tcp", target)
    cost = lambda q: np.linalg.norm((q - panda.home)[:7])  # noqa: E731
    assert cost(preferred.q) < cost(plain.q) - 1e-3
    assert "max" not in preferred.errors[posture.name]  # a preference is not part of the success test


def test_talos_hand_with_feet_fixed(talos):
    """Whole body: both soles held where they are, right gripper moved, posture preferred."""
    q0 = talos.postures["half_sitting"]
    feet = [ikt.FrameTask(f, talos.frame_pose(q0, f)) for f in ("left_sole_link", "right_sole_link")]
    hand0 = talos.frame_pose(q0, "gripper_right_base_link")
    target = pin.SE3(hand0.rotation, hand0.translation + np.array([0.15, -0.1, 0.1]))
    hand = ikt.FrameTask("gripper_right_base_link", target)
    result = ikt.solve_ik(talos, [*feet, hand, ikt.PostureTask(q0, priority=1)], seed=q0, timeout=None, max_iterations=300)
    assert result.success, result.errors
    for task in feet:
        assert_solution(talos, result.q, task.frame, task.target)
    assert_solution(talos, result.q, "gripper_right_base_link", target)
    assert np.linalg.norm(result.q[3:7]) == pytest.approx(1.0, abs=1e-12)


def test_continuous_joints():
    """Kinova Jaco (three continuous joints, nq = 9, nv = 6): steps integrate on the manifold."""
    robot = ikt.Robot.from_urdf(catalog.example_robot_data_dir() / "kinova_description/robots/kinova.urdf")
    frame = "j2s6s200_end_effector"
    rng = np.random.default_rng(11)
    solved = 0
    for i in range(20):
        target = robot.frame_pose(robot.random_configuration(rng), frame)
        result = ikt.solve_ik(robot, {frame: target}, timeout=None, max_iterations=600, rng=i)
        if result.success:
            assert_solution(robot, result.q, frame, target)
            solved += 1
    assert solved >= 19


def test_unreachable_target_returns_the_best_configuration(ur5):
    far = pin.SE3(np.eye(3), np.array([3.0, 0.0, 0.5]))
    result = ikt.solve_ik(ur5, {"tool0": far}, timeout=None, max_iterations=200, method="numeric")
    assert not result.success
    assert result.restarts >= 1 and result.iterations == 200
    assert within_urdf_limits(ur5, result.q)
    # Best found: the arm points at the target, so the distance is about 3 m minus the reach.
    start_error = np.linalg.norm(ur5.frame_pose(ur5.home, "tool0").translation - far.translation)
    assert result.errors["tool0"]["position"] < start_error - 0.3
    assert result.errors["tool0"]["position"] == pytest.approx(np.linalg.norm(
        ur5.frame_pose(result.q, "tool0").translation - far.translation), abs=1e-12)


def test_unreachable_within_timeout(ur5):
    """With a wall-time budget only, an unreachable target ends (no exception) with the best q."""
    far = pin.SE3(np.eye(3), np.array([3.0, 0.0, 0.5]))
    result = ikt.solve_ik(ur5, {"tool0": far}, timeout=0.01, method="numeric")
    assert not result.success and result.iterations >= 1
    assert within_urdf_limits(ur5, result.q)
    assert 2.0 < result.errors["tool0"]["position"] < 3.0


def test_restarts_are_reproducible(panda):
    target = panda.frame_pose(panda.random_configuration(np.random.default_rng(8)), "panda_hand_tcp")
    a = ikt.solve_ik(panda, {"panda_hand_tcp": target}, seed=panda.neutral(), timeout=None, max_iterations=300, rng=4)
    b = ikt.solve_ik(panda, {"panda_hand_tcp": target}, seed=panda.neutral(), timeout=None, max_iterations=300, rng=4)
    np.testing.assert_array_equal(a.q, b.q)
    assert a.iterations == b.iterations and a.restarts == b.restarts


# ---------------------------------------------------------------------- bad input
@pytest.mark.parametrize("kwargs, error", [
    (dict(timeout=0.0), ikt.InvalidSettingError),
    (dict(timeout=-1.0), ikt.InvalidSettingError),
    (dict(timeout=None, max_iterations=None), ikt.InvalidSettingError),
    (dict(max_iterations=0), ikt.InvalidSettingError),
    (dict(tol=0.0), ikt.InvalidSettingError),
    (dict(seed=np.zeros(5)), ikt.DimensionError),
    (dict(seed=np.full(6, np.nan)), ikt.NonFiniteError),
])
def test_bad_settings(ur5, kwargs, error):
    with pytest.raises(error):
        ikt.solve_ik(ur5, {"tool0": ur5.frame_pose(ur5.home, "tool0")}, **kwargs)


def test_bad_targets(ur5):
    T = ur5.frame_pose(ur5.home, "tool0")
    nan_pose = pin.SE3(T.rotation, np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ikt.NonFiniteError):
        ikt.solve_ik(ur5, {"tool0": nan_pose})
    with pytest.raises(ikt.NonFiniteError):
        ikt.solve_ik(ur5, {"tool0": np.array([0.1, np.inf, 0.2])})
    with pytest.raises(ikt.UnknownNameError, match="tool0"):
        ikt.solve_ik(ur5, {"tool_0": T})
    with pytest.raises(ikt.InvalidSettingError, match="proper rotation"):
        ikt.solve_ik(ur5, {"tool0": pin.SE3(2.0 * np.eye(3), np.zeros(3))})
    with pytest.raises(ikt.DimensionError):
        ikt.solve_ik(ur5, {"tool0": np.zeros(2)})
    with pytest.raises(ikt.InvalidSettingError):
        ikt.solve_ik(ur5, {})
    with pytest.raises(ikt.InvalidSettingError):
        ikt.solve_ik(ur5, [ikt.PostureTask(ur5.home, priority=1)])  # no goal
    with pytest.raises(ikt.InvalidSettingError, match="no target"):
        ikt.solve_ik(ur5, [ikt.FrameTask("tool0")])
    with pytest.raises(ikt.InvalidSettingError):
        ikt.all_solutions(ur5, {"tool0": T}, attempts=0)


# ---------------------------------------------------------------------- branches (DeMers & Kreutz-Delgado)
UR5_D = [0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823]
UR5_A = [0.0, -0.425, -0.39225, 0.0, 0.0, 0.0]
UR5_ALPHA = [np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0]
# example-robot-data's base_link is the DH base turned by π about z.
UR5_BASE = np.diag([-1.0, -1.0, 1.0, 1.0])


def ur5_analytic(T_world: np.ndarray) -> list[np.ndarray]:
    """The closed-form UR5 solutions (Hawkins 2013) of a tool0 pose in base_link: eight, or fewer
    where the elbow cannot close for some shoulder / wrist choice."""
    def A(i, theta):
        return dh_transform(UR5_A[i], UR5_ALPHA[i], UR5_D[i], theta).homogeneous

    T06 = UR5_BASE.T @ T_world
    d4, d6, a2, a3 = UR5_D[3], UR5_D[5], UR5_A[1], UR5_A[2]
    p05 = T06 @ np.array([0.0, 0.0, -d6, 1.0])
    psi, phi = np.arctan2(p05[1], p05[0]), np.arccos(d4 / np.hypot(p05[0], p05[1]))
    T60 = np.linalg.inv(T06)
    X, Y = T60[:3, 0], T60[:3, 1]
    solutions = []
    for t1 in (psi + phi + np.pi / 2, psi - phi + np.pi / 2):
        c5 = (T06[0, 3] * np.sin(t1) - T06[1, 3] * np.cos(t1) - d4) / d6
        for t5 in (np.arccos(c5), -np.arccos(c5)):
            t6 = np.arctan2((-X[1] * np.sin(t1) + Y[1] * np.cos(t1)) / np.sin(t5),
                            (X[0] * np.sin(t1) - Y[0] * np.cos(t1)) / np.sin(t5))
            T14 = np.linalg.inv(A(0, t1)) @ T06 @ np.linalg.inv(A(5, t6)) @ np.linalg.inv(A(4, t5))
            p13 = (T14 @ np.array([0.0, -d4, 0.0, 1.0]))[:3]
            n = np.linalg.norm(p13)
            c3 = (n * n - a2 * a2 - a3 * a3) / (2 * a2 * a3)
            if abs(c3) > 1.0:
                continue
            for t3 in (np.arccos(c3), -np.arccos(c3)):
                t2 = -np.arctan2(p13[1], -p13[0]) + np.arcsin(a3 * np.sin(t3) / n)
                t4 = np.arctan2(*(np.linalg.inv(A(1, t2) @ A(2, t3)) @ T14)[[1, 0], 0])
                solutions.append(np.array([t1, t2, t3, t4, t5, t6]))
    return solutions


def same_modulo_2pi(a, b, atol):
    return np.max(np.abs((a - b + np.pi) % (2 * np.pi) - np.pi)) <= atol


@pytest.mark.parametrize("method", ["analytic", "numeric"])
def test_ur5_has_eight_branches_matching_the_analytic_solution(ur5, method):
    """Both paths (EAIK's closed form, the descents) against Hawkins' closed form."""
    rng = np.random.default_rng(21)
    tested = 0
    while tested < 3:
        q_true = ur5.random_configuration(rng, margin=0.05)
        target = ur5.frame_pose(q_true, "tool0")
        analytic = ur5_analytic(target.homogeneous)
        if len(analytic) < 8:
            continue
        tested += 1
        for q in analytic:  # the reference solution is right
            assert np.max(np.abs(components(ur5, q, "tool0", target))) < 1e-9
        found = ikt.all_solutions(ur5, {"tool0": target}, reference=q_true, timeout=None, method=method)  # attempts bound it
        assert len(found) == 8 and found.method.startswith(method)
        for q in found:
            assert_solution(ur5, q, "tool0", target)
        for q in analytic:
            assert sum(same_modulo_2pi(q, f, 1e-6) for f in found) == 1
        # Sorted by distance to the reference; the first is the sampled configuration itself.
        assert same_modulo_2pi(found[0], q_true, 1e-6)
        # Sorted by the motion to each representative (the elbow's ±π range can forbid the shorter turn).
        dist = [np.linalg.norm(f - q_true) for f in found]
        assert dist == sorted(dist)
        np.testing.assert_allclose([b.distance for b in found.branches], dist, rtol=1e-12)
        # Representatives: each coordinate within π of the reference, unless its other turn is
        # outside the limits (the elbow's ±π).
        lo, hi = ur5.model.lowerPositionLimit, ur5.model.upperPositionLimit
        for f in found:
            d = f - q_true
            other = f - 2 * np.pi * np.sign(d)
            assert np.all((np.abs(d) <= np.pi + 1e-9) | (other < lo) | (other > hi))


PUMA = [(0.0, np.pi / 2, 0.6718, 0.0), (0.4318, 0.0, 0.0, 0.0), (0.0203, -np.pi / 2, 0.15005, 0.0),
        (0.0, np.pi / 2, 0.4318, 0.0), (0.0, -np.pi / 2, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0)]


def puma_wrist_analytic(p: np.ndarray) -> list[np.ndarray]:
    """(q1, q2, q3) of the four PUMA 560 postures placing the wrist centre at p.

    Wrist = (0, 0, d1) + U x1 + W y1 + d3 z1 with U = a2 c2 + a3 c23 − d4 s23,
    W = a2 s2 + a3 s23 + d4 c23: left / right from x s1 − y c1 = d3, elbow up / down from
    U² + W² = a2² + a3² + d4² + 2 a2 (a3 c3 − d4 s3).
    """
    d1, a2, d3, a3, d4 = 0.6718, 0.4318, 0.15005, 0.0203, 0.4318
    x, y, z = p
    psi, off = np.arctan2(y, x), np.arcsin(d3 / np.hypot(x, y))
    out = []
    for t1 in (psi + off, psi + np.pi - off):
        u, w = x * np.cos(t1) + y * np.sin(t1), z - d1
        k = (u * u + w * w - a2 * a2 - a3 * a3 - d4 * d4) / (2 * a2)
        for sign in (1.0, -1.0):
            t3 = -np.arctan2(d4, a3) + sign * np.arccos(k / np.hypot(a3, d4))
            t2 = np.arctan2(w, u) - np.arctan2(a3 * np.sin(t3) + d4 * np.cos(t3), a2 + a3 * np.cos(t3) - d4 * np.sin(t3))
            out.append(np.array([t1, t2, t3]))
    return out


def test_puma_has_four_postures_for_a_wrist_position():
    puma = ikt.Robot.from_dh(PUMA)
    q_true = np.array([0.4, 0.5, -0.3, 0.2, 0.6, 0.1])
    wrist = puma.frame_pose(q_true, "link4").translation
    analytic = puma_wrist_analytic(wrist)
    found = ikt.all_solutions(puma, {"link4": wrist}, reference=np.zeros(6), timeout=None)
    assert len(found) == 4
    for q in found:
        assert_solution(puma, q, "link4", wrist)
        np.testing.assert_array_equal(q[3:], 0.0)  # the wrist does not move the wrist centre: left at the reference
    for q in analytic:
        qq = np.concatenate((q, np.zeros(3)))
        assert np.max(np.abs(puma.frame_pose(qq, "link4").translation - wrist)) < 1e-12
        assert sum(same_modulo_2pi(q, f[:3], 1e-4) for f in found) == 1


def test_planar_two_link_arm_has_two_branches():
    arm = ikt.Robot.from_dh([(1.0, 0.0, 0.0, 0.0), (0.8, 0.0, 0.0, 0.0)])
    q_true = np.array([0.3, 1.1])
    p = arm.frame_pose(q_true, "ee").translation
    found = ikt.all_solutions(arm, {"ee": p}, reference=q_true, timeout=None)
    assert len(found) == 2
    # Elbow up / down: q2 = ±acos((x² + y² − l1² − l2²) / (2 l1 l2)).
    c2 = (p[0] ** 2 + p[1] ** 2 - 1.0 - 0.64) / (2 * 0.8)
    np.testing.assert_allclose(sorted(f[1] for f in found), [-np.arccos(c2), np.arccos(c2)], atol=1e-5)
    np.testing.assert_allclose(found[0], q_true, atol=1e-5)
    for q in found:
        assert_solution(arm, q, "ee", p)


def test_unreachable_has_no_branch():
    arm = ikt.Robot.from_dh([(1.0, 0.0, 0.0, 0.0), (0.8, 0.0, 0.0, 0.0)])
    assert ikt.all_solutions(arm, {"ee": np.array([2.5, 0.0, 0.0])}, attempts=20, timeout=None) == []
