"""Strict priorities: the cascade against an independent lexicographic solve written here.

The reference solves level after level with scipy's SVD null-space bases and the Clarabel
interior-point solver (no closed form, no active-set guess, no projector, no DAQP): each level minimises its own
weighted residual (and the weighted slack of its inequality rows) under the hard
constraints and with every level above kept at the optimum found for it.
"""

import numpy as np
import pinocchio as pin
import pytest
import clarabel
from scipy import sparse
from scipy.linalg import null_space

import ik_toolkit as ikt
from ik_toolkit.constraints import Constraint, Equality, Inequality

DT = 0.01


# ---------------------------------------------------------------------------- reference
def hard_bounds(robot, constraints, q):
    lower, upper = np.full(robot.nv, -np.inf), np.full(robot.nv, np.inf)
    for c in constraints:
        res = c.compute(robot, q, DT, np.zeros(robot.nv))
        if isinstance(res, ikt.Bounds):
            lower, upper = np.maximum(lower, res.lower), np.minimum(upper, res.upper)
    return lower, upper


def level_data(tasks, values):
    """Per priority, its inequality tasks (bounds, met first) as one level, (C, lo, hi, W), then its
    equality tasks as the next, (J, ẋ*, W)."""
    levels = {}
    for t in tasks:
        lv = levels.setdefault((t.priority, not isinstance(t, ikt.InequalityTask)), {"eq": [], "ineq": []})
        val = values[t.name]
        if isinstance(t, ikt.InequalityTask):
            lo, hi = t.rate_bounds(val, DT)
            lv["ineq"].append((val.jacobian, lo, hi, t.weights))
        else:
            lv["eq"].append((val.jacobian, t.desired_rate(val.residual, DT), t.weights))
    return [levels[p] for p in sorted(levels)]


def level_costs(level, v):
    """(‖√W (J v − ẋ*)‖, ‖√W dist(C v, [lo, hi])‖) of one level at v."""
    res = [np.sqrt(w) * (J @ v - e) for J, e, w in level["eq"]]
    viol = []
    for C, lo, hi, w in level["ineq"]:
        y = C @ v
        viol.append(np.sqrt(w) * (y - np.clip(y, lo, hi)))
    norm = lambda parts: float(np.linalg.norm(np.concatenate(parts))) if parts else 0.0
    return norm(res), norm(viol)


def interior_point_qp(P, q, G, h):
    """min ½xᵀPx + qᵀx s.t. G x ≤ h: Clarabel (interior point, unfazed by degenerate vertices),
    then polished on its active set (the KKT system with the active rows as equalities), since
    a level whose optimum is a zero residual needs the objective to ~1e-13 for the residual to
    1e-6."""
    for tol in (1e-10, 1e-8):
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = tol
        settings.max_iter = 400
        solution = clarabel.DefaultSolver(sparse.csc_matrix(np.triu(P)), q, sparse.csc_matrix(G), h,
                                          [clarabel.NonnegativeConeT(h.shape[0])], settings).solve()
        if str(solution.status) == "Solved":
            break
    assert str(solution.status) in ("Solved", "AlmostSolved"), f"reference QP: {solution.status}"
    x = np.array(solution.x)
    return polish(P, q, G, h, x, G @ x >= h - 1e-7)


def polish(P, q, G, h, x, active, iterations=60):
    """Exact optimum from an approximate one: active-set iterations on the KKT system.

    Solve with the active rows as equalities; add the most violated row or drop the most
    negative multiplier until both hold (a textbook primal–dual active set, started from the
    interior point's guess). Returns x unchanged if that does not settle.
    """
    n = P.shape[0]
    objective = lambda y: 0.5 * y @ P @ y + q @ y
    active = active.copy()
    for _ in range(iterations):
        m = int(active.sum())
        K = np.block([[P, G[active].T], [G[active], np.zeros((m, m))]])
        sol = np.linalg.lstsq(K, np.concatenate([-q, h[active]]), rcond=1e-14)[0]
        y, lam = sol[:n], sol[n:]
        excess = G @ y - h
        excess[active] = -np.inf
        if excess.max(initial=-np.inf) > 1e-11:
            active[int(np.argmax(excess))] = True
        elif m and lam.min() < -1e-10:
            active[np.flatnonzero(active)[int(np.argmin(lam))]] = False
        else:
            return y if objective(y) <= objective(x) + 1e-12 else x
    return x


