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
from dataclasses import dataclass, field
from pathlib import Path

from .errors import unknown_name

_ERD_SUBDIR = Path("share") / "example-robot-data" / "robots"


@dataclass(frozen=True)
class RobotSpec:
    """Static description of one catalog robot.

    Attributes:
        name: catalog name (``"ur5"``).
        urdf: URDF path relative to example-robot-data's ``robots`` folder.
        srdf: SRDF path (reference postures, disabled collision pairs), or None.
        floating_base: add a free-flyer root joint.
        end_effectors: role -> frame name, e.g. ``{"tool": "tool0"}``.
        postures: name -> configuration (rad / m) overriding or adding to the SRDF ones.
        home: name of the default posture in ``postures`` or the SRDF.
        description: one line for ``ik-toolkit robots``.
        collision_geometry: shapes for real-time collision avoidance: ``"convex"`` hulls
            of the meshes, ``"capsule"`` or the raw ``"mesh"`` (ik_toolkit.collision.geometry).
    """

    name: str
    urdf: str
    srdf: str | None
    floating_base: bool
    end_effectors: dict[str, str]
    postures: dict[str, list[float]] = field(default_factory=dict)
    home: str = "home"
    description: str = ""
    collision_geometry: str = "convex"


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
