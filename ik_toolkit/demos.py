"""Demos behind ``ik-toolkit demo NAME`` (the README's headline demo is ``reach``).

Each demo prints what it measures, returns it, and with ``record="file.html"`` writes a
self-contained meshcat recording of the motion (see :mod:`ik_toolkit.viz`).
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np
import pinocchio as pin

from .constraints import JointLimits, SupportPolygon, VelocityLimits, sole_rectangle
from .catalog import catalog_names, get_spec
from .errors import InvalidSettingError, check_int, check_positive, unknown_name
from .robot import load_robot
from .solvers import DifferentialIK
from .tasks import CoMTask, FrameTask, PostureTask


def _tool_frame(robot) -> str:
    """The frame of the robot's "tool" end effector (arms of the catalog have one)."""
    if "tool" not in robot.end_effectors:
        arms = [n for n in catalog_names() if "tool" in get_spec(n).end_effectors]
        raise InvalidSettingError(f"robot '{robot.name}' has no 'tool' end effector for this demo; "
                                  f"use one of: {', '.join(arms)}")
    return robot.end_effectors["tool"]


def _check_run(n_targets: int = 1, dt: float = 0.01, steps: int = 1, seed: int = 0) -> None:
    """The settings the demos share, checked before anything is loaded or printed."""
    check_int(n_targets, "number of targets", minimum=1)
    check_positive(dt, "dt (s)")
    check_int(steps, "steps", minimum=1)
    check_int(seed, "seed", minimum=0)


def _record(robot, trajectory, record: str | None, out, viewer_options: dict | None = None, **options) -> None:
    """Write `trajectory` to the HTML file `record` (if given) with Viewer(robot, **viewer_options)."""
    if record:
        from .viz import Viewer  # meshcat is imported only when recording

        path = Viewer(robot, **(viewer_options or {})).record(trajectory, record, **options)
        out(f"recording written to {path} ({path.stat().st_size / 1e6:.1f} MB)")


def reach(robot_name: str = "panda", n_targets: int = 5, dt: float = 0.01, max_steps: int = 600, seed: int = 0,
          backend: str = "daqp", record: str | None = None, out=print) -> list[dict]:
    """A Panda (by default) reaching a sequence of poses; prints per-target error, steps and step time.

    Each target is the frame pose of a configuration drawn around home (±0.6 rad per joint,
    inside the limits, seeded), so every target is reachable; the robot goes from one to the
    next. Returns one dict per target; with `record`, writes a meshcat HTML recording there.
    """
    _check_run(n_targets=n_targets, dt=dt, steps=max_steps, seed=seed)
    robot = load_robot(robot_name)
    frame = _tool_frame(robot)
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
    _record(robot, np.array(frames), record, out, dt=dt, targets=[r["target_pose"] for r in report])
    return report


def circle(robot_name: str = "panda", radius: float = 0.1, period: float = 4.0, dt: float = 0.01,
           record: str | None = None, out=print) -> dict:
    """The tool traces a horizontal circle at constant orientation (closed-loop tracking).

    The circle starts at the tool's home position; prints the largest tracking errors.
    """
    check_positive(radius, "radius (m)")
    check_positive(period, "period (s)")
    _check_run(dt=dt)
    from .interpolation import PosePath
    from .trajectory import track

    robot = load_robot(robot_name)
    frame = _tool_frame(robot)
    start = robot.frame_pose(robot.home, frame)
    times = np.arange(0.0, period + 0.5 * dt, dt)
    phase = 2 * np.pi * times / period
    centre = start.translation - [radius, 0.0, 0.0]
    poses = [pin.SE3(start.rotation, centre + radius * np.array([np.cos(a), np.sin(a), 0.0])) for a in phase]
    traj = track(robot, robot.home, frame, PosePath(times, poses), posture_weight=1e-6,
                 constraints=[JointLimits(), VelocityLimits()])
    position, orientation = traj.error("position"), traj.error("orientation")
    out(f"{robot.name}: '{frame}' on a {radius * 100:.0f} cm circle in {period:.1f} s ({len(times)} samples, dt = {dt} s)")
    out(f"largest tracking error: {position.max() * 1e3:.3f} mm, {orientation.max() * 1e3:.3f} mrad")
    _record(robot, traj, record, out)
    return {"position_error": float(position.max()), "orientation_error": float(orientation.max()), "trajectory": traj}


