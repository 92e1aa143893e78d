"""Joint trajectories: the Trajectory record, time scaling under joint limits, and tracking.

Tracking is the closed-loop inverse kinematics of Chiaverini et al. (eq. 5), ``q̇ = J†(ẋ_d + K e)``,
run through any DifferentialIK stack: at sample k the tracked task asks

    J v = ẋ_d,k − K r(q_k; P_k),     ẋ_d,k = (P_k+1 ⊖ P_k)/Δt_k   (feed-forward),

and q_k+1 = q_k ⊕ v Δt_k. With K = 1/Δt this is one Gauss-Newton step onto P_k+1 (Toussaint,
"iterating IK to follow a trajectory"). Tzafestas et al. then correct at position level: up to
``iterations − 1`` further Newton steps onto P_k+1, each with a step size h ∈ {1, ½, ¼, ...}
that makes the error decrease (its eq. 18), until ‖r‖ ≤ tolerance.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import pinocchio as pin

from .errors import (DimensionError, InvalidSettingError, NonFiniteError, as_array, as_list, as_vector,
                     check_flag, check_int, check_positive)
from .files import as_path, reading_npz, replacing
from .interpolation import PosePath, _per_segment, driving, sample_times, segment_times
from .profiles import Profile, Trapezoidal, get_profile
from .solvers.result import ByTask

__all__ = ["Trajectory", "track", "joint_trajectory", "segment_durations", "time_scale"]


@dataclass(repr=False)
class Trajectory:
    """A sampled joint motion, with what tracking measured along it.

    Attributes:
        times: (N,) sample times (s), strictly increasing.
        q: (N, nq) configurations.
        v: (N, nv) joint velocity at each sample (rad/s or m/s); for tracking, the velocity
            held over [t_k, t_k+1] (the last sample is at rest).
        errors: task name (or the task itself) -> metric -> (N,) values at each sample (m, rad),
            e.g. ``errors["FrameTask(ee)"]["position"]``.
        iterations: (N,) IK iterations used at each sample (0 at the start), or None.
        status: (N,) worst step status at each sample ("" at the start), or None.
        targets: (N, 4, 4) poses the tracked task was asked to reach, or None.
        info: JSON-serialisable facts: robot, frame, task, coordinate labels, settings.
    """

    times: np.ndarray
    q: np.ndarray
    v: np.ndarray
    errors: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    iterations: np.ndarray | None = None
    status: np.ndarray | None = None
    targets: np.ndarray | None = None
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.times = sample_times(self.times, "Trajectory times", min_samples=1)
        n = len(self.times)
        self.q = np.atleast_2d(as_array(self.q, "Trajectory q"))
        self.v = np.atleast_2d(as_array(self.v, "Trajectory v"))
        for name, arr in (("q", self.q), ("v", self.v)):
            if arr.ndim != 2 or arr.shape[0] != n:
                raise DimensionError(f"Trajectory {name} has shape {arr.shape}, expected ({n}, ·) for {n} times")
            if not np.all(np.isfinite(arr)):
                raise NonFiniteError(f"Trajectory {name} contains NaN or inf")
        if not isinstance(self.errors, dict) or not isinstance(self.info, dict):
            raise InvalidSettingError("Trajectory errors and info must be dicts")
        self.errors = ByTask({t: {m: as_array(x, f"Trajectory errors[{t!r}][{m!r}]") for m, x in e.items()}
                              for t, e in self.errors.items()})
        if self.iterations is not None:
            self.iterations = np.asarray(self.iterations, dtype=int)
        if self.status is not None:
            self.status = np.asarray(self.status, dtype=str)
        if self.targets is not None:
            self.targets = as_array(self.targets, "Trajectory targets")
        for name, shape in (("iterations", (n,)), ("status", (n,)), ("targets", (n, 4, 4))):
            value = getattr(self, name)
            if value is not None and value.shape != shape:
                raise DimensionError(f"Trajectory {name} has shape {value.shape}, expected {shape} for {n} times")

    def __len__(self) -> int:
        return len(self.times)

    def __repr__(self) -> str:
        """A summary: sizes, time span, the largest error per task and metric, and what else it holds."""
        parts = [f"{len(self)} samples", f"t = {self.times[0]:g}..{self.times[-1]:g} s", f"nq = {self.q.shape[1]}"]
        for task, metrics in self.errors.items():
            worst = ", ".join(f"{m} {np.max(x):.3g}" for m, x in metrics.items() if len(x))
            parts.append(f"max error {task}: {worst}")
        if self.status is not None:
            bad = sorted({str(s) for s in self.status if s not in ("", "ok")})
            parts.append(f"status: {'all ok' if not bad else ', '.join(bad)}")
        held = [name for name in ("iterations", "targets") if getattr(self, name) is not None]
        if held:
            parts.append(f"with {', '.join(held)}")
        if self.info:
            parts.append(f"info keys: {', '.join(self.info)}")
        return f"Trajectory({'; '.join(parts)})"

    @property
    def duration(self) -> float:
        """t_N − t_0 (s)."""
        return float(self.times[-1] - self.times[0])

    def error(self, metric: str = "position", task=None) -> np.ndarray:
        """(N,) error `metric` of `task`, a name or the task itself (default: the tracked task, ``info["task"]``)."""
        task = getattr(task, "name", task) or self.info.get("task")
        if task not in self.errors:
            raise InvalidSettingError(f"no errors recorded for task {task!r}; recorded: {', '.join(self.errors) or 'none'}")
        if metric not in self.errors[task]:
            raise InvalidSettingError(f"task {task!r} has no metric {metric!r}; it has {', '.join(self.errors[task])}")
        return self.errors[task][metric]

    # -------------------------------------------------------------- files
    def save(self, path: str | Path) -> Path:
        """Write a ``.npz`` file (no pickles; ``.npz`` appended if missing); returns its path.

        Written to a temporary file that replaces `path` once complete: a save that fails
        part-way (disk full, Ctrl-C) leaves the previous file as it was.
        """
        path = as_path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(path.suffix + ".npz")
        layout = [[t, list(e)] for t, e in self.errors.items()]
        try:
            meta = json.dumps({"info": self.info, "errors": layout})
        except (TypeError, ValueError) as exc:
            raise InvalidSettingError(f"Trajectory info must hold JSON values only (str, numbers, lists, dicts): {exc}") from exc
        arrays = {"times": self.times, "q": self.q, "v": self.v, "meta": np.array(meta)}
        for i, (t, metrics) in enumerate(layout):
            for j, m in enumerate(metrics):
                arrays[f"error_{i}_{j}"] = self.errors[t][m]
        for name in ("iterations", "status", "targets"):
            if getattr(self, name) is not None:
                arrays[name] = getattr(self, name)
        with replacing(path) as f:
            np.savez(f, **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "Trajectory":
        """Read a file written by :meth:`save` (never unpickles).

        Raises FileNotFoundError, or FileFormatError naming the file and what is wrong with it.
        """
        with reading_npz(path, "a Trajectory written by Trajectory.save") as f:
            meta = json.loads(str(f["meta"]))
            errors = {t: {m: f[f"error_{i}_{j}"] for j, m in enumerate(metrics)} for i, (t, metrics) in enumerate(meta["errors"])}
            optional = {name: f[name] if name in f.files else None for name in ("iterations", "status", "targets")}
            return cls(f["times"], f["q"], f["v"], errors, info=meta["info"], **optional)

    # -------------------------------------------------------------- plots
    def plot(self, velocities: bool = True, figure=None):
        """Task errors (log scale, m and rad) and joint curves against time; returns the matplotlib Figure.

        Needs matplotlib (``pip install ik_toolkit[plot]``).
        """
        try:
            import matplotlib.pyplot as plt
        except ImportError as exc:  # an optional dependency
            raise ImportError("Trajectory.plot needs matplotlib: pip install 'ik_toolkit[plot]'") from exc
        rows = (1 if self.errors else 0) + 1 + (1 if velocities else 0)
        fig = figure or plt.figure(figsize=(8, 2.6 * rows))
        axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
        ax_iter = iter(axes)
        labels = self.info.get("q_labels") or [f"q[{i}]" for i in range(self.q.shape[1])]
        if self.errors:
            ax = next(ax_iter)
            for task, metrics in self.errors.items():
                for metric, values in metrics.items():
                    # log scale: a zero error would vanish, show it at the floor instead
                    ax.semilogy(self.times, np.maximum(values, 1e-12), label=f"{task} {metric}")
            ax.set_ylabel("task error (m, rad)")
            ax.legend(fontsize="small")
        ax = next(ax_iter)
        for i in range(self.q.shape[1]):
            ax.plot(self.times, self.q[:, i], label=labels[i] if i < len(labels) else None)
        ax.set_ylabel("q (rad, m)")
        if self.q.shape[1] <= 16:
            ax.legend(fontsize="x-small", ncol=2)
        if velocities:
            ax = next(ax_iter)
            ax.plot(self.times, self.v)
            ax.set_ylabel("v (rad/s, m/s)")
        axes[-1].set_xlabel("time (s)")
        fig.tight_layout()
        return fig


def _coordinate_labels(model: pin.Model) -> list[str]:
    """One label per coordinate of q: the joint name, indexed for multi-coordinate joints."""
    labels = []
    for j in range(1, model.njoints):
        nq = model.nqs[j]
        labels += [model.names[j]] if nq == 1 else [f"{model.names[j]}[{k}]" for k in range(nq)]
    return labels


# ---------------------------------------------------------------------------- time scaling
def _check_waypoints(robot, waypoints) -> list[np.ndarray]:
    waypoints = [robot.check_q(w, f"waypoint {k}") for k, w in enumerate(as_list(waypoints, "waypoints", "configurations"))]
    if len(waypoints) < 2:
        raise InvalidSettingError(f"a joint path needs at least 2 waypoints, got {len(waypoints)}")
    return waypoints


def _per_joint(robot, limit, default, what: str) -> np.ndarray:
    if limit is None:
        return default
    arr = as_array(limit, what)
    arr = np.full(robot.nv, float(arr)) if arr.ndim == 0 else as_vector(arr, robot.nv, what)
    if np.any(np.isnan(arr)) or np.any(arr <= 0):
        raise InvalidSettingError(f"{what} must be > 0 (inf for none), got {arr}")
    return arr


def segment_durations(robot, waypoints: Sequence, velocity_limit=None, acceleration_limit=None,
                      profile: Profile | str | None = None) -> tuple[np.ndarray, list[Profile]]:
    """The shortest duration of each joint-space segment under velocity and acceleration limits.

    Segment j moves Δ = q_j+1 ⊖ q_j along ``MP(t/T)``: |v_i| = |MP'| |Δ_i|/T ≤ v_i and
    |a_i| = |MP''| |Δ_i|/T² ≤ a_i, so with V = min v_i/|Δ_i| and A = min a_i/|Δ_i| the
    segment lasts ``MP.duration(V, A)`` (see :mod:`ik_toolkit.profiles`).

    Args:
        velocity_limit: scalar or (nv,) in rad/s or m/s; default the robot's URDF limits.
        acceleration_limit: scalar or (nv,) in rad/s² or m/s²; default none.
        profile: a fixed profile for every segment, or None for the minimum-time trapezoid
            of each segment (needs acceleration limits).

    Returns:
        (durations (s), the profile of each segment).
    """
    waypoints = _check_waypoints(robot, waypoints)
    vmax = _per_joint(robot, velocity_limit, robot.velocity_limit, "velocity_limit")
    amax = _per_joint(robot, acceleration_limit, np.full(robot.nv, np.inf), "acceleration_limit")
    fixed = None if profile is None else get_profile(profile)
    if fixed is None and not np.all(np.isfinite(amax)):
        raise InvalidSettingError("the minimum-time trapezoid needs finite acceleration limits on every joint: "
                                  "pass acceleration_limit=..., or choose a profile")
    labels = robot.model.names
    durations, profiles = [], []
    for j in range(len(waypoints) - 1):
        dist = np.abs(robot.difference(waypoints[j], waypoints[j + 1]))
        moving = dist > 1e-12
        if not moving.any():
            raise InvalidSettingError(f"waypoints {j} and {j + 1} are equal: a segment must move")
        unbounded = moving & ~np.isfinite(vmax)
        if unbounded.any():
            i = int(np.flatnonzero(unbounded)[0])
            joint = labels[int(np.searchsorted(robot.model.idx_vs, i, side="right")) - 1]
            raise InvalidSettingError(f"segment {j} moves velocity coordinate {i} (joint '{joint}'), which has no "
                                      "velocity limit: pass velocity_limit=...")
        V = float(np.min(vmax[moving] / dist[moving]))
        A = float(np.min(amax[moving] / dist[moving]))
        if fixed is None:
            prof, T = Trapezoidal.fastest(V, A)
        else:
            prof, T = fixed, fixed.duration(V, A)
        durations.append(T)
        profiles.append(prof)
    return np.array(durations), profiles


def joint_trajectory(robot, waypoints: Sequence, durations, dt: float,
                     profile: Profile | str | Sequence[Profile | str] = "sine") -> Trajectory:
    """Point-to-point joint motion through waypoints: segment j is ``q_j ⊕ MP(s)·(q_j+1 ⊖ q_j)``.

    Velocities are exact, ``v = MP'(s)/T_j · (q_j+1 ⊖ q_j)``. Samples every dt or slightly
    less so that every waypoint is a sample (:func:`ik_toolkit.interpolation.segment_times`).

    Args:
        durations: per segment (s), or a scalar for all.
        profile: one Profile (or name) for all segments, or one per segment.
    """
    waypoints = _check_waypoints(robot, waypoints)
    n_seg = len(waypoints) - 1
    T = _per_segment(durations, n_seg)
    profiles = [get_profile(p) for p in profile] if isinstance(profile, (list, tuple)) else [get_profile(profile)] * n_seg
    if len(profiles) != n_seg:
        raise DimensionError(f"{len(profiles)} profiles for {n_seg} segments")
    times, segment, s = segment_times(T, dt)
    deltas = [robot.difference(waypoints[j], waypoints[j + 1]) for j in range(n_seg)]
    q = np.empty((len(times), robot.nq))
    v = np.empty((len(times), robot.nv))
    for k, (j, sk) in enumerate(zip(segment, s)):
        q[k] = robot.integrate(waypoints[j], profiles[j](sk) * deltas[j])
        v[k] = profiles[j].velocity(sk) / T[j] * deltas[j]
    info = {"robot": robot.name, "q_labels": _coordinate_labels(robot.model), "durations": T.tolist(),
            "profiles": [repr(p) for p in profiles]}
    return Trajectory(times, q, v, info=info)


def time_scale(robot, waypoints: Sequence, dt: float, velocity_limit=None, acceleration_limit=None,
               profile: Profile | str | None = None) -> Trajectory:
    """The fastest :func:`joint_trajectory` through `waypoints` within the joint limits.

    Every sample then satisfies |v| ≤ velocity_limit and, between samples, |Δv|/Δt ≤
    acceleration_limit. See :func:`segment_durations` for the arguments.
    """
    durations, profiles = segment_durations(robot, waypoints, velocity_limit, acceleration_limit, profile)
    return joint_trajectory(robot, waypoints, durations, dt, profiles)


# ---------------------------------------------------------------------------- tracking
def _trackable():
    from .tasks import DualArmAbsoluteTask, DualArmRelativeTask, FrameTask, OrientationTask, PositionTask

    return FrameTask, PositionTask, OrientationTask, DualArmAbsoluteTask, DualArmRelativeTask


def _task_target(task, pose: pin.SE3):
    """What the tracked task's set_target takes from a pose."""
    from .tasks import OrientationTask, PositionTask

    if isinstance(task, PositionTask):
        return pose.translation
    if isinstance(task, OrientationTask):
        return pose.rotation
    return pose


