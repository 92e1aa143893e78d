"""Closed-form IK (ik_toolkit.global_ik.analytic): exactness, branch counts against EAIK's own
URDF reader, PUMA branches, the Panda sweep, reasons, and the numeric path where no family applies."""

import numpy as np
import pinocchio as pin
import pytest
from eaik.IK_URDF import UrdfRobot

import ik_toolkit as ikt
from ik_toolkit import catalog
from ik_toolkit.global_ik.analytic import SWEEP_LEVELS
from test_global_ik import PUMA, components, puma_wrist_analytic, within_urdf_limits

EXACT = 1e-10


def ur(name: str):
    return ikt.Robot.from_urdf(catalog.example_robot_data_dir() / f"ur_description/urdf/{name}_robot.urdf", name=name)


def eaik_counts(robot, urdf, frame, targets) -> list[int]:
    """EAIK's own solution counts (its URDF reader, no least-squares ones). Its end effector is
    the last joint's origin with the world's orientation at q = 0, so the targets are moved
    there: ``T_eaik = (R R0ᵀ, p − R R0ᵀ (p0 − o6))`` with (R0, p0) the frame and o6 the last
    joint's origin at q = 0."""
    solver = UrdfRobot(str(urdf))
    M0 = robot.frame_pose(robot.neutral(), frame)
    robot.update(robot.neutral())
    o6 = robot.data.oMi[robot.model.njoints - 1].translation.copy()
    counts = []
    for T in targets:
        H = np.eye(4)
        H[:3, :3] = T.rotation @ M0.rotation.T
        H[:3, 3] = T.translation - H[:3, :3] @ (M0.translation - o6)
        solution = solver.IK(H)
        counts.append(int((~np.asarray(solution.is_LS, dtype=bool)).sum()))
    return counts


def ur_targets(robot, rng, n_uniform: int, n_wrist: int) -> list[pin.SE3]:
    """Forward kinematics of uniform configurations, and of ones with |sin q5| < 1e-2 (the wrist
    next to its singularity, log-uniform down to 1e-6)."""
    configurations = [rng.uniform(-np.pi, np.pi, 6) for _ in range(n_uniform)]
    for _ in range(n_wrist):
        q = rng.uniform(-np.pi, np.pi, 6)
        q[4] = rng.choice([0.0, np.pi]) + rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(-6, -2)
        configurations.append(q)
    return [robot.frame_pose(q, "tool0") for q in configurations]


@pytest.mark.parametrize("name", ["ur5", "ur10"])
def test_ur_branches_are_exact_and_as_many_as_eaik_finds(name, both_paths):
    robot = ur(name)
    assert ikt.analytic_ik(robot, "tool0").family == "6R-THREE_INNER_PARALLEL"
    rng = np.random.default_rng(11)
    targets = ur_targets(robot, rng, 400, 200)
    expected = eaik_counts(robot, catalog.example_robot_data_dir() / f"ur_description/urdf/{name}_robot.urdf", "tool0", targets)
    histogram = {}
    for T, count in zip(targets, expected):
        found = ikt.all_solutions(robot, {"tool0": T}, reference=robot.neutral())
        assert found.method == "analytic (EAIK 6R-THREE_INNER_PARALLEL)"
        assert len(found) == count
        histogram[count] = histogram.get(count, 0) + 1
        for q, branch in zip(found, found.branches):
            err = np.max(np.abs(components(robot, q, "tool0", T)))
            assert err <= EXACT and branch.error == pytest.approx(err, abs=1e-15)
            assert within_urdf_limits(robot, q)
            assert branch.distance == pytest.approx(np.linalg.norm(q - robot.neutral()), rel=1e-12)
        # No two are one branch: distinct modulo 2π, even next to the wrist singularity.
        for i in range(len(found)):
            for j in range(i):
                assert np.max(np.abs((found[i] - found[j] + np.pi) % (2 * np.pi) - np.pi)) > 1e-6
        if len(found) == 8:  # 2 shoulders x 2 elbows x 2 wrists: every label once
            assert len({b.label for b in found.branches}) == 8
    assert set(histogram) >= {2, 4, 8}  # targets where some elbows cannot close, as EAIK says