def whole_body(n_targets: int = 3, dt: float = 0.01, steps: int = 400, seed: int = 0, hierarchy: str = "strict",
               record: str | None = None, out=print) -> dict:
    """Talos reaches with its right hand while both soles and the centre of mass hold still.

    The stack of docs/benchmarks.md §2: soles (priority 0), CoM (1), hand (2; position 1,
    orientation 0.01), posture (3); with ``hierarchy="weighted"`` the same tasks are
    weighted instead (Pink's costs squared: soles 1e4, CoM 100, hand 1 / 0.01, posture
    1e-4). Targets are offsets of U([-0.1, -0.2, -0.2], [0.3, 0.2, 0.3]) m from the hand's
    home position. Prints, per target, the hand error and how far the soles and the CoM
    drifted. Returns ``{"targets": one dict per target, "frames": (N, nq), "dt": dt}``.
    """
    _check_run(n_targets=n_targets, dt=dt, steps=steps, seed=seed)
    robot = load_robot("talos")
    q = robot.home
    feet = [robot.end_effectors["left_foot"], robot.end_effectors["right_foot"]]
    hand = robot.end_effectors["right_hand"]
    level = (lambda p: p) if hierarchy == "strict" else (lambda p: 0)  # weighted: one level, the weights trade
    soles = [FrameTask(f, robot.frame_pose(q, f), weight=1e4, priority=level(0)) for f in feet]
    robot.update(q)
    com0 = robot.com().copy()
    hand_task = FrameTask(hand, robot.frame_pose(q, hand), orientation_weight=0.01, priority=level(2))
    tasks = [*soles, CoMTask(com0, weight=100.0, priority=level(1)), hand_task, PostureTask(q, weight=1e-4, priority=level(3))]
    ik = DifferentialIK(robot, tasks, [JointLimits(), VelocityLimits()], hierarchy=hierarchy)
    rng = np.random.default_rng(seed)
    home_hand = robot.frame_pose(q, hand)
    frames, report = [q], []
    out(f"talos ({hierarchy}): right hand to {n_targets} targets, soles and CoM held (up to {steps} steps of {dt} s)")
    out(f"{'target':>6} {'hand err [mm]':>14} {'sole drift [mm]':>16} {'CoM drift [mm]':>15}")
    for k in range(n_targets):
        target = pin.SE3(home_hand.rotation, home_hand.translation + rng.uniform([-0.1, -0.2, -0.2], [0.3, 0.2, 0.3]))
        hand_task.set_target(target)
        for _ in range(steps):
            step = ik.step(q, dt)
            q = step.q
            frames.append(q)
            if step.errors[hand_task.name]["position"] < 1e-3:
                break
        robot.update(q)
        hand_err = float(np.linalg.norm(robot.frame_placement(hand).translation - target.translation))
        drift = max(float(np.linalg.norm(robot.frame_placement(t.frame).translation - t.target.translation)) for t in soles)
        com_drift = float(np.linalg.norm(robot.com() - com0))
        report.append({"target": k, "hand_error": hand_err, "sole_drift": drift, "com_drift": com_drift, "target_pose": target})
        out(f"{k:>6} {hand_err * 1e3:>14.2f} {drift * 1e3:>16.3f} {com_drift * 1e3:>15.3f}")

    _record(robot, np.array(frames), record, out, viewer_options={"com": True, "support": sole_support(robot)}, dt=dt,
            targets=[r["target_pose"] for r in report])
    return {"targets": report, "frames": np.array(frames), "dt": dt}


#: Talos's soles: 0.1 m to the front, 0.11 m back, 0.069 m to each side of the sole frames (TSID's contact surfaces).
TALOS_SOLE = sole_rectangle(0.10, 0.11, 0.069, 0.069)


def sole_support(robot) -> Callable[[np.ndarray], SupportPolygon]:
    """q -> the support polygon of Talos's two soles, for ``Viewer(support=...)``."""
    feet = [robot.end_effectors["left_foot"], robot.end_effectors["right_foot"]]
    return lambda q: SupportPolygon.from_frames(robot, q, feet, TALOS_SOLE)


DEMOS: dict[str, Callable] = {"reach": reach, "circle": circle, "whole_body": whole_body}


def get_demo(name: str) -> Callable:
    """The demo called `name` (UnknownNameError with suggestions otherwise)."""
    if name not in DEMOS:
        raise unknown_name("demo", name, list(DEMOS))
    return DEMOS[name]
