"""Fuzzing the differential-IK step: random stacks under hostile settings, counted by defect class.

    python benchmarks/fuzz.py [--steps 100000] [--seed 0] [--episode 25]

Each episode draws a robot (the catalog's ur5, panda, talos and URDFs of example-robot-data:
z1, kinova, solo12 with a free flyer), a backend (daqp, proxsuite, osqp), a hierarchy
(weighted, strict), dt from 1e-4 to 0.1 s (log-uniform), a random stack of tasks (frame,
position, orientation, vector, posture, CoM, one- or two-sided position ranges) with weights
from 1e-12 to 1e6 and priorities 0–2, targets up to 50 m out of reach, random hard constraints
(joint limits of random gain, velocity limits of random scale or with inf entries, acceleration
limits, finite, infinite or mixed, collision avoidance with an obstacle, the contacts of a
floating base and its CoM in the support polygon), and a start up to 1e-2 past the joint limits;
then steps it `--episode` times, feeding q back. Every step is checked for the guarantees of the
README ("What a step guarantees"):

- ``nan``: q or v not finite;
- ``crash``: an exception that is not an IKToolkitError;
- ``position``: q outside the joint limits (or further outside than it started);
- ``velocity``: a step that claims ok/relaxed with |q_next ⊖ q|/dt beyond the velocity limits;
- ``collision``: a step that claims ok/relaxed with a real-time collision distance < 0 at q_next
  that was not already there at q;
- ``unbounded``: a fallback step (infeasible / solver_failed) beyond the velocity limits (the
  floating base: its default bounds);
- ``false_status``: infeasible / solver_failed although v = 0 meets every hard constraint;
- ``slow``: a step that took more than a second.

Prints a table of counts per class and per backend × hierarchy.
"""

from __future__ import annotations

import argparse
import collections
import math
import time
import warnings

import coal
import numpy as np
import pinocchio as pin

import ik_toolkit as ikt
from ik_toolkit.catalog import example_robot_data_dir
from ik_toolkit.collision import CollisionModel
from ik_toolkit.constraints.joint import base_coordinates, default_velocity_limits
from ik_toolkit.errors import IKToolkitError

CLASSES = ("nan", "crash", "position", "velocity", "collision", "unbounded", "false_status", "slow")
BACKENDS = ("daqp", "proxsuite", "osqp")
HIERARCHIES = ("weighted", "strict")
SLOW = 1.0  # s
# What the compiled step takes (solvers/compiled.py), for the fuzz of its stacks (--core-only)
CORE_BACKENDS = ("daqp", "proxsuite")
CORE_TASKS = ["frame", "position", "orientation", "posture", "com"]
STEP_TIMES: list = []  # wall time of every step checked (s), for the table's slowest steps

# name -> (how to load it, tool frame, contact frames)
ROBOTS = {
    "ur5": (lambda: ikt.load_robot("ur5"), "tool0", ()),
    "panda": (lambda: ikt.load_robot("panda"), "panda_hand_tcp", ()),
    "talos": (lambda: ikt.load_robot("talos"), "gripper_right_base_link", ("left_sole_link", "right_sole_link")),
    "z1": (lambda: _erd("z1_description/urdf/z1.urdf"), "link06", ()),
    "kinova": (lambda: _erd("kinova_description/robots/kinova.urdf"), "j2s6s200_end_effector", ()),
    "solo12": (lambda: _erd("solo_description/robots/solo12.urdf", True), "FL_FOOT", ("HL_FOOT", "HR_FOOT", "FR_FOOT")),
}
_LOADED: dict = {}


def _erd(path: str, floating_base: bool = False):
    return ikt.Robot.from_urdf(example_robot_data_dir() / path, floating_base=floating_base)


def robot(name: str):
    """A robot of ROBOTS, loaded once."""
    if name not in _LOADED:
        _LOADED[name] = ROBOTS[name][0]()
    return _LOADED[name]


def _log_uniform(rng, lo, hi):
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _far(rng, p):
    """A point near p, or 1–50 m away."""
    if rng.random() < 0.5:
        return p + rng.normal(scale=0.1, size=3)
    d = rng.normal(size=3)
    return p + d / np.linalg.norm(d) * _log_uniform(rng, 1.0, 50.0)


