"""docs/benchmarks.md §2: Talos whole-body step, strict priorities vs Pink's weighted stack, same run.

    python benchmarks/talos_wholebody.py [--targets 10] [--seed 0] [--steps 400] [--repeats 1] [--all-backends] [--sections]

Talos (talos_reduced, free flyer, half_sitting). Both soles fixed, CoM fixed, right gripper
(gripper_right_base_link) to its start position + U([-0.1,-0.2,-0.2], [0.3,0.2,0.3]) m with
its start orientation, posture to half_sitting; joint position + velocity limits;
dt = 0.01 s, up to 400 steps, success = hand position error < 1 mm.

- Pink (weighted): costs soles 100, CoM 10, hand 1 / 0.1, posture 1e-2, daqp.
- ik_toolkit strict: soles at priority 0, CoM 1, hand 2 (position 1, orientation 0.01 =
  Pink's 0.1²), posture 3; daqp (and proxsuite / osqp with --all-backends).
- ik_toolkit strict, no projection: the same cascade with ``projection_iterations=0``, that
  is without the Newton-chord projection that brings the soles back after integration. It
  shows what the cascade itself costs, and that the feet drift as far as Pink's when the
  first-order step is integrated as it is: that drift is integration error, not weighting.
- ik_toolkit strict, FrameContact soles: the soles as hard contacts (``FrameContact``, the level
  above priority 0) instead of priority-0 tasks, the rest as above: the same steps, at the same
  cost (the contacts are the equalities of the one-shot QP and what the projection corrects).
- ik_toolkit weighted: Pink's costs squared (our weights are on the squared error).
- "pure Python": the same solver built with IKT_PURE_PYTHON=1 (no compiled core): the strict
  cascade's evaluation, one-shot QP and projection, and the weighted step, in Python.

Libraries run interleaved target by target, so that load on the machine hits them alike.
Prints the median step time (build + solve + integration, and for strict the top-level
projection), its ratio to Pink, hand success, the median steps and compute time to reach
a target, the largest foot drift (m) over all steps, and per priority level (strict) the
median time and how it was solved (step.levels, read after the timed step: its reports are
made on first access; a one-shot QP's time is on its QP level, the levels it holds as
equalities show 0). --sections adds, for ik_toolkit, the mean time per step in task
evaluation, constraints, the cascade and the projection (their calls wrapped and timed).
"""

from __future__ import annotations

import argparse
import logging
import os
import time
import warnings
from collections import defaultdict

import numpy as np
import pinocchio as pin

import ik_toolkit as ikt
from _timing import timed_steps

DT, HAND_TOL = 0.01, 1e-3
FEET = ("left_sole_link", "right_sole_link")
HAND = "gripper_right_base_link"
OFFSET_LOW, OFFSET_HIGH = np.array([-0.1, -0.2, -0.2]), np.array([0.3, 0.2, 0.3])


def scenario(robot, n: int, seed: int):
    q0 = robot.home
    feet = {f: robot.frame_pose(q0, f) for f in FEET}
    robot.update(q0)
    com = robot.com().copy()
    hand = robot.frame_pose(q0, HAND)
    rng = np.random.default_rng(seed)
    targets = [pin.SE3(hand.rotation, hand.translation + rng.uniform(OFFSET_LOW, OFFSET_HIGH)) for _ in range(n)]
    return q0, feet, com, targets


def foot_drift(robot, q, feet) -> float:
    robot.update(q)
    return max(float(np.linalg.norm(robot.frame_placement(f).translation - feet[f].translation)) for f in FEET)


