"""Signed distances, witness points and distance Jacobians of the pairs near contact.

Conventions (pinned down by tests/test_collision.py against coal 3):

- a pair is (a, b) with a a robot body and b a robot body or an obstacle;
- ``distance`` d is signed: > 0 apart, < 0 in penetration (coal's EPA depth);
- ``normal`` n is the unit vector from a towards b, in penetration too (moving b along n
  separates the pair); the witness points satisfy ``p_b = p_a + d n`` (world, m);
- the Jacobian of d along the tangent space is ``J_d = nᵀ (J_{p_b} − J_{p_a})`` with
  the witness points held fixed on their bodies (the derivative of d where the closest
  points are unique).

Only pairs closer than an *activation distance* are computed by coal. Every pair keeps a
lower bound L of its distance, valid at the last configuration: after a step Δ it drops by
the motion bound of :mod:`.motion_bound` (and by the displacement of a moved obstacle).
When many pairs are then below the activation distance, L is raised to the gap between
bounding spheres ``|c_a − c_b| − r_a − r_b`` (and, for an obstacle, between the robot
sphere and the obstacle's own box); coal runs only where L is still below, and sets L to
the exact distance. Pairs far apart thus cost a few vectorised floating-point operations.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, replace

import coal
import numpy as np
import pinocchio as pin

from ..errors import InvalidSettingError, check_choice
from .geometry import bounding_sphere, check_kind, simplify
from .motion_bound import coordinate_levers, pair_weights, placement_displacement
from ..obstacles import ObstacleSet

PAIR_KINDS = ("self", "environment", "both")
_LEVI_CIVITA = np.zeros((3, 3, 3))
_LEVI_CIVITA[0, 1, 2] = _LEVI_CIVITA[1, 2, 0] = _LEVI_CIVITA[2, 0, 1] = 1.0
_LEVI_CIVITA[0, 2, 1] = _LEVI_CIVITA[2, 1, 0] = _LEVI_CIVITA[1, 0, 2] = -1.0
_LEVI_CIVITA = _LEVI_CIVITA.reshape(3, 9)  # (p × n)_i = Σ_jk ε_ijk p_j n_k
# Below this many rows left by the motion bound, coal (1-3 µs a pair) costs less than the
# ~30 µs of numpy calls of the sphere and box tests, so the rows go straight to coal.
_SPHERE_TEST_MIN_ROWS = 24
_GJK_TOLERANCE = 1e-10


def check_pairs(pairs: str) -> str:
    return check_choice(pairs, PAIR_KINDS, "pair selection")


@dataclass(frozen=True)
class PairDistances:
    """The pairs nearer than the activation distance at one configuration (K rows).

    Attributes:
        name_a, name_b: (K,) geometry names (b may be an obstacle name).
        environment: (K,) True for robot–obstacle pairs.
        pair_index: (K,) index of the pair in ``CollisionModel.pair_names``.
        distance: (K,) signed distance d (m), negative in penetration.
        point_a, point_b: (K, 3) witness points in the world (m), ``p_b = p_a + d n``.
        normal: (K, 3) unit normal from a towards b (world axes).
        jacobian: (K, nv) ∂d/∂q in the tangent space (m per rad or m).
        activation_distance: pairs at or beyond it are left out (m).
    """

    name_a: np.ndarray
    name_b: np.ndarray
    environment: np.ndarray
    pair_index: np.ndarray
    distance: np.ndarray
    point_a: np.ndarray
    point_b: np.ndarray
    normal: np.ndarray
    jacobian: np.ndarray
    activation_distance: float

    def __len__(self) -> int:
        return len(self.distance)

    @property
    def min_distance(self) -> float:
        """Smallest signed distance (m); inf when no pair is within the activation distance."""
        return float(self.distance.min()) if len(self.distance) else float("inf")

    def closest(self, count: int = 1) -> list[tuple[str, str, float]]:
        """The `count` closest pairs as (name_a, name_b, distance), nearest first."""
        order = np.argsort(self.distance)[:count]
        return [(self.name_a[k], self.name_b[k], float(self.distance[k])) for k in order]

    def select(self, rows: np.ndarray, activation_distance: float | None = None) -> "PairDistances":
        """The rows `rows` (boolean mask or indices) as a new PairDistances."""
        rows = np.flatnonzero(rows) if rows.dtype == bool else rows
        return PairDistances(
            self.name_a[rows], self.name_b[rows], self.environment[rows],
            self.pair_index[rows], self.distance[rows], self.point_a[rows], self.point_b[rows], self.normal[rows],
            self.jacobian[rows], self.activation_distance if activation_distance is None else activation_distance,
        )


# original collision geometry (pinocchio.GeometryModel) -> {(kind, ignore_adjacent): CollisionModel}
_BUILT: "weakref.WeakKeyDictionary[pin.GeometryModel, dict]" = weakref.WeakKeyDictionary()


class CollisionModel:
    """Simplified robot geometry, the robot's obstacles mirrored into it, and distance queries.

    ``geometry_model`` holds the simplified robot objects (one per link, see
    :func:`~ik_toolkit.collision.geometry.simplify`; ``members[i]`` lists the objects of
    ``robot.collision_model`` that object i encloses) with the self pairs of
    ``robot.collision_model`` (the URDF pairs minus those the SRDF disables), then one
    object per obstacle (attached to the world) with a pair between the obstacle and every
    robot body that can move. It is rebuilt from ``robot.obstacles`` whenever
    obstacles are added or removed; moving one only copies its pose.

    No state lives on the Robot's Pinocchio model; distances are computed from the
    ``data`` of the robot passed to :meth:`compute` after its ``update(q)``.

    Args:
        model, collision_model: the robot's kinematic model and original collision geometry.
        kind: ``"convex"``, ``"capsule"`` or ``"mesh"`` (see :mod:`.geometry`).
        ignore_adjacent: drop the self pairs of bodies on a joint and its parent (what an
            SRDF marks "Adjacent"), for robots that come without an SRDF.
    """

    @classmethod
    def of(cls, robot) -> "CollisionModel":
        """The real-time collision geometry of `robot`: shapes enclosing ``robot.collision_model``'s
        (kind ``robot.collision_geometry``), with its pairs (without an SRDF, minus those of adjacent
        links), plus ``robot.obstacles``. Built on first use and shared by the robot's copies (kept
        per original geometry and kind, not on the robot: the robot knows nothing of collision)."""
        from ..robot import as_robot

        original = as_robot(robot).collision_model
        key = (robot.collision_geometry, robot.srdf is None)
        built = _BUILT.setdefault(original, {})
        if key not in built:
            built[key] = cls(robot.model, original, robot.collision_geometry, ignore_adjacent=robot.srdf is None)
        return built[key]

    def __init__(self, model: pin.Model, collision_model: pin.GeometryModel, kind: str = "convex",
                 ignore_adjacent: bool = False):
        self.kind = check_kind(kind)
        self.robot_geometry, self.members = simplify(collision_model, kind)
        if ignore_adjacent:  # no SRDF: drop the pairs of links joined by one joint, which touch by design
            self.robot_geometry = _without_adjacent_pairs(model, self.robot_geometry)
        self.nv = model.nv
        self.n_robot_geometries = self.robot_geometry.ngeoms
        self.n_self_pairs = len(self.robot_geometry.collisionPairs)
        # mask[j, i] = 1 when velocity coordinate i moves joint j (i belongs to an ancestor of j or j).
        self._support_mask = np.zeros((model.njoints, model.nv))
        for j in range(1, model.njoints):
            for k in model.supports[j]:
                if k > 0:
                    self._support_mask[j, model.idx_vs[k]:model.idx_vs[k] + model.nvs[k]] = 1.0
        spheres = []
        for obj in self.robot_geometry.geometryObjects:
            s = bounding_sphere(obj.geometry)
            spheres.append((obj.placement.act(s.centre), s.radius))  # centre in the parent joint's frame
        self._robot_centre = np.array([c for c, _ in spheres]).reshape(-1, 3)
        self._robot_radius = np.array([r for _, r in spheres])
        self._robot_joint = np.array([o.parentJoint for o in self.robot_geometry.geometryObjects], dtype=int)
        self._moving_geometries = np.flatnonzero(self._robot_joint > 0)
        # Poses are read once per joint (reading one costs ~0.4 µs) and gathered per geometry.
        joints, self._moving_slot = np.unique(self._robot_joint[self._moving_geometries], return_inverse=True)
        self._moving_joints = joints.tolist()
        self._moving_centre = np.hstack((self._robot_centre[self._moving_geometries],
                                         np.ones((len(self._moving_geometries), 1))))[:, :, None]  # homogeneous
        extent = np.linalg.norm(self._robot_centre, axis=1) + self._robot_radius
        self._levers = coordinate_levers(model, self._robot_joint, extent)
        self._cache: tuple | None = None
        self._bound_owner = None  # the robot data the lower bounds refer to
        self._build(ObstacleSet())

    # -------------------------------------------------------------- obstacles
    def _build(self, obstacles: ObstacleSet) -> None:
        """Mirror the obstacle set into a fresh geometry model (called on add/remove only)."""
        gm = pin.GeometryModel(self.robot_geometry)  # shares the (immutable) shapes
        movable = [g for g in range(self.n_robot_geometries) if self._robot_joint[g] > 0]
        radius = list(self._robot_radius)
        obstacle_centres = []
        self._obstacle_pose, self._obstacle_extent, self._obstacle_rows = [], [], []
        box_min, box_max = [], []  # each obstacle's axis-aligned box in its own frame
        for obs in obstacles:
            index = gm.addGeometryObject(pin.GeometryObject(obs.name, 0, 0, obs.placement, obs.geometry))
            for g in movable:
                gm.addCollisionPair(pin.CollisionPair(g, index))
            sphere = bounding_sphere(obs.geometry)
            obstacle_centres.append(sphere.centre)
            radius.append(sphere.radius)
            self._obstacle_pose.append(pin.SE3(obs.placement))
            obs.geometry.computeLocalAABB()
            box_min.append(np.array(obs.geometry.aabb_local.min_))
            box_max.append(np.array(obs.geometry.aabb_local.max_))
            self._obstacle_extent.append(float(np.linalg.norm(sphere.centre) + sphere.radius))
        self.geometry_model = gm
        self.geometry_data = gm.createData()
        for request in self.geometry_data.distanceRequests:
            # coal's default 1e-6 leaves distance noise that swamps finite differences; the
            # tighter tolerance costs nothing measurable on convex shapes. GJK starts from the
            # pair's last answer (its direction and support vertices): on Talos's hulls of up to
            # 950 vertices that halves a call.
            request.gjk_tolerance = _GJK_TOLERANCE
            request.epa_tolerance = _GJK_TOLERANCE
            request.gjk_initial_guess = coal.GJKInitialGuess.CachedGuess
        self._names = [o.name for o in gm.geometryObjects]
        self._first = np.array([p.first for p in gm.collisionPairs], dtype=int)
        self._second = np.array([p.second for p in gm.collisionPairs], dtype=int)
        names = np.array(self._names, dtype=object)
        self._name_first, self._name_second = names[self._first], names[self._second]
        self._environment = self._second >= self.n_robot_geometries
        self._joint = np.concatenate((self._robot_joint, np.zeros(len(obstacles), dtype=int)))
        self._radius = np.array(radius)
        self._reach = self._radius[self._first] + self._radius[self._second]  # per pair: r_a + r_b
        self._reach_list = self._reach.tolist()  # no penetration is deeper than r_a + r_b
        self._empty = {0.0: PairDistances(names[:0], names[:0], np.zeros(0, dtype=bool), np.zeros(0, dtype=int), np.zeros(0),
                                          np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, self.nv)), 0.0)}
        self._obstacle_centre_local = np.array(obstacle_centres).reshape(-1, 3)
        self._obstacle_box_min, self._obstacle_box_max = np.array(box_min).reshape(-1, 3), np.array(box_max).reshape(-1, 3)
        self._obstacle_rotation = np.array([M.rotation for M in self._obstacle_pose]).reshape(-1, 3, 3)
        self._obstacle_translation = np.array([M.translation for M in self._obstacle_pose]).reshape(-1, 3)
        # World centres of the bounding spheres: fixed bodies now, moving bodies every step, obstacles on move.
        self._centre = np.concatenate((self._robot_centre, self._obstacle_centre_local))
        self._pair_rows = {kind: np.flatnonzero(sel) for kind, sel in
                           (("self", ~self._environment), ("environment", self._environment),
                            ("both", np.ones(len(self._first), dtype=bool)))}
        self._obstacle_rows = [np.flatnonzero(self._second == self.n_robot_geometries + i) for i in range(len(obstacles))]
        self._weights = pair_weights(self._levers, self._support_mask, self._first, self._second, self._joint)
        self._mask_a, self._mask_b = self._support_mask[self._joint[self._first]], self._support_mask[self._joint[self._second]]
        self._structure = (id(obstacles), obstacles.structure_version)
        self._poses = None
        self._cache = None
        self._bound_owner = None

    def _sync(self, obstacles: ObstacleSet) -> None:
        if (id(obstacles), obstacles.structure_version) != self._structure:
            self._build(obstacles)
        if obstacles.pose_version != self._poses:
            base = self.n_robot_geometries
            for i, obs in enumerate(obstacles):
                self.geometry_model.geometryObjects[base + i].placement = obs.placement
                self._centre[base + i] = obs.placement.act(self._obstacle_centre_local[i])
                if self._bound_owner is not None:
                    self._lower[self._obstacle_rows[i]] -= placement_displacement(
                        self._obstacle_pose[i], obs.placement, self._obstacle_extent[i])
                self._obstacle_pose[i] = pin.SE3(obs.placement)
                self._obstacle_rotation[i], self._obstacle_translation[i] = obs.placement.rotation, obs.placement.translation
            self._poses = obstacles.pose_version
            self._cache = None

    def mirror(self, obstacles: ObstacleSet) -> pin.GeometryModel:
        """``geometry_model`` with `obstacles` mirrored in (rebuilt or moved as needed), for direct coal queries."""
        self._sync(obstacles)
        return self.geometry_model

    @property
    def levers(self) -> np.ndarray:
        """ρ (nv x G): how far (m) a point of robot object g can move per unit of coordinate i (see motion_bound)."""
        return self._levers

    @property
    def n_pairs(self) -> int:
        """How many pairs (self pairs, then robot–obstacle pairs): the range of ``pair_index``."""
        return len(self._first)

    @property
    def pair_names(self) -> list[tuple[str, str]]:
        """(name_a, name_b) of every pair, self pairs first."""
        return [(self._names[a], self._names[b]) for a, b in zip(self._first, self._second)]

    # -------------------------------------------------------------- distances
    def compute(self, robot, pairs: str = "both", activation_distance: float = np.inf) -> PairDistances:
        """Pairs of kind `pairs` closer than `activation_distance` (m) at the robot's last update.

        Results are cached on (configuration, obstacle poses, pair kind): a constraint and
        a task asking at the same configuration share one computation.
        """
        self._sync(robot.obstacles)
        key = (id(robot.data), robot.q.tobytes(), pairs, self._structure, self._poses)
        if self._cache is not None:
            cached_key, cached = self._cache
            if cached_key == key and activation_distance <= cached.activation_distance:
                if activation_distance == cached.activation_distance:
                    return cached
                return cached.select(cached.distance < activation_distance, activation_distance)
        self._advance_bounds(robot)
        result = self._compute(robot, self._pair_rows[pairs], activation_distance)
        self._cache = (key, result)
        return result

    def core_arrays(self, obstacles: ObstacleSet, pairs: str) -> dict:
        """What the compiled core's CollisionAvoidance (src/core/collision_distance.hpp) reads of this
        geometry with `obstacles` mirrored in, as keyword arguments: the geometry model, the sphere
        centres (robot objects in their joint's frame, obstacles in their own), radii, the obstacles'
        boxes and extents, the pairs' motion-bound weights, and the rows of kind `pairs`."""
        gm = self.mirror(obstacles)
        return dict(geometry_model=gm, n_robot_geometries=self.n_robot_geometries, n_self_pairs=self.n_self_pairs,
                    weights=self._weights, radius=self._radius,
                    centre=np.concatenate((self._robot_centre, self._obstacle_centre_local)),
                    box_min=self._obstacle_box_min, box_max=self._obstacle_box_max,
                    extent=np.array(self._obstacle_extent, dtype=float), rows=self._pair_rows[pairs].tolist())

    def motion_bound(self, pair_index: np.ndarray, step: np.ndarray) -> np.ndarray:
        """How far (m), at most, the distance of pairs `pair_index` changes over a tangent step (nv,)
        (the bound of :mod:`.motion_bound`, w·|step|)."""
        return self._weights[pair_index] @ np.abs(step)

    def pair_joints(self, pair_index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The joints that carry the two sides of pairs `pair_index` (0: the world, for obstacles)."""
        return self._joint[self._first[pair_index]], self._joint[self._second[pair_index]]

    def _advance_bounds(self, robot) -> None:
        """Lower the distance bounds by the largest change the motion since the last call allows."""
        if self._bound_owner != id(robot.data):
            self._lower = np.full(len(self._first), -np.inf)
            self._bound_owner = id(robot.data)
        else:
            step = np.abs(pin.difference(robot.model, self._bound_q, robot.q))
            self._lower -= self._weights @ step
        self._bound_q = robot.q.copy()

    def _candidates(self, robot, rows: np.ndarray, activation_distance: float) -> np.ndarray:
        """Pairs among `rows` whose distance bound is below the activation distance."""
        if not np.isfinite(activation_distance) or len(rows) == 0:
            return rows
        lower = self._lower[rows]
        maybe = lower < activation_distance
        rows = rows[maybe]
        if len(rows) < _SPHERE_TEST_MIN_ROWS:
            return rows
        centre = self._update_centres(robot)
        a = self._first[rows]
        delta = centre[a] - centre[self._second[rows]]
        gap = np.sqrt(np.einsum("ij,ij->i", delta, delta)) - self._reach[rows]
        env = np.flatnonzero(rows >= self.n_self_pairs)  # obstacle pairs come last
        if len(env):  # a table's sphere is useless: bound by the robot sphere's gap to the obstacle's box
            o = self._second[rows[env]] - self.n_robot_geometries
            local = np.einsum("kji,kj->ki", self._obstacle_rotation[o], centre[a[env]] - self._obstacle_translation[o])
            outside = local - np.minimum(np.maximum(local, self._obstacle_box_min[o]), self._obstacle_box_max[o])
            box_gap = np.sqrt(np.einsum("ij,ij->i", outside, outside)) - self._radius[a[env]]
            gap[env] = np.maximum(gap[env], box_gap)
        lower = np.maximum(lower[maybe], gap)
        self._lower[rows] = lower
        return rows[lower < activation_distance]

    def _update_centres(self, robot) -> np.ndarray:
        """World centres of all bounding spheres (G x 3) at the robot's last update."""
        oMi = robot.data.oMi.tolist()  # one call: indexing the bound vector costs ~0.6 µs per item
        poses = np.array([oMi[j].homogeneous for j in self._moving_joints])[self._moving_slot]
        centre = self._centre
        centre[self._moving_geometries] = np.matmul(poses[:, :3], self._moving_centre)[:, :, 0]
        return centre

    def _compute(self, robot, rows: np.ndarray, activation_distance: float) -> PairDistances:
        candidates = self._candidates(robot, rows, activation_distance)
        gm, gd = self.geometry_model, self.geometry_data
        if len(candidates):
            pin.updateGeometryPlacements(robot.model, robot.data, gm, gd)
        kept, dist, pa, normal, bad = [], [], [], [], []
        lower, deepest, requests = self._lower, self._reach_list, gd.distanceRequests
        for k in candidates.tolist():
            res = pin.computeDistance(gm, gd, k)
            requests[k].updateGuess(res)
            d = res.min_distance
            lower[k] = d
            if d < activation_distance or d != d:  # NaN is kept, for repair
                n, p = res.normal, res.getNearestPoint1()
                if not (d > -deepest[k] and abs(n @ n - 1.0) < 1e-6 and p @ p < 1e12):  # NaN fails these too
                    bad.append(len(kept))
                kept.append(k)
                dist.append(d)
                pa.append(p)
                normal.append(n)
        if not kept:
            empty = self._empty.get(activation_distance)
            if empty is None:  # dataclasses.replace costs ~10 µs: keep one per activation distance
                empty = self._empty[activation_distance] = replace(self._empty[0.0], activation_distance=float(activation_distance))
            return empty
        kept = np.array(kept, dtype=int)
        dist = np.array(dist, dtype=float)
        pa = np.array(pa, dtype=float)
        normal = np.array(normal, dtype=float)
        if bad:
            self._repair(robot, kept, np.array(bad), dist, pa, normal)
            lower[kept] = dist
        pb = pa + dist[:, None] * normal
        return PairDistances(
            self._name_first[kept], self._name_second[kept], self._environment[kept], kept, dist, pa, pb, normal,
            self._jacobian(robot, kept, pa, pb, normal), float(activation_distance),
        )

    def _repair(self, robot, kept: np.ndarray, bad: np.ndarray, dist: np.ndarray, pa: np.ndarray, normal: np.ndarray) -> None:
        """Replace, in place, rows `bad` that coal could not resolve by the bounding-sphere estimate.

        coal 3's EPA can fail in deep penetration (it then reports −DBL_MAX) and a normal
        may be degenerate at exact contact. There d = |c_b − c_a| − r_a − r_b (a lower bound
        of the distance), n = (c_b − c_a)/|c_b − c_a| and p_a = c_a + r_a n, so the pair is
        still pushed apart, with finite numbers.
        """
        self._update_centres(robot)
        a, b = self._first[kept[bad]], self._second[kept[bad]]
        delta = self._centre[b] - self._centre[a]
        length = np.linalg.norm(delta, axis=1)
        n = np.where(length[:, None] > 1e-12, delta / np.maximum(length, 1e-12)[:, None], np.array([0.0, 0.0, 1.0]))
        dist[bad] = length - self._radius[a] - self._radius[b]
        pa[bad] = self._centre[a] + self._radius[a][:, None] * n
        normal[bad] = n

    def _jacobian(self, robot, kept: np.ndarray, pa: np.ndarray, pb: np.ndarray, normal: np.ndarray) -> np.ndarray:
        """J_d = nᵀ(J_{p_b} − J_{p_a}) for every kept pair (K x nv).

        With the WORLD joint Jacobian (spatial velocity at the world origin, filled by
        ``computeJointJacobians`` in ``Robot.update``), a point p on joint j moves at
        v + ω × p, so nᵀ J_p = [n; p × n]ᵀ J6 restricted to the support of j.
        """
        if len(kept) == 0:
            return np.zeros((0, self.nv))
        K = len(kept)
        J6 = robot.data.J
        points, normals = np.concatenate((pa, pb)), np.concatenate((normal, normal))
        # (p × n)ᵀ J_ang = vec(p nᵀ)ᵀ (Eᵀ J_ang) with E the Levi-Civita symbol as a 3 x 9 matrix:
        # two products instead of np.cross, which costs ~15 µs on such small arrays.
        moments = (points[:, :, None] * normals[:, None, :]).reshape(-1, 9)
        rates = normals @ J6[:3] + moments @ (_LEVI_CIVITA.T @ J6[3:])
        return rates[K:] * self._mask_b[kept] - rates[:K] * self._mask_a[kept]

    def distances(self, robot, q=None, pairs: str = "both", max_distance: float = np.inf) -> PairDistances:
        """All pairs of kind `pairs` nearer than `max_distance` (m), at `q` or the last update.

        For inspection and plotting; `q` is validated and the robot updated if given.
        """
        check_pairs(pairs)
        if not float(max_distance) > 0:
            raise InvalidSettingError(f"max_distance must be > 0 (m, inf for every pair), got {max_distance!r}")
        if q is not None:
            robot.update(robot.check_q(q))
        return self.compute(robot, pairs, max_distance)


def _without_adjacent_pairs(model: pin.Model, geometry: pin.GeometryModel) -> pin.GeometryModel:
    """A copy of `geometry` without the pairs of objects on a joint and its parent joint."""
    kept = pin.GeometryModel()
    for obj in geometry.geometryObjects:
        kept.addGeometryObject(obj)
    for pair in geometry.collisionPairs:
        ja, jb = geometry.geometryObjects[pair.first].parentJoint, geometry.geometryObjects[pair.second].parentJoint
        if model.parents[ja] != jb and model.parents[jb] != ja:
            kept.addCollisionPair(pin.CollisionPair(pair.first, pair.second))
    return kept
