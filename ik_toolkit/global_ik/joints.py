"""The joints an IK problem moves: their limits, wrap-around, steps and random restarts.

Built once per robot and set of active joints and cached (the solver builds a problem per
call, and reading joint types from Pinocchio costs more than a whole solve).
"""

from __future__ import annotations

import threading
import weakref

import numpy as np
import pinocchio as pin

TWO_PI = 2.0 * np.pi
_REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")


def _as_slice(index: np.ndarray):
    """A contiguous index array as a slice (numpy indexes a slice several times faster)."""
    if len(index) and np.array_equal(index, np.arange(index[0], index[0] + len(index))):
        return slice(int(index[0]), int(index[0]) + len(index))
    return index


class JointSpace:
    """Active velocity coordinates of `robot` (``active``, size n) and their bounds.

    Attributes:
        active: velocity indices that the solver moves; a step dq has size n.
        columns: ``active`` as a slice when contiguous (cheap Jacobian column selection).
        bounded: positions in the step of the coordinates with position limits.
        bounded_q_index: their indices in q (``bounded_q``: the same, as a slice when
            contiguous); ``lower`` / ``upper`` their limits (rad or m).
        revolute: bounded coordinates of revolute joints (angles, equal modulo 2π). One
            that leaves its range is turned by a multiple of 2π back into it when that
            is possible - same pose - and clamped otherwise. Possible always for a
            full-turn range (UR5: ±2π, elbow ±π), and for the Panda's 5.8 rad ranges once
            0.49 rad past a limit: fewer descents end against a limit (99.2 instead of
            98.7 % of the TRAC-IK samples solved within 100 iterations).
        middle: middle of each bounded range.
    """

    def __init__(self, robot, active: np.ndarray):
        model = robot.model
        self.model = model
        self.active = np.asarray(active, dtype=int)
        self.n = len(self.active)
        first, end = int(self.active[0]), int(self.active[-1]) + 1
        self.columns = slice(first, end) if np.array_equal(self.active, np.arange(first, end)) else self.active
        nqs, nvs = np.asarray(model.nqs), np.asarray(model.nvs)
        idx_qs, idx_vs = np.asarray(model.idx_qs), np.asarray(model.idx_vs)
        joint_of_v = np.repeat(np.arange(1, model.njoints), nvs[1:])
        joints = np.unique(joint_of_v[self.active])
        # Only vector-space joints: q ⊕ dq is q[active_q] += dq, no pin.integrate.
        self.vector_space = bool(np.all(nqs[joints] == nvs[joints]))
        j = joint_of_v[self.active]
        self.active_q = _as_slice(idx_qs[j] + self.active - idx_vs[j]) if self.vector_space else None

        lim = robot.limits
        position = {int(v): k for k, v in enumerate(self.active)}
        sel = [i for i, v in enumerate(lim.v_index) if int(v) in position]
        self.bounded = np.array([position[int(lim.v_index[i])] for i in sel], dtype=int)
        self.bounded_q_index = lim.q_index[sel].astype(int)
        self.bounded_q = _as_slice(self.bounded_q_index)
        self.lower, self.upper = lim.lower[sel].copy(), lim.upper[sel].copy()
        self.revolute = np.array([model.joints[int(joint_of_v[lim.v_index[i]])].shortname() in _REVOLUTE for i in sel], dtype=bool)
        self.middle = 0.5 * (self.lower + self.upper)
        self._any_revolute = bool(self.revolute.any())
        # Continuous joints (cos, sin): restarted at a uniform angle. Free flyers and
        # unbounded joints keep the seed's value.
        self.continuous_q = idx_qs[joints[(nqs[joints] == 2) & (nvs[joints] == 1)]]
        # Angle coordinates of q (revolute or continuous), compared modulo 2π by branches.
        angle_joints = [int(jj) for jj in joints if model.joints[int(jj)].shortname() in _REVOLUTE]
        self.angle_q = np.array([idx_qs[jj] for jj in angle_joints], dtype=int)

    # ------------------------------------------------------------------ cache
    _cache: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
    _lock = threading.Lock()

    @classmethod
    def of(cls, robot, active) -> "JointSpace":
        """The (cached, immutable) JointSpace of `robot` over the velocity indices `active`."""
        return cls._cached(robot, tuple(int(v) for v in active), lambda: np.asarray(active, dtype=int))

    @classmethod
    def of_frames(cls, robot, frame_ids) -> "JointSpace":
        """The JointSpace of the joints that move any of the frames (their chains to the root)."""
        model = robot.model

        def supporting() -> np.ndarray:
            joints = set()
            for fid in frame_ids:
                joints.update(model.supports[model.frames[fid].parentJoint].tolist()[1:])
            return np.array(sorted(v for j in joints for v in range(model.idx_vs[j], model.idx_vs[j] + model.nvs[j])), dtype=int)

        return cls._cached(robot, ("frames", *frame_ids), supporting)

    @classmethod
    def _cached(cls, robot, key, active) -> "JointSpace":
        with cls._lock:
            per_robot = cls._cache.setdefault(robot, {})
            space = per_robot.get(key)
        if space is None or space.model is not robot.model:
            space = cls(robot, active())
            with cls._lock:
                per_robot[key] = space
        return space

    # ------------------------------------------------------------------ configurations
    def _turned(self, x: np.ndarray, out: np.ndarray) -> np.ndarray:
        """x with the revolute coordinates flagged in `out` moved by the multiple of 2π that
        brings them nearest the middle of their range (same pose), where that lands inside."""
        turned = x + TWO_PI * np.round((self.middle - x) / TWO_PI)
        inside = (turned >= self.lower) & (turned <= self.upper)
        return np.where(out & self.revolute & inside, turned, x)

    def into_limits(self, q: np.ndarray) -> np.ndarray:
        """Turn revolute coordinates by 2π into their range where possible, clamp the rest (in place, returned)."""
        x = q[self.bounded_q]
        if self._any_revolute:
            x = self._turned(x, (x < self.lower) | (x > self.upper))
        q[self.bounded_q] = np.minimum(np.maximum(x, self.lower), self.upper)
        return q

    def within_limits(self, q: np.ndarray) -> bool:
        x = q[self.bounded_q]
        return bool(np.all(x >= self.lower) and np.all(x <= self.upper))

    def move(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """q ⊕ dq (dq over the active coordinates), full-turn revolute joints wrapped.

        Returns ``(q_new, blocked)``: ``blocked`` is None if q_new is within the limits,
        else the mask over the step of the coordinates that dq pushes past a limit (they
        are clamped in q_new; the solver re-solves the step with them fixed).
        """
        if self.vector_space:
            q_new = q.copy()
            q_new[self.active_q] += dq
        else:
            full = np.zeros(self.model.nv)
            full[self.active] = dq
            q_new = pin.integrate(self.model, q, full)
        x = q_new[self.bounded_q]
        out = (x < self.lower) | (x > self.upper)
        if not out.any():
            return q_new, None
        if self._any_revolute:
            x = self._turned(x, out)
            out = (x < self.lower) | (x > self.upper)
        q_new[self.bounded_q] = np.minimum(np.maximum(x, self.lower), self.upper)
        if not out.any():
            return q_new, None
        blocked = np.zeros(self.n, dtype=bool)
        blocked[self.bounded[out]] = True
        return q_new, blocked

    def sample(self, rng: np.random.Generator, seed: np.ndarray, spread: float = 1.0) -> np.ndarray:
        """`seed` with the bounded coordinates uniform in the middle `spread` of their range and
        continuous joints at a uniform angle.

        (Robot.random_configuration loops over joint types in Python: 175 µs for a Panda,
        too slow for restarts.)
        """
        q = seed.copy()
        span = self.upper - self.lower
        q[self.bounded_q] = self.lower + span * (0.5 + spread * (rng.random(len(span)) - 0.5))
        if len(self.continuous_q):
            a = rng.uniform(-np.pi, np.pi, len(self.continuous_q))
            q[self.continuous_q] = np.cos(a)
            q[self.continuous_q + 1] = np.sin(a)
        return q