class Ours:
    def __init__(self, robot, feet, com, strict: bool, backend: str, projection_iterations: int = 4, contacts: bool = False,
                 pure_python: bool = False):
        self.robot = robot
        constraints = [ikt.JointLimits(), ikt.VelocityLimits()]
        if strict:
            self.hand = ikt.FrameTask(HAND, position_weight=1.0, orientation_weight=0.01, priority=2)
            if contacts:  # the soles as hard contacts (the level above priority 0)
                tasks = []
                constraints += [ikt.FrameContact(f, feet[f]) for f in FEET]
            else:
                tasks = [ikt.FrameTask(f, feet[f], priority=0, name=f) for f in FEET]
            tasks += [ikt.CoMTask(com, priority=1), self.hand, ikt.PostureTask(robot.home, priority=3)]
        else:
            self.hand = ikt.FrameTask(HAND, position_weight=1.0, orientation_weight=0.01)
            tasks = [ikt.FrameTask(f, feet[f], weight=1e4, name=f) for f in FEET]
            tasks += [ikt.CoMTask(com, weight=100.0), self.hand, ikt.PostureTask(robot.home, weight=1e-4)]
        previous = os.environ.get("IKT_PURE_PYTHON")
        if pure_python:  # (read when the DifferentialIK is built)
            os.environ["IKT_PURE_PYTHON"] = "1"
        try:
            self.ik = ikt.DifferentialIK(robot, tasks, constraints, backend=backend,
                                         hierarchy="strict" if strict else "weighted",
                                         projection_iterations=projection_iterations)
        finally:
            if previous is None:
                os.environ.pop("IKT_PURE_PYTHON", None)
            else:
                os.environ["IKT_PURE_PYTHON"] = previous
        self.levels = defaultdict(list)
        self.sections = defaultdict(float)  # part of the step -> seconds, summed over the steps (--sections)
        self._result = None

    def time_sections(self):
        """Time the parts of each step (task evaluation, constraints, cascade, projection): their
        calls are wrapped, which adds a little to the step times themselves."""
        ik = self.ik
        parts = {"tasks": (ik, "_stack_tasks"), "constraints": (ik, "_evaluate_constraints")}
        if ik.cascade is not None:
            parts.update(cascade=(ik.cascade, "solve"), projection=(ik.cascade.projection, "project"))
        for name, (owner, attr) in parts.items():
            call = getattr(owner, attr)

            def timed(*args, _call=call, _name=name, **kwargs):
                t0 = time.perf_counter()
                out = _call(*args, **kwargs)
                self.sections[_name] += time.perf_counter() - t0
                return out

            setattr(owner, attr, timed)

    def start(self, target):
        self.hand.set_target(target)
        self.ik.reset()

    def step(self, q):
        self._result = self.ik.step(q, DT)
        return self._result.q

    def record(self):
        """After the timed step: its per-level reports (made on first access, outside the timing)."""
        for level in getattr(self._result, "levels", ()):
            self.levels[level.priority].append((level.seconds, level.method))


class Pink:
    def __init__(self, robot, feet, com, solver: str = "daqp"):
        import pink
        from pink.limits import ConfigurationLimit, VelocityLimit
        from pink.tasks import ComTask, FrameTask, PostureTask

        self.pink, self.model, self.solver = pink, robot.model, solver
        self.feet = [FrameTask(f, position_cost=100.0, orientation_cost=100.0) for f in FEET]
        for task, f in zip(self.feet, FEET):
            task.set_target(feet[f])
        self.com = ComTask(cost=10.0)
        self.com.set_target(com)
        self.hand = FrameTask(HAND, position_cost=1.0, orientation_cost=0.1)
        self.posture = PostureTask(cost=1e-2)
        self.posture.set_target(robot.home)
        self.limits = [ConfigurationLimit(robot.model), VelocityLimit(robot.model)]
        self.levels = {}

    def start(self, target):
        self.hand.set_target(target)
        self.configuration = None

    def step(self, q):
        if self.configuration is None or not np.array_equal(self.configuration.q, q):
            self.configuration = self.pink.Configuration(self.model, self.model.createData(), q.copy())
        v = self.pink.solve_ik(self.configuration, [*self.feet, self.com, self.hand, self.posture], DT,
                               solver=self.solver, limits=self.limits, safety_break=False)
        self.configuration.integrate_inplace(v, DT)
        return self.configuration.q


