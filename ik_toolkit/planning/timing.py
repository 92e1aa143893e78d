"""Time parameterization of a joint path under velocity, acceleration and jerk limits.

Two methods, both giving the package's :class:`~ik_toolkit.trajectory.Trajectory`:

- ``"toppra"``: time-optimal along a C² path (TOPP-RA, ``toppra``). The waypoints are
  densified (a point every ``spacing`` rad along each segment) and joined by a cubic
  spline, which then stays within about ``spacing`` of the straight segments and rounds
  the corners; the motion does not stop at the waypoints. With a ``checker`` the sampled
  motion is re-checked on the meshes and the spacing halved until it passes (after three
  halvings, the exact polyline is timed rest to rest instead).
- ``"ruckig"``: rest to rest along each straight segment (Ruckig, phase-synchronised so
  that every coordinate follows one profile: the motion stays on the segment), with a
  jerk limit if given. Slower, but exactly the path that was checked.

``time_scale`` (hand-written profiles of the source examples) remains for sine/ramp motions
through a few waypoints. Samples are every dt or slightly less, so that the end is a
sample; the first and last samples are the path's ends exactly. At every sample
|v_i| ≤ v_max,i, and between samples |Δv_i|/Δt ≤ a_max,i (the timing is stretched by the
smallest factor that makes the samples meet the limits, if TOP-RA's grid left an excess).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InvalidSettingError, check_positive
from ..interpolation import segment_times
from ..trajectory import Trajectory, _coordinate_labels, _per_joint

METHODS = ("toppra", "ruckig")
_STRETCH_ROUNDS = 8


def _tangent_path(robot, path) -> tuple[np.ndarray, np.ndarray]:
    """(validated waypoints (K, nq), X (K, nv) with X_k = Σ_{j<k} q_j+1 ⊖ q_j), consecutive repeats dropped."""
    qs = [robot.check_q(q, f"path[{k}]") for k, q in enumerate(np.atleast_2d(np.asarray(path, dtype=float)))]
    kept, steps = [qs[0]], []
    for q in qs[1:]:
        step = robot.difference(kept[-1], q)
        if np.max(np.abs(step)) > 1e-12:
            kept.append(q)
            steps.append(step)
    if not steps:
        raise InvalidSettingError("the path does not move: nothing to time")
    if robot.has_floating_base and np.any(np.abs(np.array(steps)[:, robot.floating_base_v_index]) > 1e-12):
        raise InvalidSettingError("the path moves the floating base: time parameterization covers the joints only")
    return np.array(kept), np.vstack((np.zeros(robot.nv), np.cumsum(steps, axis=0)))


def _densify(X: np.ndarray, spacing: float) -> np.ndarray:
    points = [X[:1]]
    for a, b in zip(X[:-1], X[1:]):
        n = max(1, math.ceil(np.linalg.norm(b - a) / spacing))
        points.append(a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a))
    return np.vstack(points)


class _Timed:
    """x(t), ẋ(t) of a timed path in the moving coordinates, made of segments of the given durations (s)."""

    def __init__(self, durations, evaluate):
        self.durations, self.evaluate = np.atleast_1d(np.asarray(durations, dtype=float)), evaluate
        self.duration = float(np.sum(self.durations))

    def sample(self, dt: float, vmax: np.ndarray, amax: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """(times, x, ẋ, stretch): samples every ≤ dt, slowed by `stretch` ≥ 1 until they meet the limits."""
        stretch = 1.0
        for _ in range(_STRETCH_ROUNDS):
            times = segment_times(self.durations * stretch, dt)[0]  # every segment end is a sample
            x, xd = self.evaluate(times / stretch)
            xd = xd / stretch
            ratio = max(float(np.max(np.abs(xd) / vmax)),
                        math.sqrt(float(np.max(np.abs(np.diff(xd, axis=0)) / np.diff(times)[:, None] / amax, initial=0.0))))
            if ratio <= 1.0:
                return times, x, xd, stretch
            stretch *= ratio * (1.0 + 1e-6)
        raise AssertionError("time stretching did not converge")  # each round scales the excess down


def _toppra(X: np.ndarray, vmax: np.ndarray, amax: np.ndarray, spacing: float) -> _Timed | None:
    import toppra
    import toppra.algorithm
    import toppra.constraint

    dense = _densify(X, spacing)
    s = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))))
    geometric = toppra.SplineInterpolator(s / s[-1], dense)
    constraints = [toppra.constraint.JointVelocityConstraint(np.column_stack((-vmax, vmax))),
                   toppra.constraint.JointAccelerationConstraint(np.column_stack((-amax, amax)))]
    # A grid point per densified point at least (TOPP-RA enforces the limits at grid points).
    # TOPP-RA enforces the limits at grid points only: toppra's own grid, refined until the
    # path between points is straight to 1e-4 (with 2x the densified points the samples
    # exceeded the acceleration limits by 30 % at the corners; with this grid, by 1 %).
    gridpoints = toppra.interpolator.propose_gridpoints(geometric, max_err_threshold=1e-4, max_iteration=200,
                                                        max_seg_length=0.01)
    timed = toppra.algorithm.TOPPRA(constraints, geometric, gridpoints=gridpoints,
                                    parametrizer="ParametrizeConstAccel").compute_trajectory(0.0, 0.0)
    if timed is None:
        return None
    return _Timed(float(timed.duration), lambda t: (timed(t), timed(t, 1)))


def _ruckig(X: np.ndarray, vmax: np.ndarray, amax: np.ndarray, jmax: np.ndarray) -> _Timed:
    import ruckig

    n = X.shape[1]
    generator, segments = ruckig.Ruckig(n), []
    for a, b in zip(X[:-1], X[1:]):
        request = ruckig.InputParameter(n)
        request.current_position, request.target_position = a.tolist(), b.tolist()
        request.current_velocity = request.current_acceleration = [0.0] * n
        request.target_velocity = request.target_acceleration = [0.0] * n
        request.max_velocity, request.max_acceleration, request.max_jerk = vmax.tolist(), amax.tolist(), jmax.tolist()
        request.synchronization = ruckig.Synchronization.Phase  # one profile for all: a straight segment
        segment = ruckig.Trajectory(n)
        result = generator.calculate(request, segment)
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise InvalidSettingError(f"ruckig could not time a segment: {result}")
        segments.append(segment)
    ends = np.cumsum([0.0] + [seg.duration for seg in segments])

    def evaluate(t: np.ndarray):
        x, xd = np.empty((len(t), n)), np.empty((len(t), n))
        index = np.clip(np.searchsorted(ends, t, side="right") - 1, 0, len(segments) - 1)
        for k, (tk, j) in enumerate(zip(t, index)):
            position, velocity, _ = segments[j].at_time(float(min(tk - ends[j], segments[j].duration)))
            x[k], xd[k] = position, velocity
        return x, xd

    return _Timed(np.diff(ends), evaluate)


def time_parameterize(robot, path, *, method: str = "toppra", dt: float = 0.01, velocity_limit=None,
                      acceleration_limit=None, jerk_limit=None, checker=None, spacing: float = 0.2) -> Trajectory:
    """The timed motion along `path` (K x nq waypoints) from rest to rest.

    Args:
        method: ``"toppra"`` (fast, along a spline near the path) or ``"ruckig"`` (rest to
            rest on each straight segment, jerk-limited); see the module docstring.
        dt: sample period (s).
        velocity_limit: scalar or (nv,) rad/s or m/s; default the URDF's.
        acceleration_limit: scalar or (nv,) rad/s² or m/s²; default twice the velocity
            limit per second (full speed in 0.5 s; URDFs carry no acceleration limits).
        jerk_limit: scalar or (nv,) rad/s³ (ruckig only); default none.
        checker: a ValidityChecker: the toppra motion is re-checked on the meshes (1 mm /
            0.01 rad) and brought closer to the path until it passes.
        spacing: densification of the toppra spline (rad or m along the path).

    Returns:
        a Trajectory; ``info`` holds the method, the limits used, ``stretch`` (≥ 1, the
        slow-down the samples needed) and, with a checker, ``checked_spacing``.
    """
    if method not in METHODS:
        raise InvalidSettingError(f"unknown time parameterization '{method}'; choose one of {', '.join(METHODS)}")
    dt = check_positive(dt, "dt (s)")
    spacing = check_positive(spacing, "spacing (rad)")
    vmax = _per_joint(robot, velocity_limit, robot.velocity_limit, "velocity_limit")
    amax = _per_joint(robot, acceleration_limit, 2.0 * vmax, "acceleration_limit")
    if jerk_limit is not None and method == "toppra":
        raise InvalidSettingError("toppra limits velocity and acceleration only: use method='ruckig' for a jerk limit")
    jmax = _per_joint(robot, jerk_limit, np.full(robot.nv, np.inf), "jerk_limit")
    waypoints, X = _tangent_path(robot, path)
    moving = np.flatnonzero(np.any(np.abs(np.diff(X, axis=0)) > 1e-12, axis=0))
    unbounded = [i for i in moving if not (np.isfinite(vmax[i]) and np.isfinite(amax[i]))]
    if unbounded:
        raise InvalidSettingError(f"velocity coordinate {unbounded[0]} moves and has no finite velocity or "
                                  "acceleration limit: pass velocity_limit= and acceleration_limit=")
    info = {"robot": robot.name, "method": method, "q_labels": _coordinate_labels(robot.model),
            "velocity_limit": vmax.tolist(), "acceleration_limit": amax.tolist(), "waypoints": waypoints.tolist()}
    lim = (vmax[moving], amax[moving])
    rounds = 4 if checker is not None and method == "toppra" else 1
    for attempt in range(rounds):
        timed = _toppra(X[:, moving], *lim, spacing / 2**attempt) if method == "toppra" else None
        if timed is None:  # exact polyline, rest to rest
            timed = _ruckig(X[:, moving], *lim, jmax[moving])
            info["method"] = method if method == "ruckig" else "ruckig (toppra fallback)"
        trajectory = _assemble(robot, waypoints, timed, moving, dt, lim, info)
        if checker is None or info["method"] != "toppra":
            return trajectory
        check = checker.check_path(trajectory.q)
        if check:
            trajectory.info["checked_spacing"] = spacing / 2**attempt
            return trajectory
    timed = _ruckig(X[:, moving], *lim, jmax[moving])
    info["method"] = "ruckig (toppra fallback)"
    return _assemble(robot, waypoints, timed, moving, dt, lim, info)


def _assemble(robot, waypoints: np.ndarray, timed: _Timed, moving: np.ndarray, dt: float, lim, info: dict) -> Trajectory:
    times, x, xd, stretch = timed.sample(dt, *lim)
    v = np.zeros((len(times), robot.nv))
    v[:, moving] = xd
    v[0] = v[-1] = 0.0  # rest to rest (the splines give ~1e-16)
    full = np.zeros(robot.nv)
    q = np.empty((len(times), robot.nq))
    for k, xk in enumerate(x):
        full[moving] = xk
        q[k] = robot.integrate(waypoints[0], full)
    q[0], q[-1] = waypoints[0], waypoints[-1]
    return Trajectory(times, q, v, info={**info, "stretch": stretch, "duration": float(times[-1])})
