"""The cascade's common path in the compiled core (``ik_toolkit._core.CascadeStep``).

Where every task and constraint of the stack is one the compiled weighted step evaluates
(``solvers/compiled.py``) and the joint metric is the identity, a strict cascade hands the core

- the evaluation of the stack at q: the tasks' residuals r and Jacobians J, their rates ẋ* and
  weights W, the bounds of v (the weighted step's own code, one call), in place of
  ``robot.update`` + ``_stack_tasks`` + ``_evaluate_constraints``;
- the projection (``projection.py``): its Newton-chord iterations (kinematics at q_next, the
  bounded least-norm corrections, the integration) in one call. Each correction is the
  least-norm one, δ = Aᵀ (A Aᵀ)⁻¹ b, where that meets the velocity room (its unique optimum
  then), else the core's dense QP; where a correction has no solution the Python projection
  runs from the start (its other modes).

The levels (closed forms, level QPs, the one-shot QP: DAQP, native C, called from Python) and
the bookkeeping of the cascade stay in Python: on the Talos benchmark the first version of the
core's dense QP took twice DAQP's time on the one-shot QP (76 variables, 59 equalities, proximal
iterations). Both
paths give the same v and q to 1e-9 (tests/test_cascade_core.py). As on the compiled weighted
step, ``robot``'s kinematics are not updated by a step on this path.
"""

from __future__ import annotations

import numpy as np

from ...tasks.base import TaskValue
from .. import compiled
from ..result import ByTask
from .numerics import QP_TOLERANCE
from .projection import _CHORD_RATE, PROJECTION_TOL


def for_cascade(cascade) -> "CascadeCore | None":
    """The compiled parts of `cascade`, or None where it runs on the Python path."""
    ik = cascade.ik
    if compiled.pure_python_forced() or ik._metric_scale is not None or compiled.unsupported_stack(ik) is not None:
        return None
    module = compiled.core()
    if module is None or not hasattr(module, "CascadeStep"):
        return None
    try:
        return CascadeCore(cascade, module)
    except (TypeError, ValueError):  # (a model the core cannot read: the Python path)
        return None


def _rows(index, size: int) -> list[int]:
    return np.arange(size)[index].tolist()


class CascadeCore:
    """One cascade's stack in the core: ``evaluate``, ``one_shot`` and ``project`` as the Python
    path computes them."""

    def __init__(self, cascade, module) -> None:
        ik = self.ik = cascade.ik
        self.stack = compiled.CompiledStep(ik, module)  # the tasks and bounds, their arrays kept in sync
        projection = cascade.projection
        index = {id(t): i for i, t in enumerate(ik.tasks)}
        rows = self.stack.core.rows
        self.core = module.CascadeStep(self.stack.core, [index[id(t)] for t in projection.tasks],
                                       _rows(projection.top_rows, rows), _rows(projection.keep_rows, rows),
                                       projection.iterations, PROJECTION_TOL, _CHORD_RATE, QP_TOLERANCE)
        self._names = [t.name for t in ik.tasks]
        self._offsets = np.cumsum([0] + [t.dim for t in ik.tasks]).tolist()

    def evaluate(self, q: np.ndarray, dt: float):
        """The stack at q: (values, J, e, w, r, lower, upper, relaxed) as ``_stack_tasks`` and
        ``_evaluate_constraints`` give them (bounds only)."""
        self.stack.sync()
        r, J, e, w, lower, upper, relaxed = self.core.evaluate(q, float(dt), self.ik.v_prev)
        o = self._offsets
        values = ByTask(zip(self._names, [TaskValue(r[a:b], J[a:b]) for a, b in zip(o, o[1:])]))
        return values, J, e, w, r, lower, upper, relaxed

    def project(self, projection, q_plain, v, dt, lower, upper, values, J, w, r):
        """``projection.project`` on the core (the stack's last evaluation); the Python projection
        where a correction has no solution."""
        out = self.core.project(q_plain, v, float(dt))
        if out is None:
            return projection.project(q_plain, v, dt, lower, upper, values, J, w, r)
        q_next, corrected = out
        return q_next if corrected else q_plain

    def reset(self) -> None:
        self.core.reset()