def test_the_tool_offset_is_part_of_the_chain(ur5):
    """A frame turned and shifted from tool0 (EAIK's URDF reader would drop it): exact branches."""
    model = ur5.model.copy()
    tool0 = model.frames[model.getFrameId("tool0")]
    offset = pin.SE3(pin.rpy.rpyToMatrix(0.3, -0.5, 1.1), np.array([0.05, -0.02, 0.12]))
    model.addFrame(pin.Frame("tilted", tool0.parentJoint, tool0.placement * offset, pin.FrameType.OP_FRAME))
    robot = ikt.Robot(model, name="ur5_tilted")
    rng = np.random.default_rng(3)
    for _ in range(50):
        T = robot.frame_pose(rng.uniform(-np.pi, np.pi, 6), "tilted")
        found = ikt.all_solutions(robot, {"tilted": T})
        assert len(found) >= 2
        for q in found:
            assert np.max(np.abs(components(robot, q, "tilted", T))) <= EXACT


def test_puma_has_eight_labelled_branches():
    """4 postures (shoulder x elbow, checked against the closed-form wrist-centre postures) x 2
    wrist flips, each exact; limits that forbid a negative q5 leave the 4 with q5 > 0."""
    puma = ikt.Robot.from_dh(PUMA)
    assert ikt.analytic_ik(puma).family == "6R-SPHERICAL_SECOND_TWO_PARALLEL"
    q_true = np.array([0.4, 0.5, -0.3, 0.2, 0.6, 0.1])
    T = puma.frame_pose(q_true, "ee")
    found = ikt.all_solutions(puma, {"ee": T}, reference=q_true)
    assert len(found) == 8
    np.testing.assert_allclose(found[0], q_true, atol=1e-12)
    labels = [b.label for b in found.branches]
    assert len(set(labels)) == 8
    for q in found:
        assert np.max(np.abs(components(puma, q, "ee", T))) <= EXACT
    postures = puma_wrist_analytic(puma.frame_pose(q_true, "link4").translation)
    for posture in postures:  # each posture twice (the two wrists), with the same shoulder / elbow label
        same = [b for b in found.branches
                if np.max(np.abs((b.q[:3] - posture + np.pi) % (2 * np.pi) - np.pi)) < 1e-9]
        assert len(same) == 2
        assert same[0].label.rsplit(",", 1)[0] == same[1].label.rsplit(",", 1)[0]
        assert {b.label.split("wrist ")[1] for b in same} == {"flip", "no flip"}
        assert np.sign(same[0].q[4]) == -np.sign(same[1].q[4])
    wrist_up = ikt.Robot.from_dh(PUMA, lower=[-np.pi] * 4 + [0.0, -np.pi], upper=[np.pi] * 6)
    limited = ikt.all_solutions(wrist_up, {"ee": T}, reference=q_true)
    assert len(limited) == 4 and all(q[4] > 0 for q in limited)


def test_out_of_reach_and_outside_the_limits_say_so(ur5):
    far = pin.SE3(np.eye(3), np.array([3.0, 0.0, 0.5]))
    found = ikt.all_solutions(ur5, {"tool0": far})
    assert found == [] and found.reason.startswith("out of reach")
    result = ikt.solve_ik(ur5, {"tool0": far})
    assert not result.success and result.reason.startswith("out of reach") and result.method.startswith("analytic")
    # The best effort: EAIK's nearest least-squares solution, pointing at the target.
    assert within_urdf_limits(ur5, result.q)
    start_error = np.linalg.norm(ur5.frame_pose(ur5.home, "tool0").translation - far.translation)
    assert result.errors["tool0"]["position"] < start_error - 0.3
    puma = ikt.Robot.from_dh(PUMA, lower=[-0.1] * 6, upper=[0.1] * 6)
    T = ikt.Robot.from_dh(PUMA).frame_pose(np.array([2.0, 1.0, -1.0, 0.5, 1.0, 0.5]), "ee")
    found = ikt.all_solutions(puma, {"ee": T})
    assert found == [] and found.reason.startswith("outside the joint limits")


def test_solve_ik_takes_the_branch_nearest_the_seed(ur5):
    rng = np.random.default_rng(5)
    for _ in range(100):
        T = ur5.frame_pose(rng.uniform(-np.pi, np.pi, 6), "tool0")
        seed = rng.uniform(-np.pi, np.pi, 6)
        result = ikt.solve_ik(ur5, {"tool0": T}, seed=seed)
        branches = ikt.all_solutions(ur5, {"tool0": T}, reference=seed)
        assert result.success and result.method.startswith("analytic")
        np.testing.assert_array_equal(result.q, branches[0])
        assert result.errors["tool0"]["max"] <= EXACT
        assert np.max(np.abs(components(ur5, result.q, "tool0", T))) <= EXACT


