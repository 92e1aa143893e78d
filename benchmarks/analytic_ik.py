"""Closed-form IK (ik_toolkit.global_ik.analytic) side by side: EAIK called directly,
roboticstoolbox's ik_LM, TRAC-IK (pytracik) and the numeric descent, on the TRAC-IK protocol;
all_solutions per target; solve_many throughput; collision-checked solves of a Panda at a
table; which example-robot-data arms decompose.

    python benchmarks/analytic_ik.py [--samples 10000] [--repeats 3] [--robots ur5 panda] [--branches 2000]
                                     [--throughput 10000] [--collision 1000]
    python benchmarks/analytic_ik.py --catalog      # which robots get a closed form, and why not

Protocol (as benchmarks/global_ik.py): joint configurations uniform within the URDF limits,
target = FK pose of the end effector, every query from the mid-range configuration; success
= each Cartesian component within 1e-5 and the joints within the limits (re-checked here with
Robot.frame_pose), 5 ms timeout for the iterative solvers. Times: time.perf_counter around
each call, mean over the successful queries; for the closed forms also the CPU time of the
calling thread (time.thread_time), which leaves out the time a shared machine's scheduler
takes the core away (the wall-time means there carry stalls of milliseconds). The solvers
alternate within each repeat, so that they see the same load; quote the ratios.

"EAIK direct" is the least a caller of EAIK must do for one answer within the limits: its
C++ ``calculate_IK`` on the chain built by ik_toolkit (EAIK's URDF reader drops the tool
offset), the least-squares rows dropped, the 2π representatives nearest the seed within the
limits (AnalyticIK.into_limits), the nearest taken; on the Panda, the same per value of the
locked joint's sweep. No forward-kinematics check, no error report.

TRAC-IK (pytracik, extra ``bench``): ``TRAC_IK(base, tip, urdf, 5 ms, 1e-5, Speed)``; its URDF
reader returns wrong joint limits for the Panda (all 0 but one), so the URDF limits are set
with ``set_joint_limits``.
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

import numpy as np
import pinocchio as pin

import ik_toolkit as ikt
from ik_toolkit import catalog
from global_ik import ROBOTS, TIMEOUT, TOL, meets_protocol, protocol_robots, protocol_targets, run_ours, run_rtb, summary

BASES = {"ur5": "base_link", "panda": "panda_link0", "xarm7": "link_base"}


def run_analytic(robot, frame, mid, targets) -> dict:
    ok, times, cpu, values = [], [], [], []
    for i, target in enumerate(targets):
        c0, t0 = time.thread_time(), time.perf_counter()
        result = ikt.solve_ik(robot, {frame: target}, seed=mid, tol=TOL)
        times.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        good = result.success and meets_protocol(robot, result.q, frame, target)
        if result.success and not good:
            raise AssertionError(f"solve_ik claimed a success that fails the protocol check (target {i})")
        ok.append(good)
        values.append(result.iterations if result.method != "numeric" else 0)
    extra = f"closed form, {np.mean(values):.1f} values of the swept joint" if ikt.analytic_ik(robot, frame).swept is not None else "closed form"
    return cpu_time(summary("ik_toolkit solve_ik auto", ok, times, extra + cpu_note(ok, cpu)), ok, cpu)


def cpu_note(ok, cpu) -> str:
    c = np.array(cpu)[np.array(ok)] * 1e3
    return f"; CPU time (this thread, without the machine's scheduling stalls) mean {c.mean():.3f} ms, median {np.median(c):.3f} ms"


def cpu_time(row: dict, ok, cpu) -> dict:
    row["cpu_mean_ms"] = float(np.mean(np.array(cpu)[np.array(ok)]) * 1e3)
    return row


def eaik_direct(solver, target: np.ndarray, mid: np.ndarray):
    """The branch nearest `mid` within the limits from EAIK's C++ solver, None if there is none."""
    ref = solver.angles_of(mid)
    values = [(None, None)] if solver.swept is None else solver.sweep(float(ref[solver.swept]))
    for fixed, key in values:
        Q, ls = solver._raw(target, fixed, key)
        if not len(Q):
            continue
        A, inside = solver.into_limits(Q.reshape(-1, solver.n), ref)
        inside &= ~np.asarray(ls, dtype=bool)
        if inside.any():
            A = A[inside]
            return A[np.argmin(((A - ref) ** 2).sum(axis=1))]
    return None