def reference_cascade(levels, lower, upper, n, A=None, b=None):
    """Lexicographic optimum, one QP per level in an SVD basis of the remaining null space."""
    if A is not None:
        v0, Z = np.linalg.lstsq(A, b, rcond=None)[0], null_space(A)
    else:
        v0, Z = np.zeros(n), np.eye(n)
    kept = []
    costs = []
    fin_lo, fin_up = np.isfinite(lower), np.isfinite(upper)
    for level in levels:
        r = Z.shape[1]
        Jw = np.vstack([np.sqrt(w)[:, None] * J for J, e, w in level["eq"]]) if level["eq"] else np.zeros((0, n))
        ew = np.concatenate([np.sqrt(w) * e for J, e, w in level["eq"]]) if level["eq"] else np.zeros(0)
        C = np.vstack([c[0] for c in level["ineq"]]) if level["ineq"] else np.zeros((0, n))
        lo = np.concatenate([c[1] for c in level["ineq"]]) if level["ineq"] else np.zeros(0)
        hi = np.concatenate([c[2] for c in level["ineq"]]) if level["ineq"] else np.zeros(0)
        wi = np.concatenate([c[3] for c in level["ineq"]]) if level["ineq"] else np.zeros(0)
        p = C.shape[0]
        if r == 0:
            costs.append(level_costs(level, v0))
            continue
        JZ = Jw @ Z
        P = np.zeros((r + p, r + p))
        P[:r, :r] = JZ.T @ JZ  # only semi-definite: the interior point does not mind
        P[r:, r:] = np.diag(wi)
        q = np.concatenate([JZ.T @ (Jw @ v0 - ew), np.zeros(p)])
        rows, rhs = [], []
        for M, bound, sign in ((Z[fin_up], (upper - v0)[fin_up], 1), (Z[fin_lo], (v0 - lower)[fin_lo], -1)):
            moving = np.abs(M).max(axis=1, initial=0.0) > 1e-12  # coordinates fixed above constrain nothing
            rows.append(np.hstack([sign * M[moving], np.zeros((moving.sum(), p))]))
            rhs.append(bound[moving])
        for Ck, lk, hk in kept:
            for sign, bound in ((1, hk - Ck @ v0), (-1, Ck @ v0 - lk)):
                finite = np.isfinite(bound) & (np.abs(Ck @ Z).max(axis=1, initial=0.0) > 1e-12)
                rows.append(np.hstack([sign * (Ck @ Z)[finite], np.zeros((finite.sum(), p))]))
                rhs.append(bound[finite])
        for sign, bound in ((1, hi - C @ v0), (-1, C @ v0 - lo)):
            finite = np.isfinite(bound)
            rows.append(np.hstack([sign * (C @ Z)[finite], -sign * np.eye(p)[finite]]))
            rhs.append(bound[finite])
        h = np.concatenate(rhs)
        h[(h < 0) & (h > -1e-8)] = 0.0  # the previous level's point crosses by solver tolerance only
        x = interior_point_qp(P, q, np.vstack(rows), h)
        v = v0 + Z @ x[:r]
        s = x[r:]
        costs.append(level_costs(level, v))
        violated = np.abs(s) > 1e-7
        fix = np.vstack([JZ, (C @ Z)[violated]])
        if fix.shape[0]:
            Zf = null_space(fix, rcond=1e-9)
            Z = Z @ Zf
        kept.append((C[~violated], lo[~violated], hi[~violated]))
        v0 = v
    return costs


def lexicographic_match(ours, reference, what, tol=1e-6):
    """Level by level, ours equals the reference within tol: residual and inequality slack.

    Both are numerical answers to a lexicographic problem whose lower levels are sensitive
    to the exact optimum of the upper ones (a level that is flat in some direction). Where
    the reference ends up worse than ours by more than tol (its own optimum was inexact,
    ours is feasible and better), its lower levels solved a different problem and the
    comparison stops; ours being worse at any level fails. Returns (levels matched, levels).
    """
    for k, (mine, ref) in enumerate(zip(ours, reference)):
        f_mine, f_ref = np.hypot(*mine), np.hypot(*ref)
        assert f_mine <= f_ref + tol, f"{what}, level {k}: ours {mine} is worse than the reference {ref}"
        if f_ref > f_mine + tol:
            return k, len(ours)
        assert mine[0] == pytest.approx(ref[0], abs=tol), f"{what}, level {k} residual"
        assert mine[1] == pytest.approx(ref[1], abs=tol), f"{what}, level {k} inequality slack"
    return len(ours), len(ours)


# ---------------------------------------------------------------------------- random stacks
def random_stack(robot, q, rng, n_levels, with_inequalities):
    robot.update(q)
    frames = [f for f in robot.end_effectors.values()]
    if robot.name == "panda":
        frames += ["panda_link4", "panda_link6"]
    else:
        frames += ["arm_left_4_link", "arm_right_4_link", "torso_2_link"]
    pool = []
    for i, frame in enumerate(frames):
        M = robot.frame_placement(frame)
        kind = rng.integers(3)
        off = rng.normal(scale=0.05, size=3)
        if kind == 0:
            T = pin.SE3(pin.exp3(rng.normal(scale=0.2, size=3)) @ M.rotation, M.translation + off)
            pool.append(ikt.FrameTask(frame, T, position_weight=rng.uniform(0.5, 2), orientation_weight=rng.uniform(0.05, 1), name=f"frame{i}"))
        elif kind == 1:
            pool.append(ikt.PositionTask(frame, M.translation + off, weight=rng.uniform(0.5, 2, 3), name=f"pos{i}"))
        else:
            pool.append(ikt.OrientationTask(frame, pin.exp3(rng.normal(scale=0.3, size=3)) @ M.rotation, name=f"rot{i}"))
    pool.append(ikt.CoMTask(robot.com() + rng.normal(scale=0.02, size=3), weight=rng.uniform(0.5, 2), name="com"))
    if with_inequalities:
        p = robot.frame_placement(frames[0]).translation
        shift = rng.normal(scale=0.03, size=3)
        pool.append(ikt.PositionRangeTask(frames[0], p + shift - 0.01, p + shift + 0.01, name="box"))
        c = robot.com()[:2] + rng.normal(scale=0.01, size=2)
        square = c + 0.02 * np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]])
        pool.append(ikt.CoMRegionTask(square, margin=0.005, name="com_region"))
    rng.shuffle(pool)
    k = int(rng.integers(n_levels, min(len(pool), 2 * n_levels) + 1))
    tasks = pool[:k]
    for i, t in enumerate(tasks):
        t.priority = int(i % n_levels) if i < n_levels else int(rng.integers(n_levels))
    posture_target = robot.integrate(q, rng.normal(scale=0.1, size=robot.nv))
    tasks.append(ikt.PostureTask(posture_target, priority=n_levels, name="posture"))
    for t in tasks:
        t.gain = 20.0  # rates of a few m/s or rad/s: enough to saturate the (halved) velocity limits
    return tasks


