"""Closed-form differential IK: agreement with the QP where the math says so, Mellodge's arm, singularities."""

import numpy as np
import pinocchio as pin
import pytest

import ik_toolkit as ikt

DT = 0.01
L1, L2, L3 = 1.0, 1.5, 0.5  # Mellodge's 3-link planar arm


def frame_task_at(robot, q, frame, rng, scale=0.05):
    M = robot.frame_pose(q, frame)
    target = pin.SE3(pin.exp3(rng.normal(scale=scale, size=3)) @ M.rotation, M.translation + rng.normal(scale=scale, size=3))
    return ikt.FrameTask(frame, target, position_weight=1.0, orientation_weight=0.5)


def task_rows(robot, q, task):
    robot.update(q)
    value = task.compute(robot)
    return value.jacobian, task.desired_rate(value.residual, DT)


# ---------------------------------------------------------------------------- agreement with the QP
def test_dls_is_the_weighted_qp_with_damping_lambda_squared(panda, rng):
    lam = 0.3
    for _ in range(5):
        q = panda.random_configuration(rng, margin=0.1)
        task = frame_task_at(panda, q, "panda_hand_tcp", rng)
        qp_v = ikt.DifferentialIK(panda, [task], [], damping=lam ** 2).step(q, DT).v
        J, e = task_rows(panda, q, task)
        sw = np.sqrt(task.weights)
        assert ikt.dls_step(sw[:, None] * J, sw * e, damping=lam) == pytest.approx(qp_v, abs=1e-8)


@pytest.mark.parametrize("backend", ["daqp", "proxsuite"])
def test_pseudo_inverse_is_the_least_norm_qp_and_null_space_projection_the_nearest(panda, rng, backend):
    solver = ikt.make_backend(backend, 1e-12)
    for _ in range(5):
        q = panda.random_configuration(rng, margin=0.1)
        J, e = task_rows(panda, q, frame_task_at(panda, q, "panda_hand_tcp", rng))
        n = panda.nv
        least_norm = solver.solve(ikt.QProblem(np.eye(n), np.zeros(n), A=J, b=e)).x
        assert ikt.pseudo_inverse(J) @ e == pytest.approx(least_norm, abs=1e-8)
        v0 = rng.normal(size=n)
        nearest = solver.solve(ikt.QProblem(np.eye(n), -v0, A=J, b=e)).x
        assert ikt.null_space_step(J, e, v0) == pytest.approx(nearest, abs=1e-8)
        P = ikt.null_space_projector(J)
        assert np.abs(J @ P).max() < 1e-10 and np.abs(P @ P - P).max() < 1e-10


def test_weighted_pseudo_inverse_is_the_least_metric_norm_qp(talos, rng):
    """Chiaverini et al., eq. 74 with eq. 75's base/arm metric."""
    q = talos.home
    J, e = task_rows(talos, q, frame_task_at(talos, q, "gripper_right_base_link", rng))
    M = ikt.base_arm_metric(talos, 0.2)
    qp = ikt.make_backend("daqp", 1e-12).solve(ikt.QProblem(np.diag(M), np.zeros(talos.nv), A=J, b=e)).x
    assert ikt.weighted_pseudo_inverse(J, M) @ e == pytest.approx(qp, abs=1e-8)


# ---------------------------------------------------------------------------- Mellodge's planar arm
def planar_jacobian(theta):
    """The seed's J(Θ), written out: rows ẋ, ẏ of the tip of links 1, 1.5, 0.5."""
    t1, t12, t123 = theta[0], theta[0] + theta[1], theta.sum()
    J = np.zeros((2, 3))
    J[0, 0] = -L1 * np.sin(t1) - L2 * np.sin(t12) - L3 * np.sin(t123)
    J[0, 1] = J[0, 0] + L1 * np.sin(t1)
    J[0, 2] = J[0, 1] + L2 * np.sin(t12)
    J[1, 0] = L1 * np.cos(t1) + L2 * np.cos(t12) + L3 * np.cos(t123)
    J[1, 1] = J[1, 0] - L1 * np.cos(t1)
    J[1, 2] = J[1, 1] - L2 * np.cos(t12)
    return J