def test_panda_tcp_on_the_trac_ik_protocol(panda):
    """Uniform samples within the limits, seed mid-range (benchmarks/analytic_ik.py runs 10 000):
    the sweep of the locked joint finds a branch for every one of 1000 targets here."""
    solver = ikt.analytic_ik(panda, "panda_hand_tcp")
    assert solver.swept is not None
    lim = panda.limits
    mid = panda.neutral()
    mid[lim.q_index] = 0.5 * (lim.lower + lim.upper)
    rng = np.random.default_rng(7)
    solved = 0
    for _ in range(1000):
        q_sample = mid.copy()
        q_sample[lim.q_index] = rng.uniform(lim.lower, lim.upper)
        T = panda.frame_pose(q_sample, "panda_hand_tcp")
        result = ikt.solve_ik(panda, {"panda_hand_tcp": T}, seed=mid, method="analytic")
        if result.success:
            solved += 1
            assert np.max(np.abs(components(panda, result.q, "panda_hand_tcp", T))) <= 1e-9
            assert within_urdf_limits(panda, result.q)
            np.testing.assert_array_equal(result.q[7:], mid[7:])  # the fingers stay at the seed
    assert solved >= 999


def test_panda_branches_hold_the_swept_joint_at_the_reference(panda):
    solver = ikt.analytic_ik(panda)
    q_true = panda.home.copy()
    T = panda.frame_pose(q_true, "panda_hand_tcp")
    found = ikt.all_solutions(panda, {"panda_hand_tcp": T}, reference=q_true)
    assert len(found) >= 1
    np.testing.assert_allclose(found[0], q_true, atol=1e-9)
    k = solver.swept
    for q in found:
        assert q[k] == pytest.approx(q_true[k], abs=1e-12)
        assert np.max(np.abs(components(panda, q, "panda_hand_tcp", T))) <= 1e-9


def test_no_family_gives_the_reason_and_the_descent_still_solves():
    """A 6R arm with skewed, offset axes (no two intersecting or parallel)."""
    rows = [(0.1, 0.7, 0.3, 0.0), (0.4, -0.4, 0.05, 0.2), (0.3, 1.1, 0.1, 0.0),
            (0.05, -0.8, 0.25, 0.0), (0.07, 0.6, 0.04, 0.0), (0.02, 0.3, 0.1, 0.0)]
    arm = ikt.Robot.from_dh(rows)
    with pytest.raises(ikt.NoAnalyticFamilyError, match="no known subproblem decomposition"):
        ikt.analytic_ik(arm)
    T = arm.frame_pose(np.array([0.3, -0.2, 0.5, 0.1, -0.4, 0.2]), "ee")
    with pytest.raises(ikt.NoAnalyticFamilyError, match="no known subproblem decomposition"):
        ikt.all_solutions(arm, {"ee": T}, method="analytic")
    result = ikt.solve_ik(arm, {"ee": T}, timeout=None, max_iterations=500)
    assert result.success and result.method == "numeric"
    assert np.max(np.abs(components(arm, result.q, "ee", T))) <= 1e-5
    found = ikt.all_solutions(arm, {"ee": T}, attempts=30, timeout=None)
    assert found.method == "numeric" and len(found) >= 1


def test_chains_that_are_not_revolute_or_targets_that_are_not_poses(ur5, talos):
    with pytest.raises(ikt.NoAnalyticFamilyError, match="FreeFlyer.*not revolute"):
        ikt.analytic_ik(talos, "gripper_left_base_link")
    with pytest.raises(ikt.NoAnalyticFamilyError, match="one pose target"):
        ikt.solve_ik(ur5, {"tool0": np.array([0.3, 0.2, 0.4])}, method="analytic")
    with pytest.raises(ikt.InvalidSettingError, match="method"):
        ikt.solve_ik(ur5, {"tool0": np.array([0.3, 0.2, 0.4])}, method="closed")
    position = ikt.solve_ik(ur5, {"tool0": np.array([0.3, 0.2, 0.4])}, timeout=None, max_iterations=300)  # to the descent
    assert position.success and position.method == "numeric"