def strict_and_reference(robot, q, tasks, backend, active_set=True, damping=1e-12):
    constraints = [ikt.JointLimits(), ikt.VelocityLimits(scale=0.5)]
    ik = ikt.DifferentialIK(robot, tasks, constraints, backend=backend, hierarchy="strict", damping=damping,
                            projection_iterations=0)
    if not active_set:
        ik.cascade.active_set_iterations = 0
    step = ik.step(q, DT)
    robot.update(q)
    values = {t.name: t.compute(robot) for t in tasks}
    levels = level_data(tasks, values)
    lower, upper = hard_bounds(robot, constraints, q)
    reference = reference_cascade(levels, lower, upper, robot.nv)
    ours = [level_costs(lv, step.v) for lv in levels]
    return step, ours, reference, (lower, upper)


@pytest.mark.parametrize("robot_name", ["panda", "talos"])
@pytest.mark.parametrize("with_inequalities", [False, True])
def test_each_level_matches_independent_sequential_solve(robot_name, with_inequalities, request, rng):
    robot = request.getfixturevalue(robot_name)
    methods = set()
    matched = levels = 0
    for trial in range(6):
        q = robot.random_configuration(rng, margin=0.1) if robot_name == "panda" else robot.home
        if robot_name == "talos":
            q = robot.integrate(q, np.r_[np.zeros(6), rng.normal(scale=0.05, size=robot.nv - 6)])
            q = robot.clip_to_limits(q)
        tasks = random_stack(robot, q, rng, n_levels=int(rng.integers(2, 5)), with_inequalities=with_inequalities)
        step, ours, reference, (lower, upper) = strict_and_reference(robot, q, tasks, "daqp")
        assert step.status == ikt.StepStatus.OK
        methods.update(level.method for level in step.levels)
        assert np.all(step.v >= lower - 1e-9) and np.all(step.v <= upper + 1e-9)
        equal, total = lexicographic_match(ours, reference, f"trial {trial}")
        matched, levels = matched + equal, levels + total
    assert methods & {"qp", "active_set"}, "the random stacks should make some bounds active"
    assert matched >= 0.8 * levels, f"only {matched} of {levels} levels compared"


@pytest.mark.parametrize("backend", ["daqp", "proxsuite", "osqp"])
def test_backends_agree_with_reference_when_every_active_level_is_a_qp(backend, panda, talos, rng):
    """active_set_iterations = 0: every level with an active constraint goes to the backend."""
    for robot in (panda, talos):
        for trial in range(3):
            q = robot.random_configuration(rng, margin=0.1) if robot is panda else robot.home
            tasks = random_stack(robot, q, rng, n_levels=3, with_inequalities=bool(trial % 2))
            step, ours, reference, _ = strict_and_reference(robot, q, tasks, backend, active_set=False)
            assert step.status == ikt.StepStatus.OK, step.backend_status
            lexicographic_match(ours, reference, f"{robot.name} trial {trial}")


@pytest.mark.parametrize("backend", ["daqp", "proxsuite"])
def test_a_step_warm_started_from_the_previous_active_set_equals_a_cold_one(talos, backend):
    """Each level starts from the rows active at the previous step (DAQP's working set, or the
    active-set guess): along a saturating reach, every step equals that of a solver without a
    past, and its levels match the independent cascade."""
    q = talos.home
    hand = talos.frame_pose(q, "gripper_right_base_link")
    talos.update(q)
    feet = ("left_sole_link", "right_sole_link")

    def stack():
        tasks = [ikt.FrameTask(f, talos.frame_pose(talos.home, f), priority=0, name=f) for f in feet]
        tasks += [ikt.CoMTask(talos.com().copy(), priority=1),
                  ikt.PositionTask("gripper_right_base_link", hand.translation + [0.3, -0.2, 0.2], priority=2),
                  ikt.PostureTask(talos.home, priority=3)]
        return tasks

    constraints = [ikt.JointLimits(), ikt.VelocityLimits()]
    warm = ikt.DifferentialIK(talos, stack(), constraints, backend=backend, hierarchy="strict", projection_iterations=0)
    for i in range(12):
        step = warm.step(q, DT)
        cold = ikt.DifferentialIK(talos, stack(), constraints, backend=backend, hierarchy="strict",
                                  projection_iterations=0).step(q, DT)
        assert step.status == cold.status == ikt.StepStatus.OK
        assert step.v == pytest.approx(cold.v, abs=1e-6), f"step {i}"
        if i % 4 == 3:
            levels = level_data(warm.tasks, step.values)
            reference = reference_cascade(levels, *hard_bounds(talos, constraints, q), talos.nv)
            lexicographic_match([level_costs(lv, step.v) for lv in levels], reference, f"step {i}")
        q = step.q
    assert any(level.method == "qp" for level in step.levels)  # the hand saturated the limits