def planar_tip(theta):
    c = np.cumsum(theta)
    return np.array([L1 * np.cos(c[0]) + L2 * np.cos(c[1]) + L3 * np.cos(c[2]),
                     L1 * np.sin(c[0]) + L2 * np.sin(c[1]) + L3 * np.sin(c[2])])


@pytest.fixture(scope="module")
def arm():
    return ikt.Robot.from_dh([(L1, 0, 0, 0), (L2, 0, 0, 0), (L3, 0, 0, 0)])


def seed_001_run(arm, xdot, steps=10, method="pinv", damping=0.0):
    """The seed's loop: θ̇ = V pinv(S) Uᵀ ẋ, θ ← θ + θ̇ T, with our stepper and task objects."""
    theta = np.radians([45.0, 60.0, -20.0])
    task = ikt.PositionTask("ee", gain=0.0, feedforward=np.r_[xdot, 0.0])  # r is ignored: ẋ* = ẋ_d
    ik = ikt.ClosedFormIK(arm, [task], method=method, damping=damping)
    thetas, rates = [theta], []
    for _ in range(steps):
        task.set_target(arm.frame_pose(theta, "ee").translation)
        step = ik.step(theta, 0.01)
        theta = step.q
        thetas.append(theta)
        rates.append(step.v)
    return np.array(thetas), np.array(rates)


def test_seed_001_svd_example_is_reproduced(arm):
    thetas, _ = seed_001_run(arm, [5.0, -5.0])
    theta = np.radians([45.0, 60.0, -20.0])
    expected = [theta]
    for _ in range(10):  # the MATLAB listing, with J written out by hand
        U, S, Vt = np.linalg.svd(planar_jacobian(theta))
        S_pinv = np.zeros((3, 2))
        S_pinv[:2, :2] = np.diag(1.0 / S)
        theta = theta + Vt.T @ S_pinv @ U.T @ np.array([5.0, -5.0]) * 0.01
        expected.append(theta)
    assert thetas == pytest.approx(np.array(expected), abs=1e-10)
    # The DH model is the seed's arm, and the tip moves down and right at 45°, about 0.05 m a step
    for theta in thetas:
        assert arm.frame_pose(theta, "ee").translation[:2] == pytest.approx(planar_tip(theta), abs=1e-12)
    travel = planar_tip(thetas[-1]) - planar_tip(thetas[0])
    assert travel == pytest.approx([0.5, -0.5], abs=0.02)
    assert np.degrees(np.arctan2(travel[1], travel[0])) == pytest.approx(-45.0, abs=2.0)


def test_toward_the_stretched_singularity_pinv_grows_without_bound_and_dls_stays_bounded():
    """ẋ = (5, 5) drives the arm out to θ2 = θ3 = 0 (Mellodge); there the radial direction is lost."""
    lam = 0.05
    xdot = np.array([5.0, 5.0])
    pinv_rates, dls_rates = [], []
    for eps in (1e-1, 1e-2, 1e-3, 1e-4):
        theta = np.array([np.pi / 4, eps, eps])  # almost stretched, along 45°: ẋ is radial
        J = planar_jacobian(theta)
        pinv_rates.append(np.linalg.norm(ikt.pseudo_inverse(J) @ xdot))
        dls_rates.append(np.linalg.norm(ikt.dls_step(J, xdot, damping=lam)))
    ratios = np.array(pinv_rates[1:]) / np.array(pinv_rates[:-1])
    assert np.all(ratios > 5)  # ‖J† ẋ‖ ∝ 1/ε
    assert pinv_rates[-1] > 1e4
    assert max(dls_rates) <= np.linalg.norm(xdot) / (2 * lam) + 1e-9  # ‖J^#‖ ≤ 1/(2λ)


def test_seed_001_run_outward_the_dls_rates_stay_below_the_pinv_ones(arm):
    thetas, pinv = seed_001_run(arm, [5.0, 5.0], steps=10)
    _, dls = seed_001_run(arm, [5.0, 5.0], steps=10, method="dls", damping=0.1)
    pinv_norms, dls_norms = np.linalg.norm(pinv, axis=1), np.linalg.norm(dls, axis=1)
    assert np.all(np.diff(pinv_norms[:7]) > 0)  # the closer to stretched, the faster pinv turns the joints
    assert pinv_norms.max() > 5 * pinv_norms[0]
    assert abs(thetas[6, 1]) < np.radians(15)  # ... as θ2 comes near 0 (θ2 = θ3 = 0: stretched)
    assert np.all(dls_norms <= np.linalg.norm([5.0, 5.0]) / (2 * 0.1) + 1e-9)