def run_eaik(robot, frame, mid, targets) -> dict:
    solver = ikt.analytic_ik(robot, frame)
    ok, times, cpu = [], [], []
    for target in targets:
        H = target.homogeneous
        c0, t0 = time.thread_time(), time.perf_counter()
        angles = eaik_direct(solver, H, mid)
        times.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        ok.append(angles is not None and meets_protocol(robot, solver.configuration(angles, mid), frame, target))
    return cpu_time(summary("EAIK direct (C++)", ok, times, cpu_note(ok, cpu).lstrip("; ")), ok, cpu)


def run_tracik(name, robot, frame, mid, targets) -> dict | None:
    try:
        import pytracik
    except ImportError:
        print("  pytracik not installed (pip install ik_toolkit[bench]): skipped")
        return None
    urdf = (catalog.example_robot_data_dir() / ROBOTS[name][0]).read_text()
    solver = pytracik.TRAC_IK(BASES[name], frame, urdf, TIMEOUT, TOL, pytracik.SolveType.Speed)
    n = pytracik.get_num_joints(solver)
    lim = robot.limits
    pytracik.set_joint_limits(solver, list(lim.lower[:n]), list(lim.upper[:n]))  # its URDF reader gets the Panda's wrong
    q0 = mid[:n].copy()
    ok, times = [], []
    for target in targets:
        x = pin.Quaternion(target.rotation)
        p = target.translation
        t0 = time.perf_counter()
        out = pytracik.ik(solver, q0, p[0], p[1], p[2], x.x, x.y, x.z, x.w)  # [status, q...]
        times.append(time.perf_counter() - t0)
        q = mid.copy()
        q[:n] = out[1:]
        ok.append(out[0] >= 0 and meets_protocol(robot, q, frame, target))
    return summary("TRAC-IK (pytracik, C++)", ok, times)


def branches(n: int, numeric: int, seed: int = 5) -> None:
    """all_solutions per UR5 target: closed form, EAIK's raw call, the descents (a few targets)."""
    robot = ikt.load_robot("ur5")
    solver = ikt.analytic_ik(robot, "tool0")
    rng = np.random.default_rng(seed)
    targets = [robot.frame_pose(rng.uniform(-np.pi, np.pi, 6), "tool0") for _ in range(n)]
    print(f"\nall_solutions, {n} UR5 targets (uniform joints), reference = home")
    rows = {"analytic": [], "eaik": [], "numeric": []}
    cpu = {"analytic": [], "eaik": []}
    counts = {}
    for T in targets:
        H = T.homogeneous
        c0, t0 = time.thread_time(), time.perf_counter()
        found = ikt.all_solutions(robot, {"tool0": T})
        rows["analytic"].append(time.perf_counter() - t0)
        cpu["analytic"].append(time.thread_time() - c0)
        c0, t0 = time.thread_time(), time.perf_counter()
        raw = solver._solver.calculate_IK(H)
        rows["eaik"].append(time.perf_counter() - t0)
        cpu["eaik"].append(time.thread_time() - c0)
        assert len(found) == int((~np.asarray(raw.is_LS)).sum())
        counts[len(found)] = counts.get(len(found), 0) + 1
    agree = 0
    for T in targets[:numeric]:
        t0 = time.perf_counter()
        found = ikt.all_solutions(robot, {"tool0": T}, method="numeric")
        rows["numeric"].append(time.perf_counter() - t0)
        agree += len(found) == len(ikt.all_solutions(robot, {"tool0": T}))
    print(f"  branch counts {dict(sorted(counts.items()))} (equal to EAIK's own on every target)")
    for key, label in (("analytic", "ik_toolkit all_solutions (closed form)"), ("eaik", "EAIK calculate_IK alone"),
                       ("numeric", f"ik_toolkit all_solutions numeric ({numeric} targets)")):
        t = np.array(rows[key]) * 1e3
        if t.size:
            c = np.array(cpu.get(key, [])) * 1e3
            extra = f"   CPU median {np.median(c):.3f} ms, mean {c.mean():.3f} ms" if c.size else ""
            print(f"  {label:<44} median {np.median(t):8.3f} ms   mean {t.mean():8.3f} ms{extra}")
    print(f"  numeric branch counts equal to the closed form's on {agree}/{numeric} targets")
    ratio = np.median(rows["analytic"]) / np.median(rows["eaik"])
    print(f"  median-time ratio all_solutions / EAIK calculate_IK: {ratio:.1f}")