def test_reset_forgets_the_cascades_warm_starts(talos):
    """After reset() a strict solver steps exactly as a new one: the levels' warm starts (DAQP
    models and working sets, previous active sets, previous answers) are gone."""
    q0 = talos.home
    hand = talos.frame_pose(q0, "gripper_right_base_link")
    talos.update(q0)
    tasks = [ikt.FrameTask(f, talos.frame_pose(q0, f), priority=0, name=f) for f in ("left_sole_link", "right_sole_link")]
    tasks += [ikt.CoMTask(talos.com().copy(), priority=1),
              ikt.PositionTask("gripper_right_base_link", hand.translation + [0.3, -0.2, 0.2], priority=2),
              ikt.PostureTask(q0, priority=3)]
    make = lambda: ikt.DifferentialIK(talos, tasks, [ikt.JointLimits(), ikt.VelocityLimits()], hierarchy="strict")
    used, q = make(), q0
    for _ in range(15):  # the hand saturates the velocity limits: warm-started DAQP level QPs
        step = used.step(q, DT)
        q = step.q
    assert step.levels[2].method == "qp"
    used.reset()
    fresh = make()
    qa = qb = q0
    for i in range(15):
        a, b = used.step(qa, DT), fresh.step(qb, DT)
        assert np.array_equal(a.v, b.v) and np.array_equal(a.q, b.q), f"step {i}"
        assert [lv.method for lv in a.levels] == [lv.method for lv in b.levels]
        qa, qb = a.q, b.q


def _talos_reach(talos, offset):
    q0 = talos.home
    talos.update(q0)
    tasks = [ikt.FrameTask(f, talos.frame_pose(q0, f), priority=0, name=f) for f in ("left_sole_link", "right_sole_link")]
    tasks += [ikt.CoMTask(talos.com().copy(), priority=1),
              ikt.PositionTask("gripper_right_base_link", talos.frame_pose(q0, "gripper_right_base_link").translation + offset,
                               priority=2),
              ikt.PostureTask(q0, priority=3)]
    return tasks


@pytest.mark.parametrize("offset, beta", [([0.3, -0.2, 0.2], None), ([1.5, -1.0, 0.5], None), ([0.3, -0.2, 0.2], 0.8)])
def test_the_one_shot_qp_equals_the_cascade(talos, offset, beta):
    """Once the soles and the CoM are met and the hand saturates the velocity limits, DAQP solves
    the hand's level (or the posture's) with the levels above as equalities in one QP: every step
    equals the cascade's, and its levels match the independent cascade (a reachable and a far target,
    and under a joint metric weighting the base against the arms)."""
    constraints = [ikt.JointLimits(), ikt.VelocityLimits()]
    metric = None if beta is None else ikt.base_arm_metric(talos, beta)
    make = lambda: ikt.DifferentialIK(talos, _talos_reach(talos, offset), constraints, hierarchy="strict",
                                      projection_iterations=0, metric=metric)
    shot, cascade = make(), make()
    cascade.cascade.one_shot = False
    q, used = talos.home, 0
    for i in range(40):
        a, b = shot.step(q, DT), cascade.step(q, DT)
        assert a.status == b.status == ikt.StepStatus.OK
        assert a.v == pytest.approx(b.v, abs=1e-6), f"step {i}"
        assert "one_shot" not in [lv.method for lv in b.levels]
        used += a.levels[0].method == "one_shot"
        if i % 5 == 4 and metric is None:  # (the reference cascade is the unweighted one)
            levels = level_data(shot.tasks, a.values)
            reference = reference_cascade(levels, *hard_bounds(talos, constraints, q), talos.nv)
            lexicographic_match([level_costs(lv, a.v) for lv in levels], reference, f"step {i}")
        q = a.q
    assert used >= 30, used


def test_the_one_shot_gives_way_to_the_cascade_when_the_levels_above_cannot_be_met(talos):
    """A level above that can no longer be met within the velocity limits (the CoM target jumps
    0.3 m) makes the one-shot QP infeasible: the cascade solves that step, as a solver without
    the one shot does, and the next steps take the CoM's level in one shot under the soles."""
    constraints = [ikt.JointLimits(), ikt.VelocityLimits()]
    shot = ikt.DifferentialIK(talos, _talos_reach(talos, [0.3, -0.2, 0.2]), constraints, hierarchy="strict",
                              projection_iterations=0)
    cascade = ikt.DifferentialIK(talos, _talos_reach(talos, [0.3, -0.2, 0.2]), constraints, hierarchy="strict",
                                 projection_iterations=0)
    cascade.cascade.one_shot = False
    q = talos.home
    for i in range(14):
        if i == 6:
            for ik in (shot, cascade):
                ik.tasks[2].set_target(ik.tasks[2].target + [0.0, 0.3, 0.0])
        a, b = shot.step(q, DT), cascade.step(q, DT)
        assert a.status == b.status == ikt.StepStatus.OK
        assert a.v == pytest.approx(b.v, abs=1e-6), f"step {i}"
        methods = [lv.method for lv in a.levels]
        if 3 <= i < 6:
            assert methods[:2] == ["one_shot", "one_shot"], (i, methods)
        if i == 6:
            assert "one_shot" not in methods, methods
        if i >= 8:
            assert methods[:2] == ["one_shot", "qp"], (i, methods)
        q = a.q


