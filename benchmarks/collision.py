"""Collision avoidance at control rate (issue 4), side by side with Pink's SelfCollisionBarrier.

    python benchmarks/collision.py [--targets 8] [--seed 0] [--steps 200] [--mesh-targets 2] [--mesh-steps 20]

Panda: the reach of docs/benchmarks.md §1 (bent home; targets = panda_hand_tcp poses of random
configurations; full pose, weights 1/1, posture 1e-6 = Pink's cost 1e-3; joint position +
velocity limits; dt = 0.01 s) among three obstacles (a ball, a table top, a post), with
self-collision and obstacle avoidance (d_s = 1 cm, d_i = 5 cm).
Talos: the whole body of §2 (soles and CoM fixed, right gripper to start + U([-0.1,-0.2,-0.2],
[0.3,0.2,0.3]) m, posture; Pink's costs, ours squared) with self-collision (887 pairs).

Libraries and variants run interleaved target by target so that machine load hits all alike:
ik_toolkit without / with CollisionAvoidance (convex hulls, bounding-sphere and motion-bound
filters), each on the compiled path (the default: the rows, margins and the check after the step
in the core, the QP on its dense solver) and on the pure-Python path (the reference), and, on the
Panda, with one never-binding inequality row on the Python path (what any G v ≤ h block costs
DifferentialIK and daqp there), Pink without / with SelfCollisionBarrier (d_min = 1 cm, the 40 closest pairs) on the
same hull scene and on the raw meshes (those only on the first --mesh-targets targets, at
most --mesh-steps steps: a Talos step costs Pink a quarter of a second there).
A step is QP build + solve + integration, including the distances for the next one.
Prints median step times, the ratio to the same library (and path) without collision and to
ik_toolkit with collision, targets reached, median active collision rows, and the smallest
distance of the original meshes over every step of the Panda variants that avoid collisions
(on Talos that check would cost 0.2 s per step; tests/test_collision.py covers it).
"""

from __future__ import annotations

import argparse
import logging
import warnings

import coal
import numpy as np
import pinocchio as pin

import ik_toolkit as ikt
from ik_toolkit.constraints import Inequality
from _timing import timed_steps
from diff_ik import pose_errors, targets_for
from talos_wholebody import FEET, HAND as TALOS_HAND, scenario as talos_scenario

DT, D_S, D_I, PINK_PAIRS = 0.01, 0.01, 0.05, 40
PY = "Python path: "  # the prefix of the variants on the pure-Python path
PANDA_HAND = "panda_hand_tcp"


def panda_obstacles() -> dict[str, tuple[coal.CollisionGeometry, pin.SE3]]:
    """Three obstacles around the Panda's workspace (world frame, m)."""
    return {
        "ball": (coal.Sphere(0.08), pin.SE3(np.eye(3), np.array([0.45, 0.25, 0.45]))),
        "table": (coal.Box(1.2, 1.2, 0.04), pin.SE3(np.eye(3), np.array([0.45, 0.0, -0.03]))),
        "post": (coal.Capsule(0.04, 0.8), pin.SE3(np.eye(3), np.array([-0.35, -0.35, 0.4]))),
    }


def scene_geometry(robot, base: pin.GeometryModel) -> pin.GeometryModel:
    """`base` (its self pairs kept) plus the robot's obstacles, paired with every moving body: Pink's view of the scene."""
    scene = pin.GeometryModel(base)
    moving = [g for g in range(base.ngeoms) if base.geometryObjects[g].parentJoint > 0]
    for obstacle in robot.obstacles:
        index = scene.addGeometryObject(pin.GeometryObject(obstacle.name, 0, 0, obstacle.placement, obstacle.geometry))
        for g in moving:
            scene.addCollisionPair(pin.CollisionPair(g, index))
    return scene


class InactiveRow(ikt.Constraint):
    """One inequality row that never binds: what a G v ≤ h block costs DifferentialIK and daqp."""

    def compute(self, robot, q, dt, v_prev):
        return Inequality(np.full((1, robot.nv), 1e-3), np.array([1e3]))


class Ours:
    """ik_toolkit's weighted stack, with CollisionAvoidance (`pairs`), one inactive row ("row") or
    neither; on the compiled path where the stack is the core's, unless `python` (ik.compiled = None)."""

    def __init__(self, robot, tasks, hand_task, pairs: str | None, python: bool = False):
        self.hand = hand_task
        self.avoid = ikt.CollisionAvoidance(D_S, D_I, pairs=pairs) if pairs not in (None, "row") else None
        extra = [self.avoid] if self.avoid else [InactiveRow()] if pairs == "row" else []
        constraints = [ikt.JointLimits(), ikt.VelocityLimits()] + extra
        self.ik = ikt.DifferentialIK(robot, tasks, constraints)
        if python:
            self.ik.compiled = None
        self.rows: list[int] = []

    def start(self, target: pin.SE3) -> None:
        self.hand.set_target(target)
        self.ik.reset()

    def step(self, q: np.ndarray) -> np.ndarray:
        return self.ik.step(q, DT).q

    def record(self) -> None:
        """After the timing: how many collision rows the step had."""
        if self.avoid is not None:
            self.rows.append(len(self.avoid.last))


