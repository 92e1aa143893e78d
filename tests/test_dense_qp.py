"""The compiled core's general dense QP (src/core/dense_qp.cpp, bound as _core.solve_dense_qp and
_core.DenseQP) against QPs whose solution is known by construction, against DAQP on the same QPs,
and on the QPs the package itself solves (a Panda step with collision rows, Talos' strict cascade).

    minimise ½ xᵀHx + cᵀx  s.t.  A x = b,  g_lower ≤ G x ≤ g_upper,  lower ≤ x ≤ upper

Every answer's KKT conditions are checked here, independently of the solver:
H x + c + Aᵀy + Gᵀz + z_box = 0, z > 0 only at an upper side, z < 0 only at a lower one.
"""

from __future__ import annotations

import copy

import daqp
import numpy as np
import pytest

from ik_toolkit.solvers import compiled

core = compiled.core()
pytestmark = pytest.mark.skipif(core is None or not hasattr(core, "solve_dense_qp"), reason="the compiled core is not built")

INF = np.inf


def relative_error(x, reference):
    return float(np.max(np.abs(x - reference), initial=0.0) / max(1.0, float(np.max(np.abs(reference), initial=0.0))))


def check_kkt(qp, x, y, z, z_box, stationarity=1e-8, primal=1e-8):
    """The KKT conditions of the QP at (x, y, z, z_box), each to its tolerance relative to the data's size."""
    H, c, A, b, G, gl, gu, lo, up = qp
    scale = 1.0 + np.max(np.abs(c), initial=0.0) + np.max(np.abs(H), initial=0.0) * max(1.0, np.max(np.abs(x), initial=0.0))
    residual = H @ x + c + A.T @ y + G.T @ z + z_box
    assert np.max(np.abs(residual), initial=0.0) <= stationarity * scale * max(1.0, np.max(np.abs([*y, *z, *z_box]), initial=0.0))
    size = max(1.0, np.max(np.abs(x)))
    assert np.max(np.abs(A @ x - b), initial=0.0) <= primal * size * (1 + np.max(np.abs(A), initial=0.0))
    Gx = G @ x
    assert np.all(Gx >= gl - primal * size * (1 + np.abs(gl))) and np.all(Gx <= gu + primal * size * (1 + np.abs(gu)))
    assert np.all(x >= lo - primal * size) and np.all(x <= up + primal * size)
    # complementarity: a nonzero multiplier only at the side its sign names
    dual_small = 1e-9 * scale
    for value, mult, low, high in ((Gx, z, gl, gu), (x, z_box, lo, up)):
        at_upper, at_lower = mult > dual_small, mult < -dual_small
        assert np.all(np.abs(value[at_upper] - high[at_upper]) <= 1e-7 * size * (1 + np.abs(high[at_upper])))
        assert np.all(np.abs(value[at_lower] - low[at_lower]) <= 1e-7 * size * (1 + np.abs(low[at_lower])))


def solve_daqp(qp, proximal=0.0):
    """DAQP on the same QP: its simple bounds, then G's rows, then A's as equalities (sense 5)."""
    H, c, A, b, G, gl, gu, lo, up = qp
    n = c.size
    M = np.vstack((G, A)) if A.shape[0] else G
    upper = np.concatenate((up, gu, b))
    lower = np.concatenate((lo, gl, b))
    sense = np.zeros(upper.size, dtype=np.int32)
    sense[n + G.shape[0]:] = 5
    x, _, exitflag, info = daqp.solve(H, c, M.reshape(-1, n), upper, lower, sense, primal_tol=1e-10, eps_prox=proximal)
    return x, exitflag


# ---------------------------------------------------------------- the QPs
def positive_definite(rng, n, condition=100.0):
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return (Q * np.geomspace(1.0, 1.0 / condition, n)) @ Q.T


