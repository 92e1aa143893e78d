"""The ``ik-toolkit`` command line: its outputs, exit codes and messages for wrong names."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import ik_toolkit as ikt
from ik_toolkit import catalog
from ik_toolkit.cli import main
from ik_toolkit.viz.recording import decode_scene, scene_payload


def run(*argv) -> tuple[int, str]:
    lines: list[str] = []
    code = main(list(argv), out=lambda *parts, **_: lines.append(" ".join(map(str, parts))))
    return code, "\n".join(lines)


def parse_q(text: str) -> np.ndarray:
    (line,) = [l for l in text.splitlines() if l.startswith("q = [")]
    return np.array([float(x) for x in line[5:-1].split(",")])


def test_console_script_is_installed():
    script = Path(sys.executable).parent / "ik-toolkit"
    done = subprocess.run([str(script), "robots"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert all(re.search(rf"^{name}\s", done.stdout, re.M) for name in catalog.catalog_names())


def test_robots_lists_the_catalog_and_its_frames():
    code, text = run("robots")
    assert code == 0
    for name in catalog.catalog_names():
        robot = ikt.load_robot(name)
        assert re.search(rf"^{name}\s+{robot.nq}\s+{robot.nv}\s", text, re.M)
        for role, frame in robot.end_effectors.items():
            assert f"{role}: {frame}" in text
    code, text = run("robots", "ur5")
    ur5 = ikt.load_robot("ur5")
    rows = [l.split()[0] for l in text.splitlines()[1:]]
    assert code == 0 and rows == ur5.frame_names
    assert re.search(r"^\s+tool0\s.*<- tool$", text, re.M)


def test_wrong_names_get_suggestions(capsys):
    assert run("robots", "pnda")[0] == 2
    assert "unknown robot 'pnda'; closest: panda" in capsys.readouterr().err
    assert run("ik", "ur5", "tol0", "0.3", "0.2", "0.4")[0] == 2
    assert "unknown frame of robot 'ur5' 'tol0'; closest: tool0" in capsys.readouterr().err
    assert run("demo", "rech")[0] == 2
    assert "unknown demo 'rech'; closest: reach" in capsys.readouterr().err
    assert run("bench", "dif_ik")[0] == 2
    assert "unknown benchmark 'dif_ik'; closest: diff_ik" in capsys.readouterr().err
    assert run("ik", "ur5", "tool0", "0.3", "0.2")[0] == 2
    assert "x y z (position) or x y z qx qy qz qw (pose), got 2 numbers" in capsys.readouterr().err
    assert run("ik", "ur5", "tool0", "0.3", "0.2", "0.4", "0", "0", "0", "0")[0] == 2
    assert "quaternion qx qy qz qw is zero" in capsys.readouterr().err


def test_ik_prints_a_configuration_that_reaches_the_pose():
    panda = ikt.load_robot("panda")
    q_true = panda.random_configuration(np.random.default_rng(7), margin=0.1)
    T = panda.frame_pose(q_true, "panda_hand_tcp")
    x, y, z, w = pin.Quaternion(T.rotation).coeffs()
    code, text = run("ik", "panda", "panda_hand_tcp", *map(str, [*T.translation, x, y, z, w]))
    assert code == 0 and ": reached" in text
    q = parse_q(text)
    M = panda.frame_pose(q, "panda_hand_tcp")
    assert np.linalg.norm(M.translation - T.translation) < 1e-4  # printed to 6 decimals
    assert np.linalg.norm(pin.log3(M.rotation.T @ T.rotation)) < 1e-4
    assert panda.within_limits(q, 1e-6)
    # one row per joint with its coordinates
    assert re.findall(r"^  (\w+)\s+-?\d", text, re.M) == list(panda.model.names[1:])


def test_ik_position_only_and_unreachable():
    code, text = run("ik", "ur5", "tool0", "0.3", "0.2", "0.4")
    ur5 = ikt.load_robot("ur5")
    assert code == 0
    assert np.allclose(ur5.frame_pose(parse_q(text), "tool0").translation, [0.3, 0.2, 0.4], atol=1e-5)
    code, text = run("ik", "ur5", "tool0", "3", "0", "0", "--timeout", "0.05")
    assert code == 1 and "NOT reached" in text
    err = float(re.search(r"position error ([0-9.e+-]+) m", text).group(1))
    assert err > 1.5  # the UR5 reaches ~0.95 m: 3 m is ~2 m too far


def test_demo_reach_records_every_frame(tmp_path):
    path = tmp_path / "reach.html"
    code, text = run("demo", "reach", "--targets", "2", "--record", str(path))
    assert code == 0 and f"recording written to {path}" in text
    rows = [l.split() for l in text.splitlines() if re.match(r"^\s+\d+\s+\d+\s", l)]
    assert len(rows) == 2 and all(r[-1] == "reached" for r in rows)
    n = 1 + sum(int(r[1]) for r in rows)  # home, then one configuration per step
    # dt = 0.01 s and at most 60 frames per second: every other frame is kept, and the last
    expected = len(range(0, n, 2)) + (n - 1) % 2
    commands = decode_scene(scene_payload(path.read_text(encoding="utf-8")))
    (animation,) = [c for c in commands if c["type"] == "set_animation"]
    for clip in animation["animations"]:
        assert all(len(t["keys"]) == expected for t in clip["clip"]["tracks"])
    targets = [c["path"] for c in commands if c["type"] == "set_transform" and c["path"].count("/") == 3
               and c["path"].startswith("/meshcat/targets/")]
    assert sorted(targets) == ["/meshcat/targets/target_0", "/meshcat/targets/target_1"]


def test_demo_options_that_do_not_apply_are_refused(capsys):
    assert run("demo", "whole_body", "--robot", "ur5")[0] == 2
    assert "Talos only" in capsys.readouterr().err
    assert run("demo", "reach", "--robot", "talos")[0] == 2
    assert "robot 'talos' has no 'tool' end effector for this demo; use one of: panda, ur5" in capsys.readouterr().err
    assert run("demo", "circle", "--targets", "3")[0] == 2
    assert "no targets" in capsys.readouterr().err


def test_bench_lists_and_runs_the_scripts():
    code, text = run("bench", "--list")
    scripts = sorted(p.stem for p in (Path(__file__).parents[1] / "benchmarks").glob("*.py") if not p.name.startswith("_"))
    assert code == 0 and [l.split()[0] for l in text.splitlines()] == scripts
    done = subprocess.run([sys.executable, "-m", "ik_toolkit.cli", "bench", "diff_ik", "--targets", "1"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert "== benchmarks/diff_ik.py --targets 1" in done.stdout
    assert re.search(r"\| ur5 \| ik_toolkit Python \+ daqp \| [0-9.]+ \|", done.stdout)
