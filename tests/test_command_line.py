"""run.py forwards to the CLI from where it is called; --version; pipes; screenshot sizes; role names."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ik_toolkit as ikt
from ik_toolkit.cli import main
from ik_toolkit.errors import UnknownNameError

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = Path(sys.executable).parent / "ik-toolkit"


def run_py(*argv, cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "run.py"), *argv], cwd=cwd, capture_output=True, text=True, timeout=300)


def test_run_py_forwards_any_cli_command(tmp_path):
    done = run_py("--version", cwd=tmp_path)
    assert done.returncode == 0 and done.stdout.strip() == f"ik-toolkit {ikt.__version__}"
    done = run_py("robots", "ur5", cwd=tmp_path)
    assert done.returncode == 0 and "tool0" in done.stdout and "<- tool" in done.stdout
    done = run_py("ik", "ur5", "tol0", "0.3", "0.2", "0.4", cwd=tmp_path)
    assert done.returncode == 2 and "closest: tool0" in done.stderr


def test_run_py_demo_records_where_it_is_called(tmp_path):
    before = set(ROOT.glob("*.html"))
    done = run_py("demo", "--targets", "1", "--record", "x.html", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "x.html").stat().st_size > 1e6
    assert set(ROOT.glob("*.html")) == before


def test_version(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0 and capsys.readouterr().out.strip() == f"ik-toolkit {ikt.__version__}"


def test_no_traceback_when_the_reader_of_a_pipe_goes_away():
    done = subprocess.run(f"'{SCRIPT}' robots talos | head -n 1", shell=True, capture_output=True, text=True, timeout=120)
    assert done.stdout.startswith("talos: 121 frames")
    assert "Traceback" not in done.stderr and "BrokenPipe" not in done.stderr


def test_catalog_roles_are_frame_names(panda, capsys):
    assert panda.frame_id("tool") == panda.frame_id("panda_hand_tcp")
    assert ikt.FrameTask("tool").bind(panda)._fid == panda.frame_id("panda_hand_tcp")
    with pytest.raises(UnknownNameError, match=r"closest: tool \(= panda_hand_tcp\)"):
        panda.frame_id("tol")
    T = panda.frame_pose(panda.home, "panda_hand_tcp")
    lines = []
    assert main(["ik", "panda", "tool", *(f"{x:.6f}" for x in T.translation)], out=lambda *p, **_: lines.append(" ".join(map(str, p)))) == 0
    q = np.array([float(x) for x in next(l for l in lines if l.startswith("q = ["))[5:-1].split(",")])
    assert np.linalg.norm(panda.frame_pose(q, "panda_hand_tcp").translation - T.translation) < 1e-4


def test_screenshot_has_the_size_asked_for(tmp_path, ur5):
    if os.environ.get("IKT_SKIP_BROWSER") == "1":
        pytest.skip("IKT_SKIP_BROWSER=1: browser test skipped on request")
    from PIL import Image

    recording = tmp_path / "r.html"
    ikt.Viewer(ur5).record(np.array([ur5.home, ur5.home]), str(recording), dt=0.1)
    for size in ((640, 400), (333, 517)):
        png = tmp_path / f"{size[0]}x{size[1]}.png"
        assert main(["screenshot", str(recording), str(png), "--size", f"{size[0]}x{size[1]}"], out=lambda *_, **__: None) == 0
        assert Image.open(png).size == size


def test_ik_takes_negative_numbers_in_any_notation():
    lines = []
    code = main(["ik", "ur5", "tool0", "-2e-1", "-.3", "0.4"], out=lambda *p, **_: lines.append(" ".join(map(str, p))))
    assert code == 0 and "position (-0.2, -0.3, 0.4) m: reached" in lines[0]
