"""An IK problem compiled against a robot: goals, preferences, the success test.

``targets`` (a dict frame -> SE3 / position, or a list of Task objects) become *goals*
(tasks at priority 0, which must be met) and *preferences* (tasks at priority ≥ 1,
minimised in the null space of the goals: Toussaint's ``‖q − q0‖²_W`` term). The problem
evaluates the stacked goal residual r, the weighted ``e = W^½ r`` and its Jacobian over
the active joints (those that move a goal or a preference, see ``joints.py``).

Success test (TRAC-IK's, docs/benchmarks.md §3): every goal row with a non-zero weight has
``|r_i| ≤ tol``, unweighted. For a pose these rows are the Cartesian components of
``r = [p − p_t; log3(R R_tᵀ)]`` in world axes: x, y, z (m) and the rotation vector of
the error rotation ``R R_tᵀ`` (about the world x, y, z axes, rad; KDL's ``diff``).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pinocchio as pin

from ..errors import DimensionError, InvalidSettingError, as_vector, check_positive
from ..tasks import FrameTask, PositionTask, Task
from ..tasks._geometry import as_se3, point_jacobian
from .joints import JointSpace

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class FrameGoal:
    """A world-frame pose or position goal evaluated from one ``computeFrameJacobian``.

    The residual of FrameTask (log error) / PositionTask without a reference frame, read
    from the frame's chain only instead of a full ``Robot.update`` (all joints, all
    frames): the common case, on the hot path. The orientation rows use the angular
    Jacobian J_ω instead of the exact ``Jlog3(R_e) R_eᵀ J_ω`` (the two agree at the goal,
    where Jlog3 = I): on UR5 and Panda it takes as many iterations, each 15 % cheaper.
    """

    __slots__ = ("name", "fid", "rows", "translation", "rotation", "rotation_T", "offset")

    def __init__(self, name: str, fid: int, rows: slice, translation: np.ndarray, rotation: np.ndarray | None,
                 offset: np.ndarray | None = None):
        self.name, self.fid, self.rows = name, fid, rows
        self.translation, self.rotation, self.offset = translation, rotation, offset
        self.rotation_T = None if rotation is None else np.ascontiguousarray(rotation.T)

    @staticmethod
    def accepts(task: Task) -> bool:
        if type(task) is FrameTask:
            return task.reference is None and task.orientation_error_kind == "log"
        return type(task) is PositionTask and task.reference is None

    @classmethod
    def from_task(cls, robot, task: Task, rows: slice) -> "FrameGoal":
        fid = robot.frame_id(task.frame)
        if isinstance(task, FrameTask):
            return cls(task.name, fid, rows, task.target.translation.copy(), task.target.rotation.copy())
        offset = task.offset.copy() if np.any(task.offset) else None
        return cls(task.name, fid, rows, task.target.copy(), None, offset)

    def errors(self, r: np.ndarray) -> dict[str, float]:
        """Position error (m), rotation angle (rad) and largest component of this goal's rows."""
        rows = r[self.rows].tolist()
        out = {"position": math.hypot(*rows[:3])}
        if self.rotation is not None:
            out["orientation"] = math.hypot(*rows[3:])
        out["max"] = max(abs(v) for v in rows)
        return out


def as_tasks(targets) -> list[Task]:
    """Validate a list of Task objects (or a single Task)."""
    if isinstance(targets, Task):
        targets = [targets]
    if not isinstance(targets, (list, tuple)):
        raise InvalidSettingError(
            f"targets must be a dict frame -> pose/position or a list of Task objects, got {type(targets).__name__}"
        )
    if not targets:
        raise InvalidSettingError("targets is empty: give at least one task")
    for t in targets:
        if not isinstance(t, Task):
            raise InvalidSettingError(f"targets must be Task objects, got {type(t).__name__}")
    names = [t.name for t in targets]
    if len(set(names)) != len(names):
        raise InvalidSettingError(f"task names must be unique (pass name=...), got {names}")
    return list(targets)


def _is_pose(H: np.ndarray) -> bool:
    """Finite, orthonormal, det +1 (to 1e-6): the checks of ``as_se3``, on Python floats at a
    tenth of its cost (hot path; a NaN or an infinity fails a comparison)."""
    (a, b, c, x), (d, e, f, y), (g, h, i, z) = H[:3].tolist()
    if not math.isfinite(x + y + z):
        return False
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    gram = (a * a + b * b + c * c - 1.0, d * d + e * e + f * f - 1.0, g * g + h * h + i * i - 1.0,  # R Rᵀ − I
            a * d + b * e + c * f, a * g + b * h + c * i, d * g + e * h + f * i)
    return abs(det - 1.0) < 1e-6 and max(abs(v) for v in gram) < 1e-6


