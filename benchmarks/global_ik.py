"""docs/benchmarks.md §3: global IK on the TRAC-IK protocol, side by side with roboticstoolbox's ik_LM,
and solve_many throughput against the number of workers: the numeric descent
(``method="numeric"``; the closed forms are in benchmarks/analytic_ik.py).

    python benchmarks/global_ik.py [--samples 10000] [--repeats 3] [--robots ur5 panda xarm7] [--throughput 2000]
                                   [--paths compiled python] [--load]

Protocol: joint configurations uniform within the URDF limits, target = FK pose of the
end effector; every query from the mid-range configuration, no warm start; success =
each Cartesian component (x, y, z and the error rotation vector log3(R R_tᵀ), world
axes) within 1e-5 and all joints within the limits, within a 5 ms timeout. Success is
re-checked here with Robot.frame_pose, independently of the solver's own report.
Times: time.perf_counter around each call; mean (the protocol's figure) and median over
the successful queries.

roboticstoolbox-python (extra ``bench``) runs ``ETS.ik_LM`` (C++ Levenberg-Marquardt:
30 iterations x up to 100 restarts, tol 1e-12 on ½eᵀe, joint limits on) on the same
URDF and the same targets; it is skipped when not installed.

Both paths of the descent run side by side (``--paths``): ``compiled`` (the descents in the
compiled core, global_ik/compiled.py) and ``python`` (IKT_PURE_PYTHON=1, the reference); the
ratios of their mean times to ik_LM's are measured in the same run. ``--load`` starts a second,
CPU-bound process for the protocol runs (the issue's "also under load" condition).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import sys
import time
import warnings

import numpy as np
import pinocchio as pin

import ik_toolkit as ikt
from ik_toolkit import catalog

TOL, TIMEOUT = 1e-5, 0.005
ROBOTS = {  # name -> (URDF below example-robot-data's robots/, end-effector frame)
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "tool0"),
    "panda": ("panda_description/urdf/panda.urdf", "panda_hand_tcp"),
    "xarm7": ("xarm_description/urdf/xarm7.urdf", "link_eef"),
}


def load(name: str):
    return ikt.load_robot(name) if name in ("ur5", "panda") else ikt.Robot.from_urdf(
        catalog.example_robot_data_dir() / ROBOTS[name][0], name=name)


def protocol_targets(robot, frame: str, n: int, seed: int) -> tuple[np.ndarray, list[np.ndarray], list[pin.SE3]]:
    """(mid-range start, sampled configurations, their FK poses)."""
    lim = robot.limits
    mid = robot.neutral()
    mid[lim.q_index] = 0.5 * (lim.lower + lim.upper)
    rng = np.random.default_rng(seed)
    samples = []
    for _ in range(n):
        q = mid.copy()
        q[lim.q_index] = rng.uniform(lim.lower, lim.upper)
        samples.append(q)
    return mid, samples, [robot.frame_pose(q, frame) for q in samples]


def protocol_robots(names, samples: int, seed: int):
    """(name, robot, frame, mid-range start, targets) of each robot of `names`, as the protocol runs need."""
    for name in names:
        robot = load(name)
        frame = ROBOTS[name][1]
        mid, _, targets = protocol_targets(robot, frame, samples, seed)
        yield name, robot, frame, mid, targets


def meets_protocol(robot, q: np.ndarray, frame: str, target: pin.SE3) -> bool:
    M = robot.frame_pose(q, frame)
    err = np.concatenate((M.translation - target.translation, pin.log3(M.rotation @ target.rotation.T)))
    lim = robot.limits
    x = q[lim.q_index]
    return bool(np.max(np.abs(err)) <= TOL and np.all(x >= lim.lower) and np.all(x <= lim.upper))


def summary(label: str, ok: list[bool], times: list[float], extra: str = "") -> dict:
    ok_arr, t = np.array(ok), np.array(times)
    ts = t[ok_arr] * 1e3
    row = {"label": label, "n": len(ok), "success": float(ok_arr.mean()),
           "mean_ms": float(ts.mean()) if ts.size else np.nan, "median_ms": float(np.median(ts)) if ts.size else np.nan,
           "p95_ms": float(np.percentile(ts, 95)) if ts.size else np.nan}
    print(f"  {label:<26} success {100 * row['success']:7.2f} %   mean {row['mean_ms']:.3f} ms   "
          f"median {row['median_ms']:.3f} ms   p95 {row['p95_ms']:.3f} ms  {extra}", flush=True)
    return row


@contextlib.contextmanager
def on_path(path: str):
    """Global IK on the compiled core ("compiled") or on the pure-Python reference ("python")."""
    before = os.environ.get("IKT_PURE_PYTHON")
    os.environ["IKT_PURE_PYTHON"] = "1" if path == "python" else "0"
    try:
        yield
    finally:
        if before is None:
            del os.environ["IKT_PURE_PYTHON"]
        else:
            os.environ["IKT_PURE_PYTHON"] = before


@contextlib.contextmanager
def cpu_load(enabled: bool):
    """A second process spinning on a core while the block runs (--load)."""
    if not enabled:
        yield
        return
    spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        yield
    finally:
        spinner.kill()
        spinner.wait()


def run_ours(robot, frame, mid, targets, method: str = "numeric", path: str = "compiled") -> dict:
    ok, times, iters, restarts = [], [], [], []
    for i, target in enumerate(targets):
        t0 = time.perf_counter()
        result = ikt.solve_ik(robot, {frame: target}, seed=mid, timeout=TIMEOUT, tol=TOL, rng=i, method=method)
        times.append(time.perf_counter() - t0)
        good = result.success and meets_protocol(robot, result.q, frame, target)
        if result.success and not good:
            raise AssertionError(f"solve_ik claimed a success that fails the protocol check (target {i})")
        ok.append(good)
        iters.append(result.iterations)
        restarts.append(result.restarts)
    good = np.array(ok)
    it, rs = np.array(iters), np.array(restarts)
    failed = f", failures ran {it[~good].mean():.0f} iterations" if (~good).any() else ""
    return summary(f"ik_toolkit {method}, {path}", ok, times,
                   f"iterations mean {it[good].mean():.1f}, restarts mean {rs[good].mean():.2f}{failed}")


def iteration_curve(robot, frame, mid, targets, budgets=(50, 100, 150, 200, 300, 400)) -> None:
    """Success within a number of iterations: the machine-independent side of the 5 ms figure."""
    needed = np.full(len(targets), np.inf)
    for i, target in enumerate(targets):
        result = ikt.solve_ik(robot, {frame: target}, seed=mid, timeout=None, tol=TOL, max_iterations=max(budgets), rng=i,
                              method="numeric")
        if result.success:
            needed[i] = result.iterations
    print("  solved within N iterations (no timeout): " + ", ".join(f"{b}: {100 * np.mean(needed <= b):.2f} %" for b in budgets),
          flush=True)


def run_rtb(name, robot, frame, mid, targets) -> dict | None:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import roboticstoolbox as rtb
            import xacrodoc.packages
    except ImportError:
        print("  roboticstoolbox-python not installed (pip install ik_toolkit[bench]): skipped")
        return None
    root = catalog.example_robot_data_dir()
    xacrodoc.packages.update_package_cache({"example-robot-data": str(root.parent)})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ets = rtb.Robot.URDF(str(root / ROBOTS[name][0]), gripper=frame).ets(end=frame)
    lim = robot.limits
    assert np.allclose(ets.qlim, [lim.lower[: ets.n], lim.upper[: ets.n]]), "URDF limits differ between libraries"
    q0 = mid[: ets.n]
    ok, times = [], []
    for target in targets:
        T = target.homogeneous
        t0 = time.perf_counter()
        sol = ets.ik_LM(T, q0=q0, ilimit=30, slimit=100, tol=1e-12, joint_limits=True)
        times.append(time.perf_counter() - t0)
        q = mid.copy()
        q[: ets.n] = sol.q
        ok.append(bool(sol.success) and meets_protocol(robot, q, frame, target))
    return summary("roboticstoolbox ik_LM (C++)", ok, times)


def _import_toolkit() -> None:
    import ik_toolkit.global_ik  # noqa: F401


def throughput(n: int, max_workers: int) -> None:
    """solve_many on n UR5 targets: serial, local processes, and a local Dask cluster."""
    robot = load("ur5")
    mid, _, targets = protocol_targets(robot, "tool0", n, seed=99)
    jobs = [{"tool0": T} for T in targets]
    print(f"\nsolve_many throughput: {n} UR5 targets, mid-range seed, 500-iteration budget per solve")
    reference = None
    rows = []
    for workers in range(1, max_workers + 1):
        t0 = time.perf_counter()
        results = ikt.solve_many(robot, jobs, seed=mid, workers=workers, progress=False, method="numeric")
        rows.append((f"processes, {workers} worker(s)", time.perf_counter() - t0, results))
    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError:
        print("  distributed not installed (pip install ik_toolkit[distributed]): Dask skipped")
    else:
        # The worker's statistical profiler samples Python stacks every 10 ms: it slows
        # pure-Python work like this by a third, so it is off here.
        dask.config.set({"distributed.worker.profile.enabled": False})
        for workers in range(1, max_workers + 1):
            with LocalCluster(n_workers=workers, threads_per_worker=1, dashboard_address=None) as cluster, Client(cluster) as client:
                client.run(_import_toolkit)  # a long-lived cluster has the package imported
                t0 = time.perf_counter()
                results = ikt.solve_many(robot, jobs, seed=mid, client=client, progress=False, method="numeric")
                rows.append((f"Dask LocalCluster, {workers} worker(s)", time.perf_counter() - t0, results))
    base = rows[0][1]
    for label, seconds, results in rows:
        reference = reference or results
        same = all(np.array_equal(a.q, b.q) for a, b in zip(reference, results))
        print(f"  {label:<34} {n / seconds:8.0f} targets/s   speed-up {base / seconds:4.2f}   "
              f"success {np.mean([r.success for r in results]):.4f}   identical to serial: {same}", flush=True)


def _median(rows: list[dict], key: str) -> float:
    return float(np.median([row[key] for row in rows]))


def protocol_runs(name, robot, frame, mid, targets, args) -> None:
    """The protocol on each path and on ik_LM, interleaved (each repeat runs all of them in turn, so
    they see the same load); medians of the runs and the ratios of mean times to ik_LM's."""
    print(f"{name} ({frame}, {len(robot.limits.q_index)} bounded joints)")
    runs = {path: [] for path in args.paths}
    runs["rtb"] = []
    for _ in range(args.repeats):
        for path in args.paths:
            with on_path(path):
                runs[path].append(run_ours(robot, frame, mid, targets, path=path))
        theirs = run_rtb(name, robot, frame, mid, targets)
        if theirs is not None:
            runs["rtb"].append(theirs)
    for key in [*args.paths, "rtb"]:
        if runs[key]:
            label = "roboticstoolbox ik_LM" if key == "rtb" else f"ik_toolkit {key}"
            print(f"  median of {len(runs[key])} runs, {label:<22}: success {100 * _median(runs[key], 'success'):.2f} % "
                  f"(min {100 * min(r['success'] for r in runs[key]):.2f} %), mean {_median(runs[key], 'mean_ms'):.3f} ms, "
                  f"median {_median(runs[key], 'median_ms'):.3f} ms")
    if runs["rtb"]:
        for path in args.paths:
            ratios = [a["mean_ms"] / b["mean_ms"] for a, b in zip(runs[path], runs["rtb"])]
            print(f"  mean-time ratio ik_toolkit {path} / ik_LM: median {np.median(ratios):.2f} "
                  f"(runs {', '.join(f'{x:.2f}' for x in ratios)})", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=10000)
    parser.add_argument("--robots", nargs="+", default=["ur5", "panda", "xarm7"], choices=list(ROBOTS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--throughput", type=int, default=2000, help="targets for the solve_many figure (0: skip)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--repeats", type=int, default=3, help="protocol runs per robot; medians are quoted")
    parser.add_argument("--paths", nargs="+", default=["compiled", "python"], choices=["compiled", "python"],
                        help="the descent's paths to run side by side")
    parser.add_argument("--load", action="store_true", help="run a second CPU-bound process during the protocol runs")
    parser.add_argument("--no-curve", action="store_true", help="skip the iterations curve")
    args = parser.parse_args()
    from ik_toolkit.solvers import compiled

    if "compiled" in args.paths and compiled.core() is None:
        print("  the compiled core is not built: the compiled path is skipped")
        args.paths = [p for p in args.paths if p != "compiled"]
    with cpu_load(args.load):
        print(f"TRAC-IK protocol: {args.samples} samples, tol {TOL}, timeout {TIMEOUT * 1e3:.0f} ms, "
              f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"
              f"{', a second CPU-bound process running' if args.load else ''}")
        for name, robot, frame, mid, targets in protocol_robots(args.robots, args.samples, args.seed):
            protocol_runs(name, robot, frame, mid, targets, args)
    if not args.no_curve:
        for name, robot, frame, mid, targets in protocol_robots(args.robots, args.samples, args.seed):
            print(f"{name}:", end="")
            with on_path(args.paths[0]):
                iteration_curve(robot, frame, mid, targets)
    if args.throughput:
        throughput(args.throughput, args.workers)


if __name__ == "__main__":
    main()
