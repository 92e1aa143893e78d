"""Interpolation in joint space and in task space (Toussaint, slides 44-45, Tzafestas et al., §2.1).

Joint space (slide 44): first optimise the final configuration,

    q_T = argmin_q ‖q ⊖ q0‖²_{W/T} + ‖r(q)‖²_C        (the metric W/T: T steps of metric W)

by Gauss-Newton, then interpolate ``q_t = q0 ⊕ MP(t/T)·(q_T ⊖ q0)`` with a motion profile.

Task space (Tzafestas et al.'s drive transformation, after Paul): a straight line for the position and
a rotation about one fixed axis for the orientation,

    p(s) = p0 + MP(s) (p1 − p0),    R(s) = R0 exp(MP(s) log(R0ᵀ R1)),

the geodesic of R³ × SO(3). ``method="screw"`` gives instead the one-parameter subgroup of
SE(3), ``T0 exp(MP(s) log(T0⁻¹ T1))`` (a helical motion when rotation and translation mix).
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from typing import Iterator, Sequence

import numpy as np
import pinocchio as pin

from .errors import DimensionError, InvalidSettingError, NonFiniteError, as_list, check_int, check_positive
from .profiles import Profile, get_profile
from .tasks._geometry import as_se3

__all__ = ["sample_times", "segment_times", "final_configuration", "interpolate_joints", "interpolate_poses",
           "PosePath", "pose_path"]


def sample_times(n_or_times, what: str = "times", min_samples: int = 2) -> np.ndarray:
    """Sample times (s): an int n gives n times evenly over [0, 1]; an array must be strictly increasing.

    Both need at least `min_samples` samples (2 by default: both ends of a motion).
    """
    if isinstance(n_or_times, (int, np.integer)) and not isinstance(n_or_times, bool):
        if n_or_times < max(min_samples, 2):
            raise InvalidSettingError(f"need at least {max(min_samples, 2)} samples (both ends), got {n_or_times}")
        return np.linspace(0.0, 1.0, int(n_or_times))
    try:
        t = np.asarray(n_or_times, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DimensionError(f"{what} must be a sample count or a 1-D array of times") from exc
    if t.ndim != 1 or t.size < min_samples:
        raise DimensionError(f"{what} must be a sample count or a 1-D array of at least {min_samples} times, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise NonFiniteError(f"{what} contain NaN or inf")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        k = int(bad[0])
        raise InvalidSettingError(f"{what} must be strictly increasing: t[{k}] = {t[k]:.6g} >= t[{k + 1}] = {t[k + 1]:.6g}")
    return t


def _phase(times: np.ndarray) -> np.ndarray:
    """s = (t − t0)/(t_end − t0) ∈ [0, 1]."""
    return (times - times[0]) / (times[-1] - times[0])


def segment_times(durations, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample a chain of segments of the given durations (s) every dt or slightly less.

    Segment j gets ``ceil(T_j/dt)`` equal steps, so every waypoint is a sample and no step
    exceeds dt. Returns ``(times, segment, s)``: for each sample its time, the index of the
    segment it is evaluated in and its phase s ∈ [0, 1] within that segment.
    """
    dt = check_positive(dt, "dt (s)")
    T = np.atleast_1d(np.asarray(durations, dtype=float))
    if T.ndim != 1 or T.size == 0:
        raise DimensionError("durations must be a non-empty 1-D sequence (one per segment)")
    if not np.all(np.isfinite(T)) or np.any(T <= 0):
        raise InvalidSettingError(f"segment durations must be finite and > 0 s, got {T}")
    times, segment, phase = [np.zeros(1)], [np.zeros(1, dtype=int)], [np.zeros(1)]
    start = 0.0
    for j, Tj in enumerate(T):
        n = max(1, int(np.ceil(Tj / dt - 1e-9)))
        s = np.arange(1, n + 1) / n
        times.append(start + s * Tj)
        segment.append(np.full(n, j))
        phase.append(s)
        start += Tj
    return np.concatenate(times), np.concatenate(segment), np.concatenate(phase)