def test_adaptive_damping_follows_the_smallest_singular_value():
    assert ikt.adaptive_damping(0.2, 0.1, 0.3) == 0.0
    assert ikt.adaptive_damping(0.05, 0.1, 0.3) == pytest.approx((1 - 0.25) * 0.09)
    assert ikt.adaptive_damping(0.0, 0.1, 0.3) == pytest.approx(0.09)
    theta = np.radians([45.0, 60.0, -20.0])  # far from the singularity: exactly the pseudo-inverse
    J = planar_jacobian(theta)
    assert ikt.dls_step(J, [5.0, -5.0], epsilon=0.05, lambda_max=0.2) == pytest.approx(ikt.pseudo_inverse(J) @ [5.0, -5.0], abs=1e-12)
    J = planar_jacobian(np.array([0.3, 1e-4, 1e-4]))  # at it: damped by almost λ_max
    expected = ikt.damped_pseudo_inverse(J, np.sqrt(ikt.adaptive_damping(np.linalg.svd(J, compute_uv=False)[-1], 0.05, 0.2)))
    assert ikt.dls_step(J, [5.0, 5.0], epsilon=0.05, lambda_max=0.2) == pytest.approx(expected @ [5.0, 5.0], abs=1e-12)


def test_jacobian_transpose_clik_converges(panda, rng):
    q = panda.random_configuration(rng, margin=0.2)
    target = panda.frame_pose(panda.integrate(q, rng.normal(scale=0.1, size=panda.nv)), "panda_hand_tcp").translation
    task = ikt.PositionTask("panda_hand_tcp", target, gain=10.0)
    ik = ikt.ClosedFormIK(panda, [task], method="transpose", gain=1.0)
    errors = []
    for _ in range(1500):
        step = ik.step(q, DT)
        errors.append(step.errors[task.name]["norm"])
        q = step.q
    assert errors[-1] < 1e-4 * errors[0]
    assert np.all(np.diff(errors) <= 1e-12)  # eᵀ K J Jᵀ K e ≥ 0: the error never grows (small steps)


# ---------------------------------------------------------------------------- task priority
def priority_stack(robot, q, rng, n_levels):
    tasks = []
    frames = ["panda_hand_tcp", "panda_link4", "panda_link6"]
    for k in range(n_levels):
        M = robot.frame_pose(q, frames[k])
        tasks.append(ikt.PositionTask(frames[k], M.translation + rng.normal(scale=0.03, size=3), priority=k, name=f"p{k}"))
    tasks.append(ikt.PostureTask(robot.integrate(q, rng.normal(scale=0.1, size=robot.nv)), priority=n_levels))
    return tasks


def test_recursive_priority_equals_the_strict_qp_cascade_without_inequalities(panda, rng):
    for n_levels in (1, 2, 3):
        q = panda.random_configuration(rng, margin=0.2)
        tasks = priority_stack(panda, q, rng, n_levels)
        closed = ikt.ClosedFormIK(panda, tasks, method="priority").velocity(q, DT)[0]
        strict = ikt.DifferentialIK(panda, tasks, [], hierarchy="strict", damping=1e-14, projection_iterations=0).step(q, DT).v
        assert closed == pytest.approx(strict, abs=1e-8)


