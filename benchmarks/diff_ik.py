"""docs/benchmarks.md §1: one differential-IK step (QP build + solve + integration), side by side with Pink.

    python benchmarks/diff_ik.py [--targets 50] [--seed 0] [--robots ur5,panda,ur10,kinova]

UR5 (tool0) and Panda (panda_hand_tcp) from the bent home posture, and two robots loaded from
example-robot-data's URDFs: UR10 (tool0, from UR5's home posture) and the Kinova Jaco
(j2s6s200_end_effector; three continuous joints, nq = 9, nv = 6; from a fixed configuration drawn
inside its limits). Targets are the frame
poses of configurations drawn uniformly inside the joint limits (clipped to ±π, 5 % margin);
full-pose task (weights 1, 1) + posture to home; joint position + velocity limits; dt = 0.01 s;
up to 600 steps; success = position error < 1 mm and orientation error < 0.01 rad.
Ours runs on both paths, side by side: "compiled" (the whole step in ik_toolkit._core, C++)
and "Python" (the pure-Python reference, ``ik.compiled = None``); with its default (decoupled)
pose error and, in more rows, with Pink's SE(3) log error and with the damping fixed
(adapt_damping=False). On the compiled path the daqp backend's QP is solved by the core's exact
active set (the same solution as DAQP), the proxsuite backend's by ProxQP in C++.
Posture: our weight 1e-6 on ‖J v − ẋ*‖² equals Pink's cost 1e-3 (Pink squares its costs).
Prints medians of the step time, success rates, median steps, the ratio to Pink + daqp, and how
many of the targets not reached leave the arm still moving after the 600 steps (a joint above
1e-3 rad/s over the last 20 steps: swinging at a singular boundary, where ik_toolkit's gain-ratio
damping brings it to rest).
"""

from __future__ import annotations

import argparse
import logging
import time
import warnings

import numpy as np
import pinocchio as pin

import ik_toolkit as ikt

DT, MAX_STEPS, POS_TOL, ROT_TOL = 0.01, 600, 1e-3, 1e-2
AT_REST, LAST = 1e-3, 20  # rad/s over the last steps of a target not reached
ROBOTS = {"ur5": "tool0", "panda": "panda_hand_tcp", "ur10": "tool0", "kinova": "j2s6s200_end_effector"}
URDFS = {"ur10": "ur_description/urdf/ur10_robot.urdf", "kinova": "kinova_description/robots/kinova.urdf"}


def load(name: str):
    """The robot and its start posture."""
    if name not in URDFS:
        robot = ikt.load_robot(name)
        return robot, robot.home
    robot = ikt.Robot.from_urdf(ikt.catalog.example_robot_data_dir() / URDFS[name])
    if name == "ur10":  # UR5's bent home: the same kinematic structure, away from the straight-arm singularity
        return robot, ikt.load_robot("ur5").home
    return robot, robot.random_configuration(np.random.default_rng(7), margin=0.2)


def targets_for(robot, frame: str, n: int, seed: int) -> list[pin.SE3]:
    rng = np.random.default_rng(seed)
    return [robot.frame_pose(robot.random_configuration(rng, margin=0.05, clip=np.pi), frame) for _ in range(n)]


def pose_errors(oMf: pin.SE3, target: pin.SE3) -> tuple[float, float]:
    return (float(np.linalg.norm(oMf.translation - target.translation)),
            float(np.linalg.norm(pin.log3(oMf.rotation @ target.rotation.T))))


class Run:
    """Per-library accumulator: step times (s), successes, steps to success, solver failures, and
    targets not reached where the arm was still moving at the end."""

    def __init__(self, label: str):
        self.label, self.times, self.steps, self.successes, self.failures, self.moving = label, [], [], 0, 0, 0

    def record(self, times: list[float], steps: int | None, failed: bool = False, speed: float = 0.0) -> None:
        self.times += times
        self.failures += failed
        if steps is not None:
            self.successes += 1
            self.steps.append(steps)
        elif not failed and speed > AT_REST:
            self.moving += 1


def ours(robot, home, frame, backend, pose_error="decoupled", adapt_damping=True, compiled=True):
    """A reach runner for ik_toolkit: target -> (step times, steps to success or None, failed, end speed)."""
    task = ikt.FrameTask(frame, pin.SE3.Identity(), position_weight=1.0, orientation_weight=1.0, pose_error=pose_error)
    ik = ikt.DifferentialIK(robot, [task, ikt.PostureTask(home, weight=1e-6)],
                            [ikt.JointLimits(), ikt.VelocityLimits()], backend=backend, adapt_damping=adapt_damping)
    if compiled and ik.compiled is None:
        return None  # the core is not built (or IKT_PURE_PYTHON is set): no compiled rows
    if not compiled:
        ik.compiled = None  # this instance on the pure-Python path
    fid = robot.frame_id(frame)

    def run(target):
        task.set_target(target)
        ik.reset()
        q, times, speeds = home, [], []
        for i in range(MAX_STEPS):
            t0 = time.perf_counter()
            step = ik.step(q, DT)
            times.append(time.perf_counter() - t0)
            q = step.q
            speeds.append(float(np.abs(step.v).max()))
            robot.update(q)
            p, r = pose_errors(robot.frame_placement(fid), target)
            if p < POS_TOL and r < ROT_TOL:
                return times, i + 1, False
        return times, None, False, max(speeds[-LAST:])

    return run


