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
        full_turn: revolute coordinates whose range spans 2π or more (every angle is in
            range: restarts sample the whole range, see ``sample``).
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
        self._all_of_q = isinstance(self.active_q, slice) and self.active_q == slice(0, model.nq)  # q ⊕ dq = q + dq

        lim = robot.limits
        position = {int(v): k for k, v in enumerate(self.active)}
        sel = [i for i, v in enumerate(lim.v_index) if int(v) in position]
        self.bounded = np.array([position[int(lim.v_index[i])] for i in sel], dtype=int)
        self.bounded_q_index = lim.q_index[sel].astype(int)
        self.bounded_q = _as_slice(self.bounded_q_index)
        self.lower, self.upper = lim.lower[sel].copy(), lim.upper[sel].copy()
        self.revolute = np.array([model.joints[int(joint_of_v[lim.v_index[i]])].shortname() in _REVOLUTE for i in sel], dtype=bool)
        self.middle = 0.5 * (self.lower + self.upper)
        self._lower, self._upper = self.lower.tolist(), self.upper.tolist()  # (within_limits on Python floats)
        # Revolute ranges of a full turn or more: every angle is in range (restarts sample them whole).
        self.full_turn = self.revolute & (self.upper - self.lower >= TWO_PI - 1e-9)
        # Per step index of a bounded coordinate: its index in q, limits, middle and whether
        # it turns by 2π, as Python scalars for the few coordinates a step pushes past a limit.
        self._limit_of_step = {int(i): (int(qi), float(lo), float(hi), float(mi), bool(rv)) for i, qi, lo, hi, mi, rv in
                               zip(self.bounded, self.bounded_q_index, self.lower, self.upper, self.middle, self.revolute)}
        self._masks: dict[tuple[int, ...], np.ndarray] = {}  # column_mask's cache
        self._spans: dict[float, np.ndarray] = {}  # sample's ranges per spread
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
    def _within(self, x: np.ndarray) -> tuple[np.ndarray, tuple[int, ...]]:
        """Bounded coordinates x brought within their limits, and the step indices of those clamped.

        A revolute coordinate out of range is turned by the multiple of 2π that brings it
        nearest the middle of its range (same pose) when that lands inside, else clamped.
        Returns x itself (not a copy) when it is within the limits.
        """
        clamped = np.minimum(np.maximum(x, self.lower), self.upper)
        # The common case: two ufuncs and no mask (tobytes: np.array_equal at a tenth of its cost).
        if clamped.tobytes() == x.tobytes():
            return x, ()
        blocked = []
        for k in (clamped != x).nonzero()[0].tolist():  # usually one or two coordinates
            i = int(self.bounded[k])
            _, lo, hi, middle, revolute = self._limit_of_step[i]
            if revolute:
                v = float(x[k])
                turned = v + TWO_PI * round((middle - v) / TWO_PI)
                if lo <= turned <= hi:
                    clamped[k] = turned
                    continue
            blocked.append(i)
        return clamped, tuple(blocked)

    def into_limits(self, q: np.ndarray) -> np.ndarray:
        """Turn revolute coordinates by 2π into their range where possible, clamp the rest (in place, returned)."""
        if not self.within_limits(q):  # (the common case, a seed within the limits, on Python floats)
            q[self.bounded_q] = self._within(q[self.bounded_q])[0]
        return q

    def within_limits(self, q: np.ndarray) -> bool:
        """Every bounded coordinate within its limits (a NaN is not)."""
        return all(lo <= x <= hi for lo, x, hi in zip(self._lower, q[self.bounded_q].tolist(), self._upper))

    def move(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, tuple[int, ...]]:
        """q ⊕ dq (dq over the active coordinates), within the limits.

        Returns ``(q_new, blocked)``: ``blocked`` holds the step indices of the coordinates
        that dq pushes past a limit, clamped there in q_new (the solver re-solves the step
        with them fixed); empty when q ⊕ dq is within the limits. A revolute coordinate
        past a limit is first turned by 2π back inside when that lands inside (same pose).
        """
        if self._all_of_q:
            q_new = q + dq
        elif self.vector_space:
            q_new = q.copy()
            q_new[self.active_q] += dq
        else:
            full = np.zeros(self.model.nv)
            full[self.active] = dq
            q_new = pin.integrate(self.model, q, full)
        x = q_new[self.bounded_q]
        clamped, blocked = self._within(x)
        if clamped is not x:
            q_new[self.bounded_q] = clamped
        return q_new, blocked

    def column_mask(self, steps: tuple[int, ...]) -> np.ndarray:
        """(n,) ones with zeros at step indices `steps`: ``J * mask`` drops their columns (cached)."""
        mask = self._masks.get(steps)
        if mask is None:
            mask = np.ones(self.n)
            mask[list(steps)] = 0.0
            self._masks[steps] = mask
        return mask

    def q_index(self, steps: tuple[int, ...]) -> list[int]:
        """Indices in q of the bounded coordinates at step indices `steps`."""
        return [self._limit_of_step[i][0] for i in steps]

    def pushed_outwards(self, q: np.ndarray, gradient: np.ndarray, held: tuple[int, ...]) -> tuple[int, ...]:
        """The coordinates of `held` (step indices, each at a limit) that a descent along
        −`gradient` still pushes out of their range: the sign of their bound multiplier."""
        limits = self._limit_of_step
        g, x = gradient.tolist(), q.tolist()  # Python floats: indexing them costs a tenth of numpy's
        return tuple(i for i in held if g[i] * (x[limits[i][0]] - limits[i][3]) < 0.0)

    def sample(self, rng: np.random.Generator, seed: np.ndarray, spread: float = 1.0, count: int | None = None) -> np.ndarray:
        """`seed` with the bounded coordinates uniform in the middle `spread` of their range
        (the whole range for full-turn revolute ones, where every angle is in range) and
        continuous joints at a uniform angle; `count` such configurations as the rows of a
        (count, nq) array if given.

        (Robot.random_configuration loops over joint types in Python: 175 µs for a Panda,
        too slow for restarts.)
        """
        shape = () if count is None else (count,)
        q = seed.copy() if count is None else np.repeat(seed[None], count, axis=0)
        span = self._spans.get(spread)
        if span is None:
            span = self.upper - self.lower
            span = self._spans[spread] = np.where(self.full_turn, span, spread * span)
        q[..., self.bounded_q] = self.middle + span * (rng.random(shape + span.shape) - 0.5)
        if len(self.continuous_q):
            a = rng.uniform(-np.pi, np.pi, shape + self.continuous_q.shape)
            q[..., self.continuous_q] = np.cos(a)
            q[..., self.continuous_q + 1] = np.sin(a)
        return q