def scenario(rng: np.random.Generator, robots=tuple(ROBOTS), backends=BACKENDS, hierarchies=HIERARCHIES, build=True,
             core_only=False):
    """One random episode: (description, DifferentialIK, start q, dt, the checks' data); `build` False
    only draws it (the same random numbers, nothing built: None). `core_only`: only stacks that the
    compiled step takes (solvers/compiled.py: weighted, daqp or proxsuite, its tasks and bounds)."""
    name = str(rng.choice(robots))
    rb = robot(name)
    _, tool, feet = ROBOTS[name]
    if core_only:
        backends, hierarchies = CORE_BACKENDS, ("weighted",)
    backend, hierarchy = str(rng.choice(backends)), str(rng.choice(hierarchies))
    dt = _log_uniform(rng, 1e-4, 0.1)
    q0 = rb.random_configuration(rng, margin=0.0) if rng.random() < 0.6 else rb.home.copy()
    if rng.random() < 0.2:  # a start just past the limits
        lim = rb.limits
        past = rng.uniform(0.0, 1e-2, lim.q_index.size)
        side = rng.random(lim.q_index.size) < 0.5
        q0[lim.q_index] = np.where(side, lim.upper + past, lim.lower - past)
    hand = rb.frame_pose(q0, tool)
    weight = lambda: _log_uniform(rng, 1e-12, 1e6) if rng.random() < 0.5 else 1.0
    priority = lambda: int(rng.integers(0, 3))
    tasks = []
    kinds = rng.choice(CORE_TASKS if core_only else ["frame", "position", "orientation", "vector", "posture", "com", "range", "range1"],
                       size=int(rng.integers(1, 4)), replace=False)
    for kind in kinds:
        kw = dict(weight=weight(), priority=priority(), name=str(kind))
        if kind == "frame":
            tasks.append(ikt.FrameTask(tool, target=pin.SE3(pin.exp3(rng.normal(size=3)), _far(rng, hand.translation)), **kw))
        elif kind == "position":
            tasks.append(ikt.PositionTask(tool, target=_far(rng, hand.translation), **kw))
        elif kind == "orientation":
            tasks.append(ikt.OrientationTask(tool, target=pin.exp3(rng.normal(size=3)), **kw))
        elif kind == "vector":
            tasks.append(ikt.VectorTask(tool, target=rng.normal(size=3) + 1e-3, **kw))
        elif kind == "posture":
            tasks.append(ikt.PostureTask(rb.random_configuration(rng), **kw))
        elif kind == "com":
            tasks.append(ikt.CoMTask(target=rb.update(q0).com() + rng.normal(scale=0.05, size=3), **kw))
        else:  # a box around the tool (two-sided) or a half-space (one side open)
            lo = hand.translation - rng.uniform(0.0, 0.2, 3)
            hi = hand.translation + rng.uniform(0.0, 0.2, 3)
            if kind == "range1":
                lo, hi = (None, hi) if rng.random() < 0.5 else (lo, None)
            tasks.append(ikt.PositionRangeTask(tool, lower=lo, upper=hi, **kw))
    if rng.random() < 0.5:
        tasks.append(ikt.PostureTask(rb.home, weight=_log_uniform(rng, 1e-12, 1e-2), priority=2, name="regularise"))
    constraints = []
    if rng.random() < 0.9:
        constraints.append(ikt.JointLimits(gain=float(rng.uniform(0.1, 1.0))))
    if rng.random() < 0.8:
        if rng.random() < 0.2:  # some coordinates unlimited
            lim = default_velocity_limits(rb) * rng.uniform(0.2, 1.0)
            lim[rng.random(rb.nv) < 0.3] = np.inf
            constraints.append(ikt.VelocityLimits(lim))
        else:
            constraints.append(ikt.VelocityLimits(scale=float(rng.uniform(0.1, 1.0))))
    if rng.random() < 0.3:
        a = _log_uniform(rng, 1.0, 1e3)
        accel = [a, np.inf, np.where(rng.random(rb.nv) < 0.5, a, np.inf)][int(rng.integers(0, 3))]
        constraints.append(ikt.AccelerationLimits(accel))
    collision = None
    if not core_only and rng.random() < (0.1 if name == "talos" else 0.3):
        centre = hand.translation + rng.normal(scale=0.1, size=3)
        radius = float(rng.uniform(0.02, 0.1))
        if build:
            for obstacle in list(rb.obstacles.names):
                rb.remove_obstacle(obstacle)
            rb.add_obstacle("ball", coal.Sphere(radius), pin.SE3(np.eye(3), centre))
        collision = ikt.CollisionAvoidance(safety_distance=float(rng.uniform(0.0, 0.02)), influence_distance=0.05,
                                           pairs=str(rng.choice(["environment", "both"])))
        constraints.append(collision)
    if feet and not core_only and rng.random() < 0.6:
        constraints += [ikt.FrameContact(f) if name == "talos" else ikt.PointContact(f) for f in feet]
        if name == "talos" and rng.random() < 0.5:
            constraints.append(ikt.CoMInSupport(list(feet), corners=ikt.sole_rectangle(0.1, 0.1, 0.05, 0.05)))
    damping = _log_uniform(rng, 1e-12, 1e-1) if rng.random() < 0.3 else 1e-6
    if not build:
        return None
    if collision is None:
        for obstacle in list(rb.obstacles.names):
            rb.remove_obstacle(obstacle)
    with warnings.catch_warnings():  # (the random stacks trip the conventions' warnings, e.g. priorities when weighted)
        warnings.simplefilter("ignore")
        ik = ikt.DifferentialIK(rb, tasks, constraints, backend=backend, hierarchy=hierarchy, damping=damping)
    velocity = next((c for c in constraints if isinstance(c, ikt.VelocityLimits)), None)
    label = f"{name} {backend} {hierarchy} dt={dt:.2g} tasks={list(kinds)} constraints={[type(c).__name__ for c in constraints]}"
    return label, ik, q0, dt, velocity, collision


