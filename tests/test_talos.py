"""Talos whole body with strict priorities: soles 0, CoM 1, right hand 2, posture 3 (docs/benchmarks.md §2).

Must hold: over 400 steps at dt = 0.01 s the soles drift ≤ 1e-6 m, a hand target far out of
reach never moves the feet, the joint position and velocity limits are never exceeded; on
every backend.
"""

import numpy as np
import pinocchio as pin
import pytest

import ik_toolkit as ikt

DT = 0.01
FEET = ("left_sole_link", "right_sole_link")
HAND = "gripper_right_base_link"


def stack(talos, hand_target, backend="daqp", **options):
    q0 = talos.home
    feet = {f: talos.frame_pose(q0, f) for f in FEET}
    talos.update(q0)
    com = talos.com().copy()
    hand = ikt.FrameTask(HAND, hand_target, position_weight=1.0, orientation_weight=0.01, priority=2)
    tasks = [ikt.FrameTask(f, feet[f], priority=0, name=f) for f in FEET]
    tasks += [ikt.CoMTask(com, priority=1), hand, ikt.PostureTask(talos.home, priority=3)]
    ik = ikt.DifferentialIK(talos, tasks, [ikt.JointLimits(), ikt.VelocityLimits()], backend=backend, hierarchy="strict",
                            **options)
    return ik, feet, com, hand


def run(talos, ik, feet, com, hand, steps):
    """Step from half_sitting; return the largest sole drift (m, rad), CoM drift, hand error, limit excesses."""
    lim = talos.limits
    vmax = talos.velocity_limit
    joints = np.isfinite(vmax)
    q = talos.home
    worst = {"sole": 0.0, "sole_rot": 0.0, "com": 0.0, "q": 0.0, "v": 0.0}
    for _ in range(steps):
        step = ik.step(q, DT)
        assert step.status == ikt.StepStatus.OK, step.backend_status
        realized = talos.difference(q, step.q) / DT  # what the robot actually did over the step
        q = step.q
        worst["v"] = max(worst["v"], float(np.max(np.abs(realized[joints]) - vmax[joints])))
        x = q[lim.q_index]
        worst["q"] = max(worst["q"], float(np.max(x - lim.upper)), float(np.max(lim.lower - x)))
        for f in FEET:
            M = talos.frame_pose(q, f)
            worst["sole"] = max(worst["sole"], float(np.linalg.norm(M.translation - feet[f].translation)))
            worst["sole_rot"] = max(worst["sole_rot"], float(np.linalg.norm(pin.log3(M.rotation @ feet[f].rotation.T))))
        talos.update(q)
        worst["com"] = max(worst["com"], float(np.linalg.norm(talos.com() - com)))
    hand_error = float(np.linalg.norm(talos.frame_pose(q, HAND).translation - hand.target.translation))
    return worst, hand_error


def test_soles_hold_to_a_micrometre_for_400_steps_within_the_limits(talos):
    start = talos.frame_pose(talos.home, HAND)
    target = pin.SE3(start.rotation, start.translation + [0.15, -0.1, -0.15])
    ik, feet, com, hand = stack(talos, target)
    worst, hand_error = run(talos, ik, feet, com, hand, 400)
    assert worst["sole"] <= 1e-6 and worst["sole_rot"] <= 1e-6
    assert worst["q"] <= 1e-12 and worst["v"] <= 1e-9
    assert worst["com"] <= 1e-3  # level 1: exact at first order; what is left is the second order of a step
    assert hand_error < 1e-3


def test_a_hand_target_far_out_of_reach_never_moves_the_feet(talos):
    start = talos.frame_pose(talos.home, HAND)
    target = pin.SE3(start.rotation, start.translation + [1.5, -1.0, 1.0])
    ik, feet, com, hand = stack(talos, target)
    worst, hand_error = run(talos, ik, feet, com, hand, 200)
    assert worst["sole"] <= 1e-6 and worst["sole_rot"] <= 1e-6
    assert worst["q"] <= 1e-12 and worst["v"] <= 1e-9
    assert hand_error > 1.0  # it stretched as far as the feet, the CoM and the limits let it


