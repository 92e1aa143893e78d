"""The ``ik-toolkit`` command line.

    ik-toolkit robots [NAME]                       the catalog; with NAME, all frames of that robot
    ik-toolkit demo NAME [--record out.html]       run a demo (reach, circle, whole_body)
    ik-toolkit bench [SCRIPT ...] [--list]         run benchmarks/*.py (from a repository checkout)
    ik-toolkit ik ROBOT FRAME x y z [qx qy qz qw]  solve a position (or pose) and print q
    ik-toolkit screenshot REC.html OUT.png         render a recording in headless Chromium
    ik-toolkit --version

Frames can be named by their catalog role (``tool``) too. Wrong names (robots, frames, demos, scripts) are reported with the closest known ones.
"""

from __future__ import annotations

import argparse
import ast
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

from .errors import IKToolkitError, InvalidSettingError, unknown_name

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


def _robots(args, out) -> int:
    from . import catalog
    from .robot import load_robot

    if args.name:
        robot = load_robot(args.name)
        roles = {frame: role for role, frame in robot.end_effectors.items()}
        out(f"{robot.name}: {len(robot.frame_names)} frames (nq = {robot.nq}, nv = {robot.nv})")
        for name in robot.frame_names:
            frame = robot.model.frames[robot.frame_id(name)]
            role = f"  <- {roles[name]}" if name in roles else ""
            out(f"  {name:<40} {str(frame.type).rsplit('.', 1)[-1].lower():<12} joint {robot.model.names[frame.parentJoint]}{role}")
        return 0
    out(f"{'robot':<8} {'nq':>3} {'nv':>3}  description / end-effector frames")
    for name in catalog.catalog_names():
        robot = load_robot(name)
        out(f"{name:<8} {robot.nq:>3} {robot.nv:>3}  {catalog.get_spec(name).description}")
        for role, frame in robot.end_effectors.items():
            out(f"{'':<18}{role}: {frame}")
    out("all frames of one robot: ik-toolkit robots NAME")
    return 0


def _demo(args, out) -> int:
    from . import demos

    demo = demos.get_demo(args.name)
    options = {"record": args.record, "out": out}
    if args.robot is not None:
        if args.name == "whole_body":
            raise InvalidSettingError("the whole_body demo is Talos only; drop --robot")
        options["robot_name"] = args.robot
    if args.targets is not None:
        if args.name == "circle":
            raise InvalidSettingError("the circle demo has no targets; drop --targets")
        options["n_targets"] = args.targets
    demo(**options)
    return 0


def _bench(args, out) -> int:
    if not BENCHMARKS.is_dir():
        out("the benchmarks are scripts of the repository (benchmarks/*.py), not part of the installed package: "
            "clone the repository and run `python3 run.py bench` there", file=sys.stderr)
        return 2
    scripts = {p.stem: p for p in sorted(BENCHMARKS.glob("*.py")) if not p.name.startswith("_")}
    if args.list:
        for name, path in scripts.items():
            doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
            out(f"{name:<16} {doc.strip().splitlines()[0] if doc.strip() else ''}")
        return 0
    # Leading words name scripts; everything from the first option on goes to each script.
    names, extra = [], list(args.rest)
    while extra and not extra[0].startswith("-"):
        names.append(extra.pop(0))
    for name in names:
        if name not in scripts:
            raise unknown_name("benchmark", name, list(scripts))
    code = 0
    for name in names or list(scripts):
        out(f"== benchmarks/{name}.py {' '.join(extra)}".rstrip(), flush=True)
        code = max(code, subprocess.call([sys.executable, str(scripts[name]), *extra], cwd=BENCHMARKS.parent))
    return code


def _ik(args, out) -> int:
    import pinocchio as pin

    from .global_ik import solve_ik
    from .robot import load_robot

    if len(args.values) not in (3, 7):
        raise InvalidSettingError(f"ik takes x y z (position) or x y z qx qy qz qw (pose), got {len(args.values)} numbers")
    robot = load_robot(args.robot)
    robot.frame_id(args.frame)  # an unknown frame is reported before solving
    values = np.array(args.values, dtype=float)
    if not np.isfinite(values).all():
        raise InvalidSettingError("the target contains NaN or inf")
    if len(values) == 7:
        quat = values[3:]
        norm = float(np.linalg.norm(quat))
        if norm < 1e-9:
            raise InvalidSettingError("the quaternion qx qy qz qw is zero")
        if abs(norm - 1.0) > 1e-3:  # a typed-in unit quaternion (4 decimals) is off by less
            raise InvalidSettingError(f"the quaternion qx qy qz qw must have norm 1, got {norm:.6g}")
        target = pin.SE3(pin.Quaternion(quat[3], *quat[:3]).normalized().toRotationMatrix(), values[:3])
        what = f"pose p = ({', '.join(f'{x:g}' for x in values[:3])}) m, q = ({', '.join(f'{x:g}' for x in quat)})"
    else:
        target = values
        what = f"position ({', '.join(f'{x:g}' for x in values)}) m"
    result = solve_ik(robot, {args.frame: target}, timeout=args.timeout)
    (err,) = result.errors.values()
    status = "reached" if result.success else "NOT reached (closest configuration found)"
    out(f"{robot.name}: frame '{args.frame}' to {what}: {status}")
    detail = f"position error {err['position']:.2e} m"
    if "orientation" in err:
        detail += f", orientation error {err['orientation']:.2e} rad"
    out(f"{detail}; {result.iterations} iterations, {result.restarts} restarts, {result.time * 1e3:.1f} ms")
    out("q = [" + ", ".join(f"{x:.6f}" for x in result.q) + "]")
    for j in range(1, robot.model.njoints):
        joint = robot.model.joints[j]
        coords = result.q[joint.idx_q:joint.idx_q + joint.nq]
        out(f"  {robot.model.names[j]:<32} " + " ".join(f"{x: .6f}" for x in coords))
    return 0 if result.success else 1


