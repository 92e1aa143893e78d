"""The compiled path of the weighted step: ``ik_toolkit._core`` (C++ on Pinocchio, ProxQP).

``DifferentialIK`` hands a whole step to the core when everything in its stack is something
the core evaluates:

- tasks (their own classes, not subclasses): ``FrameTask`` (world-referenced, ``log``
  orientation error, decoupled or se3 pose error), ``PositionTask`` and ``OrientationTask``
  (world-referenced, ``log``), ``PostureTask``, ``CoMTask``;
- constraints: ``JointLimits``, ``VelocityLimits``, ``AccelerationLimits``, and one
  ``CollisionAvoidance`` (its rows G v ≤ h, margins and check after the step in the core:
  collision/avoidance.py's ``CompiledRows``; the QP is then the core's general dense QP);
- ``hierarchy="weighted"`` with no inequality task (no cascade), backend ``"daqp"`` or
  ``"proxsuite"``, damping > 0. The QP is then a box QP, min ½ vᵀHv + cᵀv over lower ≤ v ≤ upper, with H
  positive definite: for ``"daqp"`` the core solves it by an exact primal active set (the unique
  solution that DAQP's dual active set finds: a Cholesky solve on the free coordinates, warm-
  started from the previous step's active set); for ``"proxsuite"`` by ProxQP's dense solver
  (C++, from the proxsuite wheel) whose answer seeds that active set (an exact polish). ProxQP's
  iterations cost several times the whole rest of the step on these small QPs (the
  ``compiled + proxsuite`` against the ``compiled + daqp`` rows of benchmarks/diff_ik.py).

The step's guarantees (solvers/safeguard.py) hold on this path too, kept in the core: q_next and v
finite (else v = 0, ``solver_failed``), a fallback step scaled into the fallback velocity box; where
the active set fails on a feasible box QP (H too ill-conditioned for a Cholesky factor), proximal
iterations of it solve it, as the Python path's rescue does (the corrections and position-level
checks of safeguard.py belong to stacks that take the Python path).

Anything else (a user's own Task subclass, a relative task, another orientation error, a
contact constraint, another backend) and the step takes the pure-Python path whole.
The two paths give the same v and q (to 1e-9; tests/test_compiled.py). The core keeps its own
copy of the model and its own Pinocchio data: after a compiled step, ``robot``'s kinematics are
not updated to q (the Python path leaves them at q); call ``robot.update(q)`` to read them.

``IKT_PURE_PYTHON=1`` in the environment forces the Python path (read when a DifferentialIK is
built); ``ik.compiled = None`` puts one instance on it (benchmarks/diff_ik.py runs both). Where the core was not built (no compiler at install time, or a failed build) or was
built against another Pinocchio, the first DifferentialIK prints one line saying so and the
Python path is used.
"""

from __future__ import annotations

import os
import sys
from functools import partial
from operator import attrgetter, is_
from types import SimpleNamespace

import numpy as np
import pinocchio as pin

from ..constraints.joint import AccelerationLimits, JointLimits, VelocityLimits
from ..tasks.base import TaskValue
from ..tasks.frame import FrameTask, OrientationTask, PositionTask
from ..tasks.joint_space import CoMTask, PostureTask
from .qp import DaqpBackend, ProxsuiteBackend, QProblem
from .result import ByTask, StepResult, StepStatus

# Task kinds of src/core/weighted_step.hpp
_FRAME_POSE, _FRAME_SE3, _POSITION, _ORIENTATION, _POSTURE, _COM = range(6)

# The attributes a task's step reads (the target first)
_PARAMETERS = {FrameTask: ("_target", "_row_weights", "gain", "feedforward", "_p_target", "_R_target"),
               PositionTask: ("target", "_row_weights", "gain", "feedforward", "offset"),
               None: ("target", "_row_weights", "gain", "feedforward")}

_core = None
_state = None  # None: not tried yet; else "ok" or the reason the core is not used


def core():
    """The ``ik_toolkit._core`` module, or None (then the reason was printed once)."""
    global _core, _state
    if _state is None:
        try:
            from .. import _core as module
        except ImportError as exc:  # not built, or built but not loadable (then say why)
            _state = "not built" if "cannot import name '_core'" in str(exc) else f"not loadable ({exc})"
        else:
            if module.pinocchio_version != pin.__version__:
                _state = f"built against Pinocchio {module.pinocchio_version}, running {pin.__version__}"
            else:
                _core, _state = module, "ok"
        if _core is None:
            print(f"ik_toolkit: the compiled core is {_state}; using the pure-Python path", file=sys.stderr)
    return _core


