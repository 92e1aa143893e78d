"""How fast a pair distance can change: a bound that lets far pairs skip coal between steps.

A point x of a body moves, when joint i turns by δ (rad), by at most ρ_i |δ| with ρ_i the
distance from joint i's axis to x, and by |δ| when a prismatic joint slides by δ (m).
The relative pose of bodies a and b depends only on the joints that support exactly one
of them (the deepest common ancestor and those above it move both rigidly). Hence, for a
tangent step Δ (``pinocchio.difference``),

    |d_ab(q ⊕ Δ) − d_ab(q)| ≤ w_abᵀ |Δ|,    w_ab,i = ρ_i(a) for i supporting a only, ρ_i(b) for b only,

with ρ_i(g) ≥ the largest distance, over all configurations, between joint i's origin (on
its axis) and a point of geometry g: the lengths of the joint placements down the chain,
the travel of prismatic joints on it, and the extent of g (|centre| + radius of its
bounding sphere in its joint's frame). Joints of other types (free flyer, spherical,
planar) use max(1, ρ) for each coordinate. A lower bound L of the distance thus stays
valid as ``L − w·|Δ|`` after the step, and a pair with L above the activation distance
needs no narrow phase.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

_UNBOUNDED = 1e9  # stands for an infinite lever (unlimited prismatic travel) without inf·0 = nan
_REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned",
             "JointModelRUBX", "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned")
_PRISMATIC = ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned")


def coordinate_levers(model: pin.Model, geometry_joint: np.ndarray, geometry_extent: np.ndarray) -> np.ndarray:
    """ρ (nv x G): displacement of geometry g's points per unit of velocity coordinate i (m/rad or m/m).

    Zero where coordinate i does not move geometry g (g's joint is not i's joint or below).
    """
    travel = np.zeros(model.njoints)  # how far a prismatic joint can move its child frame (m)
    for j in range(1, model.njoints):
        name = model.joints[j].shortname()
        if name in _PRISMATIC:
            iq = model.idx_qs[j]
            lo, hi = model.lowerPositionLimit[iq], model.upperPositionLimit[iq]
            travel[j] = min(max(abs(lo), abs(hi)), _UNBOUNDED)
        elif name not in _REVOLUTE and not name.startswith("JointModelSpherical") and model.parents[j] > 0:
            travel[j] = _UNBOUNDED  # a translating joint inside a chain (planar, free flyer): no bound
    link = np.array([np.linalg.norm(model.jointPlacements[j].translation) for j in range(model.njoints)])
    levers = np.zeros((model.nv, len(geometry_joint)))
    for g, (j, extent) in enumerate(zip(geometry_joint.tolist(), geometry_extent.tolist())):
        if j == 0:
            continue
        chain = list(model.supports[j])[1:]  # root-side first, ending with j
        for pos, i in enumerate(chain):
            below = chain[pos + 1:]
            reach = min(sum(link[k] + travel[k] for k in below) + extent, _UNBOUNDED)
            name = model.joints[i].shortname()
            lever = reach if name in _REVOLUTE else 1.0 if name in _PRISMATIC else max(1.0, reach)
            levers[model.idx_vs[i]:model.idx_vs[i] + model.nvs[i], g] = lever
    return levers


def pair_weights(levers: np.ndarray, support: np.ndarray, first: np.ndarray, second: np.ndarray,
                 geometry_joint: np.ndarray) -> np.ndarray:
    """w (P x nv) of every pair (first[k], second[k]) from the levers (nv x G') and joint supports.

    ``support[j]`` is the 0/1 mask of the coordinates supporting joint j; geometries beyond
    the levers' columns (obstacles) are fixed to the world.
    """
    n_geom = levers.shape[1]
    lever = np.hstack((levers, np.zeros((levers.shape[0], 1))))  # extra column: a world-fixed body
    col_a = np.where(first < n_geom, first, n_geom)
    col_b = np.where(second < n_geom, second, n_geom)
    mask_a, mask_b = support[geometry_joint[first]], support[geometry_joint[second]]
    common = mask_a * mask_b
    return lever[:, col_a].T * (mask_a - common) + lever[:, col_b].T * (mask_b - common)


def placement_displacement(old: pin.SE3, new: pin.SE3, extent: float) -> float:
    """Largest displacement (m) of a point within `extent` of a body's origin when it moves from `old` to `new`.

    |Δx| ≤ |Δt| + |R_new R_oldᵀ − I| |x_local| with the operator norm 2 sin(θ/2) = √(3 − tr(R_new R_oldᵀ)).
    """
    dR = new.rotation @ old.rotation.T
    chord = np.sqrt(max(3.0 - np.trace(dR), 0.0))
    return float(np.linalg.norm(new.translation - old.translation) + chord * extent)
