"""The common "reach this" loop: step until the tasks are met, the motion stops, or a budget runs out.

    result = ik.converge(q, dt=0.01, tolerance={"position": 1e-4, "orientation": 1e-3})
    result.converged, result.reason, result.steps, result.q, result.errors[task]

Convergence is judged at each step's *returned* configuration (``StepResult.errors_after``),
so ``result.errors`` are the errors at ``result.q``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InvalidSettingError, check_positive
from .result import StepResult


@dataclass
class Convergence:
    """Outcome of :meth:`DifferentialIK.converge`.

    Attributes:
        q: the last configuration (size nq).
        converged: every checked task's errors are within the tolerance at q.
        reason: ``"converged"``, ``"stalled"`` (max |v| fell below the stall velocity first: a
            target out of reach or a conflict), ``"max_steps"``, or the status of a step that
            failed (``"infeasible"``, ``"solver_failed"``), which ends the loop.
        steps: steps taken.
        errors: task -> error summary (m, rad) at q, for every task (by name or task object).
        last: the last StepResult.
        frames: (steps + 1, nq) configurations from the start, when asked for (``record=True``).
    """

    q: np.ndarray
    converged: bool
    reason: str
    steps: int
    errors: dict
    last: StepResult | None = field(repr=False)
    frames: np.ndarray | None = field(default=None, repr=False)


def default_checked(tasks) -> list:
    """The tasks a "reach" is about: those with a target, except postures (regularisers that
    rarely reach theirs)."""
    from ..tasks.joint_space import PostureTask

    return [t for t in tasks if hasattr(t, "target") and not isinstance(t, PostureTask)]


def converge(ik, q, dt: float, *, tolerance=1e-4, tasks=None, max_steps: int = 1000, stall_velocity: float = 1e-6,
             record: bool = False) -> Convergence:
    """Step `ik` from q until converged, stalled or `max_steps` (see the module docstring).

    Args:
        tolerance: bound on every error value of the checked tasks (m or rad), or a dict
            metric -> bound (``{"position": 1e-4, "orientation": 1e-3}``; metrics not named are
            not checked).
        tasks: the tasks that must be met; default :func:`default_checked`.
        stall_velocity: rad/s (or m/s): a step with max |v| below it, not converged, stops as stalled.
        record: keep every configuration in ``frames``.
    """
    if not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
        raise InvalidSettingError(f"max_steps must be an integer >= 1, got {max_steps!r}")
    check_positive(stall_velocity, "stall_velocity (rad/s)", allow_zero=True)
    bounds = dict(tolerance) if isinstance(tolerance, dict) else None
    if bounds is None:
        check_positive(tolerance, "tolerance (m, rad)", allow_zero=True)
    else:
        for metric, value in bounds.items():
            check_positive(value, f"tolerance of '{metric}'", allow_zero=True)
    checked = default_checked(ik.tasks) if tasks is None else list(tasks)
    unknown = [t for t in checked if t not in ik.tasks]
    if unknown:
        raise InvalidSettingError(f"tasks to check must be tasks of this DifferentialIK, got {[t.name for t in unknown]}")
    q = ik.robot.check_q(q)
    frames = [q] if record else None

    def met(errors) -> bool:
        for t in checked:
            for metric, value in errors[t].items():
                bound = tolerance if bounds is None else bounds.get(metric)
                if bound is not None and value > bound:
                    return False
        return True

    step, reason = None, "max_steps"
    for k in range(max_steps):
        step = ik.step(q, dt)
        q = step.q
        if record:
            frames.append(q)
        if not step.ok:
            reason = step.status.value
            break
        if met(step.errors_after):
            reason = "converged"
            break
        if np.abs(step.v).max(initial=0.0) < stall_velocity:
            reason = "stalled"
            break
    return Convergence(q, reason == "converged", reason, k + 1, step.errors_after, step,
                       np.array(frames) if record else None)
