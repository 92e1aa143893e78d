"""The compiled core (ik_toolkit._core) against the pure-Python reference: the same steps.

Both paths step from the same configurations (the Python path's trajectory) with the same history,
and must agree on v and q to 1e-9, on the task values, the QP and the status. (Along separately
integrated trajectories, round-off differences of 1e-12 are amplified where H is ill-conditioned,
at singular boundaries; the per-step comparison is what pins the math down.)
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import ik_toolkit as ikt
from ik_toolkit import catalog
from ik_toolkit.solvers import compiled

ROOT = Path(__file__).resolve().parents[1]
DT = 0.01
TOL = 1e-9

# IKT_PURE_PYTHON=1 for the whole suite: no compiled code runs, these comparisons are skipped
needs_core = pytest.mark.skipif(compiled.core() is None or compiled.pure_python_forced(),
                                reason="the compiled core is not built, or IKT_PURE_PYTHON is set")


def twins(robot, make_stack, **kwargs):
    """(Python-path ik, compiled-path ik, tasks of each) for the same stack."""
    pair = []
    for path in ("python", "compiled"):
        tasks, constraints = make_stack()
        ik = ikt.DifferentialIK(robot, tasks, constraints, **kwargs)
        if path == "python":
            ik.compiled = None
        else:
            ik.compiled = compiled.CompiledStep(ik, compiled.core())
        pair.append((ik, tasks))
    return pair


def gap(x, y) -> float:
    """Largest |x − y| (equal infinities: 0)."""
    with np.errstate(invalid="ignore"):
        d = np.where(x == y, 0.0, np.abs(x - y))
    return float(np.max(d, initial=0.0)) if not np.isnan(d).any() else np.inf


def assert_same_step(a, b):
    """The compiled step b equals the Python step a (v, q to 1e-9; values and H, c to round-off;
    the bounds to 1e-9: the acceleration limits' depend on each path's previous v)."""
    assert b.status == a.status
    assert gap(b.v, a.v) <= TOL and gap(b.q, a.q) <= TOL, (gap(b.v, a.v), gap(b.q, a.q))
    assert b.values.keys() == a.values.keys()
    for name, value in a.values.items():
        assert gap(b.values[name].residual, value.residual) <= 1e-12
        assert gap(b.values[name].jacobian, value.jacobian) <= 1e-12
    scale = 1.0 + np.abs(a.qp.H).max()
    assert gap(b.qp.H, a.qp.H) <= 1e-12 * scale and gap(b.qp.c, a.qp.c) <= 1e-12 * (1.0 + np.abs(a.qp.c).max())
    assert gap(b.qp.lower, a.qp.lower) <= TOL and gap(b.qp.upper, a.qp.upper) <= TOL
    assert all(b.errors[n] == pytest.approx(e, rel=1e-9, abs=1e-12) for n, e in a.errors.items())


def step_both(py, co, q, dt=DT):
    a, b = py.step(q, dt), co.step(q, dt)
    assert_same_step(a, b)
    if py.damping_control is not None:
        assert co.damping_control.value == pytest.approx(py.damping_control.value, rel=1e-12)
    return a


URDFS = {"ur10": ("ur_description/urdf/ur10_robot.urdf", "tool0"),
         "kinova": ("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector")}


def protocol_robot(name):
    """benchmarks/diff_ik.py's robots: (robot, frame, start posture)."""
    if name in URDFS:
        urdf, frame = URDFS[name]
        robot = ikt.Robot.from_urdf(catalog.example_robot_data_dir() / urdf)
        home = ikt.load_robot("ur5").home if name == "ur10" else robot.random_configuration(np.random.default_rng(7), margin=0.2)
        return robot, frame, home
    robot = ikt.load_robot(name)
    return robot, {"ur5": "tool0", "panda": "panda_hand_tcp"}[name], robot.home