def test_a_saturated_top_level_stays_a_warm_daqp_qp(panda):
    """The top level sees only the bounds (no general rows): its DAQP model is updated step after
    step (daqp 0.11 raises on an update with an empty constraint matrix; a failure would show as
    the active-set fallback), and each warm answer equals a cold one."""
    start = panda.frame_pose(panda.home, "panda_hand_tcp").translation
    tasks = lambda: [ikt.PositionTask("panda_hand_tcp", start + [0.6, 0.4, -0.3], priority=0),
                     ikt.PostureTask(panda.home, priority=1)]
    ik = ikt.DifferentialIK(panda, tasks(), [ikt.JointLimits(), ikt.VelocityLimits()], hierarchy="strict")
    q = panda.home
    for i in range(4):
        step = ik.step(q, DT)
        cold = ikt.DifferentialIK(panda, tasks(), [ikt.JointLimits(), ikt.VelocityLimits()], hierarchy="strict").step(q, DT)
        assert step.levels[0].method == "qp" and step.backend_status == "optimal", (i, step.levels[0], step.backend_status)
        assert step.v == pytest.approx(cold.v, abs=1e-9)
        q = step.q


def test_a_lower_level_never_degrades_a_higher_one(panda, rng):
    """Dropping the levels below k leaves the residuals of levels ≤ k unchanged."""
    for trial in range(5):
        q = panda.random_configuration(rng, margin=0.1)
        tasks = random_stack(panda, q, rng, n_levels=4, with_inequalities=True)
        full, ours, _, _ = strict_and_reference(panda, q, tasks, "daqp")
        priorities = sorted({t.priority for t in tasks})
        for cut in priorities[:-1]:
            head = [t for t in tasks if t.priority <= cut]
            _, partial, _, _ = strict_and_reference(panda, q, head, "daqp")
            for k in range(len(partial)):
                assert ours[k][0] == pytest.approx(partial[k][0], abs=1e-7)
                assert ours[k][1] == pytest.approx(partial[k][1], abs=1e-7)


# ---------------------------------------------------------------------------- weighted vs strict
def consistent_tasks(robot, q, v_true, priorities):
    """Tasks at their targets (r = 0) whose feed-forward asks exactly J v_true: no level conflicts."""
    robot.update(q)
    frame = robot.end_effectors["tool"]
    pos = ikt.PositionTask(frame, robot.frame_placement(frame).translation, priority=priorities[0], name="pos")
    rot = ikt.OrientationTask("panda_link6", robot.frame_placement("panda_link6").rotation, priority=priorities[1], name="rot")
    posture = ikt.PostureTask(q, weight=1e-3, priority=priorities[2], name="posture")
    tasks = [pos, rot, posture]
    for t in tasks:
        t.bind(robot)
        t.set_feedforward(t.compute(robot).jacobian @ v_true)
    return tasks


def test_strict_and_weighted_agree_when_no_level_conflicts(panda, rng):
    q = panda.random_configuration(rng, margin=0.2)
    v_true = rng.normal(scale=0.1, size=panda.nv)
    limits = [ikt.JointLimits(), ikt.VelocityLimits()]
    strict = ikt.DifferentialIK(panda, consistent_tasks(panda, q, v_true, (0, 1, 2)), limits,
                                hierarchy="strict", damping=1e-12, projection_iterations=0).step(q, DT)
    weighted = ikt.DifferentialIK(panda, consistent_tasks(panda, q, v_true, (0, 0, 0)), limits,
                                  damping=1e-12).step(q, DT)
    assert strict.v == pytest.approx(v_true, abs=1e-8)
    assert weighted.v == pytest.approx(v_true, abs=1e-8)


def test_one_level_is_the_weighted_qp_even_with_active_bounds(panda, rng):
    for trial in range(4):
        q = panda.random_configuration(rng, margin=0.1)
        tasks = random_stack(panda, q, rng, n_levels=1, with_inequalities=False)
        for t in tasks:
            t.priority = 0
        limits = [ikt.JointLimits(), ikt.VelocityLimits(scale=0.3)]
        strict = ikt.DifferentialIK(panda, tasks, limits, hierarchy="strict", damping=1e-4, projection_iterations=0).step(q, DT)
        weighted = ikt.DifferentialIK(panda, tasks, limits, damping=1e-4).step(q, DT)
        assert strict.v == pytest.approx(weighted.v, abs=1e-6)


def test_weighted_hierarchy_accepts_inequality_tasks(panda, rng):
    """hierarchy='weighted' with an inequality task: the box is met first, the reach in what it
    leaves, so the hand stops at the box's top, whatever the weights."""
    q = panda.home
    p = panda.frame_pose(q, "panda_hand_tcp").translation  # (a copy: frame_placement's is live)
    box = ikt.PositionRangeTask("panda_hand_tcp", p - [0.05, 0.05, 0.05], p + [0.05, 0.05, 0.0], weight=1e-3)
    reach = ikt.PositionTask("panda_hand_tcp", p + [0.0, 0.0, 0.2], weight=100.0)
    ik = ikt.DifferentialIK(panda, [box, reach], [ikt.JointLimits(), ikt.VelocityLimits()])
    for _ in range(100):
        q = ik.step(q, DT).q
    assert panda.frame_pose(q, "panda_hand_tcp").translation[2] == pytest.approx(p[2], abs=1e-6)