def _task_rate(task, P0: pin.SE3, P1: pin.SE3, dt: float) -> np.ndarray:
    """Feed-forward ẋ_d taking target P0 to P1 in dt: [linear; angular] velocity in the task's axes."""
    from .tasks import OrientationTask, PositionTask

    linear = (P1.translation - P0.translation) / dt
    angular = pin.log3(P1.rotation @ P0.rotation.T) / dt
    if isinstance(task, PositionTask):
        return linear
    if isinstance(task, OrientationTask):
        return angular
    return np.concatenate((linear, angular))


def _find_task(ik, frame):
    from .tasks import Task

    kinds = _trackable()
    if isinstance(frame, Task):
        if not any(t is frame for t in ik.tasks):
            raise InvalidSettingError(f"task {frame.name} is not in the DifferentialIK stack")
        if not isinstance(frame, kinds):
            raise InvalidSettingError(f"cannot track poses with {type(frame).__name__}; trackable: "
                                      f"{', '.join(k.__name__ for k in kinds)}")
        return frame
    ik.robot.frame_id(frame)  # unknown frame names raise with suggestions
    found = [t for t in ik.tasks if isinstance(t, kinds) and getattr(t, "frame", None) == frame]
    if len(found) != 1:
        what = "no task" if not found else "several tasks"
        raise InvalidSettingError(f"{what} of the stack track frame '{frame}' (tasks: {', '.join(t.name for t in ik.tasks)}); "
                                  "pass the task itself as `frame`")
    return found[0]


