#!/usr/bin/env python3
"""Set up and run ik_toolkit on a fresh machine that has only Python 3 and pip.

    python3 run.py demo     # headline demo (creates .venv on first use)
    python3 run.py test     # the whole test suite (creates .venv on first use)
    python3 run.py bench    # the benchmarks (installs Pink for the side-by-side runs)

The environment is a virtualenv in ./.venv with the package installed in editable mode.
"""

from __future__ import annotations

import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
PY = VENV / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
STAMP = VENV / ".ik_toolkit-installed"


def ensure_env(extras: str) -> None:
    """Create .venv and install the package with `extras` unless already done for them."""
    if not PY.exists():
        print(f"[run.py] creating {VENV}", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    done = set(STAMP.read_text().split(",")) if STAMP.exists() else set()
    wanted = set(extras.split(","))
    if wanted <= done:
        return
    print(f"[run.py] installing ik_toolkit[{extras}] into {VENV}", flush=True)
    subprocess.check_call([str(PY), "-m", "pip", "install", "--quiet", "--upgrade", "pip"])
    subprocess.check_call([str(PY), "-m", "pip", "install", "--quiet", "-e", f"{ROOT}[{extras}]"])
    STAMP.write_text(",".join(sorted(done | wanted)))


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in ("demo", "test", "bench"):
        print(__doc__)
        return 2
    cmd, rest = argv[0], argv[1:]
    if cmd == "demo":
        ensure_env("test")
        return subprocess.call([str(PY), "-m", "ik_toolkit.cli", "demo", "reach", *rest], cwd=ROOT)
    if cmd == "test":
        ensure_env("test")
        return subprocess.call([str(PY), "-m", "pytest", "-q", *rest], cwd=ROOT)
    ensure_env("test,bench")
    return subprocess.call([str(PY), "-m", "ik_toolkit.cli", "bench", *rest], cwd=ROOT)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
