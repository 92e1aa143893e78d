"""Analytic IK where the kinematics decompose: every branch of a pose in microseconds.

A serial chain of revolute joints is written in product-of-exponentials form from
Pinocchio's joint placements at the zero configuration (world axes)::

    T(θ) = [R(θ) R_t,  p_0 + R_1 p_1 + … + R_n p_n],   R_k = exp([h_1]θ_1) … exp([h_k]θ_k)

with ``h_k`` the world direction of joint k's axis at q = 0, ``p_0`` the origin of joint 1,
``p_k`` the offset from joint k's origin to joint k+1's (``p_n``: to the target frame, the
tool offset included) and ``R_t`` the frame's rotation at q = 0. EAIK (Ostermeier, Külz
and Althoff, IEEE RA-L 2025) finds a decomposition of such a chain into Paden-Kahan
subproblems where one exists (spherical wrist, three parallel axes, 3R, …) and returns
every branch in closed form. EAIK's own URDF reader places the end effector at the last
joint with the world's orientation (it drops the tool offset): the chain is built here.

A chain of seven joints is solved by locking one of them (the *swept* joint: of those whose
locking leaves a known decomposition at every probed value, the one whose sweep solves
sample targets with the least work) and sweeping its value: the seed's first, then a fixed
grid of its range coarse to fine, nearest the seed first (``AnalyticIK.sweep``).

Every solution is checked by Pinocchio's forward kinematics; one that EAIK returns with
an error above ``POLISH_ERROR`` (close to a singularity its closed forms lose digits,
1e-10 at |sin q5| = 1e-6 on a UR5) is refined by Gauss-Newton steps. EAIK's flag of a
least-squares solution (the target out of reach for that branch) is checked too: at a
singular configuration it also flags exact ones. Revolute
coordinates are brought into their limits by a multiple of 2π (the representative
nearest the reference); branches are the same when their coordinates agree to
``SAME_BRANCH`` modulo 2π. This selection runs in the compiled core where it is built
(``src/core/analytic.cpp``, the same to 1e-9; ``IKT_PURE_PYTHON=1`` keeps it here).

Next to the wrist singularity of a UR-like arm EAIK misses some reachable targets (UR5:
about 4 % of those at |sin q5| < 1e-7); the nearest branch then comes from the last joint
locked and swept, a 5R closed form (``AnalyticIK.at_wrist_singularity``).
"""

from __future__ import annotations

import math
import threading
import weakref
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..errors import NoAnalyticFamilyError
from ..solvers import compiled
from .joints import TWO_PI

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

POLISH_ERROR = 1e-12  # m, rad: EAIK's solutions above this are refined by Gauss-Newton
SAME_BRANCH = 1e-9  # rad: two exact solutions closer than this are one branch (at a singularity)
# m, rad: no exact branch but a least-squares one this close: solve_ik and all_solutions
# hand over to the descents (EAIK misses some reachable UR5 targets at |sin q5| < 1e-7).
NEAR_MISS = 0.1
# rad: spacings of the swept joint's grid, coarse to fine (see AnalyticIK.sweep)
SWEEP_LEVELS = (0.8, 0.4, 0.2, 0.1, 0.05, 0.025, 0.0125)
POLISH_WINDOW = 1e-6  # m, rad: a least-squares row of EAIK's this close to the target is refined too
POLISH_STEPS = 4  # Gauss-Newton steps of a refinement
# The wrist singularity of a UR-like arm (AnalyticIK.at_wrist_singularity): the cone test's
# tolerance, and the levels of SWEEP_LEVELS the last joint's sweep goes down to (0.1 rad: at
# most 4π / 0.1 values on a UR's ±2π joint).
WRIST_CONE = 1e-5
WRIST_LEVELS = 4
_AXES = {"X": np.array([1.0, 0.0, 0.0]), "Y": np.array([0.0, 1.0, 0.0]), "Z": np.array([0.0, 0.0, 1.0])}


def _revolute_axis(joint) -> tuple[np.ndarray, bool] | None:
    """(axis in the joint frame, continuous?) of a revolute joint model, None for any other type."""
    name = joint.shortname()
    if name in ("JointModelRX", "JointModelRY", "JointModelRZ"):
        return _AXES[name[-1]], False
    if name in ("JointModelRUBX", "JointModelRUBY", "JointModelRUBZ"):
        return _AXES[name[-1]], True
    if name == "JointModelRevoluteUnaligned":
        return np.asarray(joint.axis, dtype=float), False
    if name == "JointModelRevoluteUnboundedUnaligned":
        return np.asarray(joint.axis, dtype=float), True
    return None


@dataclass(frozen=True)
class Branch:
    """One IK solution.

    Attributes:
        q: configuration (nq), within the joint limits.
        label: its named branch, e.g. ``"shoulder left, elbow up, wrist flip"``, where the
            family has named ones (6R arms with a shoulder, a parallel elbow and a wrist), else None.
        error: largest TRAC-IK error component at q (m or rad): position difference and
            error rotation vector, world axes.
        distance: ‖q ⊖ reference‖ over the chain's joints (rad).
        residual: the six error components at q (position difference m, error rotation
            vector rad, world axes), where the path computed them (the closed form), else None.
    """

    q: np.ndarray
    label: str | None
    error: float
    distance: float
    residual: np.ndarray | None = None


class Solutions(list):
    """The configurations of the branches (a list of (nq,) arrays, nearest the reference first),
    with their details.

    Attributes:
        branches: one Branch per configuration, same order.
        reason: why the list is empty ("out of reach", "outside the joint limits", …), "" otherwise.
        method: ``"analytic (EAIK <family>)"`` or ``"numeric"``.
    """

    def __init__(self, branches=(), reason: str = "", method: str = ""):
        super().__init__(b.q for b in branches)
        self.branches: list[Branch] = list(branches)
        self.reason = reason
        self.method = method
        self.residual = math.inf  # empty closed-form result: the smallest least-squares error (m, rad)
        self.nearest = None  # and its configuration, within the limits (a best effort)