def check_step(ik, q, dt, velocity, collision):
    """Step once from q; (classes of defect found, the step or None)."""
    rb = ik.robot
    found = []
    # v = 0 admissible? (the hard constraints at q, as the step sees them)
    rb.update(q)
    lower, upper, G, h, A, b, _ = ik._evaluate_constraints(q, dt)
    zero_ok = bool(np.all(lower <= 0) and np.all(upper >= 0) and (G is None or np.all(h >= 0))
                   and (A is None or np.abs(b).max(initial=0.0) <= 1e-9))
    d_before = _min_distance(rb, q, collision)
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            step = ik.step(q, dt)
    except IKToolkitError:
        return found, None
    except Exception as exc:  # noqa: BLE001 (counted, with its message for the report)
        return ["crash"], exc
    elapsed = time.perf_counter() - t0
    STEP_TIMES.append(elapsed)
    if elapsed > SLOW:
        found.append("slow")
    if not (np.all(np.isfinite(step.q)) and np.all(np.isfinite(step.v))):
        return found + ["nan"], step
    lim = rb.limits
    x, x0 = step.q[lim.q_index], q[lim.q_index]
    if np.any(x > np.maximum(lim.upper, x0) + 1e-9) or np.any(x < np.minimum(lim.lower, x0) - 1e-9):
        found.append("position")
    rate = pin.difference(rb.model, q, step.q) / dt
    linear, angular = base_coordinates(rb)
    if angular.size and np.linalg.norm(step.v[angular]) * dt >= math.pi / 2:
        # (a base turning by more than π/2 in one step, as it may where unbounded: q ⊖ q_next's twist is
        # not v's, the logarithm wraps; its velocity is then v's, whose bounds the QP held)
        rate[linear], rate[angular] = step.v[linear], step.v[angular]
    vmax = velocity.limits if velocity is not None else None
    if step.ok:
        if vmax is not None and np.any(np.abs(rate) > vmax * (1 + 1e-6) + 1e-9):
            found.append("velocity")
        if collision is not None:
            d_after = _min_distance(rb, step.q, collision)
            if d_after < min(0.0, d_before) - 1e-9:
                found.append("collision")
    else:
        bound = default_velocity_limits(rb) if vmax is None else np.where(np.isfinite(vmax), vmax, default_velocity_limits(rb))
        if np.any(np.abs(rate) > bound * (1 + 1e-6) + 1e-9):
            found.append("unbounded")
        if zero_ok:
            found.append("false_status")
    return found, step


