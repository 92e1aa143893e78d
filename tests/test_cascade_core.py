"""The strict cascade's compiled parts (solvers/cascade/core.py) against the pure-Python reference.

Both paths step from the same configurations (the Python path's trajectory) with the same
history and must agree on v and q to 1e-9, on the task values, the status and the level reports;
along its own trajectory the compiled path holds the soles to 1e-6 m and the limits.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import ik_toolkit as ikt
from ik_toolkit.solvers import compiled

DT = 0.01
TOL = 1e-9
FEET = ("left_sole_link", "right_sole_link")
HAND = "gripper_right_base_link"

needs_core = pytest.mark.skipif(compiled.core() is None or compiled.pure_python_forced(),
                                reason="the compiled core is not built, or IKT_PURE_PYTHON is set")


def talos_stack(robot, hand_last: bool = False):
    """benchmarks/talos_wholebody.py's strict stack: soles 0, CoM 1, hand 2, posture 3 (none with
    hand_last: the hand is then the last level, with the damping)."""
    q0 = robot.home
    robot.update(q0)
    com = robot.com().copy()
    tasks = [ikt.FrameTask(f, robot.frame_pose(q0, f), priority=0, name=f) for f in FEET]
    tasks += [ikt.CoMTask(com, priority=1), ikt.FrameTask(HAND, position_weight=1.0, orientation_weight=0.01, priority=2)]
    if not hand_last:
        tasks.append(ikt.PostureTask(q0, priority=3))
    return tasks, [ikt.JointLimits(), ikt.VelocityLimits()]


def twins(robot, make_stack, monkeypatch, **kwargs):
    """(Python-path ik, compiled-path ik, tasks of each) for the same strict stack."""
    pair = []
    for path in ("python", "compiled"):
        tasks, constraints = make_stack()
        with monkeypatch.context() as m:
            if path == "python":
                m.setenv("IKT_PURE_PYTHON", "1")
            ik = ikt.DifferentialIK(robot, tasks, constraints, hierarchy="strict", **kwargs)
        assert (ik.cascade.core is None) == (path == "python")
        pair.append((ik, tasks))
    return pair


def gap(x, y) -> float:
    """Largest |x − y| (equal infinities: 0)."""
    x, y = np.asarray(x), np.asarray(y)
    with np.errstate(invalid="ignore"):
        d = np.where(x == y, 0.0, np.abs(x - y))
    return float(np.max(d, initial=0.0)) if not np.isnan(d).any() else np.inf


def assert_same_step(a, b) -> bool:
    """The compiled step b equals the Python step a: status, v and q, the task values, each level's
    residual. Returns whether the levels were solved the same way (method, freedom): not always
    so, where a bound is weakly active (its multiplier of round-off size, zero or not: whether
    the one shot is tried again at the next step) or the one shot leaves freedom below (its v
    is then one of many optima, and what is at a bound differs): the core's evaluation differs
    from Pinocchio's Python bindings' by round-off, which decides there; the step is the same."""
    assert b.status == a.status
    assert gap(b.v, a.v) <= TOL and gap(b.q, a.q) <= TOL, (gap(b.v, a.v), gap(b.q, a.q))
    assert list(b.values) == list(a.values)
    assert max(gap(b.values[name].residual, va.residual) for name, va in a.values.items()) <= 1e-12
    assert max(gap(b.values[name].jacobian, va.jacobian) for name, va in a.values.items()) <= 1e-12
    assert [(lv.priority, lv.tasks) for lv in b.levels] == [(lv.priority, lv.tasks) for lv in a.levels]
    for la, lb in zip(a.levels, b.levels):
        assert lb.residual == pytest.approx(la.residual, rel=1e-6, abs=1e-9)
    return [(lv.method, lv.free_dims) for lv in b.levels] == [(lv.method, lv.free_dims) for lv in a.levels]


def reach_both(py, co, target, steps: int):
    """Both paths from the home posture to a hand target, stepping from the Python path's
    configurations: yields the two steps of each."""
    for ik in (py, co):
        next(t for t in ik.tasks if getattr(t, "frame", None) == HAND).set_target(target)
        ik.reset()
    q = py.robot.home
    for _ in range(steps):
        a, b = py.step(q, DT), co.step(q, DT)
        yield a, b
        q = a.q


def hand_targets(robot, n: int, seed: int):
    hand = robot.frame_pose(robot.home, HAND)
    rng = np.random.default_rng(seed)
    low, high = np.array([-0.1, -0.2, -0.2]), np.array([0.3, 0.2, 0.3])
    return [pin.SE3(hand.rotation, hand.translation + rng.uniform(low, high)) for _ in range(n)]


def foot_drift(robot, q, feet) -> float:
    robot.update(q)
    return max(float(np.linalg.norm(robot.frame_placement(f).translation - feet[f].translation)) for f in FEET)


@needs_core
@pytest.mark.parametrize("hand_last", [False, True], ids=["posture last", "hand last"])
def test_the_talos_stack_gives_the_same_steps_on_both_paths(talos, monkeypatch, hand_last):
    """The benchmark's stack: the core's evaluation and projection, with the one shot of a level
    above the last (posture left no freedom) and of the last level (with its damping), the closed
    forms and level QPs of each target's first steps; the gain-ratio damping on."""
    (py, _), (co, _) = twins(talos, lambda: talos_stack(talos, hand_last), monkeypatch)
    methods, alike, steps = set(), 0, 0
    for target in hand_targets(talos, 3, seed=1):
        for a, b in reach_both(py, co, target, 30):
            alike += assert_same_step(a, b)
            steps += 1
            if py.cascade.damping_control is not None:
                assert co.cascade.damping_control.value == pytest.approx(py.cascade.damping_control.value, rel=1e-12)
            methods |= {level.method for level in a.levels}
    assert {"one_shot", "qp", "closed_form"} <= methods  # (every path of the common case was compared)
    assert alike >= 0.9 * steps, (alike, steps)  # (the same levels' methods, but at weakly active bounds)


