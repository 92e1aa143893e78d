"""Robot catalog: where example-robot-data keeps each model and what we know about it.

example-robot-data 6 installs its URDFs, SRDFs and meshes under
``<site-packages>/cmeel.prefix/share/example-robot-data/robots`` and ships no Python
loader, so we locate that folder ourselves. The per-robot facts live in the ``robots/``
folder of the repository (installed as ``ik_toolkit.robots``), one module per robot.
"""

from __future__ import annotations

import importlib
import os
import pkgutil
import sys
from pathlib import Path

from .errors import unknown_name
from .robot_spec import RobotSpec  # noqa: F401 (the catalog's entries are RobotSpecs)

_ERD_SUBDIR = Path("share") / "example-robot-data" / "robots"


def example_robot_data_dir() -> Path:
    """The installed example-robot-data ``robots`` folder.

    Looks in ``$EXAMPLE_ROBOT_DATA_DIR``, then in every ``sys.path`` entry's
    ``cmeel.prefix`` and in ``sys.prefix``.
    """
    candidates = []
    if os.environ.get("EXAMPLE_ROBOT_DATA_DIR"):
        candidates.append(Path(os.environ["EXAMPLE_ROBOT_DATA_DIR"]))
    candidates += [Path(p) / "cmeel.prefix" / _ERD_SUBDIR for p in sys.path if p]
    candidates += [Path(sys.prefix) / _ERD_SUBDIR, Path("/opt/openrobots") / _ERD_SUBDIR]
    for path in candidates:
        if path.is_dir():
            return path
    raise FileNotFoundError(
        "example-robot-data is not installed: `pip install example-robot-data` "
        "or set EXAMPLE_ROBOT_DATA_DIR to its 'robots' folder"
    )


def package_dirs() -> list[str]:
    """Folders that resolve ``package://example-robot-data/...`` mesh URIs."""
    return [str(example_robot_data_dir().parent.parent)]


def catalog_names() -> list[str]:
    """Names of all robots in the catalog."""
    from . import robots

    return sorted(m.name for m in pkgutil.iter_modules(robots.__path__) if not m.name.startswith("_"))


def get_spec(name: str) -> RobotSpec:
    """The RobotSpec of catalog robot `name` (clear error with suggestions if unknown)."""
    names = catalog_names()
    if name not in names:
        raise unknown_name("robot", name, names)
    return importlib.import_module(f"ik_toolkit.robots.{name}").SPEC
