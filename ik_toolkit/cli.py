"""The ``ik-toolkit`` command line."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ik-toolkit", description="Task-space control of robots on Pinocchio")
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="run a demo")
    demo.add_argument("name", choices=["reach"])
    demo.add_argument("--robot", default="panda")
    demo.add_argument("--targets", type=int, default=5)
    demo.add_argument("--record", default=None, help="write a meshcat HTML recording to this file")
    args = parser.parse_args(argv)
    if args.command == "demo":
        from . import demos

        demos.reach(args.robot, n_targets=args.targets, record=args.record)
    return 0


if __name__ == "__main__":
    sys.exit(main())