def _as_path(poses, dt) -> PosePath:
    if isinstance(poses, PosePath):
        if dt is not None:
            raise InvalidSettingError("the PosePath has its own times: leave dt=None")
        return poses
    poses = as_list(poses, "poses", "poses (pinocchio.SE3 or 4x4)")
    if not poses:
        raise InvalidSettingError("empty path: track needs at least one pose")
    if dt is None:
        raise InvalidSettingError("dt is required: a sample period (s) or the times of the poses")
    if np.ndim(dt) == 0:
        times = np.arange(len(poses)) * check_positive(dt, "dt (s)")
    else:
        times = sample_times(dt, "times", min_samples=1)
        if len(times) != len(poses):
            raise DimensionError(f"{len(times)} times for {len(poses)} poses")
    return PosePath(times, poses)


def track(robot_or_ik, q0, frame, poses, dt=None, *, iterations: int = 1, tolerance: float | None = None,
          feedforward: bool = True, gain: float | None = None, posture_weight: float | None = None,
          constraints=None, backend: str | None = None) -> Trajectory:
    """Follow sampled poses with closed-loop IK (see the module docstring).

    Args:
        robot_or_ik: a Robot (a stack FrameTask(frame) [+ PostureTask(q0)] under `constraints`
            is built) or a DifferentialIK whose stack holds the task to drive.
        q0: start configuration (nq,); the motion starts at rest.
        frame: the frame name of a FrameTask/PositionTask/OrientationTask of the stack, or the
            task itself (also DualArmAbsoluteTask / DualArmRelativeTask).
        poses: SE3 (or 4x4) targets, world ← frame (a PositionTask takes the translation, an
            OrientationTask the rotation), or a PosePath carrying its own times.
        dt: sample period (s), or the times of the poses (strictly increasing).
        iterations: IK iterations allowed per sample (≥ 1): the CLIK step and then position
            corrections (these ignore velocity limits over the sample: each step respects
            them, their sum may not).
        tolerance: stop correcting once ‖r‖ of the tracked task (m and rad, like Tzafestas et al.'s
            error index) is at most this; None runs all `iterations`.
        feedforward: add ẋ_d (Chiaverini et al., eq. 5); without it the motion lags unless K = 1/dt.
        gain: K (1/s) of the FrameTask built for a Robot; None is 1/dt. For a stack, set the
            task's own gain.
        posture_weight: weight of a PostureTask to q0 built for a Robot (keeps the
            redundancy near q0; None for none).
        constraints: of the stack built for a Robot; default joint limits.
        backend: QP backend of the stack built for a Robot (default daqp).

    Returns:
        a Trajectory with errors of every task of the stack at every sample (the tracked task
        against the pose of that sample), the iterations used and the targets. Afterwards
        the tracked task holds the last pose; its gain and feed-forward are restored.
    """
    from .constraints import JointLimits
    from .robot import Robot
    from .solvers import DifferentialIK
    from .tasks import FrameTask, PostureTask

    if isinstance(robot_or_ik, DifferentialIK):
        extra = [n for n, x in (("gain", gain), ("posture_weight", posture_weight), ("constraints", constraints),
                                ("backend", backend)) if x is not None]
        if extra:
            raise InvalidSettingError(f"{', '.join(extra)} configure the stack built for a Robot; "
                                      "with a DifferentialIK, set them on its tasks and constraints")
        ik = robot_or_ik
        task = _find_task(ik, frame)
        q0 = ik.robot.check_q(q0, "q0")
    elif isinstance(robot_or_ik, Robot):
        robot = robot_or_ik
        if not isinstance(frame, str):
            raise InvalidSettingError("with a Robot, frame must be a frame name")
        robot.frame_id(frame)
        q0 = robot.check_q(q0, "q0")
        task = FrameTask(frame, gain=gain)
        tasks = [task] + ([PostureTask(q0, weight=check_positive(posture_weight, "posture_weight"))] if posture_weight else [])
        ik = DifferentialIK(robot, tasks, [JointLimits()] if constraints is None else constraints, backend=backend or "daqp")
    else:
        raise InvalidSettingError(f"track needs a Robot or a DifferentialIK, got {type(robot_or_ik).__name__}")
    check_int(iterations, "iterations", minimum=1)
    check_flag(feedforward, "feedforward")
    if tolerance is not None:
        tolerance = check_positive(tolerance, "tolerance")
    path = _as_path(poses, dt)
    return _run(ik, task, q0, path, int(iterations), tolerance, feedforward)


