"""BENCHMARKS.md §1: one differential-IK step (QP build + solve + integration), side by side with Pink.

    python benchmarks/diff_ik.py [--targets 20] [--seed 0]

UR5 (tool0) and Panda (panda_hand_tcp) from the bent home posture; targets are the frame
poses of configurations drawn uniformly inside the joint limits (clipped to ±π, 5 % margin);
full-pose task (weights 1, 1) + posture to home; joint position + velocity limits; dt = 0.01 s;
up to 600 steps; success = position error < 1 mm and orientation error < 0.01 rad.
Posture: our weight 1e-6 on ‖J v − ẋ*‖² equals Pink's cost 1e-3 (Pink squares its costs).
Prints medians of the step time, success rates, median steps and the ratio to Pink + daqp.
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
ROBOTS = {"ur5": "tool0", "panda": "panda_hand_tcp"}


def targets_for(robot, frame: str, n: int, seed: int) -> list[pin.SE3]:
    rng = np.random.default_rng(seed)
    return [robot.frame_pose(robot.random_configuration(rng, margin=0.05, clip=np.pi), frame) for _ in range(n)]


def pose_errors(oMf: pin.SE3, target: pin.SE3) -> tuple[float, float]:
    return (float(np.linalg.norm(oMf.translation - target.translation)),
            float(np.linalg.norm(pin.log3(oMf.rotation @ target.rotation.T))))


def run_ours(robot, frame, targets, backend):
    task = ikt.FrameTask(frame, targets[0], position_weight=1.0, orientation_weight=1.0)
    ik = ikt.DifferentialIK(robot, [task, ikt.PostureTask(robot.home, weight=1e-6)],
                            [ikt.JointLimits(), ikt.VelocityLimits()], backend=backend)
    fid = robot.frame_id(frame)
    times, steps, successes = [], [], 0
    for target in targets:
        task.set_target(target)
        ik.reset()
        q = robot.home
        for i in range(MAX_STEPS):
            t0 = time.perf_counter()
            q = ik.step(q, DT).q
            times.append(time.perf_counter() - t0)
            robot.update(q)
            p, r = pose_errors(robot.frame_placement(fid), target)
            if p < POS_TOL and r < ROT_TOL:
                successes += 1
                steps.append(i + 1)
                break
    return times, successes, steps


def run_pink(robot, frame, targets, solver):
    import pink
    from pink.limits import ConfigurationLimit, VelocityLimit
    from pink.tasks import FrameTask, PostureTask

    model = robot.model
    data = model.createData()
    task = FrameTask(frame, position_cost=1.0, orientation_cost=1.0)
    posture = PostureTask(cost=1e-3)
    posture.set_target(robot.home)
    limits = [ConfigurationLimit(model), VelocityLimit(model)]
    fid = model.getFrameId(frame)
    times, steps, successes, failures = [], [], 0, 0
    for target in targets:
        task.set_target(target)
        configuration = pink.Configuration(model, data, robot.home.copy())
        for i in range(MAX_STEPS):
            t0 = time.perf_counter()
            try:
                v = pink.solve_ik(configuration, [task, posture], DT, solver=solver, limits=limits, safety_break=False)
            except Exception:  # Pink raises when its backend finds no solution
                failures += 1
                break
            configuration.integrate_inplace(v, DT)
            times.append(time.perf_counter() - t0)
            p, r = pose_errors(configuration.data.oMf[fid], target)
            if p < POS_TOL and r < ROT_TOL:
                successes += 1
                steps.append(i + 1)
                break
    return times, successes, steps, failures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--targets", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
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

    print(f"| robot | library + backend | median step [µs] | ratio to Pink+daqp | success | median steps |")
    print(f"|---|---|---|---|---|---|")
    for name, frame in ROBOTS.items():
        robot = ikt.load_robot(name)
        targets = targets_for(robot, frame, args.targets, args.seed)
        rows = []
        for solver in pink_solvers:
            if solver not in qpsolvers.available_solvers:
                continue
            times, succ, steps, failures = run_pink(robot, frame, targets, solver)
            note = f" ({failures} solver failures)" if failures else ""
            rows.append((f"Pink + {solver}", times, succ, steps, note))
        for backend in ("daqp", "proxsuite", "osqp"):
            times, succ, steps = run_ours(robot, frame, targets, backend)
            rows.append((f"ik_toolkit + {backend}", times, succ, steps, ""))
        ref = next((np.median(r[1]) for r in rows if r[0] == "Pink + daqp" and r[1]), None)
        for label, times, succ, steps, note in rows:
            med = np.median(times) * 1e6 if times else float("nan")
            ratio = f"{np.median(times) / ref:.2f}" if ref and times else "–"
            print(f"| {name} | {label}{note} | {med:.1f} | {ratio} | {succ}/{len(targets)} | "
                  f"{np.median(steps) if steps else '–'} |", flush=True)


if __name__ == "__main__":
    main()