def eaik_misses(robot, rng, n: int) -> list[tuple[np.ndarray, pin.SE3]]:
    """n (configuration, pose) pairs with |sin q5| < 1e-7 whose pose EAIK's 6R call misses (only
    least-squares solutions), from uniform configurations."""
    solver = ikt.analytic_ik(robot, "tool0")
    found = []
    for _ in range(200 * n):
        q = rng.uniform(-np.pi, np.pi, 6)
        q[4] = rng.choice([0.0, np.pi]) + rng.uniform(-1e-7, 1e-7)
        T = robot.frame_pose(q, "tool0")
        if np.asarray(solver._solver.calculate_IK(T.homogeneous).is_LS, dtype=bool).all():
            found.append((q, T))
            if len(found) == n:
                return found
    pytest.fail(f"{len(found)} targets that EAIK misses, wanted {n}")


def test_a_target_eaik_misses_at_the_wrist_singularity_is_solved_in_closed_form(ur5, both_paths):
    """|sin q5| < 1e-7: EAIK returns only least-squares solutions for some reachable targets.
    The nearest branch (solve_ik, the maps) comes from the last joint locked and swept (a 5R
    closed form), to the target's distance from the singular set; all_solutions, which owes
    every branch, runs the descents."""
    solver = ikt.analytic_ik(ur5, "tool0")
    cases = eaik_misses(ur5, np.random.default_rng(2), 40)
    for q, T in cases:
        assert solver.at_wrist_singularity(T.homogeneous)
        assert solver.solve(T, q)[0] == []  # every branch: not from the locked joint
        result = ikt.solve_ik(ur5, {"tool0": T}, seed=ur5.home, method="analytic")
        assert result.success and result.method.startswith("analytic") and result.iterations > 1
        err = np.max(np.abs(components(ur5, result.q, "tool0", T)))
        assert err <= 1e-6 and result.errors["tool0"]["max"] == pytest.approx(err, abs=1e-12)
        assert within_urdf_limits(ur5, result.q)
    q, T = cases[0]
    found = ikt.all_solutions(ur5, {"tool0": T}, reference=q, attempts=40, timeout=None)
    assert found.method == "numeric" and len(found) >= 1
    for p in found:
        assert np.max(np.abs(components(ur5, p, "tool0", T))) <= 1e-5
    # The maps (closed form only) count them reachable.
    reach = ikt.reachability_map(ur5, "tool0", np.array([T.translation for _, T in cases[:5]]),
                                 orientations=np.array([T.rotation for _, T in cases[:5]]), progress=False)
    assert np.diag(reach.reachable).all()
    # A target off the singular cone is not swept: out of reach stays a single EAIK call.
    far = pin.SE3(np.eye(3), np.array([3.0, 0.0, 0.5]))
    assert not solver.at_wrist_singularity(far.homogeneous) and solver.solve(far, ur5.home, nearest_only=True)[1] == 1


def test_the_compiled_selection_is_the_python_one(ur5, panda, monkeypatch):
    """src/core/analytic.cpp against the Python reference, to 1e-9: every UR5 branch (uniform and
    wrist-singular targets, out of reach, outside tight limits), Panda sweeps, the singular sweep."""
    from ik_toolkit.solvers import compiled

    if compiled.pure_python_forced() or getattr(compiled.core(), "BranchSelect", None) is None:
        pytest.skip("the compiled core (with BranchSelect) is not built, or IKT_PURE_PYTHON is set")
    rng = np.random.default_rng(21)
    cases = [(ur5, "tool0", T, rng.uniform(-np.pi, np.pi, 6), False) for T in ur_targets(ur5, rng, 60, 60)]
    cases += [(ur5, "tool0", T, ur5.home, True) for _, T in eaik_misses(ur5, rng, 5)]
    cases.append((ur5, "tool0", pin.SE3(np.eye(3), np.array([3.0, 0.0, 0.5])), ur5.home, True))
    lim = panda.limits
    for _ in range(60):
        q = panda.neutral()
        q[lim.q_index] = rng.uniform(lim.lower, lim.upper)
        cases.append((panda, "panda_hand_tcp", panda.frame_pose(q, "panda_hand_tcp"), panda.random_configuration(rng), True))
    compared = 0
    for robot, frame, T, reference, nearest in cases:
        solver = ikt.analytic_ik(robot, frame)
        runs = []
        for pure in ("1", "0"):
            monkeypatch.setenv("IKT_PURE_PYTHON", pure)
            runs.append(solver.solve(T, reference, nearest_only=nearest))
        (a, tried_a), (b, tried_b) = runs
        assert tried_a == tried_b and len(a) == len(b) and a.reason == b.reason
        fast = solver.nearest(T.homogeneous, reference, 1e-5)  # solve_ik's hot path: solve's nearest branch
        if nearest and fast is not None:
            np.testing.assert_array_equal(fast[0], b[0])
            np.testing.assert_array_equal(fast[1], b.branches[0].residual)
            assert fast[2] == tried_b
        elif nearest:
            assert not b or solver.at_wrist_singularity(T.homogeneous)  # solve's own singular sweep found it
        assert a.residual == pytest.approx(b.residual, rel=1e-9, abs=1e-12)
        for x, y in zip(a.branches, b.branches):
            np.testing.assert_allclose(x.q, y.q, atol=1e-9, rtol=0)
            np.testing.assert_allclose(x.residual, y.residual, atol=1e-9, rtol=0)
            assert x.label == y.label and x.distance == pytest.approx(y.distance, abs=1e-9)
            assert x.error == pytest.approx(y.error, abs=1e-12)
            compared += 1
    assert compared > 400


