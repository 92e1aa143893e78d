"""The joint space a planner searches: which coordinates move, their bounds, OMPL states ↔ q.

Planned joints with a vector-space configuration (revolute with limits, prismatic) become
coordinates of an OMPL ``RealVectorStateSpace`` bounded by the joint limits; continuous
joints ((cos θ, sin θ) in q) become ``SO2StateSpace`` angles, so a path may wrap through
±π. A floating base is planned when given bounds (:class:`~ik_toolkit.collision.validity.BaseBounds`):
a free flyer as an ``SE3StateSpace`` (position in the box, orientation anywhere on SO(3):
OMPL samples rotations uniformly), a planar base as an ``SE2StateSpace``, a translation
base as three more bounded reals. Every other coordinate (an unbounded floating base, the
joints left out) is frozen at the start's value. The planner's vector x holds the planned
coordinates in that order: the real ones, one angle per continuous joint (rad), then the
base's block of q as it is (x y z and the unit quaternion x y z w, or x y cos θ sin θ).

OMPL only proposes states (its own interpolation makes new ones); a motion between two is
always Pinocchio's segment ``pinocchio.interpolate`` (the SE(3) geodesic for a free flyer),
checked by the ValidityChecker, and so is every segment of the returned path.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from ompl import base as ob

from ..errors import InvalidSettingError

_INFINITE = 1e300  # Pinocchio's "no limit"


class PlanningSpace:
    """The planned coordinates of `robot` around the configuration `start`.

    Args:
        robot: the Robot.
        start: (nq,) configuration whose frozen coordinates every planned state keeps.
        joints: names of the joints to plan; default every joint except a floating base.
        base_bounds: a BaseBounds: the floating base is planned too, its position in the box.
    """

    def __init__(self, robot, start: np.ndarray, joints=None, base_bounds=None) -> None:
        model = robot.model
        names = list(model.names)
        if joints is None:
            chosen = [j for j in range(1, model.njoints) if j not in robot.floating_base_joints]
        else:
            chosen = sorted({robot.joint_id(name) for name in joints})
        base = None if base_bounds is None else base_bounds.joint
        if base is None:
            for j in set(chosen) & set(robot.floating_base_joints):
                raise InvalidSettingError(f"the floating base '{names[j]}' is planned over bounds only: "
                                          "pass base_bounds=(lower, upper) (m), or leave it out of joints")
        chosen = [j for j in chosen if j != base]
        real_q, real_v, angle_q, angle_v, lower, upper = [], [], [], [], [], []
        self.base_kind, self.base_q, self.base_v = None, np.zeros(0, dtype=int), np.zeros(0, dtype=int)
        if base is not None:
            jm = model.joints[base]
            if jm.nq == jm.nv:  # a translation base: three reals bounded by the box
                real_q += base_bounds.q_index.tolist()
                real_v += list(range(jm.idx_v, jm.idx_v + jm.nv))
                lower += base_bounds.lower.tolist()
                upper += base_bounds.upper.tolist()
            else:
                self.base_kind = "SE3" if jm.nq == 7 else "SE2"
                self.base_q = np.arange(jm.idx_q, jm.idx_q + jm.nq)
                self.base_v = np.arange(jm.idx_v, jm.idx_v + jm.nv)
        for j in chosen:
            jm = model.joints[j]
            if jm.nq == jm.nv:
                for k in range(jm.nq):
                    iq = jm.idx_q + k
                    lo, hi = model.lowerPositionLimit[iq], model.upperPositionLimit[iq]
                    if not (abs(lo) < _INFINITE and abs(hi) < _INFINITE and lo < hi):
                        raise InvalidSettingError(f"joint '{names[j]}' has no finite position limits to plan within")
                    real_q.append(iq)
                    real_v.append(jm.idx_v + k)
                    lower.append(lo)
                    upper.append(hi)
            elif jm.nq == 2 and jm.nv == 1:  # continuous: (cos θ, sin θ)
                angle_q.append(jm.idx_q)
                angle_v.append(jm.idx_v)
            else:
                raise InvalidSettingError(f"joint '{names[j]}' ({jm.shortname()}) cannot be planned over: "
                                          "plan the joints below it and keep it frozen")
        if not real_q and not angle_q and self.base_kind is None:
            raise InvalidSettingError("no joint to plan over")
        self.robot = robot
        self.start = np.array(start, dtype=float)
        self.joint_ids = sorted(chosen + ([] if base is None else [base]))
        self.real_q, self.angle_q = np.array(real_q, dtype=int), np.array(angle_q, dtype=int)
        # tangent coordinates of the x entries (the base's block: its nv coordinates)
        self.v_index = np.array(real_v + angle_v + self.base_v.tolist(), dtype=int)
        self.lower, self.upper = np.array(lower), np.array(upper)
        self.n_real, self.n_angle = len(real_q), len(angle_q)
        self.dim = self.n_real + self.n_angle + len(self.base_q)
        self.frozen = np.ones(robot.nq, dtype=bool)
        self.frozen[self.real_q] = False
        self.frozen[self.angle_q] = False
        self.frozen[self.angle_q + 1] = False
        self.frozen[self.base_q] = False
        reals = ob.RealVectorStateSpace(max(self.n_real, 1))
        if self.n_real:
            reals.setBounds(_bounds(lower, upper))
        if not angle_q and self.base_kind is None:
            self.space, self._compound = reals, False
        else:
            self.space = ob.CompoundStateSpace()
            if self.n_real:
                self.space.addSubspace(reals, 1.0)
            for _ in angle_q:
                self.space.addSubspace(ob.SO2StateSpace(), 1.0)
            if self.base_kind is not None:
                base_space = ob.SE3StateSpace() if self.base_kind == "SE3" else ob.SE2StateSpace()
                base_space.setBounds(_bounds(base_bounds.lower, base_bounds.upper))
                self.space.addSubspace(base_space, 1.0)
            self._compound = True

    # -------------------------------------------------------------- q ↔ x
    def to_x(self, q: np.ndarray) -> np.ndarray:
        """The planned coordinates of q (angles of continuous joints in (−π, π])."""
        return np.concatenate((q[self.real_q], np.arctan2(q[self.angle_q + 1], q[self.angle_q]), q[self.base_q]))

    def to_q(self, x: np.ndarray) -> np.ndarray:
        """The configuration with planned coordinates x and the start's frozen ones."""
        q = self.start.copy()
        q[self.real_q] = x[:self.n_real]
        angles = x[self.n_real:self.n_real + self.n_angle]
        q[self.angle_q], q[self.angle_q + 1] = np.cos(angles), np.sin(angles)
        q[self.base_q] = x[self.n_real + self.n_angle:]
        return q

    def frozen_mismatch(self, q: np.ndarray, tol: float = 1e-9) -> str:
        """"" when q keeps the start's frozen coordinates, else which joint differs."""
        differs = np.flatnonzero(self.frozen & (np.abs(q - self.start) > tol))
        if not len(differs):
            return ""
        joint = int(np.searchsorted(self.robot.model.idx_qs, differs[0], side="right")) - 1
        return f"joint '{self.robot.model.names[joint]}' is not planned but differs from the start"

    # -------------------------------------------------------------- OMPL states
    def read(self, state) -> np.ndarray:
        """x of an OMPL state."""
        if not self._compound:
            return np.array([state[i] for i in range(self.n_real)])
        offset = 1 if self.n_real else 0
        reals = [state[0][i] for i in range(self.n_real)] if self.n_real else []
        x = reals + [state[offset + k].value for k in range(self.n_angle)]
        if self.base_kind == "SE3":
            pose = state[offset + self.n_angle]
            r = pose.rotation()
            x += [pose.getX(), pose.getY(), pose.getZ(), r.x, r.y, r.z, r.w]
        elif self.base_kind == "SE2":
            pose = state[offset + self.n_angle]
            yaw = pose.getYaw()
            x += [pose.getX(), pose.getY(), np.cos(yaw), np.sin(yaw)]
        return np.array(x)

    def write(self, state, x: np.ndarray) -> None:
        """Set an OMPL state to x."""
        if not self._compound:
            for i in range(self.n_real):
                state[i] = float(x[i])
            return
        offset = 1 if self.n_real else 0
        for i in range(self.n_real):
            state[0][i] = float(x[i])
        for k in range(self.n_angle):
            state[offset + k].value = float(x[self.n_real + k])
        block = [float(v) for v in x[self.n_real + self.n_angle:]]
        if self.base_kind == "SE3":
            pose = state[offset + self.n_angle]
            pose.setXYZ(*block[:3])
            r = pose.rotation()
            r.x, r.y, r.z, r.w = block[3:]
        elif self.base_kind == "SE2":
            pose = state[offset + self.n_angle]
            pose.setXY(*block[:2])
            pose.setYaw(float(np.arctan2(block[3], block[2])))

    def state(self, x: np.ndarray):
        """A new OMPL state holding x (owned by the space)."""
        s = self.space.allocState()
        self.write(s, x)
        return s

    def unwrap(self, xs: np.ndarray) -> np.ndarray:
        """Waypoints x (K x dim) with each angle made continuous along the path (steps of at most π),
        and a free flyer's quaternions on one hemisphere (q and −q: the same rotation)."""
        xs = np.array(xs, dtype=float)
        if self.n_angle:
            xs[:, self.n_real:self.n_real + self.n_angle] = np.unwrap(xs[:, self.n_real:self.n_real + self.n_angle],
                                                                      axis=0)
        if self.base_kind == "SE3":
            quaternions = xs[:, -4:]
            for k in range(1, len(xs)):
                if quaternions[k] @ quaternions[k - 1] < 0:
                    quaternions[k] *= -1.0
        return xs

    def q_path(self, xs: np.ndarray) -> np.ndarray:
        return np.array([self.to_q(x) for x in xs])

    def tangent(self, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
        """q1 ⊖ q0 on the planned coordinates (rad or m)."""
        return pin.difference(self.robot.model, q0, q1)[self.v_index]


def _bounds(lower, upper) -> ob.RealVectorBounds:
    bounds = ob.RealVectorBounds(len(lower))
    for i, (lo, hi) in enumerate(zip(lower, upper)):
        bounds.setLow(i, float(lo))
        bounds.setHigh(i, float(hi))
    return bounds
