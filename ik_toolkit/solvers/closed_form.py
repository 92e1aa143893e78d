"""Closed-form differential IK (Chiaverini et al., §1–3, Toussaint "hierarchical IK & nullspace motion").

Each method maps a Jacobian J (m x n) and a desired rate e = ẋ* = ẋ_d − K r (m,) to a
velocity v (n,), with no inequality constraints (joint limits are only clipped after
integration by :class:`ClosedFormIK`):

- pseudo-inverse (SVD): v = J† e, the least-norm least-squares solution;
- damped least squares: v = Jᵀ (J Jᵀ + λ² I)⁻¹ e, bounded by ‖e‖ / (2λ) at any singularity;
  λ² may follow the smallest singular value (Chiaverini 1993, the estimate Chiaverini et al. cite):
  λ² = (1 − (σ_min/ε)²) λ²_max when σ_min < ε, else 0;
- weighted pseudo-inverse (eq. 74): J_M† = M⁻¹ Jᵀ (J M⁻¹ Jᵀ)⁻¹ for a diagonal metric M;
- Jacobian transpose (eq. 6): v = α Jᵀ e;
- null-space projection (eq. 31): v = J† e + (I − J† J) v0;
- task priority: the recursive solution v_k = v_{k−1} + (J_k N_{k−1})† (e_k − J_k v_{k−1})
  (Siciliano & Slotine 1991; the strict QP cascade when no inequality is active), eq. 39
  v = J_1† e_1 + (I − J_1† J_1) J_2^# e_2 with J_2^# the DLS inverse, eq. 40 with J_2ᵀ e_2 in
  its place, and Toussaint's nesting q = J_1^# y_1 + (I − J_1^# J_1)[J_2^# y_2 + (I − J_2^# J_2) a]
  with J_i^# = W⁻¹ J_iᵀ (J_i W⁻¹ J_iᵀ + I/ρ_i)⁻¹ (ρ_i → ∞: the exact hierarchy).

Eq. 39 and the nesting equal the recursive solution when the levels are decoupled
(J_2 J_1ᵀ = 0); otherwise they keep the primary level exact and give up some of the
secondary one (Chiaverini 1997), which never beats the recursive optimum.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..analysis import singular_values
from ..errors import DimensionError, InvalidSettingError, as_list, as_matrix, as_vector, check_positive
from ..robot import as_robot
from ..tasks.inequality import InequalityTask
from .differential import DifferentialIK
from .result import StepResult, StepStatus
from .metric import check_metric

Level = tuple[np.ndarray, np.ndarray]  # (J, e) of one priority level, rows already weighted


def _levels(levels) -> list[Level]:
    """[(J_i, e_i)]: matrices with one column per joint and a finite e_i per row."""
    levels = as_list(levels, "levels", "(J, e) pairs")
    if not levels:
        raise InvalidSettingError("levels is empty: give at least one (J, e) pair")
    out = []
    for k, level in enumerate(levels):
        if not isinstance(level, (tuple, list)) or len(level) != 2:
            raise InvalidSettingError(f"level {k} must be a (J, e) pair, got {type(level).__name__}")
        J = as_matrix(level[0], f"J of level {k}")
        out.append((J, as_vector(level[1], J.shape[0], f"e of level {k}")))
    if len({J.shape[1] for J, _ in out}) > 1:
        raise DimensionError(f"the levels' J have {[J.shape[1] for J, _ in out]} columns: one per joint velocity, the same for all")
    return out


def pseudo_inverse(J: np.ndarray, rcond: float = 1e-10) -> np.ndarray:
    """J† by SVD; singular values below rcond · σ_max are treated as zero."""
    U, S, Vt = np.linalg.svd(as_matrix(J, "J"), full_matrices=False)
    keep = S > rcond * S[0] if S.size and S[0] > 0 else np.zeros(S.size, bool)
    return (Vt[keep].T / S[keep]) @ U[:, keep].T


def damped_pseudo_inverse(J: np.ndarray, damping: float) -> np.ndarray:
    """J^# = Jᵀ (J Jᵀ + λ² I)⁻¹ with λ = `damping` (units of J); λ = 0 gives J†."""
    lam = check_positive(damping, "damping λ", allow_zero=True)
    if lam == 0:
        return pseudo_inverse(J)
    J = as_matrix(J, "J")
    return np.linalg.solve(J @ J.T + lam * lam * np.eye(J.shape[0]), J).T


def adaptive_damping(sigma_min: float, epsilon: float, lambda_max: float) -> float:
    """λ² from the smallest singular value: (1 − (σ_min/ε)²) λ_max² inside the region σ_min < ε, else 0."""
    epsilon = check_positive(epsilon, "epsilon (singular region)")
    lambda_max = check_positive(lambda_max, "lambda_max", allow_zero=True)
    sigma_min = check_positive(sigma_min, "sigma_min", allow_zero=True)
    if sigma_min >= epsilon:
        return 0.0
    return (1.0 - (sigma_min / epsilon) ** 2) * lambda_max ** 2