class Pink:
    """Pink's weighted stack (daqp), with SelfCollisionBarrier on `geometry` if given."""

    def __init__(self, robot, tasks, hand_task, geometry: pin.GeometryModel | None = None):
        import pink
        from pink.barriers import SelfCollisionBarrier
        from pink.limits import ConfigurationLimit, VelocityLimit

        self.pink, self.model, self.tasks, self.hand, self.geometry = pink, robot.model, tasks, hand_task, geometry
        self.limits = [ConfigurationLimit(robot.model), VelocityLimit(robot.model)]
        self.barriers = [] if geometry is None else [
            SelfCollisionBarrier(min(PINK_PAIRS, len(geometry.collisionPairs)), d_min=D_S)]
        self.rows: list[int] = []

    def start(self, target: pin.SE3) -> None:
        self.hand.set_target(target)
        self.configuration = None

    def step(self, q: np.ndarray) -> np.ndarray:
        if self.configuration is None:
            collision = {} if self.geometry is None else {
                "collision_model": self.geometry, "collision_data": self.geometry.createData()}
            self.configuration = self.pink.Configuration(self.model, self.model.createData(), q.copy(), **collision)
        v = self.pink.solve_ik(self.configuration, self.tasks, DT, solver="daqp", limits=self.limits,
                               barriers=self.barriers, safety_break=False)
        self.configuration.integrate_inplace(v, DT)
        return self.configuration.q


def panda_variants(robot, meshes_too: bool) -> dict:
    from pink.tasks import FrameTask, PostureTask

    def ours(pairs, python=False):
        hand = ikt.FrameTask(PANDA_HAND, pin.SE3.Identity(), position_weight=1.0, orientation_weight=1.0)
        return Ours(robot, [hand, ikt.PostureTask(robot.home, weight=1e-6)], hand, pairs, python)

    def pink(geometry):
        hand = FrameTask(PANDA_HAND, position_cost=1.0, orientation_cost=1.0)
        posture = PostureTask(cost=1e-3)
        posture.set_target(robot.home)
        return Pink(robot, [hand, posture], hand, geometry)

    variants = {"ik_toolkit": ours(None), "ik_toolkit + CollisionAvoidance": ours("both"),
                PY + "ik_toolkit": ours(None, True), PY + "ik_toolkit + 1 inactive row": ours("row", True),
                PY + "ik_toolkit + CollisionAvoidance": ours("both", True),
                "Pink": pink(None), "Pink + barrier, hulls": pink(scene_geometry(robot, ikt.CollisionModel.of(robot).robot_geometry))}
    if meshes_too:
        variants["Pink + barrier, raw meshes"] = pink(scene_geometry(robot, robot.collision_model))
    return variants


def talos_variants(robot, feet, com, meshes_too: bool) -> dict:
    from pink.tasks import ComTask, FrameTask, PostureTask

    def ours(pairs, python=False):
        hand = ikt.FrameTask(TALOS_HAND, position_weight=1.0, orientation_weight=0.01)
        tasks = [ikt.FrameTask(f, feet[f], weight=1e4, name=f) for f in FEET]
        tasks += [ikt.CoMTask(com, weight=100.0), hand, ikt.PostureTask(robot.home, weight=1e-4)]
        return Ours(robot, tasks, hand, pairs, python)

    def pink(geometry):
        tasks = []
        for f in FEET:
            tasks.append(FrameTask(f, position_cost=100.0, orientation_cost=100.0))
            tasks[-1].set_target(feet[f])
        tasks.append(ComTask(cost=10.0))
        tasks[-1].set_target(com)
        hand = FrameTask(TALOS_HAND, position_cost=1.0, orientation_cost=0.1)
        posture = PostureTask(cost=1e-2)
        posture.set_target(robot.home)
        return Pink(robot, [*tasks, hand, posture], hand, geometry)

    variants = {"ik_toolkit": ours(None), "ik_toolkit + CollisionAvoidance": ours("self"),
                PY + "ik_toolkit": ours(None, True), PY + "ik_toolkit + CollisionAvoidance": ours("self", True),
                "Pink": pink(None), "Pink + barrier, hulls": pink(ikt.CollisionModel.of(robot).robot_geometry)}
    if meshes_too:
        variants["Pink + barrier, raw meshes"] = pink(robot.collision_model)
    return variants


