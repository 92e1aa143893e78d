"""Motion planning against pyroboplan's RRT-Connect on the shared scenes (shelf: Panda, pillar: UR5).

    python benchmarks/planning.py [--runs 5] [--time-limit 2] [--skip-pyroboplan]

Both planners get the same robot (the example-robot-data URDF, its SRDF-disabled pairs), the
same obstacles, the same start and goal configurations and the same budget, and are seeded
per run. ik_toolkit: ``ikt.plan`` (OMPL RRT-Connect on the convex hulls with a 5 mm margin,
motions searched at 2 cm of point motion, the path found checked at 5 mm = the margin, a
certificate, and searched again at 5 mm if it fails there; rope shortcut). pyroboplan:
``RRTPlanner`` (rrt_connect, bidirectional, 0.05 rad collision steps on the original meshes),
measured as it returns (one row) and after its ``shortcut_path`` (100 iterations, another row).

pyroboplan pins another Pinocchio (pin 4.0 at the time of writing) than this package: it gets
its own virtual environment, ``benchmarks/.venv-pyroboplan``, created on first run (and again
when it cannot import pyroboplan) with ``python -m venv`` and ``pip install pyroboplan==1.3.1``;
it then runs as a child process and sends its paths back as JSON. Every path of either planner
is then measured here the same way: whether the whole query (planning and simplification) took
at most the budget in wall time, length (Σ‖Δq‖, rad), whether it is free on the original
meshes at 1 mm / 0.01 rad, and its clearance on the meshes (the smallest distance over samples
≤ 1 cm of point motion apart).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import coal
import numpy as np

import ik_toolkit as ikt
from ik_toolkit.catalog import example_robot_data_dir, get_spec, package_dirs
from ik_toolkit.collision import ValidityChecker
from ik_toolkit.planning import plan, scene
from ik_toolkit.planning.scenes import configuration

HERE = Path(__file__).resolve().parent
VENV = HERE / ".venv-pyroboplan"
PYROBOPLAN = "pyroboplan==1.3.1"
NOTES: list[str] = []  # the first contact of each path found in collision, printed after the table

CHILD = r'''
import json, sys, time
import numpy as np
import coal, pinocchio as pin
from pyroboplan.planning.rrt import RRTPlanner, RRTPlannerOptions
from pyroboplan.planning.path_shortcutting import shortcut_path

job = json.load(open(sys.argv[1]))
model, collision, _ = pin.buildModelsFromUrdf(job["urdf"], package_dirs=job["package_dirs"])
collision.addAllCollisionPairs()
if job["srdf"]:
    pin.removeCollisionPairs(model, collision, job["srdf"])
moving = [g for g, o in enumerate(collision.geometryObjects) if o.parentJoint > 0]
for ob in job["obstacles"]:
    shape = coal.Box(*ob["size"]) if ob["kind"] == "box" else coal.Cylinder(*ob["size"])
    index = collision.addGeometryObject(pin.GeometryObject(ob["name"], 0, 0, pin.SE3(np.array(ob["placement"])), shape))
    for g in moving:
        collision.addCollisionPair(pin.CollisionPair(g, index))
checks = [0]
compute = pin.computeCollisions
def counted(*args):
    checks[0] += 1
    return compute(*args)
pin.computeCollisions = counted  # pyroboplan calls it through the module: every state check counts
out = []
for query in job["queries"]:
    options = RRTPlannerOptions(max_step_size=0.05, rrt_connect=True, bidirectional_rrt=True,
                                max_planning_time=job["time_limit"], rng_seed=query["seed"], fast_return=True)
    planner = RRTPlanner(model, collision, options)
    checks[0] = 0
    clock = time.perf_counter()
    path = planner.plan(np.array(query["start"]), np.array(query["goal"]))
    planning = time.perf_counter() - clock
    planning_checks = checks[0]
    raw = [list(map(float, q)) for q in path] if path else None  # an empty list (or None) when the budget ran out
    if path:
        path = shortcut_path(model, collision, path, max_iters=100, max_step_size=0.05)
    total = time.perf_counter() - clock
    out.append({"path": [list(map(float, q)) for q in path] if path else None, "time": total,
                "planning_time": planning, "checks": planning_checks, "raw": raw})
json.dump(out, open(sys.argv[2], "w"))
'''


def pyroboplan_python() -> Path:
    """The pyroboplan environment's interpreter, (re)created when missing or when it cannot import pyroboplan."""
    python = VENV / "bin" / "python"
    probe = [str(python), "-c", "import pyroboplan.planning.rrt, pinocchio, coal"]
    if not python.exists() or subprocess.run(probe, capture_output=True).returncode != 0:
        print(f"creating {VENV} with {PYROBOPLAN} (its own Pinocchio) ...", flush=True)
        subprocess.run([sys.executable, "-m", "venv", "--clear", str(VENV)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "-q", PYROBOPLAN], check=True)
    return python


def obstacle_records(sc) -> list[dict]:
    records = []
    for name, shape, placement in sc.obstacles:
        if isinstance(shape, coal.Box):
            kind, size = "box", (2 * np.asarray(shape.halfSide)).tolist()
        elif isinstance(shape, coal.Cylinder):
            kind, size = "cylinder", [float(shape.radius), 2 * float(shape.halfLength)]
        else:
            raise TypeError(f"obstacle {name}: only boxes and cylinders are sent to pyroboplan")
        records.append({"name": name, "kind": kind, "size": size, "placement": placement.homogeneous.tolist()})
    return records