@needs_core
def test_the_core_evaluates_the_stack_as_the_python_path_does(talos, monkeypatch):
    """At random configurations (free-flyer base moved too): r, J, ẋ*, W of every task and the
    intersected bounds equal _stack_tasks' and _evaluate_constraints' (to round-off)."""
    (py, _), (co, _) = twins(talos, lambda: talos_stack(talos), monkeypatch)
    target = hand_targets(talos, 1, seed=7)[0]
    for ik in (py, co):
        ik.tasks[3].set_target(target)
    rng = np.random.default_rng(8)
    for _ in range(5):
        q = talos.random_configuration(rng, margin=0.05)
        py.robot.update(q)
        values, J, e, w, r = py._stack_tasks(DT)
        lower, upper, G, _, A, _, relaxed = py._evaluate_constraints(q, DT)
        assert G is None and A is None
        got = co.cascade.core.evaluate(q, DT)
        for x, y in zip(got[:5], (values, J, e, w, r)):
            if isinstance(x, dict):
                assert list(x) == list(y) and max(gap(x[n].residual, y[n].residual) for n in y) <= 1e-12
            else:
                assert gap(x, y) <= 1e-10 * (1.0 + np.abs(y).max())
        assert gap(got[5], lower) == 0.0 and gap(got[6], upper) == 0.0 and got[7] == relaxed


@needs_core
def test_the_compiled_path_holds_the_soles_and_the_limits(talos):
    """Along its own trajectory: soles within 1e-6 m of their targets at every step, q within the
    position limits, v within the velocity limits, the hand reached."""
    tasks, constraints = talos_stack(talos)
    ik = ikt.DifferentialIK(talos, tasks, constraints, hierarchy="strict")
    assert ik.cascade.core is not None
    feet = {f: talos.frame_pose(talos.home, f) for f in FEET}
    lim = talos.limits
    vmax = constraints[1].limits if constraints[1].limits is not None else None
    for target in hand_targets(talos, 2, seed=4):
        tasks[3].set_target(target)
        ik.reset()
        q = talos.home
        for _ in range(80):
            step = ik.step(q, DT)
            q = step.q
            assert foot_drift(talos, q, feet) <= 1e-6
            x = q[lim.q_index]
            assert np.all(x <= lim.upper + 1e-12) and np.all(x >= lim.lower - 1e-12)
            if vmax is not None:
                assert np.all(np.abs(step.v) <= vmax + 1e-9)
        talos.update(q)
        assert np.linalg.norm(talos.frame_placement(HAND).translation - target.translation) < 1e-3


@needs_core
def test_a_projection_the_core_cannot_finish_is_the_python_projection(talos, monkeypatch):
    """Where a correction has no solution in the core, the Python projection runs from the start:
    the same steps as the Python path (forced here at every step)."""
    (py, _), (co, _) = twins(talos, lambda: talos_stack(talos), monkeypatch)

    class NoCorrection:  # the core, except that its projection finds no correction
        def __init__(self, core):
            self.core = core

        def __getattr__(self, name):
            return getattr(self.core, name)

        def project(self, *args):
            return None

    co.cascade.core.core = NoCorrection(co.cascade.core.core)
    for a, b in reach_both(py, co, hand_targets(talos, 1, seed=5)[0], 15):
        assert_same_step(a, b)


class MyTask(ikt.PostureTask):
    """A user's own subclass: its rows are computed in Python."""


@pytest.mark.parametrize("change", ["user task", "contacts", "metric", "pure python"])
def test_what_the_core_does_not_cover_runs_the_cascade_in_python(talos, monkeypatch, change):
    tasks, constraints = talos_stack(talos)
    kwargs = {}
    if change == "user task":
        tasks[-1] = MyTask(talos.home, priority=3)
    elif change == "contacts":
        tasks = tasks[2:]
        constraints.append(ikt.FrameContact(FEET[0]))
    elif change == "metric":
        kwargs["metric"] = np.full(talos.nv, 2.0)
    else:
        monkeypatch.setenv("IKT_PURE_PYTHON", "1")
    next(t for t in tasks if getattr(t, "frame", None) == HAND).set_target(hand_targets(talos, 1, seed=6)[0])
    ik = ikt.DifferentialIK(talos, tasks, constraints, hierarchy="strict", **kwargs)
    assert ik.cascade.core is None
    step = ik.step(talos.home, DT)  # and it steps, on the Python path
    assert step.q.shape == (talos.nq,) and step.status == ikt.StepStatus.OK
