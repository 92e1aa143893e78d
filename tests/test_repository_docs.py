"""The repository stands on its own: no citation of notes outside it, named sources, notebooks that
show their stacks, recordings ignored by git, a license setuptools takes without a warning."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
OUTSIDE = re.compile("|".join((r"DESIGN\.md", r"BENCHMARKS\.md", r"\.\./shared", "/work/" + "shared")))
SEED_LABEL = re.compile(r"\bseeds? 00[0-3]", re.I)


def tracked(*patterns):
    out = subprocess.run(["git", "ls-files", *patterns], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return [ROOT / p for p in out.split()]


def test_no_citation_of_files_outside_the_repository():
    files = tracked("*.py", "*.md", "*.ipynb", "*.toml", "*.txt", "*.cfg", "*.html")
    assert files
    hits = [f"{p.relative_to(ROOT)}:{i + 1}" for p in files
            for i, line in enumerate(p.read_text(encoding="utf-8").splitlines()) if OUTSIDE.search(line)]
    assert hits == []
    for doc in ("docs/benchmarks.md", "docs/sources.md"):  # where what they held now lives
        assert (ROOT / doc).is_file()
    cited = {m for p in files for m in re.findall(r"docs/[a-z_]+\.md", p.read_text(encoding="utf-8"))}
    assert all((ROOT / c).is_file() for c in cited), cited


def test_sources_are_named_not_numbered():
    files = tracked("*.py", "*.md", "*.ipynb")
    hits = [f"{p.relative_to(ROOT)}:{i + 1}" for p in files
            for i, line in enumerate(p.read_text(encoding="utf-8").splitlines()) if SEED_LABEL.search(line)]
    assert hits == []
    sources = (ROOT / "docs/sources.md").read_text(encoding="utf-8")
    for name, title in (("Toussaint", "Robotics Kinematics"), ("Mellodge", "A Practical Approach to Dynamical Systems"),
                        ("DeMers", "Inverse kinematics of dextrous manipulators"),
                        ("Tzafestas", "A solution to the velocity control of redundant robots"), ("Chiaverini", "PRISMA")):
        assert name in sources and title in sources


@pytest.mark.parametrize("notebook", ["05_talos_whole_body_dual_arm", "07_trajectories_profiles_tracking"])
def test_notebooks_show_their_stacks(notebook):
    cells = json.loads((ROOT / "notebooks" / f"{notebook}.ipynb").read_text(encoding="utf-8"))["cells"]
    code = "\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "code")
    assert "ikt.DifferentialIK(" in code and "Task(" in code
    hidden = ("demos.whole_body(", "experiments.dual_arm_coordinated_motion(", "experiments.iterating_ik(",
              "experiments.tzafestas_triangle(", "experiments.tzafestas_circle(")
    assert not [h for h in hidden if h in code]


def test_notebook_recordings_are_ignored_by_git():
    for path in ("notebooks/recordings/05_talos_dual_arm.html", "notebooks/recordings/sub/x.html"):
        assert subprocess.run(["git", "check-ignore", "-q", path], cwd=ROOT).returncode == 0, path
    assert subprocess.run(["git", "check-ignore", "-q", "notebooks/05_talos_whole_body_dual_arm.ipynb"], cwd=ROOT).returncode == 1


def test_license_is_an_spdx_string():
    tomllib = pytest.importorskip("tomllib")

    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert project["project"]["license"] == "BSD-3-Clause"  # not the deprecated table
    (setuptools,) = [r for r in project["build-system"]["requires"] if r.startswith("setuptools")]
    assert re.fullmatch(r"setuptools>=(\d+)", setuptools) and int(setuptools.split(">=")[1]) >= 77  # SPDX strings


def test_building_the_package_gives_no_license_warning(tmp_path):
    """Build a wheel as pip installs one (isolated, with the build-system's setuptools) and read the log."""
    # (IKT_NO_COMPILE: the compiled core's build is not what this reads, and it takes minutes)
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-v", "-w", str(tmp_path), str(ROOT)],
                          capture_output=True, text=True, timeout=900, env={**os.environ, "IKT_NO_COMPILE": "1"})
    assert done.returncode == 0, done.stderr[-2000:]
    log = (done.stdout + done.stderr).lower()
    assert "project.license" not in log and "license classifiers are deprecated" not in log
    assert list(tmp_path.glob("ik_toolkit-*.whl"))