@needs_core
@pytest.mark.parametrize("pose_error", ["decoupled", "se3"])
@pytest.mark.parametrize("name", ["ur5", "panda", "ur10", "kinova"])
def test_the_benchmark_protocol_gives_the_same_steps(name, pose_error):
    """Pose + posture + joint and velocity limits, reaches to targets drawn inside the limits,
    with the gain-ratio damping on and off."""
    robot, frame, home = protocol_robot(name)
    rng = np.random.default_rng(3)
    for adapt in (True, False):
        def stack():
            return ([ikt.FrameTask(frame, pin.SE3.Identity(), pose_error=pose_error), ikt.PostureTask(home, weight=1e-6)],
                    [ikt.JointLimits(), ikt.VelocityLimits()])

        (py, (task_py, _)), (co, (task_co, _)) = twins(robot, stack, adapt_damping=adapt)
        assert co.compiled is not None
        for _ in range(2):
            target = robot.frame_pose(robot.random_configuration(rng, margin=0.05, clip=np.pi), frame)
            task_py.set_target(target)
            task_co.set_target(target)
            py.reset()
            co.reset()
            q = home
            for _ in range(100):
                q = step_both(py, co, q).q


@needs_core
def test_every_task_and_bound_of_the_core_and_their_changes(panda):
    """Position (with an offset), orientation, CoM, a partial posture with gain and feed-forward,
    per-row weights, acceleration limits (conflicts: status relaxed), a metric; targets, weights and
    gains changed between steps, and a target edited in place."""
    robot = panda
    q0 = robot.home
    robot.update(q0)
    hand = robot.frame_placement("panda_hand_tcp")
    link = robot.frame_placement("panda_link5")

    def stack():
        return ([ikt.PositionTask("panda_hand_tcp", hand.translation + [0.1, -0.2, 0.05], offset=[0.0, 0.02, 0.05], weight=[1.0, 2.0, 0.5]),
                 ikt.OrientationTask("panda_link5", pin.exp3(np.array([0.2, 0.0, 0.1])) @ link.rotation, weight=0.3, gain=20.0),
                 ikt.CoMTask(robot.com() + np.array([0.02, 0.0, 0.0]), weight=0.1),
                 ikt.PostureTask(q0, weight=1e-3, joints=["panda_joint2", "panda_joint4"], gain=5.0, feedforward=[0.1, -0.1])],
                [ikt.JointLimits(gain=0.8), ikt.VelocityLimits(scale=0.5), ikt.AccelerationLimits(20.0)])

    metric = np.linspace(1.0, 2.0, robot.nv)
    (py, tp), (co, tc) = twins(robot, stack, metric=metric)
    assert co.compiled is not None
    q = q0
    statuses = set()
    for i in range(120):
        if i == 30:  # a new target object, new weights, a new gain
            for tasks in (tp, tc):
                tasks[0].set_target(hand.translation + [-0.1, 0.2, 0.1])
                tasks[2].set_weight([0.1, 0.1, 0.0])
                tasks[1].gain = 5.0
        if i == 60:  # in-place edits: of a target (a failed prediction to the damping) and of a feed-forward
            for tasks in (tp, tc):
                tasks[0].target[:] += 0.05
                tasks[3].feedforward[:] = 0.0
        if i == 90:  # a new posture target binds at the next step
            for tasks in (tp, tc):
                tasks[3].set_target(robot.random_configuration(np.random.default_rng(0)))
        a = step_both(py, co, q, dt=0.02)
        statuses.add(a.status)
        q = a.q
    assert ikt.StepStatus.RELAXED in statuses  # the acceleration limits met the position limits' braking


@needs_core
def test_a_floating_base_posture_and_com(talos):
    """Talos: free-flyer posture rows (dDifference), the CoM, feet poses, unbounded base coordinates."""
    q0 = talos.home
    talos.update(q0)
    feet = [pin.SE3(talos.frame_placement(f)) for f in ("left_sole_link", "right_sole_link")]

    def stack():
        return ([ikt.FrameTask("left_sole_link", feet[0], weight=10.0), ikt.FrameTask("right_sole_link", feet[1], weight=10.0),
                 ikt.CoMTask(talos.com() + np.array([0.03, 0.02, -0.05])),
                 ikt.PostureTask(q0, weight=1e-3, include_floating_base=True)],
                [ikt.JointLimits(), ikt.VelocityLimits()])

    (py, _), (co, _) = twins(talos, stack)
    q = q0
    for _ in range(40):
        q = step_both(py, co, q).q