def throughput(n: int) -> None:
    """solve_many on the closed form against a loop of solve_ik; a reachability map."""
    robot = ikt.load_robot("ur5")
    mid, _, targets = protocol_targets(robot, "tool0", n, seed=99)
    jobs = [{"tool0": T} for T in targets]
    t_loop, t_many = [], []
    for _ in range(3):  # alternated; the fastest of each is quoted
        t0 = time.perf_counter()
        loop = [ikt.solve_ik(robot, job, seed=mid) for job in jobs]
        t_loop.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        many = ikt.solve_many(robot, jobs, seed=mid, progress=False)
        t_many.append(time.perf_counter() - t0)
    same = all(np.array_equal(a.q, b.q) for a, b in zip(loop, many))
    print(f"\nsolve_many, {n} UR5 TRAC-IK targets (fastest of 3): {n / min(t_many):.0f} targets/s "
          f"({n / min(t_loop):.0f} for a loop of solve_ik; identical: {same}; success {np.mean([r.success for r in many]):.4f})")
    positions = ikt.global_ik.grid([-1.0, -1.0, -0.2], [1.0, 1.0, 1.0], 0.15)
    t0 = time.perf_counter()
    reach = ikt.reachability_map(robot, "tool0", positions, orientations=20, progress=False)
    seconds = time.perf_counter() - t0
    print(f"reachability_map UR5 tool0: {reach.reachable.size} poses ({len(positions)} positions x 20 orientations) "
          f"in {seconds:.2f} s ({reach.reachable.size / seconds:.0f} poses/s), {100 * reach.fraction.mean():.1f} % reachable")


def collision_checked(n: int, seed: int = 4) -> None:
    """Panda with a table in front (a box from x = 0.35 m, top 0.45 m above the base): TCP
    targets 2-25 cm above it from configurations free of contact, seeds uniform within the
    limits; every answer checked on the original meshes (contact, and exact clearance > 0)."""
    import coal

    from ik_toolkit.collision.validity import ValidityChecker

    panda = ikt.load_robot("panda")
    panda.add_obstacle("table", coal.Box(0.8, 1.2, 0.1), pin.SE3(np.eye(3), np.array([0.75, 0.0, 0.4])))
    checker = ValidityChecker(panda, margin=0.0)
    frame = "panda_hand_tcp"
    rng = np.random.default_rng(seed)
    cases = []
    while len(cases) < n:
        q = panda.random_configuration(rng)
        T = panda.frame_pose(q, frame)
        if 0.47 < T.translation[2] < 0.7 and T.translation[0] > 0.4 and checker.is_valid_on_meshes(q):
            cases.append((T, panda.random_configuration(rng)))
    print(f"\ncollision-checked solve_ik, Panda in front of a table, {n} targets just above it, random seeds")
    for collision in (False, True):
        ok, times, touching, clearance = [], [], 0, np.inf
        for T, seed_q in cases:
            t0 = time.perf_counter()
            result = ikt.solve_ik(panda, {frame: T}, seed=seed_q, collision=collision)
            times.append(time.perf_counter() - t0)
            good = result.success and meets_protocol(panda, result.q, frame, T)
            ok.append(good)
            if good:
                contact = checker.mesh_collision(result.q) is not None
                touching += contact
                if not contact:
                    clearance = min(clearance, checker.mesh_clearance(result.q))
        summary(f"collision={collision}", ok, times,
                f"answers touching (original meshes): {touching}, smallest clearance of the others {1e3 * clearance:.2f} mm")


# example-robot-data arms: (label, URDF below robots/, frame, floating base)
CATALOG = [
    ("UR3", "ur_description/urdf/ur3_robot.urdf", "tool0", False),
    ("UR5", "ur_description/urdf/ur5_robot.urdf", "tool0", False),
    ("UR10", "ur_description/urdf/ur10_robot.urdf", "tool0", False),
    ("Panda", "panda_description/urdf/panda.urdf", "panda_hand_tcp", False),
    ("xArm7", "xarm_description/urdf/xarm7.urdf", "link_eef", False),
    ("Kinova Gen2 (j2s6s200)", "kinova_description/robots/kinova.urdf", "j2s6s200_end_effector", False),
    ("Unitree Z1", "z1_description/urdf/z1.urdf", "link06", False),
    ("SO-100", "so_arm_description/urdf/so100.urdf", "gripper", False),
    ("Baxter left arm", "baxter_description/urdf/baxter.urdf", "left_gripper", False),
    ("PR2 left arm", "pr2_description/urdf/pr2.urdf", "l_gripper_tool_frame", False),
    ("Tiago arm", "tiago_description/robots/tiago.urdf", "arm_tool_link", False),
    ("Talos left arm (fixed base)", "talos_data/robots/talos_left_arm.urdf", "gripper_left_base_link", False),
    ("Talos left arm (floating base)", "talos_data/robots/talos_reduced.urdf", "gripper_left_base_link", True),
    ("Double pendulum", "double_pendulum_description/urdf/double_pendulum.urdf", "link2", False),
]