def dls_step(J: np.ndarray, e: np.ndarray, damping: float | None = None, epsilon: float | None = None,
             lambda_max: float | None = None) -> np.ndarray:
    """Damped least squares, with a fixed λ (`damping`) or λ² = adaptive_damping(σ_min, ε, λ_max)."""
    J = as_matrix(J, "J")
    e = as_vector(e, J.shape[0], "e")
    if damping is None:
        if epsilon is None or lambda_max is None:
            raise InvalidSettingError("dls_step needs damping=λ, or epsilon and lambda_max for adaptive damping")
        s = singular_values(J)
        sigma_min = float(s[-1]) if s.size == J.shape[0] else 0.0  # fewer columns than rows: singular
        damping = np.sqrt(adaptive_damping(sigma_min, epsilon, lambda_max))
    return damped_pseudo_inverse(J, damping) @ e


def weighted_pseudo_inverse(J: np.ndarray, metric) -> np.ndarray:
    """Chiaverini et al., eq. 74: J_M† = M⁻¹ Jᵀ (J M⁻¹ Jᵀ)† for a diagonal metric M (vector of its entries)."""
    J = as_matrix(J, "J")
    Minv = 1.0 / check_metric(metric, J.shape[1])
    return (Minv[:, None] * J.T) @ pseudo_inverse(J @ (Minv[:, None] * J.T))


def transpose_step(J: np.ndarray, e: np.ndarray, gain: float = 1.0) -> np.ndarray:
    """Chiaverini et al., eq. 6: v = α Jᵀ e (the gain K of the task is already inside e)."""
    J = as_matrix(J, "J")
    return check_positive(gain, "transpose gain α") * (J.T @ as_vector(e, J.shape[0], "e"))


def null_space_projector(J: np.ndarray, rcond: float = 1e-10) -> np.ndarray:
    """I − J† J: projects a joint velocity on the null space of J (Chiaverini et al., eq. 31)."""
    J = as_matrix(J, "J")
    return np.eye(J.shape[1]) - pseudo_inverse(J, rcond) @ J


def null_space_step(J: np.ndarray, e: np.ndarray, v0: np.ndarray) -> np.ndarray:
    """Chiaverini et al., eq. 31: v = J† e + (I − J† J) v0 — the task plus the part of v0 that does not disturb it."""
    J = as_matrix(J, "J")
    e, v0 = as_vector(e, J.shape[0], "e"), as_vector(v0, J.shape[1], "v0")
    Jp = pseudo_inverse(J)
    return Jp @ e + v0 - Jp @ (J @ v0)


def recursive_priority_step(levels: Sequence[Level], damping: float = 0.0, rcond: float = 1e-10) -> np.ndarray:
    """v_k = v_{k−1} + (J_k N_{k−1})^# (e_k − J_k v_{k−1}), N_k = N_{k−1} − (J_k N_{k−1})† (J_k N_{k−1}).

    The exact strict hierarchy of equality levels (damping λ = 0), the levels below the first
    optionally damped.
    """
    levels = _levels(levels)
    damping = check_positive(damping, "damping λ", allow_zero=True)
    n = levels[0][0].shape[1]
    v, N = np.zeros(n), np.eye(n)
    for k, (J, e) in enumerate(levels):
        JN = J @ N
        inverse = pseudo_inverse(JN, rcond) if k == 0 or damping == 0 else damped_pseudo_inverse(JN, damping)
        v = v + inverse @ (e - J @ v)
        N = N - pseudo_inverse(JN, rcond) @ JN
    return v


def nested_priority_step(levels: Sequence[Level], precisions: Sequence[float] | None = None, metric=None,
                         a: np.ndarray | None = None, transpose_last: float | None = None) -> np.ndarray:
    """Toussaint's hierarchical nesting (and Chiaverini et al., eqs. 39–40).

    q = J_1^# y_1 + (I − J_1^# J_1)[J_2^# y_2 + (I − J_2^# J_2)[ … a]] with
    J_i^# = W⁻¹ J_iᵀ (J_i W⁻¹ J_iᵀ + I/ρ_i)⁻¹.

    Args:
        levels: [(J_i, y_i)] from the highest priority down.
        precisions: ρ_i per level (inf: exact, J_i^# = J_{i,W}†); default all inf. Eq. 39 with
            DLS is precisions (inf, 1/λ²).
        metric: diagonal W (vector), default identity.
        a: the null-space motion of the innermost bracket, default 0.
        transpose_last: eq. 40: the last level contributes α J_lastᵀ y_last (α = this value)
            instead of J_last^# y_last.
    """
    levels = _levels(levels)
    n = levels[0][0].shape[1]
    Winv = np.ones(n) if metric is None else 1.0 / check_metric(metric, n)
    precisions = [np.inf] * len(levels) if precisions is None else list(precisions)
    if len(precisions) != len(levels):
        raise InvalidSettingError(f"one precision per level: got {len(precisions)} for {len(levels)} levels")
    q = np.zeros(n) if a is None else as_vector(a, n, "a")
    for k in range(len(levels) - 1, -1, -1):  # innermost bracket first
        J, y = levels[k]
        if transpose_last is not None and k == len(levels) - 1:
            q = transpose_step(J, y, transpose_last) + q  # eq. 40: q̇_0 = α J_Cᵀ K_C e_C (+ nothing below)
            continue
        WJt = Winv[:, None] * J.T
        G = J @ WJt
        rho = precisions[k]
        inverse = WJt @ (pseudo_inverse(G) if np.isinf(rho) else np.linalg.inv(G + np.eye(G.shape[0]) / rho))
        q = inverse @ y + q - inverse @ (J @ q)
    return q