def test_the_sweep_goes_from_coarse_to_fine_nearest_the_seed_first(panda):
    solver = ikt.analytic_ik(panda, "panda_hand_tcp")
    k = solver.swept
    lo, hi = solver.lower[k], solver.upper[k]
    seed = 1.234
    values = list(solver.sweep(seed))
    assert values[0] == (seed, None)
    grid = np.array([v for v, _ in values[1:]])
    keys = [key for _, key in values[1:]]
    fine = SWEEP_LEVELS[-1]
    assert np.all((grid >= lo) & (grid <= hi)) and len(set(keys)) == len(keys)  # within the limits, once each
    np.testing.assert_allclose(grid, lo + fine * np.array([i for _, i in keys]), atol=1e-12)
    assert len(grid) == int((hi - lo) / fine + 1e-9) + 1  # the whole grid at the finest spacing
    start = 0
    for level, spacing in enumerate(SWEEP_LEVELS):
        # Level ℓ: the values on the ℓ-spacing grid not on a coarser one, nearest the seed first.
        on = [i for i in range(len(grid) + 1) if lo + i * fine <= hi + 1e-12 and
              round(i * fine / spacing, 9).is_integer() and
              (level == 0 or not round(i * fine / SWEEP_LEVELS[level - 1], 9).is_integer())]
        got = grid[start:start + len(on)]
        np.testing.assert_allclose(np.sort(got), lo + fine * np.array(on), atol=1e-12)
        assert np.all(np.diff(np.abs(got - seed)) >= -1e-12)
        start += len(on)
    assert start == len(grid)


def test_solve_many_and_reachability_take_the_closed_form(ur5):
    rng = np.random.default_rng(8)
    targets = [{"tool0": ur5.frame_pose(rng.uniform(-np.pi, np.pi, 6), "tool0")} for _ in range(50)]
    targets.append({"tool0": pin.SE3(np.eye(3), np.array([3.0, 0.0, 0.5]))})  # out of reach
    results = ikt.solve_many(ur5, targets, progress=False)
    assert [r.success for r in results] == [True] * 50 + [False]
    for t, r in zip(targets[:50], results):
        assert r.method.startswith("analytic")
        np.testing.assert_array_equal(r.q, ikt.solve_ik(ur5, t).q)
    positions = ikt.global_ik.grid([0.2, -0.2, 0.2], [1.2, 0.2, 0.4], 0.2)
    reach = ikt.reachability_map(ur5, "tool0", positions, orientations=4, progress=False)
    for i, p in enumerate(positions):
        for j, R in enumerate(reach.orientations):
            assert reach.reachable[i, j] == bool(ikt.analytic_ik(ur5).solve(pin.SE3(R, p), ur5.home)[0])
    assert 0 < reach.fraction.mean() < 1


def panda_at_a_table():
    """A Panda with a table in front of it: a box from x = 0.35 m, its top 0.45 m above the base."""
    import coal

    panda = ikt.load_robot("panda")
    panda.add_obstacle("table", coal.Box(0.8, 1.2, 0.1), pin.SE3(np.eye(3), np.array([0.75, 0.0, 0.4])))
    return panda


