"""Joint-space metric: how much each velocity coordinate costs (Chiaverini et al., eqs. 74–75).

A diagonal M (one positive entry per velocity coordinate, size nv) makes the solvers
regularise with ``λ vᵀ M v`` instead of ``λ ‖v‖²``: among the velocities that achieve a
task, the one of least M-norm, i.e. the weighted pseudo-inverse (eq. 74)

    J_M† = M⁻¹ Jᵀ (J M⁻¹ Jᵀ)⁻¹.

Chiaverini et al.'s vehicle–arm weighting (eq. 75) is ``M⁻¹ = diag((1 − β) I_base, β I_arm)``:
β → 0 moves only the base, β → 1 only the arm. M stays a vector: the solvers scale the
columns of the Jacobians by M^{-1/2} and never build an nv × nv matrix.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from ..errors import InvalidSettingError, as_vector, check_positive, unknown_name


def joint_metric(robot, weights: Mapping[str, float] | None = None, default: float = 1.0) -> np.ndarray:
    """Diagonal of M (nv,) from per-joint weights.

    Args:
        weights: joint name -> weight (> 0) on its velocity coordinates; the key
            ``"floating_base"`` selects the floating-base root joints (free flyer, planar, …;
            found by joint type: ``Robot.floating_base_joints``).
        default: weight of the joints not named.
    """
    model = robot.model
    M = np.full(robot.nv, check_positive(default, "default metric weight"))
    if weights is not None and not isinstance(weights, Mapping):
        raise InvalidSettingError(f"weights must be a dict joint name -> weight, got {type(weights).__name__}")
    for name, w in (weights or {}).items():
        w = check_positive(w, f"metric weight of '{name}'")
        if name == "floating_base":
            if not robot.has_floating_base:
                raise InvalidSettingError(f"robot '{robot.name}' has no floating base")
            M[robot.floating_base_v_index] = w
            continue
        names = list(model.names)
        if name not in names[1:]:
            raise unknown_name(f"joint of robot '{robot.name}'", name, ["floating_base", *names[1:]])
        j = names.index(name)
        M[model.idx_vs[j]:model.idx_vs[j] + model.nvs[j]] = w
    return M


def base_arm_metric(robot, beta: float, base_joints: list[str] | None = None) -> np.ndarray:
    """Chiaverini et al., eq. 75: M = W with W⁻¹ = diag((1 − β) I_base, β I_rest), β in (0, 1).

    base_joints: joint names forming the base; default the floating-base root joints (by joint type).
    """
    beta = check_positive(beta, "beta")
    if not 0.0 < beta < 1.0:
        raise InvalidSettingError(f"beta must lie in (0, 1) (0 or 1 would freeze a group), got {beta}")
    if base_joints is None:
        if not robot.has_floating_base:
            raise InvalidSettingError(f"robot '{robot.name}' has no floating base: pass base_joints=[...]")
        groups = {"floating_base": 1.0 / (1.0 - beta)}
    else:
        groups = {name: 1.0 / (1.0 - beta) for name in base_joints}
    return joint_metric(robot, groups, default=1.0 / beta)


def check_metric(metric, nv: int) -> np.ndarray | None:
    """Validated diagonal metric (nv,) with positive finite entries, or None."""
    if metric is None:
        return None
    M = as_vector(metric, nv, "metric (diagonal of M)")
    if np.any(M <= 0):
        raise InvalidSettingError("metric entries must be > 0")
    return M