@pytest.mark.parametrize("hierarchy,reach_priority", [("weighted", 0), ("strict", 0), ("strict", 1)])
def test_position_range_is_a_bound_in_every_mode(ur5, hierarchy, reach_priority):
    """UR5 tool sent to y = 0.71 with the range y ≤ 0.6 (Pink's barrier holds 0.6000): the bound
    holds at every step, weighted or strict, the reach at the range's priority or below, and the
    tool ends on it (it went to 0.6546 when the range was one more weighted cost)."""
    q = ur5.home
    p = ur5.frame_pose(q, "tool0").translation
    box = ikt.PositionRangeTask("tool0", upper=[np.inf, 0.6, np.inf], priority=0)
    reach = ikt.PositionTask("tool0", p + [0.0, 0.6, 0.0], priority=reach_priority)
    posture = ikt.PostureTask(ur5.home, weight=1e-6, priority=2)
    ik = ikt.DifferentialIK(ur5, [box, reach, posture], [ikt.JointLimits(), ikt.VelocityLimits()], hierarchy=hierarchy)
    ys = []
    for _ in range(200):
        step = ik.step(q, DT)
        assert step.status == ikt.StepStatus.OK
        q = step.q
        ys.append(ur5.frame_pose(q, "tool0").translation[1])
    assert max(ys) <= 0.6 + 1e-6  # (the second-order error of a step is below this here)
    assert ys[-1] == pytest.approx(0.6, abs=1e-6)
    # x and z of the target are still reached in what the bound leaves
    assert np.abs(ur5.frame_pose(q, "tool0").translation[[0, 2]] - reach.target[[0, 2]]).max() < 1e-4


# ---------------------------------------------------------------------------- status and limits
class ImpossibleEquality(Constraint):
    """v_i = 100 rad/s for one joint: no velocity limit admits it."""

    def compute(self, robot, q, dt, v_prev):
        A = np.zeros((1, robot.nv))
        A[0, -3] = 1.0
        return Equality(A, np.array([100.0]))


class ImpossibleInequality(Constraint):
    """v_0 ≥ 50 and v_0 ≤ −50 at once."""

    def compute(self, robot, q, dt, v_prev):
        G = np.zeros((2, robot.nv))
        G[0, 0], G[1, 0] = -1.0, 1.0
        return Inequality(G, np.array([-50.0, -50.0]))


@pytest.mark.parametrize("backend", ["daqp", "proxsuite", "osqp"])
@pytest.mark.parametrize("bad", [ImpossibleEquality, ImpossibleInequality])
def test_infeasible_hard_constraints_give_a_status_and_a_step_within_limits(backend, bad, panda):
    q = panda.home
    tasks = [ikt.PositionTask("panda_hand_tcp", panda.frame_pose(q, "panda_hand_tcp").translation + 0.1, priority=0),
             ikt.PostureTask(panda.home, priority=1)]
    ik = ikt.DifferentialIK(panda, tasks, [ikt.JointLimits(), ikt.VelocityLimits(), bad()], backend=backend,
                            hierarchy="strict")
    step = ik.step(q, DT)
    assert step.status in (ikt.StepStatus.INFEASIBLE, ikt.StepStatus.SOLVER_FAILED)
    assert np.all(np.abs(step.v) <= panda.velocity_limit + 1e-9)
    assert panda.within_limits(step.q)


def test_unknown_hierarchy_and_bad_projection_setting_raise(panda):
    with pytest.raises(ikt.InvalidSettingError):
        ikt.DifferentialIK(panda, [ikt.PostureTask()], hierarchy="lexicographic")
    with pytest.raises(ikt.InvalidSettingError):
        ikt.DifferentialIK(panda, [ikt.PostureTask()], hierarchy="strict", projection_iterations=-1)


# ---------------------------------------------------------------------------- contacts, support, metric
def test_frame_contacts_hold_the_soles_and_point_contacts_let_them_turn(talos):
    q0 = talos.home
    feet = {f: talos.frame_pose(q0, f) for f in ("left_sole_link", "right_sole_link")}
    hand = talos.frame_pose(q0, "gripper_left_base_link")
    # A moderate gain: at saturated velocity limits the second-order drift of a step could not be
    # corrected within the limits (the limits, hard as well, would win)
    reach = ikt.PositionTask("gripper_left_base_link", hand.translation + [0.3, 0.3, -0.3], gain=5.0, priority=0)
    posture = ikt.PostureTask(talos.home, priority=1)
    contacts = [ikt.FrameContact("left_sole_link"), ikt.PointContact("right_sole_link")]
    ik = ikt.DifferentialIK(talos, [reach, posture], [ikt.JointLimits(), ikt.VelocityLimits(), *contacts],
                            hierarchy="strict")
    q = q0
    turned = 0.0
    for _ in range(60):
        step = ik.step(q, DT)
        assert step.status == ikt.StepStatus.OK
        q = step.q
        left, right = talos.frame_pose(q, "left_sole_link"), talos.frame_pose(q, "right_sole_link")
        assert np.linalg.norm(left.translation - feet["left_sole_link"].translation) < 1e-6
        assert np.linalg.norm(pin.log3(left.rotation @ feet["left_sole_link"].rotation.T)) < 1e-6
        assert np.linalg.norm(right.translation - feet["right_sole_link"].translation) < 1e-6
        turned = max(turned, np.linalg.norm(pin.log3(right.rotation @ feet["right_sole_link"].rotation.T)))
    assert contacts[0].anchor is not None
    assert turned > 1e-4  # the point contact is free to rotate, and reaching far makes it