def test_collision_checked_solutions_do_not_touch_the_table():
    """TCP targets just above the table, reachable without contact, solved from random seeds:
    with collision=True no answer (closed form, or descent) has an original mesh in contact,
    self or table; all_solutions drops the branches that do touch (several targets have some)."""
    from ik_toolkit.collision.validity import ValidityChecker

    panda = panda_at_a_table()
    checker = ValidityChecker(panda, margin=0.0)
    rng = np.random.default_rng(4)
    frame = "panda_hand_tcp"
    targets = []
    while len(targets) < 30:
        q = panda.random_configuration(rng)
        T = panda.frame_pose(q, frame)
        if 0.47 < T.translation[2] < 0.7 and T.translation[0] > 0.4 and checker.is_valid_on_meshes(q):
            targets.append((q, T, panda.random_configuration(rng)))
    solved = {"analytic": 0, "numeric": 0}
    pruned = touching = 0
    for q, T, seed in targets:
        plain = ikt.solve_ik(panda, {frame: T}, seed=seed)
        touching += checker.mesh_collision(plain.q) is not None
        for method in ("analytic", "numeric"):
            result = ikt.solve_ik(panda, {frame: T}, seed=seed, collision=True, method=method,
                                  timeout=None, max_iterations=2000)
            if result.success:
                solved[method] += 1
                assert checker.mesh_collision(result.q) is None and checker.mesh_clearance(result.q) > 0.0
                assert np.max(np.abs(components(panda, result.q, frame, T))) <= 1e-5
        every = ikt.all_solutions(panda, {frame: T}, reference=q)
        free = ikt.all_solutions(panda, {frame: T}, reference=q, collision=True)
        assert all(checker.mesh_collision(p) is None for p in free)
        assert all(any(np.array_equal(p, e) for e in every) for p in free)
        pruned += len(free) < len(every)
    assert solved["analytic"] == 30 and solved["numeric"] >= 27
    assert pruned >= 3 and touching >= 3  # the check matters here


def test_an_answer_only_in_collision_is_no_answer():
    """The UR5 told to put tool0 inside a box obstacle: every branch touches it."""
    import coal

    ur5 = ikt.load_robot("ur5")
    T = ur5.frame_pose(np.array([0.3, -1.0, 1.2, -0.5, 0.8, 0.1]), "tool0")
    ur5.add_obstacle("block", coal.Box(0.1, 0.1, 0.1), pin.SE3(np.eye(3), T.translation))
    assert len(ikt.all_solutions(ur5, {"tool0": T})) >= 2
    found = ikt.all_solutions(ur5, {"tool0": T}, collision=True)
    assert found == [] and "collision" in found.reason
    result = ikt.solve_ik(ur5, {"tool0": T}, collision=True)
    assert not result.success and "collision" in result.reason
    with pytest.raises(ikt.InvalidSettingError, match="collision"):
        ikt.solve_ik(ur5, {"tool0": T}, collision="yes")


def test_continuous_joints_and_chains_whose_closed_form_is_partial(ur5):
    """A UR5 whose shoulder pan is a continuous joint (cos, sin in q): the same exact branches as
    the revolute one. A double pendulum's frame on its last axis: EAIK's 2R form does not take
    the orientation, so its empty answer goes to the descents, which solve it."""
    import tempfile
    from pathlib import Path

    urdf = (catalog.example_robot_data_dir() / "ur_description/urdf/ur5_robot.urdf").read_text()
    start = urdf.index('<joint name="shoulder_pan_joint" type="revolute">')
    urdf = urdf[:start] + urdf[start:].replace('type="revolute"', 'type="continuous"', 1)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "ur5_continuous.urdf"
        path.write_text(urdf)
        continuous = ikt.Robot.from_urdf(path)
    assert continuous.nq == 7 and ikt.analytic_ik(continuous, "tool0").continuous[0]
    rng = np.random.default_rng(6)
    for _ in range(30):
        q = rng.uniform(-np.pi, np.pi, 6)
        T = ur5.frame_pose(q, "tool0")
        found = ikt.all_solutions(continuous, {"tool0": T})
        assert len(found) == len(ikt.all_solutions(ur5, {"tool0": T}))
        for p in found:
            assert np.hypot(p[0], p[1]) == pytest.approx(1.0, abs=1e-12)
            assert np.max(np.abs(components(continuous, p, "tool0", T))) <= EXACT
    pendulum = ikt.Robot.from_urdf(catalog.example_robot_data_dir() / "double_pendulum_description/urdf/double_pendulum.urdf")
    solver = ikt.analytic_ik(pendulum, "link2")
    assert solver.family == "2R" and not solver.complete
    T = pendulum.frame_pose(np.array([0.7, -1.4]), "link2")
    assert solver.solve(T, pendulum.neutral())[0] == []
    result = ikt.solve_ik(pendulum, {"link2": T}, timeout=None, max_iterations=300)
    assert result.success and result.method == "numeric"
    assert np.max(np.abs(components(pendulum, result.q, "link2", T))) <= 1e-5