def _min_distance(rb, q, collision) -> float:
    """Smallest real-time collision distance (m) of the constraint's pairs at q (inf without)."""
    if collision is None:
        return math.inf
    rb.update(q)
    near = CollisionModel.of(rb).compute(rb, collision.pairs, collision.influence_distance)
    return float(near.distance.min(initial=math.inf))


def run(steps: int, seed: int = 0, episode: int = 25, robots=tuple(ROBOTS), report=None, covered=None, core_only=False,
        paths=None):
    """Fuzz `steps` steps; returns (Counter of classes, Counter per (backend, hierarchy, class), steps done,
    examples: class -> first (where, episode label, detail)). `covered` (a Counter) counts the steps per
    (robot, backend, hierarchy), `paths` (a Counter) per path ("compiled" / "Python": which one ran the
    step); `core_only`: the stacks of the compiled step only (see scenario)."""
    rng = np.random.default_rng(seed)
    counts, per = collections.Counter(), collections.Counter()
    examples: dict = {}
    done, k = 0, -1
    while done < steps:
        k += 1
        label, ik, q, dt, velocity, collision = scenario(rng, robots, core_only=core_only)
        backend, hierarchy = ik.backend.name, ik.hierarchy
        for i in range(min(episode, steps - done)):
            found, step = check_step(ik, q, dt, velocity, collision)
            done += 1
            if covered is not None:
                covered[label.split()[0], backend, hierarchy] += 1
            if paths is not None:
                paths["compiled" if ik.compiled is not None else "Python"] += 1
            for cls in found:
                counts[cls] += 1
                per[backend, hierarchy, cls] += 1
                if cls not in examples:
                    examples[cls] = (f"seed {seed} episode {k} step {i}", label, repr(step)[:300] if cls == "crash" else getattr(step, "status", None))
                    if report is not None:
                        print(f"first {cls}: {examples[cls]}", flush=True)
            if step is None or "crash" in found or "nan" in found:
                break
            q = step.q
        if report is not None and done // 5000 != (done - episode) // 5000:
            report(done, counts)
    return counts, per, done, examples


def replay(seed: int, episode: int, robots=tuple(ROBOTS), core_only=False):
    """The scenario of episode `episode` of run(seed=seed): (label, ik, q0, dt, velocity, collision)."""
    rng = np.random.default_rng(seed)
    for _ in range(episode):
        scenario(rng, robots, build=False, core_only=core_only)
    return scenario(rng, robots, core_only=core_only)


def table(counts, per, done) -> str:
    lines = [f"{done} steps", "", "| class | " + " | ".join(f"{b} {h}" for b in BACKENDS for h in HIERARCHIES) + " | total |",
             "|---" * (len(BACKENDS) * len(HIERARCHIES) + 2) + "|"]
    for cls in CLASSES:
        cells = [str(per[b, h, cls]) for b in BACKENDS for h in HIERARCHIES]
        lines.append(f"| {cls} | " + " | ".join(cells) + f" | {counts[cls]} |")
    if STEP_TIMES:
        times = np.array(STEP_TIMES)
        lines += ["", f"step wall time: median {np.median(times) * 1e3:.2f} ms, 99.9th percentile "
                      f"{np.quantile(times, 0.999) * 1e3:.0f} ms, slowest {times.max():.2f} s (a shared 2-core VM)"]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episode", type=int, default=25)
    parser.add_argument("--core-only", action="store_true", help="only the stacks the compiled step takes")
    args = parser.parse_args()
    t0 = time.perf_counter()
    progress = lambda done, counts: print(f"[{time.perf_counter() - t0:.0f} s] {done} steps: {dict(counts)}", flush=True)
    paths = collections.Counter()
    counts, per, done, examples = run(args.steps, args.seed, args.episode, report=progress, core_only=args.core_only, paths=paths)
    print(f"== benchmarks/fuzz.py --steps {args.steps} --seed {args.seed} --episode {args.episode}"
          f"{' --core-only' if args.core_only else ''}: {time.perf_counter() - t0:.0f} s "
          f"(steps on the compiled path: {paths['compiled']}, on the Python path: {paths['Python']})")
    print(table(counts, per, done))
    for cls, example in examples.items():
        print(f"first {cls}: {example}")


if __name__ == "__main__":
    main()
