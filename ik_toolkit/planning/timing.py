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

Both work on vectors: the path's tangent coordinates X, the path developed into R^nv
(X_0 = 0, X_k+1 − X_k = q_k+1 ⊖ q_k). A point X past anchor j (a waypoint, or a densified
point for toppra) is the configuration q_j ⊕ (X − X_j): the anchors exactly, Pinocchio's
straight segments between them exactly (on a floating base, SE(3) or SE(2) geodesics), and
near the corners a spline rounds a chart of its own around each anchor. The velocity of a
sample is then v = ∂(q_j ⊕ δ)/∂δ · Ẋ (``pinocchio.dIntegrate``): Ẋ itself wherever the
coordinates commute (joints, and any straight segment), slightly different from Ẋ for a
floating base's rotation on a rounded corner, and the limits below hold for this v.

``time_scale`` (hand-written profiles of the source examples) remains for sine/ramp motions
through a few waypoints. Samples are every dt or slightly less, so that the end is a
sample; the first and last samples are the path's ends exactly. At every sample
|v_i| ≤ v_max,i, and between samples |Δv_i|/Δt ≤ a_max,i (the timing is stretched by the
smallest factor that makes the samples meet the limits, if TOP-RA's grid left an excess).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from ..errors import InvalidSettingError, check_positive
from ..interpolation import segment_times
from ..trajectory import Trajectory, _coordinate_labels, _per_joint

METHODS = ("toppra", "ruckig")
_STRETCH_ROUNDS = 8


def _tangent_path(robot, path) -> tuple[np.ndarray, np.ndarray]:
    """(validated waypoints (K, nq), X (K, nv) with X_k = Σ_{j<k} q_j+1 ⊖ q_j), consecutive repeats dropped."""
    qs = [robot.check_q(q, f"path[{k}]") for k, q in enumerate(np.atleast_2d(np.asarray(path, dtype=float)))]
    if not qs:
        raise InvalidSettingError("the path has no waypoint: nothing to time (a failed plan's path is empty)")
    kept, steps = [qs[0]], []
    for q in qs[1:]:
        step = robot.difference(kept[-1], q)
        if np.max(np.abs(step)) > 1e-12:
            kept.append(q)
            steps.append(step)
    if not steps:
        raise InvalidSettingError("the path does not move: nothing to time")
    return np.array(kept), np.vstack((np.zeros(robot.nv), np.cumsum(steps, axis=0)))


class _Chart:
    """Tangent coordinates X (moving ones) ↔ configurations along a path, from anchors (q_j, X_j).

    ``place(x, xd, anchor)`` gives q = q_j ⊕ (X − X_j) and v = ∂(q_j ⊕ δ)/∂δ · Ẋ (rad, m, /s)
    for samples x (T, n) of the `moving` coordinates with velocities xd, each past its anchor j.
    """

    def __init__(self, model: pin.Model, anchors_q: np.ndarray, anchors_x: np.ndarray, moving: np.ndarray):
        self.model, self.nv = model, model.nv
        self.anchors_q, self.anchors_x, self.moving = anchors_q, anchors_x, moving
        # joints whose steps commute (all but free flyers, planar and spherical joints): there v = Ẋ exactly
        self._commuting = all(jm.nq == jm.nv or jm.nv == 1 for jm in model.joints)

    def place(self, x: np.ndarray, xd: np.ndarray, anchor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q, v = np.empty((len(x), self.model.nq)), np.zeros((len(x), self.nv))
        delta = np.zeros(self.nv)
        for k, (xk, j) in enumerate(zip(x, anchor)):
            delta[self.moving] = xk - self.anchors_x[j]
            q[k] = pin.integrate(self.model, self.anchors_q[j], delta)
            if self._commuting:
                v[k, self.moving] = xd[k]
            else:
                J = pin.dIntegrate(self.model, self.anchors_q[j], delta, pin.ArgumentPosition.ARG1)
                v[k] = J[:, self.moving] @ xd[k]
        return q, v

    def densified(self, spacing: float) -> "_Chart":
        """The chart whose anchors are the points every ≤ `spacing` along each segment (ends included)."""
        points, owner = [self.anchors_x[:1]], [0]
        for j, (a, b) in enumerate(zip(self.anchors_x[:-1], self.anchors_x[1:])):
            n = max(1, math.ceil(np.linalg.norm(b - a) / spacing))
            points.append(a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a))
            owner += [j] * n
        dense = np.vstack(points)
        q, _ = self.place(dense, np.zeros_like(dense), np.array(owner))
        ends = np.cumsum([0] + [len(p) for p in points[1:]])  # the waypoints among the dense points: exact
        q[ends] = self.anchors_q
        return _Chart(self.model, q, dense, self.moving)


class _Timed:
    """x(t), ẋ(t) of a timed path in the moving coordinates, made of segments of the given durations (s).

    ``evaluate(t)`` gives (x, ẋ, anchor of each sample in `chart`)."""

    def __init__(self, durations, evaluate, chart: _Chart):
        self.durations, self.evaluate = np.atleast_1d(np.asarray(durations, dtype=float)), evaluate
        self.duration, self.chart = float(np.sum(self.durations)), chart

    def sample(self, dt: float, vmax: np.ndarray, amax: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """(times, q, v, stretch): samples every ≤ dt, slowed by `stretch` ≥ 1 until they meet the limits."""
        stretch, moving = 1.0, self.chart.moving
        for _ in range(_STRETCH_ROUNDS):
            times = segment_times(self.durations * stretch, dt)[0]  # every segment end is a sample
            x, xd, anchor = self.evaluate(times / stretch)
            q, v = self.chart.place(x, xd / stretch, anchor)
            v[0] = v[-1] = 0.0  # rest to rest (the splines give ~1e-16)
            vm = v[:, moving]
            ratio = max(float(np.max(np.abs(vm) / vmax)),
                        math.sqrt(float(np.max(np.abs(np.diff(vm, axis=0)) / np.diff(times)[:, None] / amax, initial=0.0))))
            if ratio <= 1.0:
                return times, q, v, stretch
            stretch *= ratio * (1.0 + 1e-6)
        raise AssertionError("time stretching did not converge")  # each round scales the excess down


def _toppra(chart: _Chart, vmax: np.ndarray, amax: np.ndarray, spacing: float) -> _Timed | None:
    import toppra
    import toppra.algorithm
    import toppra.constraint

    chart = chart.densified(spacing)
    dense = chart.anchors_x
    s = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))))
    s /= s[-1]
    geometric = toppra.SplineInterpolator(s, dense)
    constraints = [toppra.constraint.JointVelocityConstraint(np.column_stack((-vmax, vmax))),
                   toppra.constraint.JointAccelerationConstraint(np.column_stack((-amax, amax)))]
    # A grid point per densified point at least (TOPP-RA enforces the limits at grid points).
    # TOPP-RA enforces the limits at grid points only: toppra's own grid, refined until the
    # path between points is straight to 1e-4 (with 2x the densified points the samples
    # exceeded the acceleration limits by 30 % at the corners; with this grid, by 1 %).
    gridpoints = toppra.interpolator.propose_gridpoints(geometric, max_err_threshold=1e-4, max_iteration=200,
                                                        max_seg_length=0.01)
    algorithm = toppra.algorithm.TOPPRA(constraints, geometric, gridpoints=gridpoints,
                                        parametrizer="ParametrizeConstAccel")
    if algorithm.compute_trajectory(0.0, 0.0) is None:
        return None
    # s(t) at constant path acceleration between grid points (toppra's ParametrizeConstAccel):
    # ṡ² linear in s, so each interval lasts 2 Δs / (ṡ_i + ṡ_i+1)
    grid, sd = algorithm.problem_data.gridpoints, algorithm.problem_data.sd_vec
    sdd = np.diff(sd**2) / (2.0 * np.diff(grid))
    t_grid = np.concatenate(([0.0], np.cumsum(2.0 * np.diff(grid) / (sd[:-1] + sd[1:]))))

    def evaluate(t: np.ndarray):
        i = np.clip(np.searchsorted(t_grid, t, side="right") - 1, 0, len(sdd) - 1)
        tau = t - t_grid[i]
        path_s = np.clip(grid[i] + sd[i] * tau + 0.5 * sdd[i] * tau**2, 0.0, 1.0)
        path_sd = sd[i] + sdd[i] * tau
        anchor = np.clip(np.searchsorted(s, path_s, side="right") - 1, 0, len(s) - 2)
        return geometric(path_s), geometric(path_s, 1) * path_sd[:, None], anchor

    return _Timed(float(t_grid[-1]), evaluate, chart)