def _per_segment(durations, n: int) -> np.ndarray:
    """Durations (s) as one value per segment (a scalar applies to all n)."""
    T = np.asarray(durations, dtype=float)
    if T.ndim == 0:
        return np.full(n, float(T))
    if T.shape != (n,):
        raise DimensionError(f"durations have shape {T.shape}, expected a scalar or ({n},) for {n} segments")
    return T


@contextmanager
def driving(task) -> Iterator:
    """Restore the feed-forward and gain of `task` after a routine drove them (its target stays where it was driven)."""
    feedforward, gain = task.feedforward, task.gain
    try:
        yield task
    finally:
        task.set_feedforward(feedforward)
        task.gain = gain


# ---------------------------------------------------------------------------- joint space
def final_configuration(robot, q0, task, horizon: int = 1, joint_weight: float = 1e-6, constraints=None,
                        iterations: int = 100, tolerance: float = 1e-10, backend: str = "daqp") -> np.ndarray:
    """Toussaint, slide 44, step 1: q_T = argmin ‖q ⊖ q0‖²_{W/T} + ‖r(q)‖²_C, by Gauss-Newton.

    Each Gauss-Newton step is one DifferentialIK step with dt = 1 s over the stack
    [task (weights C = task.weights, gain 1/dt), PostureTask(q0, weight W/T)], under
    `constraints` (default joint limits), so q_T stays within the limits.

    Args:
        task: a Task whose target is the desired final task value y_T.
        horizon: T, the number of steps the motion will take.
        joint_weight: W (1/rad²); small against C selects, among the solutions, the one
            nearest q0 (C → ∞ in the seed).
        iterations: maximum Gauss-Newton steps; stops when the step norm is below `tolerance`.
    """
    from .constraints import JointLimits
    from .solvers import DifferentialIK
    from .tasks import PostureTask

    q0 = robot.check_q(q0, "q0")
    check_int(horizon, "horizon (steps)", minimum=1)
    posture = PostureTask(q0, weight=check_positive(joint_weight, "joint_weight", allow_zero=True) / horizon,
                          name="final_configuration posture")
    ik = DifferentialIK(robot, [task, posture], [JointLimits()] if constraints is None else constraints, backend=backend)
    q = q0
    with driving(task):
        task.feedforward, task.gain = None, None  # a full Gauss-Newton step: K = 1/dt
        for _ in range(int(iterations)):
            step = ik.step(q, dt=1.0)
            q = step.q
            if np.linalg.norm(step.v) < tolerance:
                break
    return q


def interpolate_joints(robot, q0, target, n_or_times, profile: Profile | str = "sine", **optimise) -> np.ndarray:
    """Joint-space interpolation ``q_t = q0 ⊕ MP(s_t)·(q_T ⊖ q0)`` (Toussaint, slide 44).

    Args:
        q0: start configuration (nq,).
        target: the final configuration q_T (nq,), or a Task whose target is the final task
            value: q_T is then optimised by :func:`final_configuration` with T = samples − 1.
        n_or_times: number of samples, or their times (strictly increasing, s).
        profile: a Profile or its name.
        **optimise: passed to :func:`final_configuration` (joint_weight, constraints, ...).

    Returns:
        (N, nq) configurations, the first q0 and the last q_T.
    """
    from .tasks import Task

    q0 = robot.check_q(q0, "q0")
    s = _phase(sample_times(n_or_times))
    profile = get_profile(profile)
    if isinstance(target, Task):
        qT = final_configuration(robot, q0, target, horizon=len(s) - 1, **optimise)
    else:
        if optimise:
            raise InvalidSettingError(f"{sorted(optimise)} only apply when target is a Task")
        qT = robot.check_q(target, "target configuration")
    delta = robot.difference(q0, qT)
    return np.array([robot.integrate(q0, m * delta) for m in profile(s)])


