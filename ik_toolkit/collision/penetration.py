"""Toussaint's collision-penetration map as a soft task (p. 65).

    φ_col(q) = (1/m) Σ_k [m − d_k]⁺,        J_col = −(1/m) Σ_{k: d_k < m} J_{d_k}

over the pairs (a_k, b_k) closer than the margin m (m). The seed writes |p_a − p_b| for
d_k; we use the signed distance of ``CollisionModel.of(robot)``, equal to it while the pair is
apart, so that φ keeps growing in penetration where |p_a − p_b| would shrink again. With
J_d = nᵀ(J_{p_b} − J_{p_a}) and n = (p_b − p_a)/|p_b − p_a|, −J_d/m is the seed's
(1/m) (−J_{p_a} + J_{p_b})ᵀ (p_a − p_b)/|p_a − p_b| term for term.
"""

from __future__ import annotations

import numpy as np

from ..errors import check_positive
from ..tasks.base import Task, TaskValue
from .distance import CollisionModel, check_pairs


class CollisionPenetrationTask(Task):
    """r = φ_col (dimensionless, ≥ 0, zero while every pair is more than m apart); 1 row.

    Args:
        margin: m > 0 (m).
        pairs: ``"self"``, ``"environment"`` or ``"both"``.
        weight, gain, priority, name: as for every Task (weight in s²).
    """

    dim = 1

    def __init__(self, margin: float = 0.05, pairs: str = "both", **kwargs):
        self.margin = check_positive(margin, "CollisionPenetrationTask margin (m)")
        self.pairs = check_pairs(pairs)
        super().__init__(**kwargs)

    def _bind(self, robot) -> None:
        CollisionModel.of(robot)  # build the simplified geometry at bind time

    def _compute(self, robot) -> TaskValue:
        near = CollisionModel.of(robot).compute(robot, self.pairs, self.margin)
        m = self.margin
        phi = float(np.sum(m - near.distance)) / m
        J = -near.jacobian.sum(axis=0, keepdims=True) / m if len(near) else np.zeros((1, robot.nv))
        return TaskValue(np.array([phi]), J)
