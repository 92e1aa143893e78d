"""Demos behind ``ik-toolkit demo NAME`` (the README's headline demo is ``reach``)."""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from .constraints import JointLimits, VelocityLimits
from .robot import load_robot
from .solvers import DifferentialIK
from .tasks import FrameTask, PostureTask


def reach(robot_name: str = "panda", n_targets: int = 5, dt: float = 0.01, max_steps: int = 600, seed: int = 0,
          backend: str = "daqp", record: str | None = None, out=print) -> list[dict]:
    """A Panda (by default) reaching a sequence of poses; prints per-target error, steps and step time.

    Each target is the frame pose of a configuration drawn around home (±0.6 rad per joint,
    inside the limits, seeded), so every target is reachable; the robot goes from one to the
    next. Returns one dict per target; with `record`, writes a meshcat HTML recording there.
    """
    robot = load_robot(robot_name)
    frame = robot.end_effectors["tool"]
    rng = np.random.default_rng(seed)
    task = FrameTask(frame, robot.frame_pose(robot.home, frame))
    ik = DifferentialIK(robot, [task, PostureTask(robot.home, weight=1e-6)], [JointLimits(), VelocityLimits()], backend=backend)
    q = robot.home
    frames, report = [q], []
    out(f"{robot.name}: reaching {n_targets} poses with frame '{frame}' (dt = {dt} s, backend {backend})")
    out(f"{'target':>6} {'steps':>6} {'pos err [mm]':>13} {'rot err [mrad]':>15} {'step [us]':>10}  status")
    for k in range(n_targets):
        q_goal = robot.clip_to_limits(robot.integrate(robot.home, rng.uniform(-0.6, 0.6, robot.nv)))
        target = robot.frame_pose(q_goal, frame)
        task.set_target(target)
        times = []
        for i in range(max_steps):
            t0 = time.perf_counter()
            step = ik.step(q, dt)
            times.append(time.perf_counter() - t0)
            q = step.q
            frames.append(q)
            err = step.errors[task.name]
            if err["position"] < 1e-3 and err["orientation"] < 1e-2:
                break
        robot.update(q)
        final = task.compute(robot)
        pos, rot = np.linalg.norm(final.residual[:3]), np.linalg.norm(final.residual[3:])
        reached = pos < 1e-3 and rot < 1e-2
        report.append({"target": k, "steps": i + 1, "position_error": pos, "orientation_error": rot,
                       "step_time": float(np.median(times)), "reached": reached, "target_pose": pin.SE3(target)})
        out(f"{k:>6} {i + 1:>6} {pos * 1e3:>13.3f} {rot * 1e3:>15.3f} {np.median(times) * 1e6:>10.1f}  "
            f"{'reached' if reached else 'closest reachable (target out of reach or limits)'}")
    if record:
        from .viz import Viewer  # optional: the viewer module

        viewer = Viewer(robot)
        viewer.record(np.array(frames[::2]), record, dt=2 * dt, targets=[r["target_pose"] for r in report])
        out(f"recording written to {record}")
    return report