def catalog_report() -> None:
    root = catalog.example_robot_data_dir()
    print("example-robot-data arms: closed form (EAIK family) or why not")
    for label, urdf, frame, floating in CATALOG:
        path = root / urdf
        if not path.is_file():
            print(f"  {label:<32} (no {urdf} in this example-robot-data)")
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            robot = ikt.Robot.from_urdf(path, floating_base=floating, name=label)
        if frame not in robot.frame_names:
            print(f"  {label:<32} (no frame {frame})")
            continue
        from ik_toolkit.global_ik.analytic import find

        entry = find(robot, frame)
        if isinstance(entry, str):
            print(f"  {label:<32} {frame:<24} none: {entry}")
        else:
            swept = "" if entry.swept is None else f", sweeping {robot.model.names[entry.joints[entry.swept]]}"
            print(f"  {label:<32} {frame:<24} {entry.family}{swept}")


def _median(rows: list[dict], key: str) -> float:
    return float(np.median([row[key] for row in rows]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=10000)
    parser.add_argument("--robots", nargs="+", default=["ur5", "panda"], choices=["ur5", "panda"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3, help="protocol runs per robot; medians are quoted")
    parser.add_argument("--branches", type=int, default=2000, help="UR5 targets for all_solutions (0: skip)")
    parser.add_argument("--numeric-branches", type=int, default=20, help="of which solved by the descents too")
    parser.add_argument("--throughput", type=int, default=10000, help="targets for solve_many (0: skip)")
    parser.add_argument("--collision", type=int, default=1000, help="Panda-and-table targets (0: skip)")
    parser.add_argument("--catalog", action="store_true", help="only list which robots get a closed form")
    args = parser.parse_args()
    if args.catalog:
        catalog_report()
        return
    print(f"TRAC-IK protocol: {args.samples} samples, tol {TOL}, timeout {TIMEOUT * 1e3:.0f} ms for the iterative "
          f"solvers, load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    for name, robot, frame, mid, targets in protocol_robots(args.robots, args.samples, args.seed):
        print(f"{name} ({frame}): {ikt.analytic_ik(robot, frame)}")
        runs = {"auto": [], "eaik": [], "rtb": [], "tracik": [], "numeric": []}
        for _ in range(args.repeats):
            runs["auto"].append(run_analytic(robot, frame, mid, targets))
            runs["eaik"].append(run_eaik(robot, frame, mid, targets))
            for key, row in (("rtb", run_rtb(name, robot, frame, mid, targets)),
                             ("tracik", run_tracik(name, robot, frame, mid, targets)),
                             ("numeric", run_ours(robot, frame, mid, targets, method="numeric"))):
                if row is not None:
                    runs[key].append(row)
        print(f"  medians of {args.repeats} runs (success %, mean ms, ratio of mean times to ik_toolkit auto):")
        base = [row["mean_ms"] for row in runs["auto"]]
        for key, label in (("auto", "ik_toolkit solve_ik auto"), ("eaik", "EAIK direct"), ("rtb", "roboticstoolbox ik_LM"),
                           ("tracik", "TRAC-IK"), ("numeric", "ik_toolkit solve_ik numeric")):
            if runs[key]:
                ratio = np.median([row["mean_ms"] / b for row, b in zip(runs[key], base)])
                cpu = f"   CPU mean {_median(runs[key], 'cpu_mean_ms'):.3f} ms" if "cpu_mean_ms" in runs[key][0] else ""
                print(f"    {label:<28} {100 * _median(runs[key], 'success'):7.2f} %   {_median(runs[key], 'mean_ms'):7.3f} ms"
                      f"   x{ratio:6.2f}{cpu}")
    if args.branches:
        branches(args.branches, args.numeric_branches)
    if args.throughput:
        throughput(args.throughput)
    if args.collision:
        collision_checked(args.collision)


if __name__ == "__main__":
    main()