def _ruckig(chart: _Chart, vmax: np.ndarray, amax: np.ndarray, jmax: np.ndarray) -> _Timed:
    import ruckig

    X = chart.anchors_x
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
        return x, xd, index  # each sample on its segment: anchored at the segment's first waypoint

    return _Timed(np.diff(ends), evaluate, chart)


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
    chart = _Chart(robot.model, waypoints, X[:, moving], moving)
    rounds = 4 if checker is not None and method == "toppra" else 1
    for attempt in range(rounds):
        timed = _toppra(chart, *lim, spacing / 2**attempt) if method == "toppra" else None
        if timed is None:  # exact polyline, rest to rest
            timed = _ruckig(chart, *lim, jmax[moving])
            info["method"] = method if method == "ruckig" else "ruckig (toppra fallback)"
        trajectory = _assemble(waypoints, timed, dt, lim, info)
        if checker is None or info["method"] != "toppra":
            return trajectory
        check = checker.check_path(trajectory.q)
        if check:
            trajectory.info["checked_spacing"] = spacing / 2**attempt
            return trajectory
    timed = _ruckig(chart, *lim, jmax[moving])
    info["method"] = "ruckig (toppra fallback)"
    return _assemble(waypoints, timed, dt, lim, info)


def _assemble(waypoints: np.ndarray, timed: _Timed, dt: float, lim, info: dict) -> Trajectory:
    times, q, v, stretch = timed.sample(dt, *lim)
    q[0], q[-1] = waypoints[0], waypoints[-1]
    return Trajectory(times, q, v, info={**info, "stretch": stretch, "duration": float(times[-1])})
