"""What a differential-IK step returns: its status, the next configuration, and the level reports.

Both solvers (the weighted QP of ``differential.py`` and the strict cascade of ``cascade/``)
return these; they live below both so that neither imports the other for them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from ..errors import InvalidSettingError
from ..tasks.base import Task, TaskValue
from .qp import QProblem


class ByTask(dict):
    """A dict keyed by task name that also takes the Task object itself: ``d[task] == d[task.name]``."""

    # Names are looked up at dict speed; a task object reaches its name through __missing__.
    def __missing__(self, key):
        if isinstance(key, Task):
            return dict.__getitem__(self, key.name)
        raise KeyError(key)

    def __contains__(self, key) -> bool:
        return dict.__contains__(self, key.name if isinstance(key, Task) else key)

    def get(self, key, default=None):
        return self[key] if key in self else default


class StepStatus(str, Enum):
    """Outcome of a step.

    - ``ok``: the QP was solved (a strict level that every backend failed on, though the step
      so far met its hard rows, is ``held``: it and the levels below take no step of their own);
      every hard constraint holds on the returned q (README, "What a step guarantees").
    - ``relaxed``: conflicting bounds (e.g. acceleration vs position limits) were resolved
      by dropping the less important one on some coordinates; then solved.
    - ``infeasible``: the hard constraints admit no v; the returned step is the bounded
      best effort (closest to feasible the backend returned, else v = 0), inside the limits.
    - ``solver_failed``: no backend (nor the DAQP/OSQP rescue) returned a solution; v = 0.
    Either fallback is scaled into the velocity limits (a floating base: BASE_VELOCITY_LIMITS).
    """

    OK = "ok"
    RELAXED = "relaxed"
    INFEASIBLE = "infeasible"
    SOLVER_FAILED = "solver_failed"


@dataclass
class StepResult:
    """What one differential-IK step returns.

    Attributes:
        q: next configuration q ⊕ v·dt (size nq), always within the joint limits.
        v: joint velocity (size nv, rad/s or m/s).
        status: a StepStatus.
        values: task -> TaskValue (residual, Jacobian) at the *input* configuration.
        qp: the QProblem that was solved, for inspection.
        backend_status: the backend's own status text.
        errors: task -> error summary (m, rad) at the step's *input* configuration: what this
            step set out to correct (computed on first access from the residuals).
        errors_after: task -> error summary at the *returned* q: what is left after the step
            (evaluated on first access, with the targets then: read it before set_target).

    ``values``, ``errors`` and ``errors_after`` are keyed by task name and also take the task
    object: ``step.errors[task]``.
    """

    q: np.ndarray
    v: np.ndarray
    status: StepStatus
    values: dict[str, TaskValue] = field(repr=False)
    qp: QProblem | None = field(default=None, repr=False)
    backend_status: str = ""
    _tasks: tuple = field(default=(), repr=False)
    _errors: dict = field(default_factory=dict, repr=False)
    _robot: object = field(default=None, repr=False)  # the solver's robot, for errors_after

    @property
    def errors(self) -> dict[str, dict[str, float]]:
        if len(self._errors) < len(self._tasks) or not isinstance(self._errors, ByTask):
            done = self._errors
            self._errors = ByTask({t.name: done[t.name] if t.name in done else t.errors(None, self.values[t.name])
                                   for t in self._tasks})
        return self._errors

    @property
    def errors_after(self) -> dict[str, dict[str, float]]:
        """Task -> error summary (m, rad) at the returned q.

        Evaluated on first access, with the tasks' targets at that time: read it before giving a
        task a new target. It updates the solver's robot at q, which the next step from q reuses.
        """
        after = self.__dict__.get("_errors_after")  # (an attribute of its own, not a field: a cheaper __init__)
        if after is None:
            if self._robot is None:
                raise InvalidSettingError("this StepResult was made without its robot: errors_after is not available")
            robot = self._robot
            robot.update(self.q)
            self._errors_after = after = ByTask({t.name: t.errors(robot, t.compute(robot)) for t in self._tasks})
        return after

    @property
    def ok(self) -> bool:
        return self.status in (StepStatus.OK, StepStatus.RELAXED)


@dataclass(frozen=True)
class LevelReport:
    """One level of a strict step: a priority's inequality tasks, or its equality tasks.

    Attributes:
        priority: the tasks' priority (0 highest).
        tasks: names of its tasks.
        residual: ‖√W (J v − ẋ*)‖ of its equality tasks at the returned v.
        violation: ‖√W dist(C v, [lo, hi])‖ of its inequality rows at the returned v.
        method: ``closed_form``, ``active_set``, ``qp``, ``one_shot`` (met exactly as equality rows
            of the next QP level's problem, see ``TaskHierarchy.one_shot``), ``no_freedom``
            (nothing left to move), ``held`` (every backend failed on the level, whose hard rows the
            levels above already meet: it takes no step and leaves no freedom below) or ``failed``
            (the hard rows cannot be met at this level or the backend failed; the levels above stand).
        free_dims: dimension of the null space left to it by the levels above.
        seconds: wall time spent on the level (a run of closed forms is counted on its first level,
            a one-shot QP on its QP level).
    """

    priority: int
    tasks: tuple[str, ...]
    residual: float
    violation: float
    method: str
    free_dims: int
    seconds: float


@dataclass
class HierarchicalStepResult(StepResult):
    """A StepResult with one LevelReport per level (``levels``, made on first access): per priority,
    its inequality tasks' level first, then its equality tasks'."""

    _levels: object = field(default=(), repr=False)  # the reports, or the function that makes them

    @property
    def levels(self) -> tuple:
        if callable(self._levels):
            self._levels = tuple(self._levels())
        return self._levels
