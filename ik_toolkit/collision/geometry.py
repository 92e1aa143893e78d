"""Collision geometry fit for control rate: convex hulls or capsules enclosing the meshes.

Distances between raw triangle meshes cost milliseconds (docs/benchmarks.md §4); between
convex shapes coal's GJK/EPA takes about a microsecond. Each simplified shape *encloses*
its mesh (every vertex is inside), so keeping the simplified shapes apart keeps the
original meshes apart.

Kinds (the per-robot choice ``RobotSpec.collision_geometry``):

- ``"convex"``: the convex hull of the mesh vertices (``coal.Convex``), tight for any
  convex-ish link;
- ``"capsule"``: the smallest enclosing capsule found along the principal axes, looser
  but with a smooth distance;
- ``"mesh"``: the original geometry, unchanged (for comparisons).

The pieces of one link made of meshes and boxes (the Panda's four finger boxes) become one
shape around all their vertices; other primitive shapes of the URDF (cylinder, sphere)
are kept as they are. Hulls and capsules of a mesh are computed once per process.
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import coal
import numpy as np
import pinocchio as pin

from ..errors import InvalidSettingError, as_array
from ..robot_spec import GEOMETRY_KINDS, check_kind  # noqa: F401 (the kinds built here)

class BoundingSphere(NamedTuple):
    """A sphere containing a shape: centre (3,) in the shape's own frame and radius (m)."""

    centre: np.ndarray
    radius: float


def mesh_vertices(geometry: coal.CollisionGeometry) -> np.ndarray | None:
    """Vertices (n x 3, shape frame, mesh scale applied) of a BVH mesh or convex; None for primitives."""
    if isinstance(geometry, coal.BVHModelBase):
        return np.array(geometry.vertices(), dtype=float)
    if isinstance(geometry, coal.ConvexBase):
        return np.array(geometry.points(), dtype=float)
    return None


def convex_hull(points) -> coal.Convex:
    """The convex hull of `points` (n x 3, n ≥ 4, not coplanar) as a ``coal.Convex``."""
    pts = as_array(points, "convex_hull points")
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 4 or not np.all(np.isfinite(pts)):
        raise InvalidSettingError(f"convex_hull needs at least 4 finite points in an (n, 3) array, got shape {pts.shape}")
    vec = coal.StdVec_Vec3s()
    vec.extend(list(pts))
    return coal.Convex.convexHull(vec, False, "Qt")  # Qt: triangulated output, robust on flat facets


