"""Whether configurations, motions and paths of a robot are free of collision.

Two geometries, both with the robot's obstacles (``robot.add_obstacle``):

- the *real-time* geometry ``CollisionModel.of(robot)`` (convex hulls, or capsules, enclosing the
  URDF meshes): a configuration is valid when it is within the joint limits and every
  enabled pair is at least ``margin`` apart there (coal's security margin). The hulls
  contain the meshes, so valid here implies free on the meshes;
- the *original* meshes of ``robot.collision_model`` (same pairs), for the final check of a
  path and for exact clearances.

Motions are checked at samples spaced by a *point displacement*: with ρ_ig the lever of
coordinate i on robot object g (:mod:`.motion_bound`), no point of any collision object
moves more than ``Σ_i ρ_ig |Δ_i|`` along a straight segment of tangent step Δ. A segment is
cut into n pieces so that this bound is at most ``resolution`` (m) per piece and no
coordinate moves more than ``angular_resolution`` (rad or m). Between two samples every
point is then within resolution / 2 of its place at one of them, so a pair drops by at most
``resolution`` (two moving bodies) or resolution / 2 (a body and an obstacle): with the
default ``resolution = margin`` a motion whose samples are valid is free of collision all
along, on the hulls and therefore on the meshes.

A floating base may be kept within a box (``base_bounds``): its position coordinates in q
(the base origin in the world for the catalog's root joints) between a lower and an upper
corner (m). The box is part of validity like the joint limits: checked at every sample of a
motion and of a path, since a free flyer's segment (Pinocchio's SE(3) geodesic, a screw)
does not move its position along a straight line.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pinocchio as pin

from ..errors import DimensionError, InvalidSettingError, NonFiniteError, as_array, check_positive
from .distance import CollisionModel, _without_adjacent_pairs


@dataclass(frozen=True)
class Verdict:
    """Whether a configuration is valid, and why not (``reason`` is "" when valid).

    ``pair`` names the first colliding pair found (geometry or obstacle names), if any.
    """

    valid: bool
    reason: str = ""
    pair: tuple[str, str] | None = None

    def __bool__(self) -> bool:
        return self.valid


@dataclass(frozen=True)
class PathCheck:
    """Result of a dense check of a path on the original meshes.

    Attributes:
        valid: every sample is within the limits and free of collision.
        samples: how many configurations were checked.
        segment: index i of the segment (waypoint i → i+1) holding the first failing sample (-1 if none).
        q: (nq,) the first failing sample, or None.
        reason: why it fails ("" when valid).
    """

    valid: bool
    samples: int
    segment: int = -1
    q: np.ndarray | None = None
    reason: str = ""

    def __bool__(self) -> bool:
        return self.valid


@dataclass(frozen=True)
class BaseBounds:
    """A box (m) for the position of a robot's floating base: lower ≤ q[q_index] ≤ upper.

    ``joint`` is the floating base's joint id (found by type: free flyer, planar, translation);
    ``q_index`` its position coordinates in q (3, or 2 for a planar base).
    """

    joint: int
    q_index: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    @classmethod
    def of(cls, robot, bounds) -> "BaseBounds":
        """The box of `bounds` = (lower, upper) for `robot`'s floating base, validated.

        Raises: InvalidSettingError (no or several floating bases, lower > upper),
        DimensionError (not two corners of the base's position size), NonFiniteError.
        """
        if isinstance(bounds, BaseBounds):
            bounds = (bounds.lower, bounds.upper)
        if len(robot.floating_base_joints) != 1:
            raise InvalidSettingError(f"base_bounds need one floating base; robot '{robot.name}' has "
                                      f"{len(robot.floating_base_joints)}")
        joint = robot.floating_base_joints[0]
        size = 2 if robot.model.joints[joint].shortname() == "JointModelPlanar" else 3
        box = as_array(bounds, "base_bounds")
        if box.shape != (2, size):
            raise DimensionError(f"base_bounds has shape {box.shape}, expected (2, {size}): (lower, upper) corners "
                                 f"of the position of '{robot.model.names[joint]}' (m)")
        if not np.all(np.isfinite(box)):
            raise NonFiniteError(f"base_bounds contains NaN or inf: {box.tolist()}")
        if np.any(box[0] > box[1]):
            k = int(np.flatnonzero(box[0] > box[1])[0])
            raise InvalidSettingError(f"base_bounds: lower {box[0, k]:g} > upper {box[1, k]:g} on axis {'xyz'[k]}")
        start = robot.model.idx_qs[joint]
        return cls(joint, np.arange(start, start + size), box[0].copy(), box[1].copy())

    def inside(self, q: np.ndarray) -> bool:
        p = q[self.q_index]
        return bool((p >= self.lower).all() and (p <= self.upper).all())  # (the method: 3x less overhead)

    def reason(self, q: np.ndarray) -> str:
        """"" when the base of q is inside the box, else which axis is out."""
        p = q[self.q_index]
        out = np.flatnonzero((p < self.lower) | (p > self.upper))
        if not len(out):
            return ""
        k = out[0]
        return (f"base position {'xyz'[k]} = {p[k]:.6g} is outside the base bounds "
                f"[{self.lower[k]:.6g}, {self.upper[k]:.6g}]")

    def __eq__(self, other) -> bool:
        return (isinstance(other, BaseBounds) and self.joint == other.joint
                and np.array_equal(self.lower, other.lower) and np.array_equal(self.upper, other.upper))

    __hash__ = None


class ValidityChecker:
    """Configuration, motion and path validity of a robot among its obstacles.

    The checker keeps its own copy of the robot (own Pinocchio data: the caller's robot is
    never updated) and follows the caller's obstacle set, moves included.

    Args:
        robot: the robot; its obstacles are read at every query.
        margin: distance (m) every pair keeps on the real-time geometry, ≥ 0.
        resolution: largest point displacement (m) between two checked samples of a
            motion; default `margin` (motions then certified, see the module docstring),
            or 5 mm when the margin is 0.
        angular_resolution: largest change of one coordinate (rad or m) between samples.
        base_bounds: (lower, upper) corners (m) of a box the floating base's position stays
            in (see :class:`BaseBounds`); None: the base is not bounded.
    """

    def __init__(self, robot, margin: float = 0.005, resolution: float | None = None,
                 angular_resolution: float = 0.1, base_bounds=None) -> None:
        from ..robot import as_robot

        as_robot(robot)
        self.base_bounds = None if base_bounds is None else BaseBounds.of(robot, base_bounds)
        self.margin = check_positive(margin, "margin (m)", allow_zero=True)
        if resolution is None:
            resolution = self.margin if self.margin > 0 else 0.005
        self.resolution = check_positive(resolution, "resolution (m)")
        self.angular_resolution = check_positive(angular_resolution, "angular_resolution (rad)")
        self.collision = CollisionModel.of(robot)  # loads the meshes before the copy, which then shares them
        self.robot = robot.copy()
        self.model = robot.model
        self._levers = self.collision.levers.T.copy()  # G x nv
        self._linear = robot.nq == robot.nv  # every joint a vector space: samples by one product
        self._hull_model = None
        self._mesh_key = None
        self.checks = 0  # configurations checked on the real-time geometry

    # ---------------------------------------------------------------- geometries
    def _hulls(self) -> tuple[pin.GeometryModel, pin.GeometryData, object]:
        """The real-time geometry, its data and a broad phase over it (an AABB tree: ~5x fewer narrow phases)."""
        gm = self.collision.mirror(self.robot.obstacles)
        if gm is not self._hull_model:  # rebuilt after obstacles were added or removed
            gd = gm.createData()
            for request in gd.collisionRequests:
                request.security_margin = self.margin
            self._hull_model, self._hull_data = gm, gd
            self._hull_broad_phase = _broad_phase(self.model, gm, gd)
        return self._hull_model, self._hull_data, self._hull_broad_phase

    def _meshes(self) -> tuple[pin.GeometryModel, pin.GeometryData]:
        """The URDF meshes, their enabled pairs, and one pair per (moving object, obstacle)."""
        obstacles = self.robot.obstacles
        key = (id(obstacles), obstacles.structure_version)
        if key != self._mesh_key:
            meshes = self.robot.collision_model
            if self.robot.srdf is None:  # the pairs CollisionModel.of(robot) keeps
                meshes = _without_adjacent_pairs(self.model, meshes)
            gm = pin.GeometryModel(meshes)
            moving = [g for g, obj in enumerate(meshes.geometryObjects) if obj.parentJoint > 0]
            for obs in obstacles:
                index = gm.addGeometryObject(pin.GeometryObject(obs.name, 0, 0, obs.placement, obs.geometry))
                for g in moving:
                    gm.addCollisionPair(pin.CollisionPair(g, index))
            gd = gm.createData()
            self._mesh_model, self._mesh_data, self._mesh_key = gm, gd, key
            self._mesh_broad_phase = _broad_phase(self.model, gm, gd)
            self._mesh_obstacles = meshes.ngeoms
        for i, obs in enumerate(obstacles):  # poses may have moved since
            self._mesh_model.geometryObjects[self._mesh_obstacles + i].placement = obs.placement
        return self._mesh_model, self._mesh_data, self._mesh_broad_phase

    def _colliding_pair(self, q: np.ndarray, gm: pin.GeometryModel, gd: pin.GeometryData) -> tuple[str, str]:
        """The first pair in contact at q, every pair checked (the broad phase leaves no per-pair record)."""
        pin.computeCollisions(self.model, self.robot.data, gm, gd, q, True)
        for k, result in enumerate(gd.collisionResults):
            if result.isCollision():
                pair = gm.collisionPairs[k]
                return gm.geometryObjects[pair.first].name, gm.geometryObjects[pair.second].name
        raise AssertionError("no colliding pair after a reported collision")

    # ---------------------------------------------------------------- configurations
    def _within(self, q: np.ndarray) -> bool:
        """q within the joint limits and the base bounds."""
        return self.robot.within_limits(q) and (self.base_bounds is None or self.base_bounds.inside(q))

    def _limits_reason(self, q: np.ndarray) -> str:
        lim = self.robot.limits
        x = q[lim.q_index]
        outside = np.flatnonzero((x < lim.lower) | (x > lim.upper))
        if not len(outside):
            return "" if self.base_bounds is None else self.base_bounds.reason(q)
        k = outside[0]
        return (f"coordinate {lim.q_index[k]} = {x[k]:.6g} is outside its limits "
                f"[{lim.lower[k]:.6g}, {lim.upper[k]:.6g}]")

    def collision_free(self, q: np.ndarray) -> bool:
        """Hull pairs all ≥ margin apart at q, limits not checked: a planner's hot path (q not validated)."""
        self.checks += 1
        return not pin.computeCollisions(self.model, self.robot.data, self._hulls()[2], q, True)

    def is_valid(self, q) -> bool:
        """q within the limits (and base bounds) and every pair ≥ margin apart on the real-time geometry."""
        q = self.robot.check_q(q)
        return self._within(q) and self.collision_free(q)

    def check(self, q) -> Verdict:
        """Like :meth:`is_valid`, with the reason: the first coordinate outside its limits or a colliding pair."""
        q = self.robot.check_q(q)
        reason = self._limits_reason(q)
        if reason:
            return Verdict(False, reason)
        if self.collision_free(q):
            return Verdict(True)
        pair = self._colliding_pair(q, *self._hulls()[:2])
        gap = f"closer than the margin ({self.margin:g} m)" if self.margin > 0 else "in contact"
        return Verdict(False, f"'{pair[0]}' and '{pair[1]}' are {gap}", pair)

    def clearance(self, q) -> float:
        """Smallest signed distance (m) over the pairs of the real-time geometry: a lower bound of the meshes'."""
        q = self.robot.check_q(q)
        self.robot.update(q)
        return self.collision.compute(self.robot, "both").min_distance

    def mesh_collision(self, q) -> tuple[str, str] | None:
        """The first pair of original meshes (or mesh and obstacle) in contact at q, or None."""
        q = self.robot.check_q(q)
        meshes = self._meshes()
        if pin.computeCollisions(self.model, self.robot.data, meshes[2], q, True):
            return self._colliding_pair(q, *meshes[:2])
        return None

    def is_valid_on_meshes(self, q) -> bool:
        """:meth:`is_valid`, then no original mesh in contact (the final check of an IK answer)."""
        return self.is_valid(q) and self.mesh_collision(q) is None

    def mesh_clearance(self, q) -> float:
        """Smallest distance (m) between enabled pairs of the original meshes and the obstacles (ms per call)."""
        q = self.robot.check_q(q)
        gm, gd, _ = self._meshes()
        pin.computeDistances(self.model, self.robot.data, gm, gd, q)
        return min((r.min_distance for r in gd.distanceResults), default=math.inf)

    # ---------------------------------------------------------------- motions
    def sample_count(self, q0: np.ndarray, q1: np.ndarray, resolution: float | None = None,
                     angular_resolution: float | None = None) -> int:
        """Pieces n ≥ 1 of the segment q0 → q1 so that each moves points ≤ resolution and coordinates ≤ angular_resolution."""
        step = np.abs(pin.difference(self.model, q0, q1))
        displacement = float(np.max(self._levers @ step)) if len(self._levers) else 0.0
        n = max(displacement / (resolution or self.resolution),
                float(np.max(step, initial=0.0)) / (angular_resolution or self.angular_resolution))
        return max(1, math.ceil(n - 1e-12))

    def _sample(self, q0: np.ndarray, q1: np.ndarray, t: float) -> np.ndarray:
        if self._linear:
            return q0 + t * (q1 - q0)
        return pin.interpolate(self.model, q0, q1, t)

    def motion_valid(self, q0, q1) -> bool:
        """The straight segment q0 → q1 (q0 assumed valid) is valid at every sample, q1 included.

        Samples are visited q1 first, then by bisection, so a blocked motion fails early.
        """
        q0, q1 = self.robot.check_q(q0, "q0"), self.robot.check_q(q1, "q1")
        return self.segment_free(q0, q1)

    def segment_free(self, q0: np.ndarray, q1: np.ndarray, resolution: float | None = None) -> bool:
        """:meth:`motion_valid` without validating q0 and q1 (a planner's hot path), optionally at another resolution (m)."""
        if not (self._within(q1) and self.collision_free(q1)):
            return False
        n = self.sample_count(q0, q1, resolution)
        if n == 1:
            return True
        order = _bisection_order(n)
        broad_phase, model, data = self._hulls()[2], self.model, self.robot.data
        # the base's box is convex: only a non-linear segment (a screw) can leave it between its ends
        box = None if self._linear else self.base_bounds
        if self._linear:  # all samples in one product
            samples = q0 + np.asarray(order, dtype=float)[:, None] / n * (q1 - q0)
        else:
            samples = (pin.interpolate(model, q0, q1, k / n) for k in order)
        for q in samples:
            if box is not None and not box.inside(q):
                return False
            self.checks += 1
            if pin.computeCollisions(model, data, broad_phase, q, True):
                return False
        return True

    def check_path(self, path, resolution: float = 1e-3, angular_resolution: float = 0.01) -> PathCheck:
        """Every sample of the piecewise-straight `path` (K x nq), on the original meshes.

        Each segment is cut so that no point of the collision geometry moves more than
        `resolution` (m) and no coordinate more than `angular_resolution` (rad or m) between
        samples; the first sample out of the limits (or the base bounds) or in contact is reported.
        """
        res = check_positive(resolution, "resolution (m)")
        ang = check_positive(angular_resolution, "angular_resolution (rad)")
        path = [self.robot.check_q(q, f"path[{i}]") for i, q in enumerate(np.atleast_2d(np.asarray(path, dtype=float)))]
        meshes = self._meshes()
        data, samples = self.robot.data, 0
        for i in range(len(path)):
            if i == 0:
                pieces = [path[0]]
            else:
                n = self.sample_count(path[i - 1], path[i], res, ang)
                pieces = (self._sample(path[i - 1], path[i], k / n) for k in range(1, n + 1))
            for q in pieces:
                samples += 1
                reason = self._limits_reason(q)
                if not reason and pin.computeCollisions(self.model, data, meshes[2], q, True):
                    pair = self._colliding_pair(q, *meshes[:2])
                    reason = f"'{pair[0]}' touches '{pair[1]}'"
                if reason:
                    return PathCheck(False, samples, max(i - 1, 0), q.copy(), reason)
        return PathCheck(True, samples)


def _broad_phase(model: pin.Model, gm: pin.GeometryModel, gd: pin.GeometryData):
    """Pinocchio's AABB-tree broad phase over (gm, gd): the same verdicts as every enabled pair checked."""
    return pin.BroadPhaseManager_DynamicAABBTreeCollisionManager(model, gm, gd)


@lru_cache(maxsize=256)
def _bisection_order(n: int) -> tuple[int, ...]:
    """Sample indices 1..n-1 of a segment in n pieces, midpoints of ever finer halves first."""
    order, spans = [], deque([(1, n - 1)])
    while spans:
        lo, hi = spans.popleft()
        if lo > hi:
            continue
        mid = (lo + hi) // 2
        order.append(mid)
        spans.extend(((lo, mid - 1), (mid + 1, hi)))
    return tuple(order)