def pure_python_forced() -> bool:
    return os.environ.get("IKT_PURE_PYTHON", "") not in ("", "0")


def unsupported(ik) -> str | None:
    """Why the compiled step cannot run this DifferentialIK's stack (None: it can)."""
    if ik.cascade is not None:
        return "a strict hierarchy or an inequality task (the cascade)"
    if type(ik.backend) not in (DaqpBackend, ProxsuiteBackend):
        return f"backend {ik.backend.name}"
    if ik._merit_mask is not None:  # (velocity-level tasks are not the core's anyway)
        return "velocity-level tasks in the gain ratio's merit"
    if not ik.damping > 0:  # H = JᵀWJ + λ M is then positive definite: one solution, the same on both paths
        return "no damping (the QP may have many solutions)"
    return unsupported_stack(ik)


def unsupported_stack(ik) -> str | None:
    """Why the core cannot evaluate this DifferentialIK's tasks and constraints (None: it can)."""
    for t in ik.tasks:
        kind = type(t)
        if kind not in (FrameTask, PositionTask, OrientationTask, PostureTask, CoMTask):
            return f"task {t.name} ({kind.__name__})"
        if kind in (FrameTask, PositionTask, OrientationTask) and t.reference is not None:
            return f"task {t.name}: relative to a frame"
        if getattr(t, "orientation_error_kind", "log") != "log":
            return f"task {t.name}: {t.orientation_error_kind} orientation error"
    for c in ik.constraints:
        if type(c) not in (JointLimits, VelocityLimits, AccelerationLimits) and not _in_core(c):
            return f"constraint {c.name}"
    if not all(map(_in_core, ik._position_checks)):  # (safeguard.py checks them after the step; the core checks its own)
        return "constraints checked at the position level after the step"
    if sum(map(_in_core, ik.constraints)) > 1:
        return "more than one CollisionAvoidance"
    return None


def _in_core(c) -> bool:
    """A constraint whose own class puts its rows in the core (``compiled_rows``: CollisionAvoidance,
    which sits above the solvers); not a subclass, whose rows may differ."""
    return "compiled_rows" in type(c).__dict__


def for_solver(ik) -> "CompiledStep | None":
    """The compiled step of `ik`, or None where the Python path runs it."""
    if pure_python_forced():
        return None
    module = core()  # (the first DifferentialIK says here when there is no core)
    if module is None or unsupported(ik) is not None:
        return None
    try:
        return CompiledStep(ik, module)
    except (TypeError, ValueError) as exc:  # e.g. a model the core cannot read: say so, run on Python
        print(f"ik_toolkit: the compiled core cannot take this stack ({exc}); using the pure-Python path", file=sys.stderr)
        return None


