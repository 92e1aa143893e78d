"""Differential IK: one QP per control step (weighted task stack under hard constraints).

At configuration q, each task gives (r, J, W); with ẋ* = ẋ_d − K r the step solves

    minimise  Σ_tasks ‖J v − ẋ*‖²_W + λ ‖v‖²   subject to the constraints,

i.e. H = Jᵀ W J + λ I and c = −Jᵀ W ẋ* with the Jacobians of all tasks stacked first so
that one product builds H. Then q_next = q ⊕ v·dt on the configuration manifold.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from ..constraints.base import Bounds, Constraint, Equality, Inequality
from ..errors import InvalidSettingError, OutsideLimitsError, as_list, check_flag, check_int, check_positive
from ..robot import as_robot
from ..tasks.base import Task, TaskValue
from ..tasks.inequality import InequalityTask
from . import compiled
from .gain_ratio import GainRatioDamping
from .conventions import warn_ignored_priorities, warn_pink_gains
from .convergence import Convergence, converge
from .metric import check_metric
from .cascade import TaskHierarchy
from .qp import Backend, QProblem, make_backend, rescue
from .result import ByTask, StepResult, StepStatus
from .safeguard import fallback_limits, secure


class DifferentialIK:
    """Velocity-level IK over a task stack.

    Args:
        robot: the Robot.
        tasks: list of Task.
        constraints: list of Constraint (JointLimits, VelocityLimits, ...).
        backend: ``"daqp"`` (default: fastest on these small dense QPs, see benchmarks/),
            ``"proxsuite"``, ``"osqp"``, ``"qpsolvers:<name>"`` or a Backend instance. The answers
            of the iterative ones (all but daqp and quadprog) are polished to the exact optimum
            (``solvers/polish.py``), so that every backend takes daqp's steps.
        tolerance: the backend's own stopping tolerance (daqp's primal tolerance, the eps settings
            of proxsuite, osqp and of qpsolvers' solvers).
        damping: λ ≥ 0 on ‖v‖² (s²/rad²), keeps H positive definite at singularities.
        hierarchy: ``"weighted"`` (one QP; task priorities ignored) or ``"strict"`` (levels by
            task priority, solved lexicographically: see ``solvers/cascade/``). Inequality
            tasks (PositionRangeTask, CoMRegionTask) are bounds, solved by that cascade before
            the tasks of their priority (weighted: before all the weighted tasks).
        metric: diagonal M (nv,) of the joint-space metric; the damping becomes λ vᵀ M v and
            least norm becomes least M-norm (Chiaverini et al., eq. 74; see ``solvers/metric.py``).
        projection_iterations: strict hierarchy only: iterations, at most (a Gauss–Newton step,
            then chord steps on its Jacobian), that remove the second-order drift of the contacts,
            else of the top priority's equality tasks (0: off).
        adapt_damping: raise λ above `damping` after a step whose first-order prediction of the
            tasks' residuals failed (Levenberg–Marquardt gain ratio, see ``solvers/gain_ratio.py``),
            and bring it back down when predictions hold again: in the weighted QP, and on the
            last level of a cascade (``hierarchy="strict"`` or inequality tasks; the levels above
            stay exact). It stops an arm from swinging between its velocity limits at a singular
            boundary when the target is out of reach; where the linear model holds it leaves
            λ = `damping`.
        start_outside_limits: what a step does from a q outside the joint position limits:
            ``"recover"`` (default) moves back inside (never further out; status as usual);
            ``"raise"`` refuses it with OutsideLimitsError naming the joints (Pink's safety break).
    """

    def __init__(self, robot, tasks: list[Task], constraints: list[Constraint] | None = None,
                 backend: str | Backend = "daqp", damping: float = 1e-6, hierarchy: str = "weighted",
                 tolerance: float = 1e-9, metric=None, projection_iterations: int = 4, adapt_damping: bool = True,
                 start_outside_limits: str = "recover"):
        # Every setting is checked before the tasks and constraints are bound (binding changes them).
        as_robot(robot)
        if hierarchy not in ("weighted", "strict"):
            raise InvalidSettingError(f"unknown hierarchy '{hierarchy}'; choose 'weighted' or 'strict'")
        if start_outside_limits not in ("recover", "raise"):
            raise InvalidSettingError(f"unknown start_outside_limits '{start_outside_limits}'; choose 'recover' or 'raise'")
        check_int(projection_iterations, "projection_iterations", minimum=0)
        check_positive(tolerance, "tolerance")
        check_positive(damping, "damping", allow_zero=True)
        check_flag(adapt_damping, "adapt_damping")
        tasks = as_list(tasks, "tasks", "Task objects")
        constraints = [] if constraints is None else as_list(constraints, "constraints", "Constraint objects")
        for t in tasks:
            if not isinstance(t, Task):
                raise InvalidSettingError(f"tasks must be Task objects, got {type(t).__name__}")
            t.bind(robot)
        for c in constraints:
            if not isinstance(c, Constraint):
                raise InvalidSettingError(f"constraints must be Constraint objects, got {type(c).__name__}")
            c.bind(robot)
        names = [t.name for t in tasks]
        if len(set(names)) != len(names):
            raise InvalidSettingError(f"task names must be unique (pass name=...), got {names}")
        self.robot = robot
        self.tasks = tasks
        self.constraints = sorted(constraints, key=lambda c: c.rank)
        self.damping = check_positive(damping, "damping", allow_zero=True)
        self.hierarchy = hierarchy
        self.backend = make_backend(backend, tolerance)
        self.v_prev = np.zeros(robot.nv)
        self._warm: np.ndarray | None = None
        self._no_lower, self._no_upper = np.full(robot.nv, -np.inf), np.full(robot.nv, np.inf)
        lim = robot.limits
        # The position limits over all of q (±inf where a coordinate has none): a clip without gather/scatter
        self._q_lower, self._q_upper = np.full(robot.nq, -np.inf), np.full(robot.nq, np.inf)
        self._q_lower[lim.q_index], self._q_upper[lim.q_index] = lim.lower, lim.upper
        self._task_tuple = tuple(tasks)
        self._robot_error_tasks = [t for t in tasks if t.errors_need_robot]
        self._target_tasks = [t for t in tasks if hasattr(t, "target")]
        self._previous_velocity_tasks = [t for t in tasks if getattr(t, "uses_previous_velocity", False)]
        # The gain ratio's merit leaves out velocity-level rows: their r is 0 at every step, so the
        # prediction r + J v·dt says nothing about the next one (None: no such rows)
        self._merit_mask = None
        if any(t.velocity_level for t in tasks):
            self._merit_mask = np.concatenate([np.full(t.dim, 0.0 if t.velocity_level else 1.0) for t in tasks])
        self.start_outside_limits = start_outside_limits
        self._gains_checked_dt = None  # the dt at which the task gains were last checked (conventions.warn_pink_gains)
        if hierarchy == "weighted":
            warn_ignored_priorities(tasks)
        # The guarantees every step keeps (safeguard.py): the fallback's velocity box, the constraints
        # checked at the position level
        self._fallback_limits = fallback_limits(robot, self.constraints)
        self._position_checks = [c for c in self.constraints if c.checked_after_step]
        self._static_results = [c.compute(robot, None, None, None) if c.static else None for c in self.constraints]
        metric = check_metric(metric, robot.nv)
        self._metric_scale = None if metric is None else 1.0 / np.sqrt(metric)
        self._damping_diag = self.damping if metric is None else self.damping * metric
        self._damping_unit = 1.0 if metric is None else metric
        #: the weighted QP's Levenberg–Marquardt adaptation of λ (``adapt_damping``), or None
        #: (a cascade has its own, on its last level: ``cascade.damping_control``)
        self.damping_control = None
        self.cascade = None
        if hierarchy == "strict" or any(isinstance(t, InequalityTask) for t in tasks):
            self.cascade = TaskHierarchy(self, strict=hierarchy == "strict", projection_iterations=projection_iterations,
                                         adapt_damping=adapt_damping)
        elif adapt_damping:
            self.damping_control = GainRatioDamping(self.damping, self._target_tasks)
        #: the stack's step in ik_toolkit._core, or None where the Python path runs it (solvers/compiled.py)
        self.compiled = compiled.for_solver(self)

    # ------------------------------------------------------------------ building
    def _stack_tasks(self, dt: float) -> tuple[dict[str, TaskValue], np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Evaluate every task; stack J (M x nv), ẋ* (M,), W (M,) and the residuals r (M,) over all of them."""
        if not self.tasks:
            empty = np.zeros(0)
            return ByTask(), np.zeros((0, self.robot.nv)), empty, empty, empty
        values = ByTask()
        blocks_J, blocks_w, blocks_r = [], [], []
        robot = self.robot
        for task in self._previous_velocity_tasks:
            task.set_previous_velocity(self.v_prev)
        first = self.tasks[0]
        one_law = True  # every task has the first one's gain and no feed-forward: one ẋ*(r) for the stack
        for task in self.tasks:
            value = task.compute(robot)
            values[task.name] = value
            blocks_J.append(value.jacobian)
            blocks_w.append(task._row_weights)
            blocks_r.append(value.residual)
            one_law = one_law and task.gain == first.gain and task.feedforward is None
        if len(blocks_J) == 1:
            return values, blocks_J[0], first.desired_rate(blocks_r[0], dt), blocks_w[0], blocks_r[0]
        r = np.concatenate(blocks_r)
        e = first.desired_rate(r, dt) if one_law else np.concatenate([t.desired_rate(b, dt) for t, b in zip(self.tasks, blocks_r)])
        return values, np.concatenate(blocks_J), e, np.concatenate(blocks_w), r

    def _evaluate_constraints(self, q: np.ndarray, dt: float):
        """Intersect all bounds (in rank order) and stack inequalities / equalities."""
        lower = upper = None
        relaxed = False
        G, h, A, b = [], [], [], []
        for c, static in zip(self.constraints, self._static_results):
            res = static if static is not None else c.compute(self.robot, q, dt, self.v_prev)
            if res is None:
                continue
            if isinstance(res, Bounds):
                if lower is None:
                    lower, upper = res.lower, res.upper
                    admit_zero = c.admits_zero
                    continue
                new_lo, new_up = np.maximum(lower, res.lower), np.minimum(upper, res.upper)
                admit_zero = admit_zero and c.admits_zero
                if admit_zero:  # both boxes contain 0: they cannot conflict
                    lower, upper = new_lo, new_up
                    continue
                conflict = new_lo > new_up
                if conflict.any():
                    # Keep the more important (earlier) interval on those coordinates, as close
                    # to the new one as it allows.
                    relaxed = True
                    lo, up = lower[conflict], upper[conflict]
                    new_lo[conflict] = np.minimum(np.maximum(res.lower[conflict], lo), up)
                    new_up[conflict] = np.maximum(np.minimum(res.upper[conflict], up), new_lo[conflict])
                lower, upper = new_lo, new_up
            elif isinstance(res, Inequality):
                G.append(res.G)
                h.append(res.h)
            elif isinstance(res, Equality):
                A.append(res.A)
                b.append(res.b)
        if lower is None:
            lower, upper = self._no_lower, self._no_upper
        if not G and not A:  # bounds only: the common case
            return lower, upper, None, None, None, None, relaxed
        stack = lambda blocks: np.vstack(blocks) if blocks else None
        cat = lambda blocks: np.concatenate(blocks) if blocks else None
        return lower, upper, stack(G), cat(h), stack(A), cat(b), relaxed

    def build_qp(self, q, dt: float) -> tuple[QProblem, dict[str, TaskValue], bool]:
        """The QP of one step at q (validated), for inspection: (qp, task values, relaxed)."""
        q = self.robot.check_q(q)
        dt = check_positive(dt, "dt (s)")
        self._check_targets()
        return self._build(q, dt)[:3]

    def _build(self, q: np.ndarray, dt: float):
        """(QP, task values, relaxed, (J, r, w) for the damping's prediction) at q."""
        self.robot.update(q, copy=False)  # q is check_q's private copy
        values, J, e, w, r = self._stack_tasks(dt)
        WJ = J * w[:, None]
        H = np.dot(J.T, WJ)  # one product over all tasks, never an nv x nv matrix per task (np.dot: see cascade/numerics.py)
        damping = self._damping_diag
        if self.damping_control is not None:  # λ ≥ λ₀ from the previous step's gain ratio
            lam = self.damping_control.update(q, r, self.merit_weights(w))
            if lam != self.damping:
                damping = lam * self._damping_unit
        H.ravel()[:: H.shape[0] + 1] += damping  # (a view: H is contiguous; cheaper than H.flat)
        c = -np.dot(e, WJ)
        lower, upper, G, h, A, b, relaxed = self._evaluate_constraints(q, dt)
        return QProblem(H, c, lower, upper, G, h, A, b), values, relaxed, (J, r, w)

    def merit_weights(self, w: np.ndarray) -> np.ndarray:
        """The stacked row weights w with the velocity-level tasks' rows at 0 (for the gain ratio)."""
        return w if self._merit_mask is None else w * self._merit_mask

    def _check_targets(self) -> None:
        for t in self._target_tasks:
            if t.target is None:
                raise InvalidSettingError(f"{t.name} has no target: call set_target(...) before stepping")

    # ------------------------------------------------------------------ stepping
    def step(self, q, dt: float, v_prev=None) -> StepResult:
        """One control step from q over dt seconds; returns the next configuration and more.

        Inputs are validated before any state changes. ``v_prev`` overrides the previous
        velocity used by acceleration limits (default: this object's last step).
        """
        q = self.robot.check_q(q)
        if not (type(dt) in (float, int) and 0 < dt < math.inf):  # fast path of check_positive (not a bool)
            dt = check_positive(dt, "dt (s)")
        if v_prev is not None:
            v_prev = self.robot.check_v(v_prev, "v_prev")
        self._check_targets()
        if self.start_outside_limits == "raise":
            outside = self.robot.limit_violations(q)
            if outside:
                raise OutsideLimitsError(f"q is outside the joint limits ({'; '.join(outside)}) and this "
                                         "DifferentialIK was made with start_outside_limits='raise'")
        if dt != self._gains_checked_dt:
            warn_pink_gains(self.tasks, dt)
            self._gains_checked_dt = dt
        if v_prev is not None:
            self.v_prev = v_prev
        if self.compiled is not None:
            return self.compiled.step(q, dt)
        if self.cascade is not None:
            return self.cascade.step(q, dt)
        qp, values, relaxed, stack = self._build(q, dt)
        sol = self.backend.solve(qp, self._warm)
        failed = sol.x is None or not sol.success or qp.violation(sol.x, bounds=False) > 1e-6
        if failed:
            # The backend may fail on a feasible problem (ill-conditioned H, a far optimum, its caps): DAQP,
            # scaled and proximal, tells; its answer is kept when it is better (feasible)
            again = rescue(qp, self.backend.tolerance)
            if again.success or sol.x is None:
                sol, failed = again, not again.success
        status = StepStatus.RELAXED if relaxed else StepStatus.OK
        if sol.x is None:
            v = np.zeros(self.robot.nv)
            status = StepStatus.SOLVER_FAILED
        else:
            v = sol.x
            if failed:
                status = StepStatus.INFEASIBLE
        # Project onto the bounds: exact for boxes, removes the backend's tolerance-level overshoot.
        v = np.minimum(np.maximum(v, qp.lower), qp.upper)
        # Errors that need the robot at the input configuration are taken now (secure may move it), the rest on demand.
        eager = {t.name: t.errors(self.robot, values[t.name]) for t in self._robot_error_tasks}
        v, q_next, status = secure(self, q, v, self._integrate(q, v, dt), dt, qp.lower, qp.upper, status, False)
        if self.damping_control is not None:
            J, r, w = stack
            self.damping_control.expect(q_next, r, self.merit_weights(w), J, v, dt)
        self.v_prev = v
        self._warm = v
        return StepResult(q_next, v, status, values, qp, sol.status, self._task_tuple, eager, self.robot)

    def converge(self, q, dt: float, **options) -> Convergence:
        """Step from q until the tasks are met at the returned q, the motion stalls, or max_steps:
        the "reach this" loop. Options: tolerance, tasks, max_steps, stall_velocity, record (see
        :func:`ik_toolkit.solvers.convergence.converge`)."""
        return converge(self, q, dt, **options)

    def __repr__(self) -> str:
        tasks = ", ".join(f"{t.name}" + (f" p{t.priority}" if self.hierarchy == "strict" else "") for t in self.tasks)
        constraints = ", ".join(c.name for c in self.constraints)
        return (f"DifferentialIK(robot='{self.robot.name}', hierarchy='{self.hierarchy}', backend='{self.backend.name}', "
                f"damping={self.damping:g}, tasks=[{tasks}], constraints=[{constraints}])")

    def _integrate(self, q: np.ndarray, v: np.ndarray, dt: float) -> np.ndarray:
        """q ⊕ v·dt, with bounded coordinates kept inside [min(q_low, q), max(q_high, q)]."""
        q_next = pin.integrate(self.robot.model, q, v * dt if dt != 1.0 else v)
        return np.minimum(np.maximum(q_next, np.minimum(self._q_lower, q)), np.maximum(self._q_upper, q))

    def reset(self) -> None:
        """Forget the previous velocity and the warm starts (the strict cascade's too)."""
        self.v_prev = np.zeros(self.robot.nv)
        self._warm = None
        if self.damping_control is not None:
            self.damping_control.reset()
        if self.cascade is not None:
            self.cascade.reset()
        if self.compiled is not None:
            self.compiled.reset()