# ---------------------------------------------------------------------------- task space
_METHODS = ("drive", "screw")


def interpolate_poses(T0, T1, n_or_times, profile: Profile | str = "sine", method: str = "drive") -> list[pin.SE3]:
    """Poses from T0 to T1 (pinocchio.SE3 or 4x4, world ← frame) along a profile.

    ``method="drive"`` (default, Tzafestas et al.): straight line and rotation about the fixed axis
    of R0ᵀR1 (see module docstring); ``"screw"``: the SE(3) exponential path.
    """
    T0, T1 = as_se3(T0, "T0"), as_se3(T1, "T1")
    return _poses_between(T0, T1, get_profile(profile)(_phase(sample_times(n_or_times))), _check_method(method))


def _check_method(method: str) -> str:
    if method not in _METHODS:
        raise InvalidSettingError(f"unknown interpolation method '{method}'; choose one of {', '.join(_METHODS)}")
    return method


def _poses_between(T0: pin.SE3, T1: pin.SE3, m: np.ndarray, method: str) -> list[pin.SE3]:
    """Poses at the fractions m = MP(s) of the way from T0 to T1."""
    if method == "screw":
        twist = pin.log6(T0.actInv(T1)).vector
        return [T0 * pin.exp6(mk * twist) for mk in m]
    dp = T1.translation - T0.translation
    axis_angle = pin.log3(T0.rotation.T @ T1.rotation)
    return [pin.SE3(T0.rotation @ pin.exp3(mk * axis_angle), T0.translation + mk * dp) for mk in m]


@dataclass
class PosePath:
    """Sampled poses: ``poses[k]`` (pinocchio.SE3, world ← frame) at ``times[k]`` (s)."""

    times: np.ndarray
    poses: list[pin.SE3]

    def __post_init__(self) -> None:
        self.times = sample_times(self.times, "PosePath times", min_samples=1)
        self.poses = as_list(self.poses, "PosePath poses", "poses (SE3 or 4x4)")
        if len(self.poses) != len(self.times):
            raise DimensionError(f"PosePath has {len(self.poses)} poses for {len(self.times)} times")
        self.poses = [as_se3(P, f"pose {k}") for k, P in enumerate(self.poses)]

    def __len__(self) -> int:
        return len(self.poses)

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) positions (m)."""
        return np.array([P.translation for P in self.poses])

    @property
    def matrices(self) -> np.ndarray:
        """(N, 4, 4) homogeneous matrices."""
        return np.array([P.homogeneous for P in self.poses])


def pose_path(waypoints: Sequence, durations, dt: float, profile: Profile | str = "sine", method: str = "drive") -> PosePath:
    """A multi-waypoint pose path: one :func:`interpolate_poses` segment per pair of waypoints.

    Each segment starts and ends at rest for profiles with MP'(0) = MP'(1) = 0 (sine,
    quintic, trapezoidal); ``linear`` moves at constant speed through each segment, as
    Tzafestas et al.'s r = t/T.

    Args:
        waypoints: at least 2 poses (SE3 or 4x4).
        durations: one per segment (s), or a scalar for all.
        dt: sample period (s); see :func:`segment_times`.
    """
    waypoints = [as_se3(W, f"waypoint {k}") for k, W in enumerate(as_list(waypoints, "waypoints", "poses (SE3 or 4x4)"))]
    if len(waypoints) < 2:
        raise InvalidSettingError(f"a pose path needs at least 2 waypoints, got {len(waypoints)}")
    times, segment, s = segment_times(_per_segment(durations, len(waypoints) - 1), dt)
    profile, method = get_profile(profile), _check_method(method)
    poses = []
    for j in range(len(waypoints) - 1):
        poses += _poses_between(waypoints[j], waypoints[j + 1], profile(s[segment == j]), method)
    return PosePath(times, poses)