METHODS = ("pinv", "dls", "adaptive_dls", "transpose", "priority", "eq39", "eq40", "nested")


class ClosedFormIK:
    """A stepper over the same Task objects as DifferentialIK, solved in closed form.

    Args:
        robot: the Robot.
        tasks: equality tasks (an InequalityTask needs the QP solvers).
        method: ``pinv``, ``dls``, ``adaptive_dls``, ``transpose`` (all tasks stacked as one
            weighted level), or by priority level ``priority`` (recursive, exact), ``eq39``,
            ``eq40``, ``nested`` (Toussaint, precisions ρ = 1/damping² below the first level).
        damping: λ of the DLS methods (units of the weighted task rows); note that
            DifferentialIK's damping is λ² (on ‖v‖²).
        epsilon, lambda_max: singular region and largest damping of ``adaptive_dls``.
        gain: α of the Jacobian transpose (``transpose``, ``eq40``).
        metric: diagonal joint-space metric W (``pinv`` becomes eq. 74, ``nested`` uses it).

    ``step(q, dt)`` returns a StepResult; joint limits are only clipped after integration.
    """

    def __init__(self, robot, tasks, method: str = "priority", damping: float = 0.0, epsilon: float = 0.05,
                 lambda_max: float = 0.1, gain: float = 1.0, metric=None):
        as_robot(robot)
        tasks = as_list(tasks, "tasks", "Task objects")
        if method not in METHODS:
            raise InvalidSettingError(f"unknown closed-form method '{method}'; choose one of {', '.join(METHODS)}")
        if any(isinstance(t, InequalityTask) for t in tasks):
            raise InvalidSettingError("inequality tasks need DifferentialIK (a QP); the closed forms are equalities only")
        self.robot = robot
        self.method = method
        self.damping = check_positive(damping, "damping λ", allow_zero=True)
        self.epsilon = check_positive(epsilon, "epsilon (singular region)")
        self.lambda_max = check_positive(lambda_max, "lambda_max", allow_zero=True)
        self.gain = check_positive(gain, "transpose gain α")
        self.metric = check_metric(metric, robot.nv)
        # The task evaluation and the grouping by priority are DifferentialIK's (no solve is made)
        self._ik = DifferentialIK(robot, tasks, [], hierarchy="strict", projection_iterations=0)

    @property
    def tasks(self):
        return self._ik.tasks

    def velocity(self, q, dt: float) -> tuple[np.ndarray, dict]:
        """(v, task values) at q, without integrating."""
        q = self.robot.check_q(q)
        dt = check_positive(dt, "dt (s)")
        self._ik._check_targets()
        self.robot.update(q)
        values, J, e, w, _ = self._ik._stack_tasks(dt)
        sw = np.sqrt(w)
        Jw, ew = J * sw[:, None], e * sw
        levels = [(Jw[lvl.eq_rows], ew[lvl.eq_rows]) for lvl in self._ik.cascade.levels]
        m = self.method
        if m == "pinv":
            v = (pseudo_inverse(Jw) if self.metric is None else weighted_pseudo_inverse(Jw, self.metric)) @ ew
        elif m == "dls":
            v = dls_step(Jw, ew, damping=self.damping)
        elif m == "adaptive_dls":
            v = dls_step(Jw, ew, epsilon=self.epsilon, lambda_max=self.lambda_max)
        elif m == "transpose":
            v = transpose_step(Jw, ew, self.gain)
        elif m == "priority":
            v = recursive_priority_step(levels, self.damping)
        else:
            below = np.inf if self.damping == 0 else 1.0 / self.damping ** 2
            precisions = [np.inf] + [below] * (len(levels) - 1)
            v = nested_priority_step(levels, precisions, self.metric if m == "nested" else None,
                                     transpose_last=self.gain if m == "eq40" and len(levels) > 1 else None)
        return v, values

    def step(self, q, dt: float) -> StepResult:
        """One step: q ⊕ v·dt with the bounded coordinates clipped to their limits."""
        v, values = self.velocity(q, dt)
        q = self.robot.check_q(q)
        q_next = self.robot.clip_to_limits(self.robot.integrate(q, v * dt))
        eager = {t.name: t.errors(self.robot, values[t.name]) for t in self._ik._robot_error_tasks}
        return StepResult(q_next, v, StepStatus.OK, values, None, self.method, self._ik._task_tuple, eager, self._ik.robot)