class MeshClearance:
    """Smallest signed distance of the ORIGINAL meshes (self pairs + obstacles) seen so far."""

    def __init__(self, robot):
        self.robot, self.scene = robot, scene_geometry(robot, robot.collision_model)
        self.data, self.geometry_data = robot.model.createData(), self.scene.createData()

    def __call__(self, q: np.ndarray) -> float:
        pin.computeDistances(self.robot.model, self.data, self.scene, self.geometry_data, q)
        return min(r.min_distance for r in self.geometry_data.distanceResults)


def run(variants: dict, q0, targets, reached, steps: int, mesh_targets: int, mesh_steps: int, clearance=None):
    stats = {name: {"times": [], "reached": 0, "tried": 0, "failures": 0, "clearance": np.inf, "path": []} for name in variants}
    for index, target in enumerate(targets):
        for name, variant in variants.items():
            raw = "raw meshes" in name
            if raw and index >= mesh_targets:
                continue
            s = stats[name]
            s["tried"] += 1
            variant.start(target)

            def done(i, q, s=s, target=target, variant=variant):
                if isinstance(variant, Ours):
                    variant.record()
                s["path"].append(q)
                hit = bool(reached(q, target))
                s["reached"] += hit
                return hit

            timed_steps(variant.step, q0, mesh_steps if raw else steps, s, done)
    if clearance is not None:  # after the timing: mesh distances would flush the caches between steps
        for name, s in stats.items():
            if ("barrier" in name or "Collision" in name) and "raw meshes" not in name:
                s["clearance"] = min(clearance(q) for q in s["path"])
    return stats


def report(title: str, variants: dict, stats: dict) -> None:
    med = {name: np.median(s["times"]) if s["times"] else float("nan") for name, s in stats.items()}
    ours = med["ik_toolkit + CollisionAvoidance"]
    print(f"\n{title}\n")
    print("| variant | median step [µs] | ratio to same library without collision | ratio to ik_toolkit + CA "
          "| reached | median collision rows | min mesh distance [m] | solver failures |")
    print("|---|---|---|---|---|---|---|---|")
    for name, s in stats.items():
        base = med["Pink"] if name.startswith("Pink") else med[PY + "ik_toolkit"] if name.startswith(PY) else med["ik_toolkit"]
        rows = variants[name].rows
        print(f"| {name} | {med[name] * 1e6:.0f} | {med[name] / base:.2f} | {med[name] / ours:.2f} | "
              f"{s['reached']}/{s['tried']} | {np.median(rows) if rows else '–'} | "
              f"{s['clearance'] if np.isfinite(s['clearance']) else '–'} | {s['failures']} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--targets", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--mesh-targets", type=int, default=2)
    parser.add_argument("--mesh-steps", type=int, default=20)
    parser.add_argument("--robots", nargs="+", default=["panda", "talos"], choices=["panda", "talos"])
    parser.add_argument("--no-clearance", action="store_true", help="skip the (slow) original-mesh distance check")
    args = parser.parse_args()
    logging.disable(logging.WARNING)
    warnings.filterwarnings("ignore")

    if "panda" in args.robots:
        robot = ikt.load_robot("panda")
        for name, (geometry, placement) in panda_obstacles().items():
            robot.add_obstacle(name, geometry, placement)
        fid = robot.frame_id(PANDA_HAND)

        def reached(q, target):
            robot.update(q)
            position, rotation = pose_errors(robot.frame_placement(fid), target)
            return position < 1e-3 and rotation < 1e-2

        targets = targets_for(robot, PANDA_HAND, args.targets, args.seed)
        variants = panda_variants(robot, args.mesh_targets > 0)
        stats = run(variants, robot.home, targets, reached, args.steps, args.mesh_targets, args.mesh_steps,
                    None if args.no_clearance else MeshClearance(robot))
        report(f"Panda, self-collision + 3 obstacles, {len(targets)} targets, up to {args.steps} steps "
               f"({ikt.CollisionModel.of(robot).n_self_pairs} self pairs + {len(ikt.CollisionModel.of(robot).pair_names) - ikt.CollisionModel.of(robot).n_self_pairs} "
               "obstacle pairs)", variants, stats)

    if "talos" in args.robots:
        robot = ikt.load_robot("talos")
        q0, feet, com, targets = talos_scenario(robot, args.targets, args.seed)
        hand = robot.frame_id(TALOS_HAND)

        def reached(q, target):
            robot.update(q)
            return np.linalg.norm(robot.frame_placement(hand).translation - target.translation) < 1e-3

        variants = talos_variants(robot, feet, com, args.mesh_targets > 0)
        stats = run(variants, q0, targets, reached, args.steps, args.mesh_targets, args.mesh_steps)  # 887 mesh pairs: no clearance
        report(f"Talos, self-collision ({ikt.CollisionModel.of(robot).n_self_pairs} pairs), {len(targets)} hand targets, "
               f"up to {args.steps} steps", variants, stats)


if __name__ == "__main__":
    main()