@needs_core
def test_the_step_guarantees_hold_alike_on_both_paths():
    """A case of the fuzz of the compiled stacks (benchmarks/fuzz.py): Talos, acceleration limits
    alone, a start past the position limits: a box crossed by round-off (the braking bound −1.8e-15
    below the other, pinned), then an empty one (solver_failed: v = 0 clipped into the box, then
    scaled into the fallback velocity box, safeguard.py). The same steps on both paths."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("ikt_benchmark_fuzz", ROOT / "benchmarks" / "fuzz.py")
    fuzz = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fuzz)
    _, py, q, dt, _, _ = fuzz.replay(0, 1344, core_only=True)
    _, co, _, _, _, _ = fuzz.replay(0, 1344, core_only=True)
    py.compiled = None
    assert co.compiled is not None
    statuses, crossed = [], False
    for _ in range(10):
        a = step_both(py, co, q, dt)
        statuses.append(a.status)
        crossed = crossed or bool(np.any((a.qp.lower > a.qp.upper) & (a.qp.lower - a.qp.upper < 1e-12)))
        if a.status is ikt.StepStatus.SOLVER_FAILED:
            excess = np.max(np.abs(a.v) / py._fallback_limits)
            assert 0.99 < excess <= 1.0 + 1e-12  # (scaled down, to the fallback box's edge)
        q = a.q
    assert crossed and statuses.count(ikt.StepStatus.SOLVER_FAILED) == 1, statuses


class MyTask(ikt.PositionTask):
    """A user's own subclass: its rows are computed in Python."""


@pytest.mark.parametrize("make", [
    lambda r: ([MyTask("tool0", np.zeros(3))], []),
    lambda r: ([ikt.FrameTask("tool0", pin.SE3.Identity(), reference="base_link")], []),
    lambda r: ([ikt.FrameTask("tool0", pin.SE3.Identity(), orientation_error="quaternion")], []),
    lambda r: ([ikt.PostureTask(), ikt.VectorTask("tool0", target=[0.0, 0.0, 1.0])], []),
    lambda r: ([ikt.PostureTask()], [ikt.JointLimits(), ikt.FrameContact("tool0")]),
], ids=["user subclass", "relative task", "quaternion error", "vector task", "other constraint"])
def test_what_the_core_does_not_cover_takes_the_python_path_whole(ur5, make):
    tasks, constraints = make(ur5)
    ik = ikt.DifferentialIK(ur5, tasks, constraints)
    assert ik.compiled is None
    assert compiled.unsupported(ik) is not None
    q = ik.step(ur5.home, DT).q  # and it steps (on the Python path)
    assert q.shape == (ur5.nq,)


def test_other_backends_and_the_cascade_take_the_python_path(ur5):
    stack = lambda: [ikt.FrameTask("tool0", pin.SE3.Identity()), ikt.PostureTask(priority=1)]
    assert ikt.DifferentialIK(ur5, stack(), backend="osqp").compiled is None
    assert ikt.DifferentialIK(ur5, stack(), hierarchy="strict").compiled is None
    assert ikt.DifferentialIK(ur5, stack(), damping=0.0).compiled is None  # H may be singular: many solutions
    supported = ikt.DifferentialIK(ur5, stack(), backend="proxsuite")
    assert compiled.unsupported(supported) is None
    assert (supported.compiled is not None) == (compiled.core() is not None and not compiled.pure_python_forced())


@needs_core
def test_ikt_pure_python_forces_the_python_path(ur5, monkeypatch):
    stack = lambda: [ikt.FrameTask("tool0", pin.SE3.Identity()), ikt.PostureTask()]
    monkeypatch.setenv("IKT_PURE_PYTHON", "1")
    assert ikt.DifferentialIK(ur5, stack()).compiled is None
    monkeypatch.setenv("IKT_PURE_PYTHON", "0")
    assert ikt.DifferentialIK(ur5, stack()).compiled is not None


