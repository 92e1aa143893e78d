"""What describes one robot before it is loaded: its files, frames, postures and geometry choice.

Below the catalog (whose entries in ``robots/`` are RobotSpecs) and the Robot (which records
the collision geometry choice and validates it here, at construction).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .errors import check_choice

#: Shapes for real-time collision avoidance: convex hulls of the meshes, enclosing capsules, or the
#: original meshes (see ik_toolkit.collision.geometry, which builds them).
GEOMETRY_KINDS = ("convex", "capsule", "mesh")


def check_kind(kind: str) -> str:
    """`kind` if it is one of GEOMETRY_KINDS, else a clear error."""
    return check_choice(kind, GEOMETRY_KINDS, "collision geometry")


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
            of the meshes, ``"capsule"`` or the raw ``"mesh"`` (``GEOMETRY_KINDS``; built by ik_toolkit.collision.geometry).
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
