"""Pink and mink habits that would fail silently here are warned about, once."""

import warnings

import numpy as np
import pytest

import ik_toolkit as ikt
from ik_toolkit.errors import ConventionWarning


def reach(robot, gain, dt=0.01, steps=300):
    goal = robot.frame_pose(robot.home, "tool0")
    goal.translation += [0.05, -0.05, 0.05]
    task = ikt.FrameTask("tool0", goal, gain=gain)
    ik = ikt.DifferentialIK(robot, [task], [ikt.JointLimits(), ikt.VelocityLimits()])
    q = robot.home
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(steps):
            step = ik.step(q, dt)
            q = step.q
    return step.errors[task.name]["position"], [w for w in caught if issubclass(w.category, ConventionWarning)]


def test_a_per_step_gain_is_warned_about_once(ur5):
    error, caught = reach(ur5, gain=0.5)  # Pink's "half the error per step"
    assert len(caught) == 1  # 300 steps, one warning
    message = str(caught[0].message)
    assert "gain=0.5 is in 1/s" in message and "gain=50 here" in message
    assert error > 0.01  # what the habit gives: far from the target after 3 s
    error, caught = reach(ur5, gain=0.5 / 0.01)  # what Pink's gain=0.5 means
    assert caught == [] and error < 1e-6


def test_slow_gains_that_are_clearly_meant_are_not_warned_about(ur5):
    assert reach(ur5, gain=None, steps=2)[1] == []   # the default: 1/dt
    assert reach(ur5, gain=20.0, steps=2)[1] == []   # > 1 1/s
    assert reach(ur5, gain=0.5, dt=1.0, steps=2)[1] == []  # half the error per step of 1 s: the same in both conventions
    assert reach(ur5, gain=0.0, steps=2)[1] == []    # feed-forward only


def test_priorities_in_the_weighted_mode_are_warned_about(ur5):
    tasks = lambda: [ikt.FrameTask("tool0", ur5.frame_pose(ur5.home, "tool0")), ikt.PostureTask(priority=1, weight=1e-3)]
    with pytest.warns(ConventionWarning, match=r"PostureTask: 1\) are ignored by hierarchy='weighted'"):
        ikt.DifferentialIK(ur5, tasks())
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConventionWarning)
        ikt.DifferentialIK(ur5, tasks(), hierarchy="strict")
        ikt.DifferentialIK(ur5, [ikt.FrameTask("tool0", ur5.frame_pose(ur5.home, "tool0")), ikt.PostureTask(weight=1e-3)])