def _enclosing_circle(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Smallest circle containing the 2-D points (Welzl's algorithm, iterative form)."""
    pts = xy[np.random.default_rng(0).permutation(len(xy))]

    def circle2(a, b):
        c = (a + b) / 2
        return c, float(np.linalg.norm(a - c))

    def circle3(a, b, c):
        ab, ac = b - a, c - a
        den = 2 * (ab[0] * ac[1] - ab[1] * ac[0])
        if abs(den) < 1e-14:  # collinear: the widest pair
            pairs = [(a, b), (a, c), (b, c)]
            return max((circle2(*p) for p in pairs), key=lambda cr: cr[1])
        u = np.array([ac[1] * (ab @ ab) - ab[1] * (ac @ ac), ab[0] * (ac @ ac) - ac[0] * (ab @ ab)]) / den
        return a + u, float(np.linalg.norm(u))

    inside = lambda cr, p: np.linalg.norm(p - cr[0]) <= cr[1] * (1 + 1e-12) + 1e-12
    cr = (pts[0], 0.0)
    for i in range(1, len(pts)):
        if inside(cr, pts[i]):
            continue
        cr = (pts[i], 0.0)
        for j in range(i):
            if inside(cr, pts[j]):
                continue
            cr = circle2(pts[i], pts[j])
            for k in range(j):
                if not inside(cr, pts[k]):
                    cr = circle3(pts[i], pts[j], pts[k])
    return cr


def fit_capsule(points) -> tuple[coal.Capsule, pin.SE3]:
    """A capsule enclosing `points` (n x 3), and its pose in the points' frame.

    For each principal axis of the points: the radius r is that of the smallest circle
    enclosing the points projected across the axis; the segment [t0, t1] along the axis is
    the shortest one such that every point (axial coordinate t, radial distance ρ ≤ r) lies
    within r of it, i.e. t1 = max(t − √(r² − ρ²)) and t0 = min(t + √(r² − ρ²)). The axis
    giving the smallest volume wins. Returns ``(coal.Capsule(r, t1 − t0), gMc)`` with the
    capsule's z axis along the chosen axis.
    """
    pts = as_array(points, "fit_capsule points")
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2 or not np.all(np.isfinite(pts)):
        raise InvalidSettingError(f"fit_capsule needs at least 2 finite points in an (n, 3) array, got shape {pts.shape}")
    if len(pts) > 60:  # only hull vertices can be extreme
        pts = np.array(convex_hull(pts).points(), dtype=float)
    mean = pts.mean(axis=0)
    _, _, axes = np.linalg.svd(pts - mean, full_matrices=False)
    best = None
    for axis in axes:
        R = _frame_with_z(axis)
        local = (pts - mean) @ R  # coordinates in (x, y, z = axis)
        centre_xy, radius = _enclosing_circle(local[:, :2])
        radius *= 1 + 1e-9
        rho = np.linalg.norm(local[:, :2] - centre_xy, axis=1)
        reach = np.sqrt(np.maximum(radius**2 - rho**2, 0.0))
        t1 = float(np.max(local[:, 2] - reach))
        t0 = float(np.min(local[:, 2] + reach))
        if t1 < t0:  # shorter than its width: a sphere-like capsule of zero length
            mid = (t0 + t1) / 2
            t0 = t1 = mid
        volume = np.pi * radius**2 * (t1 - t0) + 4 / 3 * np.pi * radius**3
        if best is None or volume < best[0]:
            centre = mean + R @ np.array([centre_xy[0], centre_xy[1], (t0 + t1) / 2])
            best = (volume, radius, t1 - t0, R, centre)
    _, radius, length, R, centre = best
    return coal.Capsule(radius, length), pin.SE3(R, centre)


def _frame_with_z(axis: np.ndarray) -> np.ndarray:
    """A rotation whose third column is the unit vector `axis`."""
    z = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack((x, np.cross(z, x), z))


def bounding_sphere(geometry: coal.CollisionGeometry) -> BoundingSphere:
    """A sphere containing `geometry`, in its own frame (exact for spheres and capsules)."""
    if isinstance(geometry, coal.Sphere):
        return BoundingSphere(np.zeros(3), float(geometry.radius))
    if isinstance(geometry, coal.Capsule):
        return BoundingSphere(np.zeros(3), float(geometry.radius + geometry.halfLength))
    if isinstance(geometry, coal.Cylinder):
        return BoundingSphere(np.zeros(3), float(np.hypot(geometry.radius, geometry.halfLength)))
    if isinstance(geometry, coal.Box):
        return BoundingSphere(np.zeros(3), float(np.linalg.norm(geometry.halfSide)))
    pts = mesh_vertices(geometry)
    if pts is not None and len(pts):
        centre = (pts.min(axis=0) + pts.max(axis=0)) / 2
        return BoundingSphere(centre, float(np.max(np.linalg.norm(pts - centre, axis=1))))
    geometry.computeLocalAABB()  # cones, ellipsoids: the sphere around the local AABB
    return BoundingSphere(np.array(geometry.aabb_center, dtype=float), float(geometry.aabb_radius))


class SimpleShape(NamedTuple):
    """A simplified shape and its pose ``gMs`` in the frame of the shape it replaces."""

    geometry: coal.CollisionGeometry
    offset: pin.SE3


@lru_cache(maxsize=512)
def _simplified_mesh(mesh_path: str, scale: tuple[float, float, float], kind: str, vertices_key: bytes) -> SimpleShape:
    # Keyed by file, scale and the vertex bytes: identical meshes (left/right arms of the
    # same file and scale) and repeated loads of a robot are simplified once per process.
    pts = np.frombuffer(vertices_key).reshape(-1, 3)
    if kind == "convex":
        return SimpleShape(convex_hull(pts), pin.SE3.Identity())
    capsule, offset = fit_capsule(pts)
    return SimpleShape(capsule, offset)


def simplify_shape(obj: pin.GeometryObject, kind: str) -> SimpleShape:
    """The simplified stand-in of one geometry object (meshes only; primitives are kept)."""
    pts = mesh_vertices(obj.geometry)
    if kind == "mesh" or pts is None or isinstance(obj.geometry, coal.ConvexBase) and kind == "convex":
        return SimpleShape(obj.geometry, pin.SE3.Identity())
    return _simplified_mesh(obj.meshPath, tuple(np.asarray(obj.meshScale, dtype=float)), kind, np.ascontiguousarray(pts).tobytes())


class SimplifiedGeometry(NamedTuple):
    """The simplified model and, per simplified object, the original objects it encloses."""

    model: pin.GeometryModel
    members: list[list[int]]


def _corners(box: coal.Box) -> np.ndarray:
    return np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * np.asarray(box.halfSide)


def _joint_frame_vertices(obj: pin.GeometryObject) -> np.ndarray | None:
    """Vertices of a mesh, convex or box in its parent joint's frame; None for curved shapes."""
    geometry = obj.geometry
    pts = _corners(geometry) if isinstance(geometry, coal.Box) else mesh_vertices(geometry)
    if pts is None:
        return None
    return pts @ obj.placement.rotation.T + obj.placement.translation


def simplify(collision_model: pin.GeometryModel, kind: str) -> SimplifiedGeometry:
    """A GeometryModel of simplified objects, one per link, with the original pairs.

    The objects of one link (same parent frame) made of meshes and boxes, like the four
    boxes of a Panda finger, become one hull (or capsule) around all their vertices: SRDF
    pairs are per link, so the pairs stay exactly those of `collision_model`, and a link
    costs one distance instead of one per piece. Other objects are simplified one by one
    (:func:`simplify_shape`). A merged object takes the name of the link's first object.
    With kind ``"mesh"`` the objects are copied unchanged.
    """
    check_kind(kind)
    objects = list(collision_model.geometryObjects)
    groups: dict[int, list[int]] = {}
    for index, obj in enumerate(objects):
        groups.setdefault(obj.parentFrame if kind != "mesh" else -1 - index, []).append(index)
    simplified, members, owner = pin.GeometryModel(), [], {}
    for group in groups.values():
        first = objects[group[0]]
        vertices = [_joint_frame_vertices(objects[i]) for i in group] if len(group) > 1 else [None]
        if all(v is not None for v in vertices):
            pts = np.vstack(vertices)
            geometry, placement = (convex_hull(pts), pin.SE3.Identity()) if kind == "convex" else fit_capsule(pts)
            parts = [(first, geometry, placement, group)]
        else:
            parts = []
            for i in group:
                shape = simplify_shape(objects[i], kind)
                parts.append((objects[i], shape.geometry, objects[i].placement * shape.offset, [i]))
        for obj, geometry, placement, originals in parts:
            index = simplified.addGeometryObject(pin.GeometryObject(obj.name, obj.parentJoint, obj.parentFrame, placement, geometry))
            members.append(originals)
            owner.update({i: index for i in originals})
    seen = set()
    for pair in collision_model.collisionPairs:
        a, b = sorted((owner[pair.first], owner[pair.second]))
        if a != b and (a, b) not in seen:
            seen.add((a, b))
            simplified.addCollisionPair(pin.CollisionPair(a, b))
    return SimplifiedGeometry(simplified, members)
