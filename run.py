#!/usr/bin/env python3
"""Set up and run ik_toolkit on a fresh machine that has only Python 3 and pip.

    python3 run.py demo [NAME] [--record x.html]   a demo (default the headline one, reach)
    python3 run.py test [PYTEST ARGS]              the whole test suite
    python3 run.py bench [SCRIPT ...]              the benchmarks (installs Pink for the side-by-side runs)
    python3 run.py build                           recompile the compiled core in place, only what changed
    python3 run.py COMMAND ...                     any other `ik-toolkit` command: robots, ik, screenshot, --version

The environment is a virtualenv in ./.venv with the package installed in editable mode (creates it
on first use). Commands run in the directory run.py is called from, so relative paths (--record
x.html) are the caller's. To call `ik-toolkit` itself, activate the environment:
`source .venv/bin/activate` (Windows: `.venv\\Scripts\\activate`).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
PY = VENV / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
STAMP = VENV / ".ik_toolkit-installed"


def _digest(paths: list[Path]) -> str:
    return hashlib.sha256(b"".join(p.read_bytes() for p in paths)).hexdigest()[:16]


def ensure_env(extras: str) -> None:
    """Create .venv and install the package with `extras` unless already done for them, with
    this pyproject.toml (a changed one, e.g. a new dependency, installs again); where only the
    compiled core's sources changed (setup.py, src/core/), recompile what changed in place."""
    if not PY.exists():
        print(f"[run.py] creating {VENV}", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    project = _digest([ROOT / "pyproject.toml"])
    core = _digest([ROOT / "setup.py", *sorted((ROOT / "src" / "core").glob("*.[ch]pp"))])
    stamp = STAMP.read_text().split(";") if STAMP.exists() else []
    done = set(stamp[0].split(",")) if len(stamp) == 3 and stamp[1] == project else set()
    wanted = set(extras.split(","))
    if wanted <= done:
        if stamp[2] != core:
            build_core()
            STAMP.write_text(";".join([stamp[0], project, core]))
        return
    print(f"[run.py] installing ik_toolkit[{extras}] into {VENV}", flush=True)
    subprocess.check_call([str(PY), "-m", "pip", "install", "--quiet", "--upgrade", "pip"])
    subprocess.check_call([str(PY), "-m", "pip", "install", "--quiet", "-e", f"{ROOT}[{extras}]"])
    STAMP.write_text(";".join([",".join(sorted(done | wanted)), project, core]))


def build_core() -> int:
    """Recompile the compiled core in place, only the sources that changed (pip's builds start
    afresh every time); its build requirements are installed into .venv for it."""
    import tomllib

    print("[run.py] compiling the changed sources of the compiled core", flush=True)
    requires = tomllib.loads((ROOT / "pyproject.toml").read_text())["build-system"]["requires"]
    subprocess.check_call([str(PY), "-m", "pip", "install", "--quiet", *requires])
    return subprocess.call([str(PY), "setup.py", "-q", "build_ext", "--inplace"], cwd=ROOT)


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(__doc__)
        return 0 if argv else 2
    cmd, rest = argv[0], argv[1:]
    if cmd == "test":
        ensure_env("test")
        return subprocess.call([str(PY), "-m", "pytest", "-q", *rest], cwd=ROOT)
    if cmd == "build":  # for developers of src/core
        ensure_env("test")
        return build_core()
    if cmd == "bench":
        ensure_env("test,bench")
        return subprocess.call([str(PY), "-m", "ik_toolkit.cli", "bench", *rest])
    ensure_env("test")
    if cmd == "demo" and (not rest or rest[0].startswith("-")):
        rest = ["reach", *rest]  # the headline demo
    return subprocess.call([str(PY), "-m", "ik_toolkit.cli", cmd, *rest])


if __name__ == "__main__":
    try:
        sys.exit(main(sys.argv[1:]))
    except BrokenPipeError:  # `python3 run.py | head`: the reader went away
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        sys.exit(141)
