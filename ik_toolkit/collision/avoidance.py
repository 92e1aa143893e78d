"""Collision avoidance as a hard constraint: the velocity damper on pair distances.

For every pair closer than the influence distance d_i (Faverjon–Tournassoud 1987,
Kanoun et al. 2011):

    ḋ = J_d v ≥ −ξ (d − d_s) / (d_i − d_s)     ⇔     −J_d v ≤ ξ (d − d_s) / (d_i − d_s)

with d_s the safety distance and ξ the approach speed allowed at d_i (m/s). The rate
ξ/(d_i − d_s) is capped at 1/dt so that, to first order, one step never crosses d_s.
Pairs beyond d_i add no row.

Below d_s (in contact, in penetration) the pairs must separate, each at
s_k = min(rate·(d_s − d_k), ξ). Within 5 % of d_i − d_s below d_s, where linearisation
errors leave pairs that slide along d_s, a pair is only held (ḋ ≥ 0). Separating pairs
can disagree: an obstacle squeezed between two links asks them to move apart in opposite
directions, and no v achieves both. The separating pairs P therefore get the rates they
can reach together: a small QP (the same daqp backend) finds

    v* = argmin ‖J_P v − s‖² + μ‖v‖²   s.t.  J_P v ≥ 0 (none deeper), the other pairs' rows,
                                            the velocity limits and the joint-limit box,

and the rows require ḋ_k ≥ 0.9 min(J_k v*, s_k). A lone pair is pushed out at 0.9 s_k; a
squeezed pair is held where it is; v* satisfies every collision row, so collisions alone
never make the step infeasible (a JointLimits gain below 1 at a limit still can), and
the numbers stay finite.
"""

from __future__ import annotations

import numpy as np

from ..constraints.base import Constraint, Inequality
from ..constraints.joint import JointLimits
from ..errors import InvalidSettingError, check_positive
from ..solvers.qp import QProblem, make_backend, rescue
from .distance import CollisionModel, PairDistances, check_pairs

_HOLD_BAND = 0.05  # fraction of d_i − d_s below d_s where a pair is held rather than pushed out
_RATE_MARGIN = 0.9  # fraction of the jointly reachable separation rate that is required


class CollisionAvoidance(Constraint):
    """Keep the simplified geometries of ``CollisionModel.of(robot)`` at least d_s apart.

    Args:
        safety_distance: d_s ≥ 0 (m), the closest any pair may come.
        influence_distance: d_i > d_s (m); pairs farther apart are not constrained (nor computed).
        pairs: ``"self"`` (robot–robot pairs the SRDF leaves enabled), ``"environment"``
            (robot–obstacle) or ``"both"``.
        approach_speed: ξ > 0 (m/s), the approach speed allowed at d_i, falling linearly to 0 at d_s.

    After each ``compute`` the distances it used are in :attr:`last` (a PairDistances:
    names, signed distances, witness points, normals, Jacobians) for inspection.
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
        self.last: PairDistances | None = None
        self._separation_qp = make_backend("daqp")
        self._joint_box: JointLimits | None = None  # the widest joint-limit box (gain 1), for separation

    def bind(self, robot) -> "CollisionAvoidance":
        CollisionModel.of(robot)  # build the simplified geometry now rather than in the first step
        self._joint_box = JointLimits().bind(robot)
        return self

    def compute(self, robot, q, dt, v_prev) -> Inequality | None:
        near = CollisionModel.of(robot).compute(robot, self.pairs, self.influence_distance)
        self.last = near
        if len(near) == 0:
            return None
        d_s, d_i = self.safety_distance, self.influence_distance
        rate = min(self.approach_speed / (d_i - d_s), 1.0 / dt)  # 1/s
        h = rate * (near.distance - d_s)
        G = -near.jacobian
        # Just below d_s (linearisation errors leave pairs there), rows only hold: ḋ ≥ 0.
        inside = near.distance < d_s - _HOLD_BAND * (d_i - d_s)
        np.maximum(h, 0.0, out=h, where=~inside)
        if inside.any():
            wanted = np.minimum(-h[inside], self.approach_speed)
            h[inside] = -self._shared_separation(robot, q, dt, -G[inside], wanted, G[~inside], h[~inside])
        return Inequality(G, h)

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