def pose_matrix(target, frame: str) -> np.ndarray:
    """The 4x4 matrix of a pose target (pinocchio.SE3 or 4x4), checked: finite, a proper rotation."""
    H = target.homogeneous if isinstance(target, pin.SE3) else np.asarray(target, dtype=float)
    if not _is_pose(H):
        H = as_se3(target, f"target of frame '{frame}'").homogeneous  # raises the precise error
    return H


@functools.lru_cache(maxsize=64)
def _frame_weights(sizes: tuple[int, ...], scale: float) -> tuple[np.ndarray, np.ndarray, float]:
    """W^½ of dict frame goals of `sizes` rows (6 pose, 3 position): `scale` (1/L) on position rows,
    1 on rotation rows; as a column; and 1 / max(W), with ‖r‖² ≥ G / max(W). One read-only array per
    layout (built once: numpy calls cost more than a compiled descent's iteration)."""
    w = np.array([v for size in sizes for v in [scale] * 3 + [1.0] * (size - 3)])
    w.flags.writeable = False
    return w, w[:, None], 1.0 / float(w.max()) ** 2


def frame_goals(robot, targets: dict) -> list[FrameGoal]:
    """Goals from a dict frame -> pinocchio.SE3 / 4x4 pose or (3,) position (m)."""
    if not targets:
        raise InvalidSettingError("targets is empty: give at least one frame target")
    goals, row = [], 0
    for frame, target in targets.items():
        fid = robot.frame_id(frame)  # UnknownNameError with suggestions
        if isinstance(target, pin.SE3) or np.shape(target) == (4, 4):
            H = pose_matrix(target, frame)
            goals.append(FrameGoal(frame, fid, slice(row, row + 6), H[:3, 3].copy(), H[:3, :3].copy()))
            row += 6
        elif np.shape(target) == (3,):
            goals.append(FrameGoal(frame, fid, slice(row, row + 3), as_vector(target, 3, f"target of frame '{frame}'"), None))
            row += 3
        else:
            raise DimensionError(
                f"target of frame '{frame}' must be a pinocchio.SE3, a 4x4 matrix or a (3,) position, "
                f"got {type(target).__name__} of shape {np.shape(target)}"
            )
    return goals


