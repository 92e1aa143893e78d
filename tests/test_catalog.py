"""Robot catalog: the three robots, their postures, and loading from a built wheel."""

import subprocess
import sys
import zipfile

import numpy as np
import pytest

import ik_toolkit as ikt
from ik_toolkit import catalog


@pytest.mark.parametrize("name,nq,nv,frame", [("ur5", 6, 6, "tool0"), ("panda", 9, 9, "panda_hand_tcp"),
                                              ("talos", 39, 38, "right_sole_link")])
def test_catalog_robot(name, nq, nv, frame, request):
    robot = request.getfixturevalue(name)
    assert (robot.nq, robot.nv) == (nq, nv)
    assert frame in robot.end_effectors.values()
    assert robot.within_limits(robot.home)
    # Home is not singular for the arms' tool frames.
    if name != "talos":
        assert ikt.analysis.analyse(robot, robot.home, frame).singular_values[-1] > 1e-3


def test_talos_half_sitting_and_free_flyer(talos):
    assert "half_sitting" in talos.postures
    assert np.allclose(talos.home, talos.postures["half_sitting"])
    assert talos.floating_base_joints == [1]
    assert list(talos.floating_base_v_index) == [0, 1, 2, 3, 4, 5]
    assert talos.home[2] > 0.9  # standing


def test_srdf_disabled_pairs_are_removed(ur5):
    import pinocchio as pin

    full = pin.GeometryModel(ur5.collision_model)
    full.addAllCollisionPairs()
    assert 0 < len(ur5.collision_model.collisionPairs) < len(full.collisionPairs)


def test_catalog_names():
    assert {"ur5", "panda", "talos"} <= set(catalog.catalog_names())


def test_catalog_from_a_built_wheel(tmp_path):
    """The wheel ships robots/ as ik_toolkit.robots and loads without the source tree."""
    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    # (IKT_NO_COMPILE: the compiled core is not what this checks, and its build takes a minute)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path), str(root)],
                   check=True, env={**__import__("os").environ, "IKT_NO_COMPILE": "1"})
    wheel = next(tmp_path.glob("ik_toolkit-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    assert "ik_toolkit/robots/ur5.py" in names and "ik_toolkit/robots/talos.py" in names
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    code = "import ik_toolkit, sys; r = ik_toolkit.load_robot('panda'); print(ik_toolkit.__file__, r.nq)"
    out = subprocess.run([sys.executable, "-I", "-c", f"import sys; sys.path.insert(0, {str(site)!r}); "
                          + "import site; [sys.path.append(p) for p in site.getsitepackages()]; " + code],
                         check=True, capture_output=True, text=True, cwd=tmp_path).stdout
    assert str(site) in out and out.strip().endswith(" 9")
