"""Reading a step's results: errors before and after the step, look-up by task, the converge loop, reprs."""

import numpy as np
import pinocchio as pin
import pytest

import ik_toolkit as ikt
from ik_toolkit import experiments
from ik_toolkit.errors import InvalidSettingError


def reach_setup(robot, offset=(0.1, -0.1, 0.05), hierarchy="weighted"):
    goal = robot.frame_pose(robot.home, "tool0")
    goal.translation += offset
    task = ikt.FrameTask("tool0", goal, priority=0)
    posture = ikt.PostureTask(weight=1e-6, priority=1 if hierarchy == "strict" else 0)
    ik = ikt.DifferentialIK(robot, [task, posture], [ikt.JointLimits(), ikt.VelocityLimits()], hierarchy=hierarchy)
    return goal, task, posture, ik


@pytest.mark.parametrize("hierarchy", ["weighted", "strict"])
def test_errors_before_and_after_the_step(ur5, hierarchy):
    goal, task, posture, ik = reach_setup(ur5, hierarchy=hierarchy)
    q = ur5.home
    step = ik.step(q, 0.01)
    # errors: at the input configuration; errors_after: at the returned q (checked against FK)
    assert step.errors[task]["position"] == pytest.approx(np.linalg.norm(ur5.frame_pose(q, "tool0").translation - goal.translation))
    after = np.linalg.norm(ur5.frame_pose(step.q, "tool0").translation - goal.translation)
    assert step.errors_after[task]["position"] == pytest.approx(after, rel=1e-12)
    assert step.errors_after[task]["position"] < step.errors[task]["position"]
    angle = np.linalg.norm(pin.log3(ur5.frame_pose(step.q, "tool0").rotation @ goal.rotation.T))
    assert step.errors_after[task]["orientation"] == pytest.approx(angle, abs=1e-12)
    # ... which is the next step's `errors`
    following = ik.step(step.q, 0.01)
    assert following.errors[task] == pytest.approx(step.errors_after[task], rel=1e-12)
    # look-up by task object or by name, for values too
    for table in (step.values, step.errors, step.errors_after):
        assert table[task] is table[task.name] and task in table and table.get(posture) is table[posture.name]


def test_converge_reaches_or_says_why_not(ur5):
    goal, task, posture, ik = reach_setup(ur5)
    result = ik.converge(ur5.home, 0.01, tolerance={"position": 1e-4, "orientation": 1e-3}, record=True)
    assert result.converged and result.reason == "converged"
    assert result.frames.shape == (result.steps + 1, ur5.nq) and np.array_equal(result.frames[-1], result.q)
    assert np.linalg.norm(ur5.frame_pose(result.q, "tool0").translation - goal.translation) <= 1e-4
    assert result.errors[task]["position"] <= 1e-4 and posture in result.errors
    # one step fewer would not have been converged: it stops at the first step that is
    ik.reset()
    q = ur5.home
    for _ in range(result.steps - 1):
        q = ik.step(q, 0.01).q
    assert np.linalg.norm(ur5.frame_pose(q, "tool0").translation - goal.translation) > 1e-4 or \
        np.linalg.norm(pin.log3(ur5.frame_pose(q, "tool0").rotation @ goal.rotation.T)) > 1e-3
    # out of reach: the motion stops short and says so
    far, far_task, _, far_ik = reach_setup(ur5, offset=(2.0, 0.0, 0.0))
    result = far_ik.converge(ur5.home, 0.01, max_steps=2000)
    assert not result.converged and result.reason in ("stalled", "max_steps")
    assert result.errors[far_task]["position"] > 1.0
    result = far_ik.converge(ur5.home, 0.01, max_steps=3)
    assert result.reason == "max_steps" and result.steps == 3
    with pytest.raises(InvalidSettingError, match="max_steps"):
        ik.converge(ur5.home, 0.01, max_steps=0)
    with pytest.raises(InvalidSettingError, match="tasks of this DifferentialIK"):
        ik.converge(ur5.home, 0.01, tasks=[ikt.CoMTask([0, 0, 0])])


def test_reprs_are_summaries(ur5):
    _, task, _, ik = reach_setup(ur5)
    text = repr(ik)
    assert text.startswith("DifferentialIK(robot='ur5', hierarchy='weighted', backend='daqp'")
    assert "FrameTask(tool0)" in text and "PostureTask" in text and "JointLimits" in text and "VelocityLimits" in text
    trajectory = experiments.dual_arm_coordinated_motion().trajectory
    text = repr(trajectory)
    assert len(text) < 1000 and text.startswith(f"Trajectory({len(trajectory)} samples; t = 0..")
    worst = trajectory.errors[next(iter(trajectory.errors))]["position"].max()
    assert f"position {worst:.3g}" in text


def test_trajectory_errors_by_task(ur5):
    goal = ur5.frame_pose(ur5.home, "tool0")
    task = ikt.FrameTask("tool0", goal)
    ik = ikt.DifferentialIK(ur5, [task, ikt.PostureTask(weight=1e-6)])
    trajectory = ikt.track(ik, ur5.home, task, [goal, goal], 0.01)
    assert trajectory.errors[task] is trajectory.errors[task.name]
    assert np.array_equal(trajectory.error("position", task), trajectory.error("position", task.name))