class IKProblem:
    """Goals and preferences over the active joints of `robot`.

    Args:
        robot: the Robot (its data is never touched).
        targets: dict frame -> SE3 / 4x4 pose or (3,) position, or a list of Task objects.
        tol: success tolerance on each goal row (m or rad), > 0.
        length_scale: L (m) of dict frame targets: the descent minimises
            ``‖p − p_t‖²/L² + ‖log3(R R_tᵀ)‖²`` (task lists use their own weights).
        scratch: a ``robot.copy()`` to evaluate tasks on; reuse one across solves
            (creating Pinocchio data costs 20 µs for a UR5, 1 ms for a Talos).
    """

    def __init__(self, robot, targets, tol: float = 1e-5, scratch=None, length_scale: float = 0.25):
        self.tol = check_positive(tol, "tol (m, rad)")
        self.robot = robot
        self.scratch = scratch if scratch is not None else robot.copy()
        self.model, self.data = robot.model, self.scratch.data
        self._placements = self.data.oMf  # frame placements, read after each computeFrameJacobian
        self.frames: list[FrameGoal] | None = None
        # Frame goals of a task list with preferences: Python evaluates them through their tasks,
        # the compiled descent (global_ik/compiled.py) as frame goals with the tasks' own Jacobian.
        self.task_frames: list[FrameGoal] | None = None
        if isinstance(targets, dict):
            self.frames = frame_goals(robot, targets)
            self.goals, self.preferences, self.tasks = [], [], []
            self.dim = self.frames[-1].rows.stop
            # Metres compared with radians through a length L: position rows weighted 1/L².
            scale = 1.0 / check_positive(length_scale, "length_scale (m)")
            self.sqrt_weights, self._weight_column, self._r2_per_G = _frame_weights(
                tuple(g.rows.stop - g.rows.start for g in self.frames), scale)
            self.checked_rows = None
        else:
            self._compile_tasks(as_tasks(targets))
        if self.frames is not None:
            self._goal_positions = np.concatenate([g.translation for g in self.frames])
        self._one_pose = self.frames is not None and len(self.frames) == 1 and self.frames[0].rotation is not None \
            and self.frames[0].offset is None and self.sqrt_weights is not None  # the common case
        # Frame goals move the joints supporting their frame; other tasks may move any joint.
        if self.frames is not None:
            self.joints = JointSpace.of_frames(robot, [g.fid for g in self.frames])
        else:
            self.joints = JointSpace.of(robot, np.arange(self.model.nv))
        self.n = self.joints.n
        self._columns = self.joints.columns
        if self.tasks:
            self._weight_column = None if self.sqrt_weights is None else self.sqrt_weights[:, None]
            # ‖r‖² ≥ G / max(W): a lower bound of the residual from the error index G = ‖W^½ r‖².
            self._r2_per_G = 1.0 if self.sqrt_weights is None else 1.0 / float(self.sqrt_weights.max()) ** 2
        self._tol2 = self.tol * self.tol

    def _compile_tasks(self, tasks: list[Task]) -> None:
        for t in tasks:
            t.bind(self.robot)  # unknown frames / joints raise here
            if getattr(t, "target", 0) is None:
                raise InvalidSettingError(f"{t.name} has no target: call set_target(...) first")
        self.tasks = tasks
        self.goals = [t for t in tasks if t.priority == 0]
        self.preferences = [t for t in tasks if t.priority > 0]
        if not self.goals:
            raise InvalidSettingError("no goal: at least one task must have priority 0 (priority >= 1 are preferences)")
        bounds = np.cumsum([0] + [t.dim for t in self.goals])
        self.goal_rows = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])]
        self.dim = int(bounds[-1])
        weights = np.concatenate([t.weights for t in self.goals])
        self.sqrt_weights = None if np.all(weights == 1.0) else np.sqrt(weights)
        self.checked_rows = None if np.all(weights > 0) else np.nonzero(weights > 0)[0]
        if all(FrameGoal.accepts(t) for t in self.goals):
            goals = [FrameGoal.from_task(self.robot, t, rows) for t, rows in zip(self.goals, self.goal_rows)]
            if self.preferences:  # evaluated through Task.compute here (the exact Jacobian); the compiled path's goals
                self.task_frames = goals
            else:
                self.frames = goals

    def restrict(self, active: np.ndarray) -> None:
        """Solve over the joints `active` only (the others keep their seed values)."""
        self.joints = JointSpace.of(self.robot, active)
        self.n = self.joints.n
        self._columns = self.joints.columns

    def free_columns(self, q: np.ndarray, threshold: float = 1e-9) -> np.ndarray:
        """Mask over the active joints whose goal and preference columns vanish at q."""
        if self.frames is not None:
            return np.abs(self.evaluate(q)[2]).max(axis=0) <= threshold
        self.scratch.update(q)
        seen = np.zeros(self.n)
        for t in self.tasks:
            seen += np.abs(t.compute(self.scratch).jacobian[:, self._columns]).max(axis=0)
        return seen <= threshold

    # ------------------------------------------------------------------ evaluation
    def start_scores(self, Q: np.ndarray) -> np.ndarray:
        """How promising each row of Q (configurations) is as a descent start, smaller is
        better: for frame goals ``Σ ‖p − p_t‖²`` over their frame origins (m², forward
        kinematics only, about a fifth of an ``evaluate`` a row; on the Panda it picks the same
        starts as G), else G = ‖e‖²."""
        if self.frames is None:
            return np.array([float(e.dot(e)) for e in (self.evaluate(q)[1] for q in Q)])
        model, data, fids = self.model, self.data, [g.fid for g in self.frames]
        kinematics, placement = pin.forwardKinematics, pin.updateFramePlacement
        positions = []
        append = positions.append
        for q in Q:
            kinematics(model, data, q)
            for fid in fids:
                append(placement(model, data, fid).translation)
        d = np.array(positions).reshape(len(Q), -1) - self._goal_positions  # rows: the frames' x, y, z in turn
        return (d * d).sum(axis=1)

    def evaluate(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Goal residual r (dim,), weighted residual e = W^½ r and weighted Jacobian (dim x n)."""
        if self._one_pose:
            return self._evaluate_pose(q)
        if self.frames is not None:
            r, J = self._evaluate_frames(q)
        else:
            self.scratch.update(q)
            r = np.empty(self.dim)
            J = np.empty((self.dim, self.n))
            for task, rows in zip(self.goals, self.goal_rows):
                value = task.compute(self.scratch)
                r[rows] = value.residual
                J[rows] = value.jacobian[:, self._columns]
        if self.sqrt_weights is None:
            return r, r, J
        J *= self._weight_column  # J is a fresh array
        return r, r * self.sqrt_weights, J

    def _evaluate_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``evaluate`` for one weighted pose goal, the hot path: one Pinocchio call, the
        placement read as one 4x4 array, no stacking."""
        g = self.frames[0]
        # A new array, not the column slice weighted in place: a contiguous J makes every
        # product with it cheaper (Panda: 9 columns, 7 active).
        J = pin.computeFrameJacobian(self.model, self.data, q, g.fid, LWA)[:, self._columns] * self._weight_column
        H = self._placements[g.fid].homogeneous
        r = np.concatenate((H[:3, 3] - g.translation, pin.log3(H[:3, :3].dot(g.rotation_T))))
        return r, r * self.sqrt_weights, J

    def _evaluate_frames(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        model, data, cols = self.model, self.data, self._columns
        r = np.empty(self.dim)
        J = np.empty((self.dim, self.n))
        for g in self.frames:
            J6 = pin.computeFrameJacobian(model, data, q, g.fid, LWA)[:, cols]
            M = data.oMf[g.fid]
            a = g.rows.start
            if g.offset is None:
                r[a:a + 3] = M.translation - g.translation
                J[a:a + 3] = J6[:3]
            else:
                arm = M.rotation @ g.offset
                r[a:a + 3] = M.translation + arm - g.translation
                J[a:a + 3] = point_jacobian(J6, arm)
            if g.rotation is not None:
                r[a + 3:a + 6] = pin.log3(M.rotation.dot(g.rotation_T))
                J[a + 3:a + 6] = J6[3:]
        return r, J

    def converged(self, r: np.ndarray, G: float | None = None) -> bool:
        """Every checked goal row within tol (the success test). G = ‖e‖² short-cuts the common case."""
        if self.checked_rows is not None:
            return float(np.max(np.abs(r[self.checked_rows]))) <= self.tol
        if G is not None and G * self._r2_per_G > self.dim * self._tol2:
            return False  # some |r_i| > tol since ‖r‖² > dim tol²
        tol = self.tol
        return all(abs(v) <= tol for v in r.tolist())  # (a NaN fails; numpy reductions cost 5-10 µs here)

    def preference_step(self, q: np.ndarray, J: np.ndarray, damping: float = 1e-6) -> tuple[np.ndarray, float]:
        """Null-space step for the preferences at q, and their cost ``‖e2‖²``.

        With the goal Jacobian J (weighted, dim x n), ``N = I − J⁺J`` and the weighted
        preference stack (e2, J2): ``z = argmin ‖J2 N z + e2‖² + λ‖z‖²``; the step ``N z``
        (Toussaint's ``(I − J♯J) h``) leaves the goals' linearisation unchanged.
        """
        self.scratch.update(q)
        rows_e, rows_J = [], []
        for task in self.preferences:
            value = task.compute(self.scratch)
            w = np.sqrt(task.weights)
            rows_e.append(w * value.residual)
            rows_J.append(w[:, None] * value.jacobian[:, self._columns])
        e2, J2 = np.concatenate(rows_e), np.vstack(rows_J)
        N = np.eye(self.n) - np.linalg.pinv(J, rcond=1e-10) @ J
        A = J2 @ N
        z = np.linalg.solve(A.T @ A + damping * np.eye(self.n), -(A.T @ e2))
        return N @ z, float(e2 @ e2)

    def report(self, q: np.ndarray, r: np.ndarray) -> tuple[bool, dict[str, dict[str, float]]]:
        """Success and per-goal errors at q, whose goal residual is r.

        Frame targets given as a dict are reported under their frame name; tasks under
        their name with their own error summary (``position`` m, ``orientation`` rad ...).
        Every goal gets ``max``: its largest |r_i| over the checked rows, compared with tol.
        """
        success = self.joints.within_limits(q) and self.converged(r)
        if not self.tasks:
            return success, {g.name: g.errors(r) for g in self.frames}
        self.scratch.update(q)
        errors = {}
        for task in self.tasks:
            value = task.compute(self.scratch)
            summary = task.errors(self.scratch, value)
            if task.priority == 0:
                checked = np.abs(value.residual[task.weights > 0])
                summary["max"] = float(checked.max()) if checked.size else 0.0
            errors[task.name] = summary
        return success, errors