def _screenshot(args, out) -> int:
    from .viz import browser

    try:
        width, height = (int(x) for x in args.size.lower().split("x"))
    except ValueError:
        raise InvalidSettingError(f"--size must be WIDTHxHEIGHT in pixels, e.g. 1200x800, got '{args.size}'") from None
    if not Path(args.recording).is_file():
        raise FileNotFoundError(f"no recording at {args.recording}")
    try:
        png = browser.screenshot(args.recording, args.png, t=args.time, width=width, height=height)
    except browser.BrowserMissing as exc:
        out(f"ik-toolkit screenshot: error: {exc}", file=sys.stderr)
        return 2
    out(f"screenshot written to {png}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ik-toolkit", description="Task-space control of robots on Pinocchio")
    parser.add_argument("--version", action="version", version=f"ik-toolkit {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    robots = sub.add_parser("robots", help="list the robot catalog, or all frames of one robot")
    robots.add_argument("name", nargs="?", help="a catalog robot: list all its frames")
    demo = sub.add_parser("demo", help="run a demo (the README's headline demo is 'reach')")
    demo.add_argument("name", help="reach, circle or whole_body")
    demo.add_argument("--robot", default=None, help="catalog robot (reach, circle; default panda)")
    demo.add_argument("--targets", type=int, default=None, help="number of targets (reach, whole_body)")
    demo.add_argument("--record", default=None, metavar="FILE.html", help="write a self-contained meshcat recording")
    bench = sub.add_parser("bench", help="run the benchmarks (benchmarks/*.py of a repository checkout)")
    bench.add_argument("--list", action="store_true", help="list the benchmark scripts")
    bench.add_argument("rest", nargs=argparse.REMAINDER, metavar="SCRIPT ... [OPTIONS]",
                       help="scripts to run (default all); options after them go to each script")
    ik = sub.add_parser("ik", help="solve IK for one frame and print q")
    ik.add_argument("robot")
    ik.add_argument("frame")
    ik.add_argument("values", nargs="+", type=float, metavar="x y z [qx qy qz qw]",
                    help="target position (m), optionally with the orientation as a unit quaternion")
    ik.add_argument("--timeout", type=float, default=1.0, help="time budget (s, default 1)")
    # argparse (before Python 3.13) takes "-2e-3" for an option: let every "-digit" be a number, as 3.13 does
    ik._negative_number_matcher = re.compile(r"^-\.?\d")
    shot = sub.add_parser("screenshot", help="render a recording to PNG in headless Chromium")
    shot.add_argument("recording")
    shot.add_argument("png")
    shot.add_argument("--time", type=float, default=0.0, help="animation time to show (s)")
    shot.add_argument("--size", default="1200x800", help="window size WIDTHxHEIGHT (px)")
    return parser


def _version() -> str:
    """The installed distribution's version."""
    from importlib import metadata

    try:
        return metadata.version("ik_toolkit")
    except metadata.PackageNotFoundError:  # imported from a checkout that was never installed
        return "(not installed)"


COMMANDS = {"robots": _robots, "demo": _demo, "bench": _bench, "ik": _ik, "screenshot": _screenshot}


def main(argv: list[str] | None = None, out=None) -> int:
    """Run the command line; returns the exit status (2 for bad input, with a message on stderr)."""
    def say(*parts, file=None, **kwargs):
        if out is not None:
            out(*parts)
        else:
            print(*parts, file=file or sys.stdout, **kwargs)

    args = build_parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args, say)
    except (IKToolkitError, FileNotFoundError) as exc:
        print(f"ik-toolkit {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # The reader went away (`ik-toolkit robots panda | head`): stop quietly, and point stdout at
        # /dev/null so that the interpreter's final flush does not raise again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, as a shell reports it


if __name__ == "__main__":
    sys.exit(main())