def test_eq39_keeps_the_primary_exact_and_matches_the_cascade_when_levels_decouple(panda, rng):
    q = panda.random_configuration(rng, margin=0.2)
    primary, secondary = priority_stack(panda, q, rng, 2)[:2]
    levels = []
    for t in (primary, secondary):
        levels.append(task_rows(panda, q, t))
    v39 = ikt.nested_priority_step(levels)
    v_rec = ikt.recursive_priority_step(levels)
    (J1, e1), (J2, e2) = levels
    assert J1 @ v39 == pytest.approx(e1, abs=1e-10)
    assert np.linalg.norm(J2 @ v_rec - e2) <= np.linalg.norm(J2 @ v39 - e2) + 1e-12  # eq. 39 never beats it
    assert np.linalg.norm(J2 @ v_rec - e2) < np.linalg.norm(J2 @ v39 - e2) - 1e-6  # and here it loses
    # Decoupled levels (disjoint joints: J1 J2ᵀ = 0): the same velocity
    joints = list(panda.model.names)[1:]
    low = ikt.PostureTask(panda.integrate(q, rng.normal(scale=0.1, size=panda.nv)), joints=joints[:4])
    high = ikt.PostureTask(panda.integrate(q, rng.normal(scale=0.1, size=panda.nv)), joints=joints[4:7])
    levels = [task_rows(panda, q, low), task_rows(panda, q, high)]
    assert ikt.nested_priority_step(levels) == pytest.approx(ikt.recursive_priority_step(levels), abs=1e-12)


def test_eq39_with_dls_and_eq40_with_a_transpose_settle_both_levels(panda, rng):
    """Position primary, orientation secondary, both reachable: at steady state both are met."""
    q = panda.random_configuration(rng, margin=0.2)
    goal = panda.integrate(q, rng.normal(scale=0.15, size=panda.nv))
    for method, kwargs in (("eq39", {"damping": 0.05}), ("eq40", {"gain": 1.0})):
        M = panda.frame_pose(goal, "panda_hand_tcp")
        pos = ikt.PositionTask("panda_hand_tcp", M.translation, gain=20.0, priority=0)
        rot = ikt.OrientationTask("panda_hand_tcp", M.rotation, gain=20.0, priority=1)
        ik = ikt.ClosedFormIK(panda, [pos, rot], method=method, **kwargs)
        x = q
        for i in range(2000):
            step = ik.step(x, DT)
            x = step.q
            if i > 50:  # the primary level is exact throughout: its error decays at its gain
                assert step.errors[pos.name]["norm"] < 1e-3
        assert step.errors[pos.name]["norm"] < 1e-6
        assert step.errors[rot.name]["orientation"] < 1e-4


def test_seed_000_nesting(panda, rng):
    """One task: q* = argmin ‖q − a‖²_W + ρ‖J q − y‖² exactly; ρ → ∞ and W = I: eq. 39 with J†."""
    q = panda.random_configuration(rng, margin=0.2)
    J, y = task_rows(panda, q, frame_task_at(panda, q, "panda_hand_tcp", rng))
    W = rng.uniform(0.5, 2.0, panda.nv)
    a = rng.normal(size=panda.nv)
    rho = 30.0
    expected = np.linalg.solve(np.diag(W) + rho * J.T @ J, W * a + rho * J.T @ y)
    assert ikt.nested_priority_step([(J, y)], [rho], metric=W, a=a) == pytest.approx(expected, abs=1e-10)
    tasks = priority_stack(panda, q, rng, 2)[:2]
    levels = [task_rows(panda, q, t) for t in tasks]
    J1, e1 = levels[0]
    eq39 = ikt.pseudo_inverse(J1) @ e1 + ikt.null_space_projector(J1) @ (ikt.pseudo_inverse(levels[1][0]) @ levels[1][1])
    gaps = [np.abs(ikt.nested_priority_step(levels, [rho, rho]) - eq39).max() for rho in (1e4, 1e6, 1e8)]
    assert gaps[0] > 10 * gaps[1] > 100 * gaps[2]  # the hierarchical limit ρ → ∞, at rate 1/ρ
    assert ikt.nested_priority_step(levels) == pytest.approx(eq39, abs=1e-10)


def test_closed_form_ik_rejects_what_it_cannot_do(panda):
    with pytest.raises(ikt.InvalidSettingError):
        ikt.ClosedFormIK(panda, [ikt.PostureTask()], method="newton")
    with pytest.raises(ikt.InvalidSettingError):
        ikt.ClosedFormIK(panda, [ikt.PositionRangeTask("panda_hand_tcp", upper=[1, 1, 1])])
    with pytest.raises(ikt.InvalidSettingError):
        ikt.dls_step(np.eye(2), np.ones(2))
    with pytest.raises(ikt.InvalidSettingError):
        ikt.nested_priority_step([(np.eye(2), np.ones(2))], [1.0, 2.0])