def pink_runner(robot, home, frame, solver):
    """The same reach with Pink (cost 1e-3 on the posture = our weight 1e-6)."""
    import pink
    from pink.limits import ConfigurationLimit, VelocityLimit
    from pink.tasks import FrameTask, PostureTask

    model = robot.model
    data = model.createData()
    task = FrameTask(frame, position_cost=1.0, orientation_cost=1.0)
    posture = PostureTask(cost=1e-3)
    posture.set_target(home)
    limits = [ConfigurationLimit(model), VelocityLimit(model)]
    fid = model.getFrameId(frame)

    def run(target):
        task.set_target(target)
        configuration = pink.Configuration(model, data, home.copy())
        times, speeds = [], []
        for i in range(MAX_STEPS):
            t0 = time.perf_counter()
            try:
                v = pink.solve_ik(configuration, [task, posture], DT, solver=solver, limits=limits, safety_break=False)
            except Exception:  # Pink raises when its backend finds no solution
                return times, None, True
            configuration.integrate_inplace(v, DT)
            times.append(time.perf_counter() - t0)
            speeds.append(float(np.abs(v).max()))
            p, r = pose_errors(configuration.data.oMf[fid], target)
            if p < POS_TOL and r < ROT_TOL:
                return times, i + 1, False
        return times, None, False, max(speeds[-LAST:])

    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--targets", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--robots", default=",".join(ROBOTS), help="comma-separated, from " + ", ".join(ROBOTS))
    args = parser.parse_args()
    logging.disable(logging.WARNING)  # Pink logs every 1e-6 rad limit crossing
    warnings.filterwarnings("ignore")
    try:
        import pink  # noqa: F401
        pink_solvers = ["daqp", "proxqp", "osqp", "quadprog"]
    except ImportError:
        pink_solvers = []
        print("pin-pink is not installed (pip install pin-pink): Pink columns omitted")
    import qpsolvers

    print("| robot | library + backend | median step [µs] | ratio to Pink+daqp | success | median steps | not reached, still moving |")
    print("|---|---|---|---|---|---|---|")
    for name in args.robots.split(","):
        frame = ROBOTS[name]
        robot, home = load(name)
        targets = targets_for(robot, frame, args.targets, args.seed)
        runners = [(Run(f"Pink + {solver}"), pink_runner(robot, home, frame, solver))
                   for solver in pink_solvers if solver in qpsolvers.available_solvers]
        for compiled, path in ((True, "compiled"), (False, "Python")):
            runners += [(Run(f"ik_toolkit {path} + {backend}"), ours(robot, home, frame, backend, compiled=compiled))
                        for backend in ("daqp", "proxsuite", "osqp") if compiled is False or backend != "osqp"]
            # Pink's pose error (SE(3) log): the same algorithm as Pink's, for a like-for-like success rate
            runners.append((Run(f"ik_toolkit {path} + daqp, se3 error"), ours(robot, home, frame, "daqp", pose_error="se3", compiled=compiled)))
            # the damping fixed (no gain-ratio adaptation): what the adaptation costs and what it stops
            runners.append((Run(f"ik_toolkit {path} + daqp, fixed damping"),
                            ours(robot, home, frame, "daqp", adapt_damping=False, compiled=compiled)))
        runners = [(acc, run) for acc, run in runners if run is not None]
        for target in targets:  # interleaved, so that machine noise hits every library alike
            for acc, run in runners:
                acc.record(*run(target))
        ref = next((np.median(acc.times) for acc, _ in runners if acc.label == "Pink + daqp" and acc.times), None)
        for acc, _ in runners:
            med = np.median(acc.times) * 1e6 if acc.times else float("nan")
            ratio = f"{np.median(acc.times) / ref:.2f}" if ref and acc.times else "–"
            note = f" ({acc.failures} solver failures)" if acc.failures else ""
            print(f"| {name} | {acc.label}{note} | {med:.1f} | {ratio} | {acc.successes}/{len(targets)} | "
                  f"{np.median(acc.steps) if acc.steps else '–'} | {acc.moving}/{len(targets) - acc.successes - acc.failures} |",
                  flush=True)


if __name__ == "__main__":
    main()