def test_contacts_are_solved_as_the_equivalent_priority_0_tasks(talos, monkeypatch):
    """Soles as FrameContacts vs as priority-0 FrameTasks (gain 1/dt both), CoM, a moving hand and
    the posture below: the same steps, by the same methods (the one-shot QP once the hand's level
    has active bounds, the projection on the soles alone), and the soles held to 0.1 µm. (The
    contacts took the cascade without its one shot, and a projection onto the soles *and* the CoM
    that saturated velocities left too few coordinates for: 2.4x the time, soles held to 2 µm.)"""
    q0 = talos.home
    feet = ("left_sole_link", "right_sole_link")
    anchors = {f: talos.frame_pose(q0, f) for f in feet}
    talos.update(q0)
    com = talos.com().copy()
    hand = talos.frame_pose(q0, "gripper_right_base_link")
    target = pin.SE3(hand.rotation, hand.translation + [0.25, -0.15, 0.2])
    runs = {}
    # both on the Python path (the contacts are not the core's): the same solver's choices at weakly
    # active bounds (tests/test_cascade_core.py compares the two paths)
    monkeypatch.setenv("IKT_PURE_PYTHON", "1")
    for contacts in (False, True):
        reach = ikt.FrameTask("gripper_right_base_link", target, position_weight=1.0, orientation_weight=0.01, priority=2)
        tasks = [ikt.CoMTask(com, priority=1), reach, ikt.PostureTask(talos.home, priority=3)]
        constraints = [ikt.JointLimits(), ikt.VelocityLimits()]
        if contacts:
            constraints += [ikt.FrameContact(f, anchors[f]) for f in feet]
        else:
            tasks += [ikt.FrameTask(f, anchors[f], priority=0, name=f) for f in feet]
        ik = ikt.DifferentialIK(talos, tasks, constraints, hierarchy="strict")
        q, qs, methods, drift = q0, [], [], 0.0
        for _ in range(60):
            step = ik.step(q, DT)
            assert step.status == ikt.StepStatus.OK
            q = step.q
            qs.append(q)
            methods.append([level.method for level in step.levels][-3:])  # (CoM, hand, posture)
            drift = max(drift, max(np.linalg.norm(talos.frame_pose(q, f).translation - anchors[f].translation) for f in feet))
        runs[contacts] = (np.array(qs), methods, drift)
    assert runs[True][1] == runs[False][1]
    assert "one_shot" in {m for ms in runs[True][1] for m in ms}  # the bounds did become active
    assert np.abs(runs[True][0] - runs[False][0]).max() < 1e-8
    assert runs[True][2] < 1e-7 and runs[False][2] < 1e-7


def test_com_stays_in_the_support_polygon_with_its_margin(talos):
    q0 = talos.home
    feet = ["left_sole_link", "right_sole_link"]
    corners = ikt.sole_rectangle(0.10, 0.11, 0.069, 0.069)
    support = ikt.CoMInSupport(feet, corners=corners, margin=0.02)
    polygon = ikt.SupportPolygon.from_frames(talos, q0, feet, corners)
    talos.update(q0)
    far = talos.com() + [0.5, 0.3, 0.0]  # far outside the feet
    tasks = [ikt.FrameTask(f, talos.frame_pose(q0, f), priority=0, name=f) for f in feet]
    tasks += [ikt.CoMTask(far, priority=1), ikt.PostureTask(talos.home, priority=2)]
    ik = ikt.DifferentialIK(talos, tasks, [ikt.JointLimits(), ikt.VelocityLimits(), support], hierarchy="strict")
    q, inside = q0, []
    for _ in range(150):
        step = ik.step(q, DT)
        assert step.status == ikt.StepStatus.OK
        q = step.q
        talos.update(q)
        inside.append(polygon.distance_inside(talos.com()))
    assert min(inside) >= 0.02 - 1e-6  # the margin holds (up to the second-order error of a step)
    assert inside[-1] == pytest.approx(0.02, abs=1e-5)  # and the CoM went as far as it may