class CompiledStep:
    """One DifferentialIK's stack in the core; ``step`` returns what ``DifferentialIK.step`` does."""

    def __init__(self, ik, module):
        self._statuses = (StepStatus.OK, StepStatus.RELAXED, StepStatus.INFEASIBLE, StepStatus.SOLVER_FAILED)
        self.ik = ik
        robot = ik.robot
        lim = robot.limits
        unit = np.broadcast_to(np.asarray(ik._damping_unit, float), (robot.nv,)).copy()
        # DAQP (dual active set) on the Python path: the core's exact active set; ProxQP: ProxQP
        solver = "proxsuite" if isinstance(ik.backend, ProxsuiteBackend) else "active-set"
        self.core = module.WeightedStep(robot.model, lim.q_index.tolist(), lim.v_index.tolist(), lim.lower, lim.upper,
                                        float(ik.damping), unit, ik.damping_control is not None,
                                        float(ik.backend.tolerance), solver)
        for t in ik.tasks:
            if isinstance(t, FrameTask):
                kind = _FRAME_SE3 if t.pose_error == "se3" else _FRAME_POSE
            else:
                kind = {PositionTask: _POSITION, OrientationTask: _ORIENTATION, PostureTask: _POSTURE, CoMTask: _COM}[type(t)]
            self.core.add_task(kind, getattr(t, "_fid", -1), t.dim)
        self.core.set_fallback_limits(ik._fallback_limits)  # (safeguard.py's guarantees, kept in the core)
        self._collision = None  # the CollisionAvoidance's rows in the core (collision/avoidance.py's CompiledRows)
        for c in ik.constraints:
            if isinstance(c, JointLimits):
                self.core.add_joint_limits(c.gain)
            elif isinstance(c, VelocityLimits):
                self.core.add_velocity_limits(c._limits)
            elif isinstance(c, AccelerationLimits):
                self.core.add_acceleration_limits(c._limits)
            else:
                self._collision = c.compiled_rows(robot, module)
                module.attach_collision(self.core, self._collision.core)
        self._module = module
        # The core reads each task's arrays where the task holds them (in-place edits count, as on the
        # Python path); a tuple of the objects read, compared by identity, says when to point it anew
        # (the target first: a new target object is a new target, as for the damping).
        self._getters = [attrgetter(*_PARAMETERS.get(type(t), _PARAMETERS[None])) for t in ik.tasks]
        self._keys = [None] * len(ik.tasks)
        self._held = [()] * len(ik.tasks)  # the arrays the core points into (copies where a task's were not C float64)
        # Every task's binding and parameters read in one C call (dotted names through a namespace
        # of the tasks), compared by identity with the last step's: the per-task loop runs only on a change
        tasks = SimpleNamespace(**{f"t{i}": t for i, t in enumerate(ik.tasks)})
        names = [f"t{i}.{a}" for i, t in enumerate(ik.tasks) for a in ("_bound_model", *_PARAMETERS.get(type(t), _PARAMETERS[None]))]
        read_all = attrgetter(*names) if names else (lambda _: ())
        self._read_all = partial(read_all, tasks)
        self._last = None
        self._names = [t.name for t in ik.tasks]
        module.set_task_value_type(TaskValue)

    def _push(self, i: int, t, key: tuple) -> None:
        core = self.core
        held = []

        def exact(a):  # the task's own array where the core can read it as it is
            if a is not None and not (a.dtype == np.float64 and a.flags.c_contiguous):
                a = np.ascontiguousarray(a, dtype=np.float64)
            held.append(a)
            return a

        core.set_weights(i, exact(t._row_weights))
        core.set_rate(i, -1.0 if t.gain is None else float(t.gain), exact(t.feedforward))
        if isinstance(t, FrameTask):
            core.set_target(i, exact(t._p_target), exact(t._R_target))
        elif isinstance(t, PositionTask):
            core.set_target(i, exact(t.target), None)
            core.set_offset(i, exact(t.offset))
        elif isinstance(t, OrientationTask):
            core.set_target(i, None, exact(t.target))
        elif isinstance(t, CoMTask):
            core.set_target(i, exact(t.target), None)
        else:
            core.set_posture(i, exact(t.target), t._idx.tolist(), bool(t._lie), bool(t._all))
        self._keys[i], self._held[i] = key, tuple(held)

    def sync(self) -> bool:
        """Point the core at the tasks' current arrays; True when every target object is the one
        of the previous step (for the gain ratio)."""
        ik = self.ik
        robot = ik.robot
        same_targets = True  # every target object is the one of the previous step
        now, last = self._read_all(), self._last
        if last is None or not all(map(is_, now, last)):
            model, keys = robot.model, self._keys
            for i, (t, read) in enumerate(zip(ik.tasks, self._getters)):
                if t._bound_model is not model:  # (a new posture target binds at the next step)
                    t.bind(robot)
                key, old = read(t), keys[i]
                if old is None or not all(map(is_, key, old)):
                    same_targets = same_targets and old is not None and key[0] is old[0]
                    self._push(i, t, key)
            now = self._read_all()
        self._last = now
        collision = self._collision
        if collision is not None and collision.sync():  # (obstacles added or removed: a new core object)
            self._module.attach_collision(self.core, collision.core)
        return same_targets

    def step(self, q: np.ndarray, dt: float):
        """The step from q (validated) over dt: a StepResult equal to the Python path's."""
        ik = self.ik
        robot = ik.robot
        same_targets = self.sync()
        collision = self._collision
        q_next, v, status, values, H, c, lower, upper, lam, backend_status = self.core.step(q, float(dt), ik.v_prev, same_targets)
        if ik.damping_control is not None:
            ik.damping_control.value = lam
        ik.v_prev = ik._warm = v
        qp = QProblem(H, c, lower, upper)
        if collision is not None:
            collision.fresh = True
            G, h = collision.core.last_rows()
            if len(h):
                qp.G, qp.h = G, h
        return StepResult(q_next, v, self._statuses[status], ByTask(zip(self._names, values)),
                          qp, backend_status, ik._task_tuple, {}, robot)

    def reset(self) -> None:
        self.core.reset()