def known_solution(rng, n, m_eq, m_in, degenerate=False):
    """A QP built around its solution: x⋆ and multipliers chosen first (some rows active with a zero
    multiplier, some one-sided, some with coinciding sides, bounds inf on a side), c from the KKT
    conditions; H positive definite makes x⋆ the unique solution."""
    H = positive_definite(rng, n, condition=10.0 ** rng.uniform(0, 3))
    x = rng.uniform(-1, 1, n)
    A = rng.standard_normal((m_eq, n))
    b = A @ x
    y = rng.standard_normal(m_eq)
    G = rng.standard_normal((m_in, n))
    if degenerate and m_in >= 2:  # repeated rows and rows that are combinations of others
        G[m_in // 2] = G[0]
        G[-1] = G[0] - 2 * G[1] if m_in >= 3 else G[0]
    Gx = G @ x
    gl, gu, z = Gx - rng.uniform(0.1, 1, m_in), Gx + rng.uniform(0.1, 1, m_in), np.zeros(m_in)
    lo, up, zb = x - rng.uniform(0.1, 1, n), x + rng.uniform(0.1, 1, n), np.zeros(n)
    for value, mult, low, high in ((Gx, z, gl, gu), (x, zb, lo, up)):
        for i in range(value.size):
            kind = rng.integers(8)
            if kind == 0:  # active at the upper side
                high[i], mult[i] = value[i], rng.uniform(0.1, 2)
            elif kind == 1:
                low[i], mult[i] = value[i], -rng.uniform(0.1, 2)
            elif kind == 2:  # active, zero multiplier (degenerate)
                (high if rng.integers(2) else low)[i] = value[i]
            elif kind == 3:  # sides coincide: an equality, either sign
                low[i] = high[i] = value[i]
                mult[i] = rng.standard_normal()
            elif kind == 4:
                low[i] = -INF
            elif kind == 5:
                high[i] = INF
            elif kind == 6:
                low[i], high[i] = -INF, INF
    if degenerate and m_in >= 2:  # the copies of row 0 inactive, or active on row 0's sides
        for i in {m_in // 2, m_in - 1}:
            gl[i], gu[i], z[i] = -INF, INF, 0.0
    c = -(H @ x + A.T @ y + G.T @ z + zb)
    return (H, c, A, b, G, gl, gu, lo, up), x


def random_feasible(rng, n, m_eq, m_in):
    """Random data with sides placed around a random feasible point, c unrelated to it."""
    H = positive_definite(rng, n, condition=10.0 ** rng.uniform(0, 4))
    x0 = rng.uniform(-1, 1, n)
    A = rng.standard_normal((m_eq, n))
    G = rng.standard_normal((m_in, n))
    Gx = G @ x0
    gl = Gx - rng.exponential(0.3, m_in)
    gu = Gx + rng.exponential(0.3, m_in)
    gl[rng.random(m_in) < 0.3] = -INF
    gu[rng.random(m_in) < 0.3] = INF
    lo, up = x0 - rng.exponential(0.5, n), x0 + rng.exponential(0.5, n)
    lo[rng.random(n) < 0.2] = -INF
    return (H, rng.standard_normal(n) * 10.0 ** rng.uniform(-1, 2), A, A @ x0, G, gl, gu, lo, up)


def solve(qp, proximal=0.0, tolerance=1e-9):
    return core.solve_dense_qp(*qp, proximal=proximal, tolerance=tolerance)


# ---------------------------------------------------------------- random QPs
@pytest.mark.parametrize("degenerate", [False, True])
def test_qps_of_known_solution_are_solved_to_round_off(degenerate):
    rng = np.random.default_rng(14 + degenerate)
    worst = 0.0
    for trial in range(150):
        n = int(rng.integers(1, 30))
        qp, x_known = known_solution(rng, n, int(rng.integers(0, max(1, n // 3))), int(rng.integers(0, 2 * n + 1)), degenerate)
        x, status, iterations, y, z, z_box = solve(qp)
        assert status == "solved", (trial, status)
        worst = max(worst, relative_error(x, x_known))
        check_kkt(qp, x, y, z, z_box)
        x_daqp, flag = solve_daqp(qp)
        if flag == 1:  # (DAQP may refuse degenerate working sets; ours must not)
            assert relative_error(x, x_daqp) <= 1e-9, trial
    assert worst <= 1e-9


def test_random_qps_equal_daqp():
    rng = np.random.default_rng(7)
    solved = 0
    for trial in range(200):
        n = int(rng.integers(1, 40))
        qp = random_feasible(rng, n, int(rng.integers(0, max(1, n // 2))), int(rng.integers(0, 3 * n)))
        x, status, iterations, y, z, z_box = solve(qp)
        x_daqp, flag = solve_daqp(qp)
        assert flag == 1 and status == "solved", (trial, flag, status)
        assert relative_error(x, x_daqp) <= 1e-9, trial
        check_kkt(qp, x, y, z, z_box)
        solved += 1
    assert solved == 200


def test_the_largest_sizes_the_package_meets_equal_daqp():
    """100 variables, 200 two-sided and one-sided rows, 10 equalities (a whole-body level with
    collision rows)."""
    rng = np.random.default_rng(100)
    for trial in range(6):
        qp = random_feasible(rng, 100, 10, 200)
        x, status, iterations, y, z, z_box = solve(qp)
        x_daqp, flag = solve_daqp(qp)
        assert status == "solved" and flag == 1
        assert relative_error(x, x_daqp) <= 1e-9
        check_kkt(qp, x, y, z, z_box)
        assert iterations > 10  # (the test is not vacuous: many rows join the working set)


def infeasible_qps(rng):
    n = 6
    H, c = positive_definite(rng, n), rng.standard_normal(n)
    none = (np.zeros((0, n)), np.zeros(0), np.zeros((0, n)), np.zeros(0), np.zeros(0))
    box = (-np.ones(n), np.ones(n))
    ones = np.ones((1, n))
    g = rng.standard_normal((1, n))
    yield "row beyond the box", (H, c, *none[:2], ones, np.array([n + 1.0]), np.array([INF]), *box)
    yield "two rows crossing", (H, c, *none[:2], np.vstack((g, -g)), np.array([1.0, 1.0]), np.array([INF, INF]),
                                np.full(n, -INF), np.full(n, INF))
    yield "equality outside the box", (H, c, ones, np.array([2.0 * n]), *none[2:], *box)
    yield "inconsistent dependent equalities", (H, c, np.vstack((g, 2 * g)), np.array([1.0, 3.0]), *none[2:],
                                                np.full(n, -INF), np.full(n, INF))
    yield "empty box", (H, c, *none, np.zeros(n), np.r_[1.0, -1.0, np.ones(n - 2)])
    yield "empty row", (H, c, *none[:2], g, np.array([1.0]), np.array([0.0]), *box)
    # random: many rows each leaving a random half-space, their intersection empty with the box
    for _ in range(30):
        m = 40
        G = rng.standard_normal((m, n))
        direction = rng.standard_normal(n)
        G[:, :] = G - np.outer(G @ direction, direction) / (direction @ direction)  # all rows ⟂ direction ...
        G[0] = direction
        G[1] = -direction  # ... but these two: direction·x ≥ 1 and ≤ −1
        yield "random crossing", (H, c, *none[:2], G, np.r_[1.0, 1.0, np.full(m - 2, -INF)],
                                  np.r_[INF, INF, np.abs(rng.standard_normal(m - 2))], -10 * np.ones(n), 10 * np.ones(n))


def test_infeasible_qps_are_reported_as_daqp_reports_them():
    rng = np.random.default_rng(3)
    for name, qp in infeasible_qps(rng):
        x, status, *_ = solve(qp)
        assert status == "infeasible" and x is None, name
        if name != "inconsistent dependent equalities":  # (DAQP calls every dependent equality infeasible)
            assert solve_daqp(qp)[1] == -1, name


def test_dependent_consistent_equalities_are_solved():
    rng = np.random.default_rng(4)
    n = 8
    H, c = positive_definite(rng, n), rng.standard_normal(n)
    a = rng.standard_normal((3, n))
    A = np.vstack((a, a[0] + a[1], 2 * a[2]))  # 5 rows of rank 3
    x0 = rng.standard_normal(n)
    qp = (H, c, A, A @ x0, np.zeros((0, n)), np.zeros(0), np.zeros(0), np.full(n, -INF), np.full(n, INF))
    x, status, _, y, z, z_box = solve(qp)
    assert status == "solved"
    check_kkt(qp, x, y, z, z_box)
    # the same optimum from the independent rows alone (a KKT solve written here)
    K = np.block([[H, a.T], [a, np.zeros((3, 3))]])
    expected = np.linalg.solve(K, np.r_[-c, a @ x0])[:n]
    assert relative_error(x, expected) <= 1e-10


def test_semi_definite_hessians_with_the_proximal_iterations_reach_daqp_s_optimum():
    rng = np.random.default_rng(5)
    for trial in range(60):
        n = int(rng.integers(2, 25))
        rank = int(rng.integers(0, n))
        M = rng.standard_normal((n, rank))
        H = M @ M.T  # positive semi-definite, rank < n
        qp = random_feasible(rng, n, int(rng.integers(0, max(1, n // 3))), int(rng.integers(0, 2 * n)))
        qp = (H, *qp[1:7], np.where(np.isfinite(qp[7]), qp[7], qp[8] - 2.0), qp[8])  # a bounded box: a bounded optimum
        x, status, iterations, y, z, z_box = solve(qp, proximal=1e-6)
        assert status == "solved", (trial, status)
        check_kkt(qp, x, y, z, z_box, stationarity=1e-6)
        x_daqp, flag = solve_daqp(qp, proximal=1e-6)
        assert flag == 1, trial
        objective = lambda v: 0.5 * v @ H @ v + qp[1] @ v  # noqa: E731
        assert abs(objective(x) - objective(x_daqp)) <= 1e-7 * (1 + abs(objective(x_daqp))), trial
    # without the proximal term the factorisation fails: a status, not a wrong answer
    assert solve((np.zeros((3, 3)), np.ones(3), np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)), np.zeros(0), np.zeros(0),
                  -np.ones(3), np.ones(3)))[1] == "not convex"
    # a linear program over the box: the proximal iterations reach its vertex
    x, status, *_ = solve((np.zeros((3, 3)), np.array([1.0, -2.0, 0.5]), np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)),
                           np.zeros(0), np.zeros(0), -np.ones(3), np.ones(3)), proximal=1e-3)
    assert status == "solved" and np.allclose(x, [-1.0, 1.0, -1.0], atol=1e-9, rtol=0)


def test_non_finite_data_is_reported():
    qp, _ = known_solution(np.random.default_rng(6), 5, 1, 4)
    for index in (0, 1, 2, 3, 4):
        bad = list(copy.deepcopy(qp))
        bad[index] = bad[index].copy()
        bad[index].flat[0] = np.nan
        x, status, *_ = solve(tuple(bad))
        assert status == "not finite" and x is None, index
    bad = list(copy.deepcopy(qp))
    bad[7] = bad[7].copy()
    bad[7][0] = np.nan
    assert solve(tuple(bad))[1] == "not finite"
    bad[7][0] = INF  # x ≥ +inf: nothing satisfies it
    assert solve(tuple(bad))[1] == "infeasible"
    with pytest.raises(ValueError):  # mismatched sizes: a clear error, not a crash
        core.solve_dense_qp(qp[0], qp[1][:-1], *qp[2:])


def test_the_iteration_limit_stops_the_solve():
    rng = np.random.default_rng(8)
    qp = random_feasible(rng, 30, 0, 60)
    x, status, iterations, *_ = solve(qp)
    assert status == "solved" and iterations > 3
    solver = core.DenseQP(1e-9, 2)
    x, status, iterations, *_ = solver.solve(*qp)
    assert status == "iteration limit" and x is None and iterations <= 3


def test_the_warm_start_gives_the_cold_answer_in_fewer_iterations():
    """A control loop's QPs: the same sizes, data drifting from one solve to the next. The working
    set carried over is exact whatever the new data (its rows leave where their multipliers turn
    negative)."""
    rng = np.random.default_rng(9)
    qp = list(random_feasible(rng, 40, 4, 80))
    solver = core.DenseQP()
    warm_total = cold_total = 0
    for step in range(40):
        qp[1] = qp[1] + 0.05 * rng.standard_normal(qp[1].size)
        qp[0] = qp[0] + 1e-3 * np.eye(40) * (step % 3)
        x_warm, status, warm_iterations, y, z, z_box = solver.solve(*qp)
        x_cold, status_cold, cold_iterations, *_ = solve(qp)
        assert status == status_cold == "solved"
        assert relative_error(x_warm, x_cold) <= 1e-10
        check_kkt(tuple(qp), x_warm, y, z, z_box)
        warm_total += warm_iterations
        cold_total += cold_iterations
    assert warm_total < 0.5 * cold_total
    # a different size: the working set is forgotten, the answer still exact
    other = random_feasible(rng, 12, 1, 10)
    x, status, *_ = solver.solve(*other)
    assert status == "solved" and relative_error(x, solve(other)[0]) <= 1e-12
    # an infeasible QP in between: reported, and the next solve is exact again
    assert solver.solve(*next(iter(infeasible_qps(rng)))[1])[1] == "infeasible"
    assert relative_error(solver.solve(*other)[0], solve(other)[0]) <= 1e-12


# ---------------------------------------------------------------- the package's own QPs
def capture(monkeypatch, run):
    """The QProblems DAQP solves on the Python path while `run()` steps (with the proximal weight
    it used), in the form (H, c, A, b, G, g_lower, g_upper, lower, upper)."""
    from ik_toolkit.solvers import qp as qp_module

    monkeypatch.setenv("IKT_PURE_PYTHON", "1")
    seen = []
    original = qp_module.DaqpBackend._solve

    def spy(self, qp, warm_start):
        sol = original(self, qp, warm_start)
        n = qp.n
        A = qp.A if qp.A is not None else np.zeros((0, n))
        G = qp.G if qp.G is not None else np.zeros((0, n))
        lower = qp.lower if qp.lower is not None else np.full(n, -INF)
        upper = qp.upper if qp.upper is not None else np.full(n, INF)
        h = qp.h if qp.h is not None else np.zeros(0)
        b = qp.b if qp.b is not None else np.zeros(0)
        data = tuple(np.array(a, dtype=float) for a in (qp.H, qp.c, A, b, G, np.full(G.shape[0], -INF), h, lower, upper))
        seen.append((data, self.proximal, sol))
        return sol

    monkeypatch.setattr(qp_module.DaqpBackend, "_solve", spy)
    run()
    return seen


def compare_with_daqp(seen, minimum):
    compared = 0
    for data, proximal, sol in seen:
        x, status, iterations, y, z, z_box = solve(data, proximal=proximal)
        if not sol.success:
            continue
        assert status == "solved", status
        assert relative_error(x, sol.x) <= 1e-9
        check_kkt(data, x, y, z, z_box, stationarity=1e-8 if proximal == 0 else 1e-5)
        compared += 1
    assert compared >= minimum
    return compared


def test_the_qps_of_a_panda_step_with_collision_rows_equal_daqp(panda, monkeypatch):
    import coal
    import pinocchio as pin

    import ik_toolkit as ikt

    for name in panda.obstacles.names:
        panda.remove_obstacle(name)
    q = panda.home
    start = panda.frame_pose(q, "panda_hand_tcp")
    target = start.translation + np.array([0.1, 0.4, -0.1])
    panda.add_obstacle("ball", coal.Sphere(0.08), pin.SE3(np.eye(3), (start.translation + target) / 2 + [0, 0, 0.02]))
    try:
        def run():
            task = ikt.FrameTask("panda_hand_tcp", target=pin.SE3(start.rotation, target))
            constraints = [ikt.JointLimits(), ikt.VelocityLimits(),
                           ikt.CollisionAvoidance(safety_distance=0.01, influence_distance=0.05, pairs="both")]
            ik = ikt.DifferentialIK(panda, [task, ikt.PostureTask(panda.home, weight=1e-6)], constraints, backend="daqp")
            x = q
            for _ in range(120):
                x = ik.step(x, 0.01).q

        seen = capture(monkeypatch, run)
    finally:
        panda.remove_obstacle("ball")
    with_rows = [s for s in seen if s[0][4].shape[0] > 0]
    assert len(with_rows) >= 10  # the collision rows were there
    compare_with_daqp(with_rows, minimum=10)


def from_daqp(H, f, A, bupper, blower, sense, settings):
    """A QP as DAQP takes it (simple bounds on the first entries, then A's rows; sense 5 an
    equality) in the form (H, c, A, b, G, g_lower, g_upper, lower, upper), with its proximal weight."""
    n = f.size
    A = np.zeros((0, n)) if A is None else np.asarray(A, dtype=float).reshape(-1, n)
    simple = bupper.size - A.shape[0]
    lower, upper = np.full(n, -INF), np.full(n, INF)
    lower[:simple], upper[:simple] = blower[:simple], bupper[:simple]
    row_sense = sense[simple:]
    equal = (row_sense & 4) != 0
    data = (np.array(H, dtype=float), np.array(f, dtype=float), A[equal], bupper[simple:][equal], A[~equal],
            blower[simple:][~equal], bupper[simple:][~equal], lower, upper)
    return data, float(settings.get("eps_prox", 0.0))


class RecordingModel:
    """daqp.Model, recording every problem it solves (with DAQP's answer)."""

    def __init__(self, log):
        self._model, self._log, self.settings = daqp.Model(), log, {}

    def setup(self, H, f, A, bupper, blower, sense):
        self._problem = dict(H=H, f=f, A=A, bupper=bupper, blower=blower, sense=sense)
        return self._model.setup(H, f, A, bupper, blower, sense)

    def update(self, **changes):
        self._problem.update({k: v for k, v in changes.items() if v is not None})
        return self._model.update(**changes)

    def solve(self):
        self._model.settings = self.settings
        x, fval, exitflag, info = self._model.solve()
        p = self._problem
        self._log.append((*from_daqp(p["H"], p["f"], p["A"], p["bupper"], p["blower"], p["sense"], self.settings),
                          x.copy(), exitflag))
        return x, fval, exitflag, info


def test_the_qps_of_talos_strict_cascade_equal_daqp(talos, monkeypatch):
    """The level QPs of the strict Talos stack (soles, CoM, hand, posture), as the cascade hands
    them to DAQP: semi-definite Hessians (BᵀB of a level's freedom) with DAQP's proximal term.
    Where H + the proximal term leaves the optimum unique the answers are equal; else (the one-shot
    QP's free directions) the optimal values are."""
    import pinocchio as pin

    import ik_toolkit as ikt
    from ik_toolkit.solvers.cascade import level_qp, one_shot, projection

    log = []

    class Recording:
        Model = staticmethod(lambda: RecordingModel(log))

        @staticmethod
        def solve(H, f, A, bupper, blower, sense, **settings):
            x, fval, exitflag, info = daqp.solve(H, f, A, bupper, blower, sense, **settings)
            log.append((*from_daqp(H, f, A, bupper, blower, sense, settings), x.copy(), exitflag))
            return x, fval, exitflag, info

    for module in (level_qp, one_shot, projection):
        monkeypatch.setattr(module, "daqp", Recording)
    monkeypatch.setenv("IKT_PURE_PYTHON", "1")
    q = talos.home
    feet = {f: talos.frame_pose(q, f) for f in ("left_sole_link", "right_sole_link")}
    talos.update(q)
    hand = talos.frame_pose(q, "gripper_right_base_link")
    tasks = [ikt.FrameTask(f, feet[f], priority=0, name=f) for f in feet]
    tasks += [ikt.CoMTask(talos.com().copy(), priority=1),
              ikt.FrameTask("gripper_right_base_link", pin.SE3(hand.rotation, hand.translation + [0.3, -0.2, -0.3]),
                            position_weight=1.0, orientation_weight=0.01, priority=2),
              ikt.PostureTask(talos.home, priority=3)]
    ik = ikt.DifferentialIK(talos, tasks, [ikt.JointLimits(), ikt.VelocityLimits()], backend="daqp", hierarchy="strict")
    for _ in range(40):
        q = ik.step(q, 0.01).q
    assert len(log) >= 20 and max(entry[0][1].size for entry in log) >= 30  # whole-body levels
    compared = unique = 0
    for data, proximal, x_daqp, exitflag in log:
        if exitflag < 1:
            continue
        x, status, iterations, y, z, z_box = solve(data, proximal=proximal)
        assert status == "solved", status
        check_kkt(data, x, y, z, z_box, stationarity=1e-6)
        H, c = data[0], data[1]
        objective = lambda v: 0.5 * v @ H @ v + c @ v  # noqa: E731
        assert abs(objective(x) - objective(x_daqp)) <= 1e-9 * (1 + abs(objective(x_daqp)))
        if np.linalg.eigvalsh(H).min() > 1e-6 * max(1.0, np.abs(H).max()):
            assert relative_error(x, x_daqp) <= 1e-9
            unique += 1
        compared += 1
    assert compared >= 20 and unique >= 10