@dataclass
class _Candidates:
    """Chain angles (rows) of the exact solutions at one value of the swept joint and counts
    of what was dropped."""

    angles: list[np.ndarray] = field(default_factory=list)
    q: list[np.ndarray] = field(default_factory=list)  # the configurations
    errors: list[float] = field(default_factory=list)
    distances: list[float] = field(default_factory=list)  # ‖angles − reference angles‖ (rad)
    residuals: list = field(default_factory=list)  # the six error components of each (see AnalyticIK.residual)
    exact: int = 0  # exact solutions before the limits
    outside: int = 0  # of those, outside the joint limits
    residual: float = math.inf  # no exact solution: the smallest error of EAIK's least-squares ones (m, rad)
    nearest: np.ndarray | None = None  # its configuration


class AnalyticIK:
    """The closed-form IK of one frame of a robot (``ikt.analytic_ik(robot, frame)``).

    Attributes:
        robot_name, frame: what it solves for.
        family: EAIK's kinematic family, e.g. ``"6R-THREE_INNER_PARALLEL"`` (UR5),
            ``"6R-SPHERICAL_SECOND_TWO_PARALLEL"`` (PUMA).
        joints: Pinocchio ids of the chain's joints, base first.
        swept: index in the chain of the joint swept on a 7-joint chain, else None.
        H: (n, 3) joint axes at q = 0 (world); P: (n + 1, 3) offsets (m); R_tool: frame rotation at q = 0.
        named: whether branches get labels (see ``labels``).
    """

    def __init__(self, robot, frame: str, joints: list[int], axes: np.ndarray, offsets: np.ndarray,
                 R_tool: np.ndarray, continuous: np.ndarray, swept: int | None, family: str):
        import eaik.pybindings.EAIK as EAIK

        self._EAIK = EAIK
        # No reference to the robot: the cache is keyed by it (weakly).
        self.robot_name, self.frame, self.fid = robot.name, frame, robot.frame_id(frame)
        self.model = robot.model
        self.joints, self.H, self.P, self.R_tool = joints, axes, offsets, R_tool
        self.n = len(joints)
        self.swept, self.family = swept, family
        model = robot.model
        self.q_index = np.array([model.idx_qs[j] for j in joints], dtype=int)
        self.v_index = np.array([model.idx_vs[j] for j in joints], dtype=int)
        self.continuous = continuous
        self._any_continuous = bool(continuous.any())
        self.lower = np.where(continuous, -np.inf, model.lowerPositionLimit[self.q_index])
        self.upper = np.where(continuous, np.inf, model.upperPositionLimit[self.q_index])
        self._HT, self._PT = np.asfortranarray(axes.T), np.asfortranarray(offsets.T)  # as Eigen takes them, no copy
        self._lower_tol, self._upper_tol = self.lower - 1e-12, self.upper + 1e-12  # EAIK's angles at a limit
        self._solver = None if swept is not None else EAIK.Robot(axes.T, offsets.T, R_tool, [], True)
        self.named = self.n == 6 and _has_named_branches(axes, offsets)
        self._local = threading.local()
        self.work = 0  # EAIK calls and forward kinematics so far (compares swept joints, see _sweep_score)
        self._locked: dict[tuple, object] = {}  # EAIK solvers at grid values of a locked joint (see sweep)
        # The wrist singularity of a 6R arm whose axes 2-4 are parallel (UR): see at_wrist_singularity.
        self._wrist = _wrist_singularity(EAIK, axes, offsets, R_tool) if swept is None and self.n == 6 else None
        self._select = None  # the compiled core's BranchSelect, made on first use (see _compiled)

    def __repr__(self) -> str:
        swept = "" if self.swept is None else f", sweeping joint '{self.model.names[self.joints[self.swept]]}'"
        return f"AnalyticIK('{self.robot_name}', '{self.frame}', family={self.family}{swept})"

    @property
    def complete(self) -> bool:
        """Whether an empty answer is final: on a 6-joint chain EAIK returns every branch (up to
        its misses next to a singularity, see NEAR_MISS). A swept chain can miss a narrow
        interval of the locked joint; on fewer joints EAIK's closed forms may not take the
        whole pose (a 2R chain whose frame sits on its last axis): solve_ik and all_solutions
        then hand an empty answer to the descents."""
        return self.n == 6 and self.swept is None

    @property
    def method(self) -> str:
        return f"analytic (EAIK {self.family})"

    # ------------------------------------------------------------------ configurations
    def _data(self) -> pin.Data:
        data = getattr(self._local, "data", None)
        if data is None:
            data = self._local.data = self.model.createData()
        return data

    def configuration(self, angles: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """`reference` (nq) with the chain's joints at `angles` (cos, sin for continuous joints)."""
        q = reference.copy()
        if self._any_continuous:
            c = self.continuous
            q[self.q_index[~c]] = angles[~c]
            q[self.q_index[c]] = np.cos(angles[c])
            q[self.q_index[c] + 1] = np.sin(angles[c])
        else:
            q[self.q_index] = angles
        return q

    def angles_of(self, q: np.ndarray) -> np.ndarray:
        """The chain's joint angles (rad) in q."""
        a = q[self.q_index]  # (a copy: fancy indexing)
        if a.dtype != np.float64:
            a = a.astype(float)
        if self._any_continuous:
            c = self.continuous
            a[c] = np.arctan2(q[self.q_index[c] + 1], q[self.q_index[c]])
        return a

    def residual(self, q: np.ndarray, target: np.ndarray) -> list[float]:
        """TRAC-IK's six error components (m, rad) of the frame at q against the 4x4 `target`:
        position difference and rotation vector of ``R R_tᵀ``, world axes.

        On Python floats (a tenth of the cost of numpy on 3-vectors): for an error rotation of
        less than 7e-5 rad its rotation vector is ``vee(R_e − R_eᵀ) / 2`` to a relative 1e-9
        (``sin θ ≈ θ``); larger ones go through ``pin.log3``.
        """
        self.work += 1
        model, data = self.model, self._data()
        pin.forwardKinematics(model, data, q)
        (a, b, c, x), (d, e, f, y), (g, h, i, z) = pin.updateFramePlacement(model, data, self.fid).homogeneous[:3].tolist()
        (ta, tb, tc, tx), (td, te, tf, ty), (tg, th, ti, tz) = target[:3].tolist()
        trace = a * ta + b * tb + c * tc + d * td + e * te + f * tf + g * tg + h * th + i * ti
        if trace > 3.0 - 5e-9:  # cos θ = (trace − 1) / 2 > 1 − 2.5e-9: θ < 7e-5 rad
            # R_e = R R_tᵀ: entry (m, n) = row m of R · row n of R_t.
            rotation = [0.5 * ((g * td + h * te + i * tf) - (d * tg + e * th + f * ti)),
                        0.5 * ((a * tg + b * th + c * ti) - (g * ta + h * tb + i * tc)),
                        0.5 * ((d * ta + e * tb + f * tc) - (a * td + b * te + c * tf))]
        else:
            R = np.array(((a, b, c), (d, e, f), (g, h, i)))
            rotation = pin.log3(R.dot(target[:3, :3].T)).tolist()
        return [x - tx, y - ty, z - tz] + rotation

    def pose_at(self, q: np.ndarray) -> np.ndarray:
        """The 4x4 pose of the frame at q (a target that q meets exactly)."""
        model, data = self.model, self._data()
        pin.forwardKinematics(model, data, q)
        return pin.updateFramePlacement(model, data, self.fid).homogeneous

    def error(self, q: np.ndarray, target: np.ndarray) -> float:
        """Largest TRAC-IK error component at q (m, rad), see ``residual``."""
        return max(map(abs, self.residual(q, target)))

    def errors(self, q: np.ndarray, target: np.ndarray) -> dict[str, float]:
        """IKResult's error summary of the frame at q (see error_summary)."""
        return error_summary(self.residual(q, target))

    def polish(self, q: np.ndarray, target: np.ndarray, steps: int = POLISH_STEPS) -> tuple[np.ndarray, float]:
        """Gauss-Newton steps on the chain's joints towards `target`: (q, error)."""
        model, data = self.model, self._data()
        err = self.error(q, target)
        for _ in range(steps):
            if err <= POLISH_ERROR:
                break
            J = pin.computeFrameJacobian(model, data, q, self.fid, LWA)[:, self.v_index]
            M = data.oMf[self.fid]
            r = np.concatenate((M.translation - target[:3, 3], pin.log3(M.rotation.dot(target[:3, :3].T))))
            angles = self.angles_of(q) - np.linalg.lstsq(J, r, rcond=1e-10)[0]
            q_new = self.configuration(angles, q)
            err_new = self.error(q_new, target)
            if err_new >= err:
                break
            q, err = q_new, err_new
        return q, err

    def into_limits(self, A: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rows of chain angles turned by multiples of 2π to the representative nearest the
        reference angles within the limits; and a mask of the rows that then are within them."""
        shifted = A + TWO_PI * np.round((reference - A) * (1.0 / TWO_PI))
        shifted -= TWO_PI * (shifted > self.upper)
        shifted += TWO_PI * (shifted < self.lower)
        inside = ((shifted >= self._lower_tol) & (shifted <= self._upper_tol)).all(axis=1)
        return shifted, inside

    # ------------------------------------------------------------------ solving
    def _raw(self, target: np.ndarray, fixed: float | None, key: tuple | None = None, joint: int | None = None):
        """EAIK's solutions ((rows, n) chain angles) and their least-squares flags, the chain's
        joint `joint` (default: the swept one) locked at `fixed` unless None; `key`: its grid
        index (see sweep), whose locked solver is kept for the next targets."""
        self.work += 1
        solver = self._solver
        try:
            if fixed is not None:
                solver = self._locked.get(key) if key is not None else None
                if solver is None:
                    locked = self.swept if joint is None else joint
                    solver = self._EAIK.Robot(self._HT, self._PT, self.R_tool, [(locked, fixed)], True)
                    if key is not None:
                        self._locked[key] = solver
            solution = solver.calculate_IK(target)
        except RuntimeError:  # EAIK finds no decomposition at this value of the locked joint
            return _NO_ROWS, _NO_FLAGS
        return solution.Q, solution.is_LS

    def _compiled(self):
        """The compiled core's BranchSelect of this chain, or None for the Python path (no core,
        or IKT_PURE_PYTHON set)."""
        if compiled.pure_python_forced():
            return None
        if self._select is None:
            kind = getattr(compiled.core(), "BranchSelect", None)  # None: no core, or one built before it
            if kind is None:
                return None
            self._select = kind(self.model, self.fid, self.q_index.tolist(), self.v_index.tolist(),
                                             self.continuous.tolist(), self.lower, self.upper, POLISH_ERROR,
                                             POLISH_WINDOW, POLISH_STEPS, SAME_BRANCH)
        return self._select

    def candidates(self, target: np.ndarray, reference: np.ndarray, tol: float, fixed: float | None = None,
                   nearest_only: bool = False, ref_angles: np.ndarray | None = None,
                   check_flagged: bool = True, key: tuple | None = None, joint: int | None = None,
                   select=False) -> _Candidates:
        """The distinct exact solutions within the limits of a 4x4 `target` (joint `joint`, default
        the swept one, locked at `fixed` unless None), nearest the reference first; with
        `nearest_only`, the first of them only. `key`: `fixed`'s grid key (see sweep);
        `select`: the compiled BranchSelect or None (default: ``_compiled()``).

        EAIK's least-squares solutions (the target out of reach for that branch) are checked
        too when `check_flagged`: at a singular configuration EAIK flags exact ones so (the
        Panda at its home with joint 6 locked at its value there); those within `tol` (after a
        polish if within ``POLISH_WINDOW``) are kept. The sweep checks them at its first value
        only (each check is a forward kinematics: the Panda's solves took twice as long
        checking them all). On a 6-joint chain with none exact, the smallest error of the rest
        is kept (``residual``): next to a singularity EAIK can miss a reachable target (UR5 at
        |sin q5| < 1e-7), which a small residual tells apart from a target out of reach.
        """
        ref_angles = self.angles_of(reference) if ref_angles is None else ref_angles
        Q, ls = self._raw(target, fixed, key, joint)
        if not len(Q):
            return _Candidates()
        if select is False:  # not given by the caller (solve resolves it once per target)
            select = self._compiled()
        if select is not None:  # the same selection in C++ (src/core/analytic.cpp)
            A, q, R, errors, distances, exact, outside, residual, nearest = select.select(
                Q, ls, ref_angles, reference, target, tol, nearest_only, check_flagged, fixed is None)
            return _Candidates(list(A), list(q), errors.tolist(), distances.tolist(), list(R), exact, outside,
                               residual, nearest)
        Q = Q.reshape(-1, self.n)
        A, inside = self.into_limits(Q, ref_angles)
        claimed = ~np.asarray(ls, dtype=bool)  # rows EAIK claims exact
        if not check_flagged:
            inside &= claimed
        out = _Candidates(exact=int(claimed.sum()), outside=int((claimed & ~inside).sum()))
        if not inside.any():
            return out  # the common case of a sweep's value: nothing to check
        distance = ((A - ref_angles) ** 2).sum(axis=1)
        kept: list[list[float]] = []
        for k in np.argsort(distance, kind="stable").tolist():
            if not inside[k]:
                continue
            angles = A[k]
            row = angles.tolist()
            if kept and any(_same_branch(row, other) for other in kept):
                continue  # a copy of a branch (EAIK at a singularity): the nearest one is kept
            q = self.configuration(angles, reference)
            r = self.residual(q, target)
            err = max(map(abs, r))
            if err > POLISH_ERROR and (claimed[k] or err < POLISH_WINDOW):
                q, _ = self.polish(q, target)
                angles = np.clip(self.angles_of(q), self.lower, self.upper)  # a polish may step past a limit
                q = self.configuration(angles, reference)
                r = self.residual(q, target)
                err = max(map(abs, r))
            if err > tol:
                out.exact -= bool(claimed[k])
                if not claimed[k] and fixed is None and err < out.residual:
                    out.residual, out.nearest = err, q
                continue
            out.exact += not claimed[k]
            kept.append(row)
            out.angles.append(angles)
            out.q.append(q)
            out.errors.append(err)
            out.residuals.append(np.array(r))
            out.distances.append(math.sqrt(float(((angles - ref_angles) ** 2).sum())) if angles is not A[k] else math.sqrt(distance[k]))
            if nearest_only:
                break
        return out

    def sweep(self, seed_angle: float, joint: int | None = None, levels: int = len(SWEEP_LEVELS)):
        """(value, grid index or None) of the swept joint to try, in order: the seed's value
        (brought within the limits), then a grid of its range coarse to fine: every
        ``SWEEP_LEVELS[0]`` (0.8 rad) from the lower limit, then the midpoints between those
        (0.4 rad), and so on to ``SWEEP_LEVELS[-1]`` (0.0125 rad), each level's new values
        nearest the seed first. The grid is fixed (its EAIK solvers are kept, see _raw); a
        continuous joint's is anchored at the seed's value − π (not kept). Panda, 1000 TRAC-IK
        targets from mid-range, counted on a 0.005 rad grid: 3.4 values on average, 113 at
        most, none missed; the outward sweep every 0.1 rad then 0.02 rad took 7.9, 184 at most."""
        k = self.swept if joint is None else joint
        lo, hi = self.lower[k], self.upper[k]
        keep = math.isfinite(lo)
        if not keep:
            lo, hi = seed_angle - math.pi, seed_angle + math.pi - 1e-9
        start = min(max(seed_angle, lo), hi)
        yield start, None
        fine = SWEEP_LEVELS[-1]
        last = int((hi - lo) / fine + 1e-9)  # grid values lo + i · fine, i = 0 … last
        centre = (start - lo) / fine
        step = 1 << (len(SWEEP_LEVELS) - 1)  # level 0: every `step` grid values
        grid = [(0, step)] + [(step >> (j + 1), step >> j) for j in range(len(SWEEP_LEVELS) - 1)]
        for offset, spacing in grid[:levels]:  # level ℓ ≥ 1: the midpoints of level ℓ − 1's values
            for i in _nearest_first(offset, spacing, last, centre):
                value = lo + i * fine
                if abs(value - start) > 1e-12:
                    yield value, ((k, i) if keep else None)

    def solve(self, target, reference: np.ndarray, tol: float = 1e-5, nearest_only: bool = False,
              accept=None) -> tuple[Solutions, int]:
        """The branches of a pose `target` (SE3 or 4x4), nearest `reference` (nq) first; and the
        number of EAIK calls (values of the swept joint tried; 1 on a 6-joint chain, more at
        its wrist singularity).

        On a 7-joint chain: the branches at the first value of the sweep (see ``sweep``)
        that has any. `accept(q) -> bool` (e.g. collision-free) filters the branches; a
        rejected branch counts as "rejected" in the reason of an empty result. With
        `nearest_only`, a 6R target that EAIK misses at the wrist singularity (see
        ``at_wrist_singularity``) is solved with the last joint locked and swept.
        """
        H = target.homogeneous if isinstance(target, pin.SE3) else np.asarray(target, dtype=float)
        tried, exact, outside, rejected = 0, 0, 0, 0
        ref_angles = self.angles_of(reference)
        state = {"residual": math.inf, "nearest": None}
        select = self._compiled()
        for fixed, key, joint in self._values(H, ref_angles, nearest_only, state):
            tried += 1
            found = self.candidates(H, reference, tol, fixed, nearest_only and accept is None, ref_angles,
                                    tried == 1 or joint is not None, key, joint, select)
            exact += found.exact
            outside += found.outside
            if found.residual < state["residual"]:
                state["residual"], state["nearest"] = found.residual, found.nearest
            branches = []
            named = self.named and found.angles and not nearest_only  # solve_ik reports no label
            labels = self.labels(np.array(found.angles), H) if named else [None] * len(found.q)
            for q, label, err, distance, r in zip(found.q, labels, found.errors, found.distances, found.residuals):
                if accept is not None and not accept(q):
                    rejected += 1
                    continue
                branches.append(Branch(q, label, err, distance, r))
                if nearest_only:
                    break
            if branches:
                return Solutions(branches, "", self.method), tried
        residual = state["residual"]
        empty = Solutions([], _reason(exact, outside, rejected, self.swept is not None, residual), self.method)
        empty.residual, empty.nearest = residual, state["nearest"]
        return empty, tried

    def nearest(self, H: np.ndarray, reference: np.ndarray, tol: float):
        """``solve(H, reference, tol, nearest_only=True)``'s branch on the compiled path without
        its bookkeeping (solve_ik's hot path): (q, its six error components, EAIK calls), or
        None when there is no compiled core or no branch at the sweep's values (then ``solve``
        tells why, and tries the wrist singularity's sweep)."""
        select = self._compiled()
        if select is None:
            return None
        ref_angles = self.angles_of(reference)
        values = [(None, None)] if self.swept is None else self.sweep(float(ref_angles[self.swept]))
        for tried, (fixed, key) in enumerate(values, 1):
            Q, ls = self._raw(H, fixed, key)
            if len(Q) and (tried == 1 or not ls.all()):  # past the first value only rows EAIK claims exact count
                _, q, R, *_ = select.select(Q, ls, ref_angles, reference, H, tol, True, tried == 1, fixed is None)
                if len(q):
                    return q[0], R[0], tried
        return None

    def _values(self, H: np.ndarray, ref_angles: np.ndarray, nearest_only: bool, state: dict):
        """(value, grid key, locked joint) for solve to try: EAIK's call as it is (None, None,
        None) on a 6-joint chain, else the swept joint's sweep; then, on a 6R arm when nothing
        was found, the target a near miss (``NEAR_MISS``) at the wrist singularity and
        `nearest_only`: the last joint's sweep down to ``WRIST_LEVELS``'s spacing."""
        if self.swept is not None:
            for fixed, key in self.sweep(float(ref_angles[self.swept])):
                yield fixed, key, None
            return
        yield None, None, None
        if nearest_only and state["residual"] < NEAR_MISS and self.at_wrist_singularity(H):
            last = self.n - 1
            for fixed, key in self.sweep(float(ref_angles[last]), last, WRIST_LEVELS):
                yield fixed, key, last

    def at_wrist_singularity(self, H: np.ndarray) -> bool:
        """Whether a 4x4 target may be reached only next to the wrist singularity of a 6R arm
        whose axes 2, 3, 4 are parallel (UR): there axis 6 is parallel to axis 4, which turns
        about axis 1 alone, so the target's axis 6 (``R R_tᵀ h6``, fixed by its rotation) lies
        on axis 4's cone about axis 1: ``| |u · h1| − |h4 · h1| | < WRIST_CONE``. EAIK then
        loses some reachable targets (UR5 at |sin q5| < 1e-7): the pose fixes only a sum of the
        parallel angles, and locking joint 6 at a value of that family leaves a 5R chain that
        EAIK solves in closed form (to the target's distance from the singular set, ~1e-8)."""
        if self._wrist is None:
            return False
        h1, cone, h6_tool = self._wrist
        u = H[:3, :3].dot(h6_tool)
        return abs(abs(float(u.dot(h1))) - cone) < WRIST_CONE

    # ------------------------------------------------------------------ labels
    def _label_terms(self) -> tuple:
        """Constants of ``labels`` (zero configuration, world axes), computed once."""
        terms = getattr(self, "_terms", None)
        if terms is not None:
            return terms
        H, o = self.H, np.cumsum(self.P, axis=0)  # o[k]: origin of joint k+1 at q = 0; o[6]: the frame's
        w0 = _closest_point_on(o[5], H[5], o[4], H[4])
        w_tool = self.R_tool.T.dot(w0 - o[6])  # the wrist point in the target frame
        x0 = o[3] if abs(abs(float(H[3].dot(H[1]))) - 1.0) < 1e-9 else w0  # the arm's wrist: axis 4 if parallel, else w
        bend = _sinusoid(H[2], x0 - o[2], _cross(H[1], o[2] - o[1]))
        wrist = _sinusoid(H[4], H[5], _cross(H[3], H[4]))
        # Sign that makes "up" mean: the elbow on the side of +h1 of the line from the shoulder
        # to the wrist, measured at q = 0 with the elbow bent by +0.5 rad (a generic posture).
        x_bent = o[2] + _rotate(H[2], 0.5, x0 - o[2])
        u = x_bent - o[1]
        u = u - u.dot(H[1]) * H[1]
        e = o[2] - o[1]
        e = e - e.dot(H[1]) * H[1]
        height = float((e - e.dot(u) / u.dot(u) * u).dot(H[0]))
        w_bent = o[2] + _rotate(H[2], 0.5, w0 - o[2])
        shoulder0 = float(H[1].dot(_cross(H[0], w_bent - o[0])))
        up = math.copysign(1.0, height * _evaluate(bend, np.array([0.5]))[0] * shoulder0)
        axes = (tuple(H[0].tolist()), tuple(H[1].tolist()), tuple(_cross(H[0], H[1]).tolist()), tuple(self.P[0].tolist()))
        terms = self._terms = (tuple(w_tool.tolist()), bend, wrist, up, axes)
        return terms

    def labels(self, A: np.ndarray, target: np.ndarray) -> list[str]:
        """Named branches of the rows of chain angles A of a 6R arm reaching the 4x4 `target`:

        - shoulder: ``right`` when ``h2 · (h1 × (w − o1)) > 0``, w the point of the last axis
          nearest the fifth (fixed by the target: the same for every branch), o1 on axis 1;
        - elbow: ``up`` when the elbow (axis 3) bends towards +h1 from the line joining the
          shoulder (axis 2) and the wrist (axis 4 where parallel to axis 2, else w), viewed
          along h2 (``bend · shoulder`` keeps the sign it has at q = 0 bent by +0.5 rad);
        - wrist: ``flip`` when ``det[h4, h5, h6] < 0``.

        Each sign is a sinusoid of one joint angle (q1, q3, q5) with constants from the zero
        configuration: the axes of the later joints turn rigidly with the earlier ones.
        """
        w_tool, bend, wrist, up, (h1, h2, h1h2, o1) = self._label_terms()
        # On Python floats (a few rows): w = p + R w_tool; n = h1 × (w − o1); the shoulder's
        # sinusoid h2 · rotate(h1, q1, ·) · n is a cos q1 + b sin q1 (h1 · n = 0: no constant).
        (r00, r01, r02, px), (r10, r11, r12, py), (r20, r21, r22, pz) = target[:3].tolist()
        x, y, z = w_tool
        d = (px + r00 * x + r01 * y + r02 * z - o1[0], py + r10 * x + r11 * y + r12 * z - o1[1],
             pz + r20 * x + r21 * y + r22 * z - o1[2])
        n = (h1[1] * d[2] - h1[2] * d[1], h1[2] * d[0] - h1[0] * d[2], h1[0] * d[1] - h1[1] * d[0])
        a = h2[0] * n[0] + h2[1] * n[1] + h2[2] * n[2]
        b = h1h2[0] * n[0] + h1h2[1] * n[1] + h1h2[2] * n[2]
        (ba, bb, bc), (wa, wb, wc) = bend, wrist
        cos, sin = math.cos, math.sin
        out = []
        for q1, _, q3, _, q5, *_ in A.tolist():  # on Python floats: a few rows
            shoulder = a * cos(q1) + b * sin(q1)
            elbow = up * (ba * cos(q3) + bb * sin(q3) + bc) * shoulder
            flip = wa * cos(q5) + wb * sin(q5) + wc
            out.append(_LABELS[shoulder > 0, elbow > 0, flip < 0])
        return out


def _wrist_singularity(EAIK, H: np.ndarray, P: np.ndarray, R_tool: np.ndarray):
    """(h1, |h4 · h1|, R_tᵀ h6) of a 6R chain whose axes 2, 3, 4 are parallel and whose last
    joint, locked, leaves a known 5R decomposition (see AnalyticIK.at_wrist_singularity), else None."""
    if not all(abs(abs(float(H[1].dot(H[k]))) - 1.0) < 1e-9 for k in (2, 3)):
        return None
    for value in np.linspace(-2.5, 2.5, 5):
        locked = _eaik_robot(EAIK, H, P, R_tool, [(5, float(value))])
        if isinstance(locked, str) or not locked.has_known_decomposition():
            return None
    return H[0].copy(), abs(float(H[3].dot(H[0]))), R_tool.T.dot(H[5])


def error_summary(r) -> dict[str, float]:
    """IKResult's error summary of the six components r (see AnalyticIK.residual): position
    (m), orientation (rad), max."""
    x, y, z, a, b, c = r
    return {"position": math.hypot(x, y, z), "orientation": math.hypot(a, b, c),
            "max": max(abs(x), abs(y), abs(z), abs(a), abs(b), abs(c))}


_LABELS = {(s, e, f): f"shoulder {'right' if s else 'left'}, elbow {'up' if e else 'down'}, wrist {'flip' if f else 'no flip'}"
           for s in (False, True) for e in (False, True) for f in (False, True)}


def _nearest_first(offset: int, spacing: int, last: int, centre: float):
    """The integers offset + m · spacing within [0, last], nearest `centre` first."""
    up = offset + spacing * max(0, math.ceil((centre - offset) / spacing))
    down = up - spacing
    while up <= last or down >= 0:
        if down < 0 or (up <= last and up - centre <= centre - down):
            yield up
            up += spacing
        else:
            yield down
            down -= spacing


def _rotate(axis: np.ndarray, angle: float, v: np.ndarray) -> np.ndarray:
    """Rodrigues: v turned by `angle` about the unit `axis`."""
    c, s = math.cos(angle), math.sin(angle)
    return v * c + _cross(axis, v) * s + axis * axis.dot(v) * (1.0 - c)


def _sinusoid(axis: np.ndarray, v: np.ndarray, n: np.ndarray) -> tuple[float, float, float]:
    """(a, b, c) with ``rotate(axis, θ, v) · n = a cos θ + b sin θ + c`` (Rodrigues)."""
    along = float(axis.dot(v)) * float(axis.dot(n))
    return float(v.dot(n)) - along, float(_cross(axis, v).dot(n)), along


def _evaluate(terms: tuple[float, float, float], theta: np.ndarray) -> np.ndarray:
    a, b, c = terms
    return a * np.cos(theta) + b * np.sin(theta) + c


def _same_branch(a: list[float], b: list[float]) -> bool:
    """Whether two rows of angles agree to SAME_BRANCH modulo 2π (Python floats: rows of six)."""
    for x, y in zip(a, b):
        d = abs(x - y) % TWO_PI
        if min(d, TWO_PI - d) > SAME_BRANCH:
            return False
    return True


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b of two 3-vectors (np.cross costs 20x more on single vectors)."""
    return np.array((a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]))


def _reason(exact: int, outside: int, rejected: int, swept: bool, residual: float = math.inf) -> str:
    where = " for any value of the swept joint" if swept else ""
    if exact == 0:
        nearest = f" (EAIK's least-squares solutions miss it by {residual:.1e} or more)" if math.isfinite(residual) else ""
        return f"out of reach: no exact solution{where}{nearest}"
    if rejected:
        return f"every solution within the limits was rejected (in collision){where}: {rejected} rejected, {outside} outside the joint limits"
    return f"outside the joint limits: {outside} exact solution(s){where}, none within the limits"


def _closest_point_on(o: np.ndarray, h: np.ndarray, o_other: np.ndarray, h_other: np.ndarray) -> np.ndarray:
    """The point of the line (o, h) nearest the line (o_other, h_other) (o itself if parallel)."""
    n = _cross(h, h_other)
    nn = float(n.dot(n))
    if nn < 1e-18:
        return o
    t = float(_cross(o_other - o, h_other).dot(n)) / nn
    return o + t * h


def _has_named_branches(H: np.ndarray, P: np.ndarray) -> bool:
    """A shoulder (h1 ⟂ h2), an elbow parallel to it (h2 ∥ h3) and a wrist whose middle
    axis meets the last (PUMA, UR, most industrial 6R arms)."""
    parallel = abs(abs(float(H[1].dot(H[2]))) - 1.0) < 1e-9
    perpendicular = abs(float(H[0].dot(H[1]))) < 1e-9
    o5, o6 = P[:5].sum(axis=0), P[:6].sum(axis=0)
    n = _cross(H[4], H[5])
    meet = np.linalg.norm(n) > 1e-9 and abs(float((o6 - o5).dot(n))) / np.linalg.norm(n) < 1e-9
    return parallel and perpendicular and meet


# ---------------------------------------------------------------------- construction
def chain_at_zero(robot, frame: str):
    """The PoE description of the chain that moves `frame`: (joint ids, H, P, R_tool,
    continuous mask), or a str saying why the chain is not a serial chain of revolute joints."""
    model = robot.model
    fid = robot.frame_id(frame)
    joints = [int(j) for j in model.supports[model.frames[fid].parentJoint].tolist()[1:]]
    if not joints:
        return f"frame '{frame}' is not moved by any joint"
    axes_local, continuous = [], []
    for j in joints:
        found = _revolute_axis(model.joints[j])
        if found is None:
            kind = model.joints[j].shortname().replace("JointModel", "")
            return (f"joint '{model.names[j]}' ({kind}) on the chain to '{frame}' is not revolute: "
                    "EAIK solves chains of revolute joints")
        axes_local.append(found[0])
        continuous.append(found[1])
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    M_tool = pin.updateFramePlacement(model, data, fid)
    H = np.array([data.oMi[j].rotation.dot(a) for j, a in zip(joints, axes_local)])
    H /= np.linalg.norm(H, axis=1, keepdims=True)
    origins = np.array([data.oMi[j].translation for j in joints] + [M_tool.translation])
    P = np.vstack((origins[:1], np.diff(origins, axis=0)))
    return joints, H, P, M_tool.rotation.copy(), np.array(continuous, dtype=bool)


def build(robot, frame: str) -> AnalyticIK | str:
    """The AnalyticIK of `frame`, or why none applies."""
    try:
        import eaik.pybindings.EAIK as EAIK
    except ImportError:  # pragma: no cover - eaik is a dependency
        return "the eaik package is not installed (pip install eaik)"
    chain = chain_at_zero(robot, frame)
    if isinstance(chain, str):
        return chain
    joints, H, P, R, continuous = chain
    n = len(joints)
    if n > 7:
        return f"the chain to '{frame}' has {n} joints: analytic IK covers up to 6, or 7 by sweeping one"
    if n <= 6:
        solver = _eaik_robot(EAIK, H, P, R, [])
        if isinstance(solver, str) or not solver.has_known_decomposition():
            family = solver if isinstance(solver, str) else solver.get_kinematic_family()
            return (f"no known subproblem decomposition of the {n} joint axes to '{frame}' "
                    f"(EAIK: {family}): no spherical wrist, three parallel or intersecting axes")
        return AnalyticIK(robot, frame, joints, H, P, R, continuous, None, solver.get_kinematic_family())
    # Seven joints: lock one whose locking leaves a known decomposition at every probed value;
    # of those, the one whose sweep solves the most sample targets in the fewest values.
    probes = np.linspace(-2.5, 2.5, 5)
    best, best_score, seen = None, None, set()
    for k in reversed(range(n)):
        families = set()
        for value in probes:
            locked = _eaik_robot(EAIK, H, P, R, [(k, float(value))])
            known = not isinstance(locked, str) and locked.has_known_decomposition()
            families.add(locked.get_kinematic_family() if known else None)
            seen.add(locked if isinstance(locked, str) else locked.get_kinematic_family())
        if None in families:
            continue
        solver = AnalyticIK(robot, frame, joints, H, P, R, continuous, k, "/".join(sorted(families)))
        score = _sweep_score(robot, solver)
        if best_score is None or score < best_score:
            best, best_score = solver, score
    if best is None:
        return (f"the chain to '{frame}' has 7 joints and locking none of them leaves a known subproblem "
                f"decomposition for every value (EAIK: {'; '.join(sorted(seen))}): offsets between the axes")
    return best


def _eaik_robot(EAIK, H: np.ndarray, P: np.ndarray, R: np.ndarray, fixed: list):
    """EAIK's solver of the chain, or its error message (it raises on some degenerate geometries)."""
    try:
        return EAIK.Robot(H.T, P.T, R, fixed, True)
    except RuntimeError as exc:
        return str(exc)


def _sweep_score(robot, solver: AnalyticIK, samples: int = 64) -> tuple[int, int]:
    """(targets missed, EAIK calls + forward kinematics) of the sweep from mid-range on
    `samples` targets: configurations uniform within the limits (fixed seed). Panda, 1000
    TRAC-IK targets, with the earlier outward sweep (every 0.1 rad, then 0.02 rad): joint 6
    locked, 7.9 values tried per target, 0.39 ms; joint 5, 5.7 values but 0.94 ms (EAIK
    flags most of its exact solutions as least-squares ones, each checked); joint 7, 15
    values. 64 samples: with 16 or 32 joint 5 scored best. Joint 6 still scores best with
    the coarse-to-fine sweep (3.6 values per target). About 0.1 s per lockable joint, once
    per robot and frame."""
    rng = np.random.default_rng(0)
    lo = np.where(np.isfinite(solver.lower), solver.lower, -np.pi)
    hi = np.where(np.isfinite(solver.upper), solver.upper, np.pi)
    middle = solver.configuration(0.5 * (lo + hi), robot.clip_to_limits(pin.neutral(solver.model)))
    missed, solver.work = 0, 0
    for _ in range(samples):
        target = solver.pose_at(solver.configuration(rng.uniform(lo, hi), middle))
        missed += not solver.solve(target, middle, 1e-6, nearest_only=True)[0]
    return missed, solver.work


_NO_ROWS, _NO_FLAGS = np.empty((0, 0)), np.empty(0, dtype=bool)
_cache: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_lock = threading.Lock()


def find(robot, frame: str) -> AnalyticIK | str:
    """The cached AnalyticIK of `frame` on `robot`, or the reason why none applies (a str).
    An unknown frame raises UnknownNameError."""
    robot.frame_id(frame)
    with _lock:
        per_robot = _cache.setdefault(robot, {})
        entry = per_robot.get(frame)
    if entry is None or (not isinstance(entry, str) and entry.model is not robot.model):
        entry = build(robot, frame)
        with _lock:
            per_robot[frame] = entry
    return entry


def analytic_ik(robot, frame: str | None = None) -> AnalyticIK:
    """The closed-form solver of `frame` (default: the robot's ``tool`` end effector, else its
    only one); raises NoAnalyticFamilyError saying why when the chain does not decompose."""
    if frame is None:
        ends = robot.end_effectors
        frame = ends.get("tool") or (next(iter(ends.values())) if len(ends) == 1 else None)
        if frame is None:
            raise NoAnalyticFamilyError(f"{robot.name}: name the frame (end effectors: {ends or 'none'})")
    entry = find(robot, frame)
    if isinstance(entry, str):
        raise NoAnalyticFamilyError(f"{robot.name}: no analytic IK for '{frame}': {entry}; "
                                    "solve_ik and all_solutions use the numeric descent")
    return entry


def pose_target(robot, targets) -> tuple[AnalyticIK, np.ndarray] | None:
    """(solver, 4x4 target) when `targets` is one pose of a frame with an analytic solver, else None.

    Only a dict {frame: SE3 or 4x4} qualifies: positions, several frames and task lists go
    to the numeric descent. The target is validated as by the numeric path.
    """
    if not isinstance(targets, dict) or len(targets) != 1:
        return None
    (frame, target), = targets.items()
    if not (isinstance(target, pin.SE3) or np.shape(target) == (4, 4)):
        return None
    solver = find(robot, frame)
    if isinstance(solver, str):
        return None
    from .problem import pose_matrix

    return solver, pose_matrix(target, frame)  # raises on NaN, a non-rotation, ... as the numeric path


METHODS = ("auto", "analytic", "numeric")


def dispatch(robot, targets, method: str) -> tuple[AnalyticIK, np.ndarray] | None:
    """(solver, 4x4 target) when `method` takes the analytic path for `targets`, None for the
    numeric descent. ``method="analytic"`` raises NoAnalyticFamilyError when it cannot apply."""
    if method not in METHODS:
        from ..errors import InvalidSettingError

        raise InvalidSettingError(f"method must be one of {METHODS}, got {method!r}")
    if method == "numeric":
        return None
    found = pose_target(robot, targets)
    if found is None and method == "analytic":
        if isinstance(targets, dict) and len(targets) == 1:
            (frame, target), = targets.items()
            if isinstance(target, pin.SE3) or np.shape(target) == (4, 4):
                analytic_ik(robot, frame)  # raises with the reason
        raise NoAnalyticFamilyError("analytic IK takes one pose target {frame: SE3 or 4x4}; positions, several "
                                    "frames and task lists use method='numeric'")
    return found