@pytest.mark.parametrize("backend", ["proxsuite", "osqp"])
def test_other_backends_hold_the_soles_too(talos, backend):
    start = talos.frame_pose(talos.home, HAND)
    target = pin.SE3(start.rotation, start.translation + [0.25, 0.1, 0.2])
    ik, feet, com, hand = stack(talos, target, backend)
    ik.cascade.active_set_iterations = 0  # every level with an active bound goes to the backend
    worst, _ = run(talos, ik, feet, com, hand, 40)
    assert worst["sole"] <= 1e-6 and worst["sole_rot"] <= 1e-6
    assert worst["q"] <= 1e-12 and worst["v"] <= 1e-9


def test_the_projection_holds_the_soles_under_a_joint_metric_and_is_what_holds_them(talos):
    start = talos.frame_pose(talos.home, HAND)
    target = pin.SE3(start.rotation, start.translation + [0.2, -0.15, 0.1])
    metric = ikt.base_arm_metric(talos, 0.8)  # the projection then corrects in the M-norm
    worst, _ = run(talos, *stack(talos, target, metric=metric), 60)
    assert worst["sole"] <= 1e-6 and worst["sole_rot"] <= 1e-6
    assert worst["q"] <= 1e-12 and worst["v"] <= 1e-9
    # without it, integrating v leaves the second-order error of each step at the feet
    worst, _ = run(talos, *stack(talos, target, metric=metric, projection_iterations=0), 60)
    assert worst["sole"] > 1e-5


def test_levels_report_what_they_did(talos):
    start = talos.frame_pose(talos.home, HAND)
    ik, _, _, _ = stack(talos, pin.SE3(start.rotation, start.translation + [0.3, 0.0, 0.0]))
    step = ik.step(talos.home, DT)
    assert [level.priority for level in step.levels] == [0, 1, 2, 3]
    assert step.levels[0].tasks == FEET
    assert step.levels[0].free_dims == talos.nv and step.levels[1].free_dims == talos.nv - 12
    assert step.levels[0].residual < 1e-9 and step.levels[1].residual < 1e-9  # both met exactly
    assert step.levels[2].residual > 0  # the hand asks 30 m/s: the velocity limits hold it back
    assert all(level.seconds > 0 for level in step.levels)


def test_the_projection_stops_unevaluated_only_where_its_error_bound_holds(talos, monkeypatch):
    """A chord step whose predicted error (_CHORD_RATE · e_k² / e_{k−1}) is below the tolerance ends
    the projection without evaluating its result: it does so on most reaching steps, and the
    soles at every returned configuration are still within twice that tolerance (0.1 µm)."""
    from ik_toolkit.solvers.cascade import projection

    evaluations = []
    residual = ikt.Task.residual
    monkeypatch.setattr(ikt.Task, "residual", lambda task, robot: evaluations.append(task.name) or residual(task, robot))
    # the Python projection, whose evaluations are counted here (the core's is the same, in C++:
    # tests/test_cascade_core.py)
    monkeypatch.setenv("IKT_PURE_PYTHON", "1")
    start = talos.frame_pose(talos.home, HAND)
    worst, stopped, steps = 0.0, 0, 0
    for offset in ([0.25, -0.15, 0.2], [0.3, 0.1, -0.1], [-0.05, -0.2, 0.25]):
        ik, feet, _, _ = stack(talos, pin.SE3(start.rotation, start.translation + offset))
        q = talos.home
        for _ in range(12):
            evaluations.clear()
            q = ik.step(q, DT).q
            chord_evaluations = len(evaluations) // len(FEET)
            steps += 1
            stopped += chord_evaluations == 1  # one chord step, then the bound: no evaluation after it
            talos.update(q)
            worst = max(worst, *(float(np.linalg.norm(ik.tasks[i].residual(talos))) for i in range(len(FEET))))
    assert stopped >= 0.5 * steps, (stopped, steps)
    assert worst <= 2 * projection.PROJECTION_TOL, worst