def test_com_region_task_is_an_inequality_level(talos):
    """CoM region at priority 1 under the soles, a hand pulling at 2: the CoM stays in the region
    (which it leaves without that level), at the hand's expense."""
    q0 = talos.home
    feet = ["left_sole_link", "right_sole_link"]
    polygon = ikt.SupportPolygon.from_frames(talos, q0, feet, ikt.sole_rectangle(0.10, 0.11, 0.069, 0.069))
    hand = talos.frame_pose(q0, "gripper_right_base_link")
    outcome = {}
    for with_region in (True, False):
        reach = ikt.PositionTask("gripper_right_base_link", hand.translation + [0.8, -0.3, -0.4], gain=10.0, priority=2)
        tasks = [ikt.FrameTask(f, talos.frame_pose(q0, f), priority=0, name=f) for f in feet]
        tasks += [reach, ikt.PostureTask(talos.home, priority=3)]
        if with_region:
            tasks.append(ikt.CoMRegionTask(polygon, margin=0.03, gain=50.0, priority=1))  # half the distance a step
        ik = ikt.DifferentialIK(talos, tasks, [ikt.JointLimits(), ikt.VelocityLimits()], hierarchy="strict")
        q, inside = q0, []
        for _ in range(150):
            step = ik.step(q, DT)
            if with_region:
                assert step.levels[1].violation == pytest.approx(0.0, abs=1e-6)  # at first order, always
            q = step.q
            talos.update(q)
            inside.append(polygon.distance_inside(talos.com()))
        outcome[with_region] = (min(inside), float(np.linalg.norm(talos.frame_pose(q, reach.frame).translation - reach.target)))
    # The hand saturates the legs at 7 rad/s: the CoM (nonlinear in q) leaves the region by the
    # second-order error of such a step (the next step pulls it back), never by more.
    assert outcome[True][0] >= 0.03 - 1e-3
    assert outcome[False][0] < 0.03 - 0.01  # without the level, the CoM goes 1 cm further out at least
    assert outcome[True][1] > outcome[False][1] + 0.01  # and the hand gets closer


def test_support_polygon_geometry():
    P = ikt.SupportPolygon([[0, 0], [2, 0], [2, 1], [0, 1], [1, 0.5]])  # interior point dropped
    assert len(P.vertices) == 4
    assert P.inscribed_radius() == pytest.approx(0.5)
    assert P.distance_inside([1.0, 0.25]) == pytest.approx(0.25)
    assert P.distance_inside([3.0, 0.5]) == pytest.approx(-1.0)
    N, d = P.halfplanes(0.1)
    assert np.all(N @ [1.0, 0.5] <= d)
    with pytest.raises(ikt.InvalidSettingError):
        P.halfplanes(0.6)
    with pytest.raises(ikt.InvalidSettingError):
        ikt.SupportPolygon([[0, 0], [1, 1], [2, 2]])


def test_metric_gives_the_weighted_pseudo_inverse(talos, rng):
    """One task, no limits, tiny damping: v = M⁻¹Jᵀ(JM⁻¹Jᵀ)⁻¹ ẋ* (Chiaverini et al., eq. 74).

    (1e-9: the weighted QP of a 3-row task in 38 variables is only as definite as its damping.)"""
    q = talos.home
    hand = talos.frame_pose(q, "gripper_right_base_link")
    for beta in (0.1, 0.9):
        M = ikt.base_arm_metric(talos, beta)
        task = ikt.PositionTask("gripper_right_base_link", hand.translation + [0.01, -0.02, 0.01])
        for hierarchy in ("weighted", "strict"):
            ik = ikt.DifferentialIK(talos, [task], [], damping=1e-9, metric=M, hierarchy=hierarchy, projection_iterations=0)
            step = ik.step(q, DT)
            value = step.values[task.name]
            J, e = value.jacobian, task.desired_rate(value.residual, DT)
            Minv = 1.0 / M
            expected = (Minv[:, None] * J.T) @ np.linalg.solve(J @ (Minv[:, None] * J.T), e)
            assert step.v == pytest.approx(expected, abs=1e-6)
    base = talos.floating_base_v_index
    slow_base = ikt.DifferentialIK(talos, [task], [], metric=ikt.base_arm_metric(talos, 0.95)).step(q, DT).v
    fast_base = ikt.DifferentialIK(talos, [task], [], metric=ikt.base_arm_metric(talos, 0.05)).step(q, DT).v
    assert np.linalg.norm(fast_base[base]) > 5 * np.linalg.norm(slow_base[base])


def test_joint_metric_groups(talos):
    M = ikt.joint_metric(talos, {"floating_base": 4.0, "arm_right_1_joint": 2.0})
    assert np.all(M[talos.floating_base_v_index] == 4.0)
    j = talos.joint_id("arm_right_1_joint")
    assert M[talos.model.idx_vs[j]] == 2.0
    assert np.count_nonzero(M == 1.0) == talos.nv - 7
    with pytest.raises(ikt.UnknownNameError):
        ikt.joint_metric(talos, {"arm_rihgt_1_joint": 2.0})
    with pytest.raises(ikt.InvalidSettingError):
        ikt.base_arm_metric(talos, 1.0)


def test_floating_base_velocity_can_be_limited(talos):
    q = talos.home
    hand = talos.frame_pose(q, "gripper_right_base_link")
    limits = talos.velocity_limit.copy()
    limits[talos.floating_base_v_index] = 0.05
    task = ikt.PositionTask("gripper_right_base_link", hand.translation + [0.5, 0.0, -0.5])
    for hierarchy in ("weighted", "strict"):
        v = ikt.DifferentialIK(talos, [task], [ikt.VelocityLimits(limits)], hierarchy=hierarchy).step(q, DT).v
        base = v[talos.floating_base_v_index]
        assert np.all(np.abs(base) <= 0.05 + 1e-9)
        assert np.abs(base).max() == pytest.approx(0.05, abs=1e-6)  # the limit is what stops it