def queries(sc, robot, checker, runs: int) -> list[dict]:
    confs = {k: configuration(robot, checker, sc.frame, pose) for k, pose in sc.poses.items()}
    out = []
    for seed in range(runs * len(sc.queries)):
        start, goal = (confs[k] for k in sc.queries[seed % len(sc.queries)])
        out.append({"start": start.tolist(), "goal": goal.tolist(), "seed": seed})
    return out


def measure(robot, exact: ValidityChecker, path) -> dict:
    """Length, freedom on the meshes at 1 mm / 0.01 rad, and mesh clearance of a path."""
    path = np.asarray(path, dtype=float)
    samples = [path[0]]
    for a, b in zip(path[:-1], path[1:]):
        n = exact.sample_count(a, b, 0.01, 0.05)
        samples += [a + k / n * (b - a) for k in range(1, n + 1)]
    dense = exact.check_path(path, 1e-3, 0.01)
    return {"length": float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1))), "free": bool(dense),
            "reason": dense.reason, "clearance": min(exact.mesh_clearance(q) for q in samples)}


def run_ours(robot, checker, jobs, time_limit: float) -> list[dict]:
    out = []
    for job in jobs:
        checks = checker.checks
        clock = time.perf_counter()
        result = plan(robot, job["start"], job["goal"], seed=job["seed"], time_limit=time_limit, checker=checker,
                      verify=None)
        total = time.perf_counter() - clock
        out.append({"path": result.path.tolist() if result else None, "time": total,
                    "planning_time": result.planning_time, "checks": checker.checks - checks})
    return out


def run_pyroboplan(name: str, robot, sc, jobs, time_limit: float) -> list[dict]:
    spec = get_spec(name)
    root = example_robot_data_dir()
    job = {"urdf": str(root / spec.urdf), "srdf": str(root / spec.srdf) if spec.srdf else None,
           "package_dirs": package_dirs(), "obstacles": obstacle_records(sc), "queries": jobs,
           "time_limit": time_limit}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "child.py").write_text(CHILD)
        (tmp / "job.json").write_text(json.dumps(job))
        subprocess.run([str(pyroboplan_python()), str(tmp / "child.py"), str(tmp / "job.json"), str(tmp / "out.json")],
                       check=True)
        return json.loads((tmp / "out.json").read_text())


def summary(label: str, robot, exact, results, time_limit: float) -> str:
    solved = [r for r in results if r["path"] is not None]
    measured = [measure(robot, exact, r["path"]) for r in solved]
    rate = np.median([r["checks"] / r["planning_time"] for r in results if r["planning_time"] > 0])
    row = [label, f"{len(solved)}/{len(results)}", f"{sum(r['time'] <= time_limit for r in solved)}/{len(results)}",
           f"{np.median([r['time'] for r in solved]):.3f}" if solved else "-",
           f"{np.median([m['length'] for m in measured]):.2f}" if measured else "-",
           f"{sum(m['free'] for m in measured)}/{len(measured)}",
           f"{np.median([m['clearance'] for m in measured]) * 1000:.1f}" if measured else "-",
           f"{min(m['clearance'] for m in measured) * 1000:.1f}" if measured else "-",
           f"{rate:,.0f}"]
    contacts = sorted({m["reason"] for m in measured if not m["free"]})
    NOTES.extend(f"{label}: {c}" for c in contacts)
    return "| " + " | ".join(row) + " |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="seeds per query (4 queries a scene)")
    parser.add_argument("--time-limit", type=float, default=2.0, help="planning budget per query (s)")
    parser.add_argument("--skip-pyroboplan", action="store_true")
    args = parser.parse_args()
    print(f"| scene, planner | solved | solved within {args.time_limit:g} s (wall) | median time (s) | median length (rad) | free at 1 mm / 0.01 rad "
          "| median clearance (mm) | min clearance (mm) | collision checks / s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for scene_name in ("shelf", "pillar"):
        sc = scene(scene_name)
        robot = ikt.load_robot(sc.robot)
        sc.apply(robot)
        checker = ValidityChecker(robot)
        exact = ValidityChecker(robot, margin=0.0)
        jobs = queries(sc, robot, checker, args.runs)
        ours = run_ours(robot, checker, jobs, args.time_limit)
        print(summary(f"{scene_name} ({sc.robot}), ik_toolkit", robot, exact, ours, args.time_limit), flush=True)
        if not args.skip_pyroboplan:
            theirs = run_pyroboplan(sc.robot, robot, sc, jobs, args.time_limit)
            raw = [{**r, "path": r["raw"], "time": r["planning_time"]} for r in theirs]
            print(summary(f"{scene_name} ({sc.robot}), pyroboplan RRT-Connect", robot, exact, raw, args.time_limit), flush=True)
            print(summary(f"{scene_name} ({sc.robot}), pyroboplan + shortcut_path", robot, exact, theirs,
                          args.time_limit), flush=True)
    if NOTES:
        print("\nPaths in contact on the meshes (first contact at 1 mm / 0.01 rad):")
        print("\n".join(f"- {note}" for note in NOTES))


if __name__ == "__main__":
    main()