@needs_core
def test_proxsuite_in_the_core_gives_the_same_steps_as_daqp_in_python(ur5):
    """The core's ProxQP (then the active-set polish) against the Python path's DAQP."""
    target = ur5.frame_pose(ur5.random_configuration(np.random.default_rng(5)), "tool0")
    stack = lambda: ([ikt.FrameTask("tool0", target), ikt.PostureTask(weight=1e-6)], [ikt.JointLimits(), ikt.VelocityLimits()])
    py = ikt.DifferentialIK(ur5, *stack())
    py.compiled = None
    co = ikt.DifferentialIK(ur5, *stack(), backend="proxsuite")
    co.compiled = compiled.CompiledStep(co, compiled.core())
    q = ur5.home
    for _ in range(100):
        a, b = py.step(q, DT), co.step(q, DT)
        np.testing.assert_allclose(b.v, a.v, rtol=0, atol=TOL)
        assert b.backend_status.startswith("proxsuite")
        q = a.q


def test_a_missing_core_says_so_once_and_the_python_path_runs():
    code = """
import sys
sys.modules["ik_toolkit._core"] = None  # as where the build failed or no compiler was found
import numpy as np, pinocchio as pin, ik_toolkit as ikt
robot = ikt.load_robot("ur5")
for _ in range(2):
    ik = ikt.DifferentialIK(robot, [ikt.FrameTask("tool0", pin.SE3.Identity()), ikt.PostureTask()])
    assert ik.compiled is None
    step = ik.step(robot.home, 0.01)
print(step.status.value)
"""
    env = {k: v for k, v in os.environ.items() if k != "IKT_PURE_PYTHON"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
    lines = [line for line in out.stderr.splitlines() if "ik_toolkit" in line]
    assert len(lines) == 1 and "pure-Python path" in lines[0], out.stderr


def test_the_build_without_a_compiler_does_not_fail(tmp_path):
    """setup.py's build_ext with CXX=/bin/false (a compiler that fails): the build goes on without
    the core and says the pure-Python path will be used."""
    env = dict(os.environ, CXX="/bin/false")
    out = subprocess.run([sys.executable, str(ROOT / "setup.py"), "-q", "build_ext", "--build-lib", str(tmp_path / "lib"),
                          "--build-temp", str(tmp_path / "tmp")], cwd=ROOT, capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "pure-Python path will be used" in out.stderr
    assert not list((tmp_path / "lib").rglob("_core*"))


@needs_core
@pytest.mark.parametrize("solver", ["active-set", "proxsuite"])
def test_the_box_qp_meets_its_optimality_conditions_and_daqp(solver):
    """Random strictly convex box QPs (conditioning down to 1e-8, infinite and pinned bounds): the
    core's solution is in the box, satisfies KKT (gradient zero on free coordinates, pointing out
    of the box on the bound ones), and its objective is DAQP's."""
    import daqp

    rng = np.random.default_rng(0)
    for _ in range(300):
        n = int(rng.integers(1, 12))
        A = rng.normal(size=(int(rng.integers(1, 2 * n + 1)), n))
        H = A.T @ A + 10 ** rng.uniform(-8, 0) * np.eye(n)
        c = rng.normal(size=n) * 10 ** rng.uniform(-2, 2)
        lower, upper = -np.abs(rng.normal(size=n)), np.abs(rng.normal(size=n))
        lower[rng.random(n) < 0.2] = -np.inf
        upper[rng.random(n) < 0.2] = np.inf
        pinned = rng.random(n) < 0.1
        lower[pinned] = upper[pinned] = rng.normal(size=pinned.sum())
        x, solved, status = compiled.core().solve_box_qp(H, c, lower, upper, solver)
        assert solved, status
        assert np.all(x >= lower) and np.all(x <= upper)
        g = H @ x + c
        tol = 1e-9 * (1.0 + np.abs(c).max() + np.abs(H).max())
        free = (x > lower) & (x < upper)
        assert np.all(np.abs(g[free]) <= tol)
        assert np.all(g[(x == upper) & ~pinned] <= tol) and np.all(g[(x == lower) & ~pinned] >= -tol)
        ref = daqp.solve(H, c, np.zeros((0, n)), upper, lower, np.zeros(n, dtype=np.int32), primal_tol=1e-12)[0]
        f = lambda v: 0.5 * v @ H @ v + c @ v
        assert f(x) <= f(ref) + 1e-9 * (1.0 + abs(f(ref)))