def _run(ik, task, q0: np.ndarray, path: PosePath, iterations: int, tolerance: float | None, feedforward: bool) -> Trajectory:
    robot, times, poses = ik.robot, path.times, path.poses
    n = len(path)
    errors = {t.name: {} for t in ik.tasks}

    def residual_norm(q: np.ndarray) -> float:
        robot.update(q)
        return float(np.linalg.norm(task.compute(robot).residual))

    def record(q: np.ndarray) -> None:
        robot.update(q)
        for t in ik.tasks:
            for metric, value in t.errors(robot, t.compute(robot)).items():
                errors[t.name].setdefault(metric, []).append(value)

    qs, vs, used, status = [q0], [], [0], [""]
    v_prev = np.zeros(robot.nv)
    q = q0
    with driving(task):
        gain = task.gain
        task.set_target(_task_target(task, poses[0]))
        record(q0)
        for k in range(n - 1):
            h = float(times[k + 1] - times[k])
            # CLIK step: target P_k, feed-forward P_k -> P_k+1, the task's own gain
            task.set_target(_task_target(task, poses[k]))
            task.set_feedforward(_task_rate(task, poses[k], poses[k + 1], h) if feedforward else None)
            task.gain = gain
            step = ik.step(q, h, v_prev=v_prev)
            q_next, count, worst = step.q, 1, step.status
            # corrections: Newton steps onto P_k+1 (K = 1/h, no feed-forward)
            task.set_target(_task_target(task, poses[k + 1]))
            task.set_feedforward(None)
            task.gain = None
            err = residual_norm(q_next)
            while count < iterations and (tolerance is None or err > tolerance):
                corr = ik.step(q_next, h, v_prev=v_prev)
                count += 1
                if not corr.ok:
                    worst = corr.status
                trial, scale = corr.q, 1.0
                e_trial = residual_norm(trial)
                while e_trial >= err and scale > 1.0 / 16:  # Tzafestas et al., eq. 18: h such that G decreases
                    scale *= 0.5
                    trial = robot.integrate(q_next, scale * h * corr.v)
                    e_trial = residual_norm(trial)
                if e_trial >= err:
                    break
                q_next, err = trial, e_trial
            v_prev = robot.difference(q, q_next) / h
            vs.append(v_prev)
            qs.append(q_next)
            used.append(count)
            status.append(worst.value)
            record(q_next)
            q = q_next
    vs.append(np.zeros(robot.nv))
    info = {"robot": robot.name, "task": task.name, "frame": getattr(task, "frame", None), "iterations": iterations,
            "tolerance": tolerance, "feedforward": feedforward, "q_labels": _coordinate_labels(robot.model)}
    return Trajectory(times, np.array(qs), np.array(vs), {t: {m: np.array(x) for m, x in e.items()} for t, e in errors.items()},
                      np.array(used), np.array(status), path.matrices, info)