def run(libraries: dict, robot, q0, feet, targets, steps: int):
    stats = {name: {"times": [], "success": 0, "drift": 0.0, "failures": 0, "limits": 0.0, "steps": [], "seconds": []}
             for name in libraries}
    lim = robot.limits
    hand_id = robot.frame_id(HAND)
    for target in targets:
        for name, lib in libraries.items():
            lib.start(target)
            s = stats[name]
            start = len(s["times"])

            def done(i, q, lib=lib, s=s, start=start, target=target):
                if hasattr(lib, "record"):
                    lib.record()
                s["drift"] = max(s["drift"], foot_drift(robot, q, feet))
                x = q[lim.q_index]
                s["limits"] = max(s["limits"], float(np.max(x - lim.upper)), float(np.max(lim.lower - x)))
                if np.linalg.norm(robot.frame_placement(hand_id).translation - target.translation) >= HAND_TOL:
                    return False
                s["success"] += 1
                s["steps"].append(i + 1)
                s["seconds"].append(sum(s["times"][start:]))
                return True

            timed_steps(lib.step, q0, steps, s, done)
    return stats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--targets", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--all-backends", action="store_true", help="also run the strict stack on proxsuite and osqp")
    parser.add_argument("--sections", action="store_true",
                        help="also print, for ik_toolkit, the mean time per step in each part (wrapped calls)")
    parser.add_argument("--repeats", type=int, default=1,
                        help="runs of the whole benchmark; the table is the last run's, then each library's ratio per run")
    args = parser.parse_args()
    logging.disable(logging.WARNING)
    warnings.filterwarnings("ignore")
    robot = ikt.load_robot("talos")
    q0, feet, com, targets = scenario(robot, args.targets, args.seed)
    libraries = {}
    try:
        import pink  # noqa: F401
        libraries["Pink weighted + daqp"] = Pink(robot, feet, com)
    except ImportError:
        print("pin-pink is not installed (pip install pin-pink): Pink column omitted")
    libraries["ik_toolkit strict + daqp"] = Ours(robot, feet, com, True, "daqp")
    libraries["ik_toolkit strict + daqp, pure Python"] = Ours(robot, feet, com, True, "daqp", pure_python=True)
    libraries["ik_toolkit strict + daqp, no projection"] = Ours(robot, feet, com, True, "daqp", projection_iterations=0)
    libraries["ik_toolkit strict + daqp, FrameContact soles"] = Ours(robot, feet, com, True, "daqp", contacts=True)
    libraries["ik_toolkit weighted + daqp"] = Ours(robot, feet, com, False, "daqp")
    libraries["ik_toolkit weighted + daqp, pure Python"] = Ours(robot, feet, com, False, "daqp", pure_python=True)
    if args.all_backends:
        libraries["ik_toolkit strict + proxsuite"] = Ours(robot, feet, com, True, "proxsuite")
        libraries["ik_toolkit strict + osqp"] = Ours(robot, feet, com, True, "osqp")
    if args.sections:
        for lib in libraries.values():
            if hasattr(lib, "time_sections"):
                lib.time_sections()
    ratios = defaultdict(list)  # library -> its median step / Pink's, one per run
    steps, elapsed = defaultdict(int), defaultdict(float)  # over all runs: step count and time per library
    for _ in range(max(1, args.repeats)):
        stats = run(libraries, robot, q0, feet, targets, args.steps)
        for name, s in stats.items():
            steps[name] += len(s["times"])
            elapsed[name] += sum(s["times"])
        ref = np.median(stats["Pink weighted + daqp"]["times"]) if "Pink weighted + daqp" in stats else None
        for name, s in stats.items():
            if ref and s["times"]:
                ratios[name].append(float(np.median(s["times"]) / ref))
    print(f"Talos whole body, {len(targets)} hand targets, up to {args.steps} steps, dt = {DT} s\n")
    print("| library | median step [µs] | ratio to Pink | hand reached (1 mm) | median steps to reach | "
          "median time to reach [ms] | max foot drift [m] | max limit excess | solver failures |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, s in stats.items():
        med = np.median(s["times"]) if s["times"] else float("nan")
        ratio = f"{med / ref:.2f}" if ref else "–"
        reach = f"{np.median(s['steps']):.0f} | {np.median(s['seconds']) * 1e3:.1f}" if s["steps"] else "– | –"
        print(f"| {name} | {med * 1e6:.0f} | {ratio} | {s['success']}/{len(targets)} | {reach} | {s['drift']:.1e} | "
              f"{max(s['limits'], 0.0):.1e} | {s['failures']} |")
    if args.repeats > 1 and ratios:
        print(f"\nratio to Pink over {args.repeats} runs (median [min, max]):")
        for name, r in ratios.items():
            print(f"  {name:<44} {np.median(r):.2f} [{min(r):.2f}, {max(r):.2f}]")
    for name, lib in libraries.items():
        if not getattr(lib, "levels", None):
            continue
        print(f"\n{name}: cost per level (median over steps)")
        print("| priority | median time [µs] | closed form | active set | QP | in the QP below (one shot) | no freedom left |")
        print("|---|---|---|---|---|---|---|")
        for priority, rows in sorted(lib.levels.items()):
            secs = [r[0] for r in rows]
            methods = [r[1] for r in rows]
            counts = " | ".join(str(methods.count(m)) for m in ("closed_form", "active_set", "qp", "one_shot", "no_freedom"))
            print(f"| {priority} | {np.median(secs) * 1e6:.0f} | {counts} |")
    if args.sections:
        for name, lib in libraries.items():
            parts = getattr(lib, "sections", None)
            if parts:
                per_step = ", ".join(f"{part} {seconds / steps[name] * 1e6:.0f}" for part, seconds in parts.items())
                print(f"\n{name}: mean µs per step in {per_step}; whole step {elapsed[name] / steps[name] * 1e6:.0f}")


if __name__ == "__main__":
    main()
