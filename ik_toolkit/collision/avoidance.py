"""Collision avoidance as a hard constraint: the velocity damper on pair distances.

For every pair closer than the influence distance d_i (Faverjon–Tournassoud 1987,
Kanoun et al. 2011):

    ḋ = J_d v ≥ −ξ (d − d_s − m) / (d_i − d_s)   ⇔   −J_d v ≤ ξ (d − d_s − m) / (d_i − d_s)

with d_s the safety distance, ξ the approach speed allowed at d_i (m/s) and m ≥ 0 the pair's
margin. The rate ξ/(d_i − d_s) is capped at 1/dt, so that the first-order prediction
d + J_d v·dt never crosses d_s + m. Pairs beyond d_i add no row.

The margin covers what that prediction misses: the second-order term of integrating v and,
on convex hulls, the switch of the closest features (a first-order effect that shows when a
link slides along an obstacle at speed: the UR5's wrist sank 2.5 mm below d_s = 10 mm over a
floor without it). Each step m_k becomes the largest of (a) 1.5 times the pair's last shortfall
below its prediction, measured at the new configuration, (b) how far the material points at its
last witness points slid along each other (the tangential part of their relative displacement),
(c) 10 % of how far the pair's bodies could move on the last step (the motion bound w·|Δq| of
:mod:`.motion_bound`), and (d) its previous value times 0.97. So the faster a link moves near an
obstacle, the more room it keeps. Self pairs keep at most 5 % of d_i − d_s (2 mm by default):
some sit at d_s by design (Talos's gripper fingers), and a larger margin would push them apart
at every step, against the tasks.

Pairs within their margin of d_s, or below it (in contact, in penetration), must separate,
each at s_k = min((d_s + m_k − d_k)/dt, ξ). Separating pairs can disagree: an obstacle squeezed
between two links asks them to move apart in opposite directions, and no v achieves both.
The separating pairs P therefore get the rates they can reach together: a small QP (the same
daqp backend) finds

    v* = argmin ‖J_P v − s‖² + μ‖v‖²   s.t.  J_P v ≥ 0 (none deeper), the other pairs' rows,
                                            the velocity limits and the joint-limit box,

and the rows require ḋ_k ≥ 0.9 min(J_k v*, s_k). A lone pair is pushed out at 0.9 s_k; a
squeezed pair is held where it is; v* satisfies every collision row, so collisions alone
never make the step infeasible (a JointLimits gain below 1 at a limit still can), and
the numbers stay finite.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..constraints.base import Constraint, Inequality
from ..constraints.joint import JointLimits
from ..errors import InvalidSettingError, check_positive
from ..solvers.qp import QProblem, make_backend, rescue
from .distance import CollisionModel, PairDistances, check_pairs

# A pair's margin above d_s (m, see the module doc): the largest of its last shortfall below the
# first-order prediction times _MARGIN_FACTOR, _SLIDE_FRACTION of how far its witness points slid,
# _MOTION_FRACTION of how far its bodies could move on the last step, and its previous margin times
# _MARGIN_DECAY (it outlives the motion that made it by about 1 / (1 − _MARGIN_DECAY) steps); at most
# _SELF_MARGIN_CAP · (d_i − d_s) for self pairs. Tuned on the UR5 sliding over a floor at its velocity
# limits (shortfalls up to 12 % of that motion bound), the Panda's self pairs and Talos reaching
# with its 887 self pairs (tests/test_collision.py, benchmarks/collision.py).
_MARGIN_FACTOR = 1.5
_SLIDE_FRACTION = 1.0
_MOTION_FRACTION = 0.1
_SELF_MARGIN_CAP = 0.05
_MARGIN_DECAY = 0.97
_RATE_MARGIN = 0.9  # fraction of the jointly reachable separation rate that is required


class CollisionAvoidance(Constraint):
    """Keep the simplified geometries of ``CollisionModel.of(robot)`` (which enclose the URDF's meshes)
    at least d_s apart, with a margin for what a first-order step misses (see the module doc).

    Args:
        safety_distance: d_s ≥ 0 (m), the closest any pair may come.
        influence_distance: d_i > d_s (m); pairs farther apart are not constrained (nor computed).
        pairs: ``"self"`` (robot–robot pairs the SRDF leaves enabled), ``"environment"``
            (robot–obstacle) or ``"both"``.
        approach_speed: ξ > 0 (m/s), the approach speed allowed at d_i, falling linearly to 0 at d_s.

    After each ``compute`` the distances it used are in :attr:`last` (a PairDistances:
    names, signed distances, witness points, normals, Jacobians) for inspection.

    Where DifferentialIK runs its step in the compiled core (solvers/compiled.py), the same rows,
    margins, separation and check after the step run there, in one call (:class:`CompiledRows`).
    """

    rank = 3

    def __init__(self, safety_distance: float = 0.01, influence_distance: float = 0.05, pairs: str = "both",
                 approach_speed: float = 0.5):
        self.safety_distance = check_positive(safety_distance, "CollisionAvoidance safety_distance (m)", allow_zero=True)
        self.influence_distance = check_positive(influence_distance, "CollisionAvoidance influence_distance (m)")
        if self.safety_distance >= self.influence_distance:
            raise InvalidSettingError(
                f"CollisionAvoidance: safety_distance ({safety_distance} m) must be smaller than "
                f"influence_distance ({influence_distance} m)"
            )
        self.pairs = check_pairs(pairs)
        self.approach_speed = check_positive(approach_speed, "CollisionAvoidance approach_speed (m/s)")
        self._last: PairDistances | None = None
        self._compiled: CompiledRows | None = None  # where the compiled step computes the rows (its last pairs)
        self._self_cap = _SELF_MARGIN_CAP * (self.influence_distance - self.safety_distance)  # (m)
        self._separation_qp = make_backend("daqp")
        self._joint_box: JointLimits | None = None  # the widest joint-limit box (gain 1), for separation
        self._margin = np.zeros(0)  # per pair of CollisionModel.of(robot): the margin kept above d_s (m)
        self._previous = None  # the last compute: q, its pairs (indices, distances, Jacobians, witness points,
        #                        normals) and the placements of their joints

    def bind(self, robot) -> "CollisionAvoidance":
        CollisionModel.of(robot)  # build the simplified geometry now rather than in the first step
        self._joint_box = JointLimits().bind(robot)
        return self

    @property
    def last(self) -> PairDistances | None:
        """The pairs of the last step's rows (None before the first)."""
        if self._compiled is not None and self._compiled.fresh:
            self._last = self._compiled.last()
        return self._last

    def compiled_rows(self, robot, module) -> "CompiledRows":
        """These rows in the compiled core `module` (ik_toolkit._core), for a compiled step of `robot`
        (its margins start afresh); :attr:`last` then reads the core's pairs."""
        self._compiled = CompiledRows(self, robot, module)
        return self._compiled

    def compute(self, robot, q, dt, v_prev) -> Inequality | None:
        near = CollisionModel.of(robot).compute(robot, self.pairs, self.influence_distance)
        margin = self._margins(robot, near, dt)
        self._last, self._compiled = near, None
        if len(near) == 0:
            return None
        d_s, d_i = self.safety_distance, self.influence_distance
        rate = min(self.approach_speed / (d_i - d_s), 1.0 / dt)  # 1/s
        margin = np.where(near.environment, margin, np.minimum(margin, self._self_cap))
        gap = near.distance - d_s - margin  # what the first-order step may still close (m)
        h = rate * gap
        G = -near.jacobian
        inside = gap < 0.0  # within the margin of d_s, or below: pushed back out
        if inside.any():
            wanted = np.minimum(-gap[inside] / dt, self.approach_speed)
            h[inside] = -self._shared_separation(robot, q, dt, -G[inside], wanted, G[~inside], h[~inside])
        return Inequality(G, h)

    def _margins(self, robot, near, dt: float) -> np.ndarray:
        """The margins m (m) of the pairs of `near`, updated from the motion since the last call
        (see the module doc); a motion no step of `dt` could make (a new start) teaches nothing."""
        collision = CollisionModel.of(robot)
        if self._margin.shape[0] != collision.n_pairs:  # (obstacles added or removed: new pair indices)
            self._margin, self._previous = np.zeros(collision.n_pairs), None
        self._margin *= _MARGIN_DECAY
        previous, q, index = self._previous, robot.q, near.pair_index
        joints = collision.pair_joints(index)
        placements = {j: robot.data.oMi[j].homogeneous for j in set(joints[0].tolist() + joints[1].tolist())}
        if previous is not None and len(near):
            step = pin.difference(robot.model, previous[0], q)
            common, now, then = np.intersect1d(index, previous[1], assume_unique=True, return_indices=True)
            if common.size and not np.count_nonzero(np.abs(step) > robot.velocity_limit * (1.001 * dt) + 1e-12):
                _, _, distance, jacobian, point_a, point_b, normal, placed = previous
                shortfall = distance[then] + np.dot(jacobian[then], step) - near.distance[now]  # > 0: lower than predicted
                motion = self._motion_margin(collision, previous, common, now, then, step, joints, placements)
                self._margin[common] = np.maximum(self._margin[common], np.maximum(_MARGIN_FACTOR * shortfall, motion))
        self._previous = (q.copy(), index, near.distance, near.jacobian, near.point_a, near.point_b, near.normal, placements)
        return self._margin[index]

    @staticmethod
    def _motion_margin(collision, previous, pairs, now, then, step, joints, placements) -> np.ndarray:
        """The margin (m) the last motion asks of pairs `pairs` (rows `now` of this call, `then` of the
        last): the larger of how far the material points at their last witness points slid along
        each other and _MOTION_FRACTION of how far their bodies could move."""
        point_a, point_b, normal, placed = previous[4][then], previous[5][then], previous[6][then], previous[7]
        moved = np.zeros_like(point_a)
        for side, points, sign in ((joints[0][now], point_a, 1.0), (joints[1][now], point_b, -1.0)):
            before = np.array([placed[j] for j in side.tolist()])
            after = np.array([placements[j] for j in side.tolist()])
            local = np.einsum("kji,kj->ki", before[:, :3, :3], points - before[:, :3, 3])
            moved += sign * (np.einsum("kij,kj->ki", after[:, :3, :3], local) + after[:, :3, 3] - points)
        slide = np.linalg.norm(moved - np.sum(moved * normal, axis=1)[:, None] * normal, axis=1)
        return np.maximum(_SLIDE_FRACTION * slide, _MOTION_FRACTION * collision.motion_bound(pairs, step))

    def _shared_separation(self, robot, q, dt, J, wanted, G_other, h_other) -> np.ndarray:
        """Rates (m/s) the separating rows J (∂d/∂q) reach together, at most `wanted` (see module doc)."""
        if self._joint_box is None:
            self.bind(robot)
        box = self._joint_box.compute(robot, q, dt, None)
        vmax = robot.velocity_limit
        H = J.T @ J
        H.flat[:: H.shape[0] + 1] += 1e-6 * max(float(np.max(np.diag(H))), 1e-12)
        qp = QProblem(H, -J.T @ wanted, np.maximum(box.lower, -vmax), np.minimum(box.upper, vmax),
                      np.vstack((-J, G_other)), np.concatenate((np.zeros(len(wanted)), h_other)))
        solution = self._separation_qp.solve(qp)
        if solution.x is None or not solution.success:  # (a tiny J: H ~ 1e-6, which DAQP calls nonconvex)
            solution = rescue(qp)
        if solution.x is None or not np.all(np.isfinite(solution.x)):
            return np.zeros_like(wanted)  # hold: v = 0 satisfies ḋ ≥ 0 and every other row
        # Ask a little less than v* reaches, and nothing where it reaches next to nothing:
        # nearly opposed rows then keep slack, which active-set solvers need to not cycle.
        rates = _RATE_MARGIN * np.clip(J @ solution.x, 0.0, wanted)
        return np.where(rates > 1e-3 * wanted, rates, 0.0)

    checked_after_step = True

    def holds(self, robot, q, q_next) -> bool:
        """No pair's real-time distance at q_next below 0, or below its distance at q when it was
        already below 0 there (separating takes steps). The distances at q_next are those the
        next step's ``compute`` reads (cached on the configuration)."""
        now = CollisionModel.of(robot).compute(robot, self.pairs, self.influence_distance)
        deep = now.distance < 0.0
        if not deep.any():
            return True
        before = self.last
        if before is None or not len(before):
            return False
        was = dict(zip(before.pair_index.tolist(), before.distance.tolist()))
        return all(d >= min(0.0, was.get(k, 0.0)) - 1e-9 for k, d in zip(now.pair_index[deep].tolist(), now.distance[deep].tolist()))

    def __repr__(self) -> str:
        return (f"CollisionAvoidance(pairs={self.pairs!r}, safety_distance={self.safety_distance}, "
                f"influence_distance={self.influence_distance}, approach_speed={self.approach_speed})")


class CompiledRows:
    """A CollisionAvoidance's rows in the compiled core (src/core/collision_avoidance.hpp), built
    from ``CollisionModel.of(robot)`` with the robot's obstacles, and kept in step with them: a
    moved obstacle's pose is passed on before the next step, an added or removed one rebuilds it
    (the margins start afresh, as on the Python path)."""

    def __init__(self, avoidance: CollisionAvoidance, robot, module):
        self.avoidance, self.robot, self.module = avoidance, robot, module
        self.fresh = False  # the core's last pairs are newer than avoidance._last
        self._build()

    def _build(self) -> None:
        a, robot, obstacles = self.avoidance, self.robot, self.robot.obstacles
        self.collision = CollisionModel.of(robot)
        lim = robot.limits
        self.core = self.module.CollisionAvoidance(
            robot.model, **self.collision.core_arrays(obstacles, a.pairs), safety_distance=a.safety_distance,
            influence_distance=a.influence_distance, approach_speed=a.approach_speed, self_margin_cap=a._self_cap,
            velocity_limit=robot.velocity_limit, q_index=lim.q_index.tolist(), v_index=lim.v_index.tolist(),
            lower=lim.lower, upper=lim.upper, tolerance=a._separation_qp.tolerance)
        self._structure = (id(obstacles), obstacles.structure_version)
        self._poses = obstacles.pose_version

    def sync(self) -> bool:
        """Pass on the obstacles' changes since the last call; True when the core object was rebuilt."""
        obstacles = self.robot.obstacles
        if (id(obstacles), obstacles.structure_version) != self._structure:
            self._build()
            return True
        if obstacles.pose_version != self._poses:
            for i, obs in enumerate(obstacles):
                self.core.move_obstacle(i, obs.placement.rotation, obs.placement.translation)
            self._poses = obstacles.pose_version
        return False

    def rows(self, q: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(G, h) at q (valid) over dt, from the core's own kinematics (the margins advance as in a
        step; the compiled step calls the core directly, with its kinematics)."""
        self.sync()
        G, h = self.core.rows(q, dt)
        self.fresh = True
        return G, h

    def last(self) -> PairDistances:
        """The core's pairs of its last rows, as CollisionModel.compute gives them."""
        self.fresh = False
        index, distance, point_a, point_b, normal, jacobian = self.core.last()
        index = index.astype(int)
        c = self.collision
        return PairDistances(c._name_first[index], c._name_second[index], c._environment[index], index, distance,
                             point_a, point_b, normal, jacobian, float(self.avoidance.influence_distance))
