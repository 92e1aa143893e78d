"""What the viewer draws besides the robot: geometry objects, triads, markers, polygons.

Every function takes a meshcat node (a ``meshcat.Visualizer`` at some path, live or
recording) and sets objects under it. Meshes and coal primitives go through Pinocchio's
own meshcat loader, so URDF meshes, textures and primitives look as in Pinocchio.
"""

from __future__ import annotations

import warnings

import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
from pinocchio.visualize import MeshcatVisualizer

from ..support_polygon import convex_hull
from . import collada

AXIS_COLORS = (0xE8412C, 0x3CB44B, 0x2D6FE0)  # x red, y green, z blue


class _NodeNamedLoader(MeshcatVisualizer):
    """Pinocchio's MeshcatVisualizer used only for ``loadViewerGeometryObject``, at a path we choose."""

    def __init__(self, vis: meshcat.Visualizer) -> None:
        super().__init__(pin.Model())
        self.initViewer(viewer=vis)
        self.node = ""

    def getViewerNodeName(self, geometry_object, geometry_type):  # noqa: N802 (Pinocchio's name)
        return self.node

    def loadMeshFromFile(self, geometry_object):  # noqa: N802
        mesh = super().loadMeshFromFile(geometry_object)
        if hasattr(mesh, "dae_raw"):  # Pinocchio's DaeMeshGeometry: work around meshcat's merge bug
            mesh.dae_raw = collada.split_materials(mesh.dae_raw)
        return mesh


def load_geometry(vis: meshcat.Visualizer, path: str, geometry_object: pin.GeometryObject,
                  color=None) -> None:
    """Load one geometry object (mesh file, BVH or coal primitive) at `path` under `vis`.

    The object's own placement and mesh scale are NOT applied here; see ``static_transform``.
    `color`: RGBA in [0, 1] overriding the model's colour (meshes with their own Collada
    materials keep them).
    """
    loader = _NodeNamedLoader(vis)
    loader.node = vis[path].path.lower()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        loader.loadViewerGeometryObject(geometry_object, pin.GeometryType.VISUAL,
                                        None if color is None else np.asarray(color, dtype=float))
    for w in caught:  # Pinocchio warns (and draws nothing) for unsupported geometry; say which
        warnings.warn(f"viewer: {w.message}", stacklevel=2)


def static_transform(geometry_object: pin.GeometryObject) -> np.ndarray:
    """4x4 placement of a geometry in its parent joint's frame, mesh scale included.

    Kept apart from the joint's motion so that animated transforms stay rigid (meshcat
    animates position and quaternion only; Talos has mirrored meshes with scale -1).
    """
    return geometry_object.placement.homogeneous @ np.diag([*geometry_object.meshScale, 1.0])


def _aligned_cylinder(axis: int, length: float, radius: float) -> np.ndarray:
    """Transform taking meshcat's y-aligned, centred cylinder to [0, length] along `axis`."""
    T = np.eye(4)
    if axis == 0:
        T[:3, :3] = [[0, 1, 0], [-1, 0, 0], [0, 0, 1]]
    elif axis == 2:
        T[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
    T[:3, 3] = 0.5 * length * np.eye(3)[axis]
    return T


def triad(vis: meshcat.Visualizer, scale: float = 0.1, opacity: float = 1.0) -> None:
    """Three solid axes (x red, y green, z blue) of length `scale` m, drawn under `vis`."""
    radius = 0.06 * scale
    for axis, (name, color) in enumerate(zip("xyz", AXIS_COLORS)):
        material = mg.MeshLambertMaterial(color=color, opacity=opacity, transparent=opacity < 1)
        vis[name].set_object(mg.Cylinder(scale, radius), material)
        vis[name].set_transform(_aligned_cylinder(axis, scale, radius))
    vis["origin"].set_object(mg.Sphere(1.6 * radius), mg.MeshLambertMaterial(color=0x333333))


def marker(vis: meshcat.Visualizer, radius: float, color: int, opacity: float = 1.0) -> None:
    """A sphere of `radius` m."""
    vis.set_object(mg.Sphere(radius), mg.MeshLambertMaterial(color=color, opacity=opacity, transparent=opacity < 1))


def disc(vis: meshcat.Visualizer, radius: float, color: int, thickness: float = 0.004) -> None:
    """A flat disc of `radius` m in the node's x-y plane."""
    vis.set_object(mg.Cylinder(thickness, radius), mg.MeshLambertMaterial(color=color))
    vis.set_transform(_aligned_cylinder(2, 0.0, radius))


def support_polygon(vis: meshcat.Visualizer, points: np.ndarray, color: int, lift: float = 0.002) -> None:
    """The convex hull in x-y of `points` (k x 3, world m), filled translucent, at their lowest z."""
    pts = np.asarray(points, dtype=float)
    hull = convex_hull(pts[:, :2])
    z = float(pts[:, 2].min()) + lift
    vertices = np.column_stack([hull, np.full(len(hull), z)]).astype(np.float32)
    faces = np.array([[0, k, k + 1] for k in range(1, len(hull) - 1)], dtype=np.uint32)  # a fan: the hull is convex
    vis["fill"].set_object(mg.TriangularMeshGeometry(vertices, faces),
                           mg.MeshBasicMaterial(color=color, opacity=0.35, transparent=True))
    loop = np.vstack([vertices, vertices[:1]]).T
    vis["outline"].set_object(mg.Line(mg.PointsGeometry(loop), mg.LineBasicMaterial(color=color)))


def path(vis: meshcat.Visualizer, points: np.ndarray, color: int) -> None:
    """A polyline through `points` (k x 3, world m)."""
    vis.set_object(mg.Line(mg.PointsGeometry(np.asarray(points, dtype=np.float32).T), mg.LineBasicMaterial(color=color)))


def segments(vis: meshcat.Visualizer, starts: np.ndarray, ends: np.ndarray, color: int) -> None:
    """Line segments from starts[k] to ends[k] (k x 3 each, world m), e.g. a planner's tree."""
    points = np.empty((2 * len(starts), 3), dtype=np.float32)
    points[0::2], points[1::2] = starts, ends
    vis.set_object(mg.LineSegments(mg.PointsGeometry(points.T), mg.LineBasicMaterial(color=color)))
