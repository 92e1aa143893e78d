"""Robot: a Pinocchio model with its data, geometry, named frames and postures.

``Robot.update(q)`` runs the one Pinocchio pass that a control step needs (forward
kinematics, joint Jacobians, frame placements); tasks and constraints then read frame
placements and Jacobians from it. Nothing is stored on the Pinocchio objects themselves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np
import pinocchio as pin

from . import catalog
from .obstacles import ObstacleSet
from .robot_spec import check_kind
from .errors import (DimensionError, FileFormatError, InvalidSettingError, NonFiniteError, as_array, as_list, as_vector, check_instance,
                     check_name, check_positive, check_rng, unknown_name)

_INFINITE = 1e300  # Pinocchio marks "no limit" with +-DBL_MAX
_FLOAT = np.dtype(np.float64)
# check_q's tolerance on a unit block b is |‖b‖² − 1| ≤ 2e-3; |‖b‖ − 1| < _UNIT_FAST implies it
# (‖b‖² − 1 = (‖b‖ − 1)(‖b‖ + 1)), so Pinocchio's isNormalized at _UNIT_FAST passes only what it passes
_UNIT_FAST = 9.99e-4
# The joints whose unit block (_unit_norm_block) is the one Pinocchio's normalize / isNormalized take
_PIN_UNIT_JOINTS = {"JointModelFreeFlyer", "JointModelSpherical", "JointModelPlanar", "JointModelRUBX",
                    "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned"}
# Joint types that, as a root joint (parent: the world), make a floating base: they move the whole
# robot (position and heading) rather than one link of it
FLOATING_BASE_JOINT_TYPES = ("JointModelFreeFlyer", "JointModelPlanar", "JointModelTranslation")
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class JointLimits:
    """Position limits of the bounded coordinates.

    ``q_index[k]`` and ``v_index[k]`` locate coordinate k in q and in v; only joints whose
    configuration is a vector space (revolute with limits, prismatic) have bounds.
    Continuous joints and free flyers are unbounded. Units: rad or m.
    """

    q_index: np.ndarray
    v_index: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


class Robot:
    """A kinematic model and the state of its last `update`.

    Args:
        model: the Pinocchio model (not modified).
        name: a display name.
        geometry: callable returning ``(collision_model, visual_model)``, called on first
            use so that IK without collision or display never parses meshes.
        srdf: path of an SRDF file with reference postures and disabled collision pairs.
        postures: name -> configuration, added to those of the SRDF.
        end_effectors: role -> frame name.
        home: name of the default posture.
        collision_geometry: the shapes of the real-time collision geometry that the collision
            layer builds (``ik_toolkit.collision.CollisionModel.of(robot)``): ``"convex"`` hulls,
            ``"capsule"`` or the original ``"mesh"`` (``ik_toolkit.robot_spec.GEOMETRY_KINDS``).
    """

    def __init__(
        self,
        model: pin.Model,
        *,
        name: str = "robot",
        geometry: Callable[[], tuple[pin.GeometryModel, pin.GeometryModel]] | None = None,
        srdf: str | Path | None = None,
        postures: dict[str, Sequence[float]] | None = None,
        end_effectors: dict[str, str] | None = None,
        home: str | None = None,
        collision_geometry: str = "convex",
    ) -> None:
        check_instance(model, pin.Model, "Robot model")
        check_name(name, "Robot name")
        for what, value in (("postures", postures), ("end_effectors", end_effectors)):
            if value is not None and not isinstance(value, dict):
                raise InvalidSettingError(f"{what} must be a dict, got {type(value).__name__}")
        self.model = model
        self.data = model.createData()
        self.name = name
        self.srdf = str(srdf) if srdf else None
        self._geometry_loader = geometry
        self._geometry: tuple[pin.GeometryModel, pin.GeometryModel] | None = None
        self._frame_names = [f.name for f in model.frames]
        self._frame_ids = {}
        for i, n in enumerate(self._frame_names):  # first occurrence wins, as in Pinocchio
            self._frame_ids.setdefault(n, i)
        self._unit_blocks = [(j, b) for j in range(1, model.njoints) if (b := _unit_norm_block(model.joints[j])) is not None]
        # Pinocchio's own normalisation takes exactly these blocks (check_q's fast path)
        self._pin_normalizes = all(model.joints[j].shortname() in _PIN_UNIT_JOINTS for j, _ in self._unit_blocks)
        self.postures: dict[str, np.ndarray] = {}
        if self.srdf:
            self.postures.update(_srdf_postures(model, self.srdf))
        for key, value in (postures or {}).items():
            self.postures[key] = self.check_q(value, f"posture '{key}'")
        self.end_effectors: dict[str, str] = {}
        for frame in (end_effectors or {}).values():
            self.frame_id(frame)
        self.end_effectors = dict(end_effectors or {})
        if home is None:
            home = "home" if "home" in self.postures else None
        elif home not in self.postures:
            raise unknown_name(f"posture of robot '{name}' for home", home, self.postures)
        self._home_name = home
        self.limits = _joint_limits(model)
        # (a URDF velocity limit of 0 or none means no limit)
        self.velocity_limit = np.where((np.abs(model.velocityLimit) < _INFINITE) & (model.velocityLimit > 0), model.velocityLimit, np.inf)
        #: root joints that move the whole robot in the world (free flyer, planar, 3-D translation),
        #: found by joint type, never by name
        self.floating_base_joints = [
            j for j in range(1, model.njoints)
            if model.joints[j].shortname() in FLOATING_BASE_JOINT_TYPES and model.parents[j] == 0
        ]
        self._q: np.ndarray | None = None
        self._q_key: bytes | None = None  # q of the last full update (Jacobians valid)
        self._placements_key: bytes | None = None  # q of the last update (placements valid)
        self._com_valid = False
        self._com_jacobian: np.ndarray | None = None
        self.collision_geometry = check_kind(collision_geometry)
        self.obstacles = ObstacleSet()  # the robot's world, shared with its copies

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_urdf(
        cls,
        urdf: str | Path,
        srdf: str | Path | None = None,
        floating_base: bool = False,
        package_dirs: Sequence[str] | None = None,
        name: str | None = None,
        **kwargs,
    ) -> "Robot":
        """Load any URDF (continuous joints give nq != nv).

        Args:
            urdf: path to the URDF file.
            srdf: optional SRDF (reference postures, disabled collision pairs).
            floating_base: add a free-flyer root joint (quaternion x y z w in q).
            package_dirs: folders resolving ``package://`` mesh URIs; defaults to the
                URDF's grandparent folders and example-robot-data.
        """
        from .files import as_path

        urdf = as_path(urdf, "urdf")
        if not urdf.is_file():
            raise FileNotFoundError(f"URDF not found: {urdf}")
        if srdf is not None and not as_path(srdf, "srdf").is_file():
            raise FileNotFoundError(f"SRDF not found: {srdf}")
        if floating_base:
            model = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
        else:
            model = pin.buildModelFromUrdf(str(urdf))
        dirs = [str(as_path(d, "package_dirs entry")) for d in as_list(package_dirs or [], "package_dirs", "folders")]
        if package_dirs is None:
            dirs = [str(p) for p in urdf.resolve().parents[:4]]
            try:
                dirs += catalog.package_dirs()
            except FileNotFoundError:
                pass

        def geometry() -> tuple[pin.GeometryModel, pin.GeometryModel]:
            collision = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.COLLISION, package_dirs=dirs)
            visual = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.VISUAL, package_dirs=dirs)
            collision.addAllCollisionPairs()
            if srdf is not None:
                pin.removeCollisionPairs(model, collision, str(srdf))
            return collision, visual

        return cls(model, name=name or urdf.stem, geometry=geometry, srdf=srdf, **kwargs)

    @classmethod
    def from_dh(cls, rows, **kwargs) -> "Robot":
        """Serial arm from Denavit-Hartenberg rows; see :func:`ik_toolkit.dh.build_dh_model`."""
        from .dh import build_dh_model

        model, geometry = build_dh_model(rows, **{k: kwargs.pop(k) for k in ("lower", "upper", "velocity", "link_radius") if k in kwargs})
        kwargs.setdefault("end_effectors", {"tool": "ee"})
        kwargs.setdefault("name", "dh_arm")
        return cls(model, geometry=geometry, **kwargs)

    # ------------------------------------------------------------------ naming
    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    @property
    def frame_names(self) -> list[str]:
        return list(self._frame_names)

    def frame_id(self, name: str | int) -> int:
        """Index of frame `name`, or of the frame of an end-effector role (``"tool"``); unknown
        names raise UnknownNameError with the closest frames and roles."""
        if isinstance(name, (int, np.integer)):
            if not 0 <= name < len(self._frame_names):
                raise unknown_name("frame index", str(name), [str(i) for i in range(len(self._frame_names))])
            return int(name)
        try:
            return self._frame_ids[name]
        except (KeyError, TypeError):
            pass
        if isinstance(name, str) and name in self.end_effectors:
            return self._frame_ids[self.end_effectors[name]]
        raise unknown_name(f"frame of robot '{self.name}'", str(name), self._frame_names, self.end_effectors)

    def joint_id(self, name: str) -> int:
        """Index of joint `name` (UnknownNameError with suggestions otherwise)."""
        names = list(self.model.names)
        if not isinstance(name, str) or name not in names[1:]:
            raise unknown_name(f"joint of robot '{self.name}'", name, names[1:])
        return names.index(name)

    @property
    def home(self) -> np.ndarray:
        """The default posture: the catalog's home, else the neutral configuration."""
        if self._home_name is not None:
            return self.postures[self._home_name].copy()
        return pin.neutral(self.model)

    @property
    def has_floating_base(self) -> bool:
        return bool(self.floating_base_joints)

    @property
    def floating_base_v_index(self) -> np.ndarray:
        """Velocity indices that belong to the floating-base root joints (found by joint type)."""
        idx = [np.arange(self.model.idx_vs[j], self.model.idx_vs[j] + self.model.nvs[j]) for j in self.floating_base_joints]
        return np.concatenate(idx) if idx else np.zeros(0, dtype=int)

    # ------------------------------------------------------------------ geometry
    def _load_geometry(self) -> tuple[pin.GeometryModel, pin.GeometryModel]:
        if self._geometry is None:
            if self._geometry_loader is None:
                self._geometry = (pin.GeometryModel(), pin.GeometryModel())
            else:
                self._geometry = self._geometry_loader()
        return self._geometry

    @property
    def collision_model(self) -> pin.GeometryModel:
        """Collision geometry as in the URDF, with the SRDF-disabled pairs removed."""
        return self._load_geometry()[0]

    @property
    def visual_model(self) -> pin.GeometryModel:
        return self._load_geometry()[1]

    # ------------------------------------------------------------------ configurations
    def check_q(self, q, what: str = "q") -> np.ndarray:
        """Validated float copy of `q` (size nq, finite, unit quaternions for free flyers)."""
        arr = q if type(q) is np.ndarray and q.dtype is _FLOAT else as_array(q, what)  # (`is`: dtypes are singletons)
        if arr.shape != (self.nq,):
            raise DimensionError(f"{what} has shape {arr.shape}, expected ({self.nq},) = nq of robot '{self.name}'")
        if not math.isfinite(arr.dot(arr)):  # (the method: np.dot adds its dispatch, 0.25 µs)
            raise NonFiniteError(f"{what} contains NaN or inf")
        if not self._unit_blocks:
            return arr if arr is not q else arr.copy()
        if self._pin_normalizes and pin.isNormalized(self.model, arr, _UNIT_FAST):
            # every block within the tolerance: one C++ call normalises them all, in a copy (b / ‖b‖,
            # as below; the per-block loop costs 5 µs on three continuous joints)
            return pin.normalize(self.model, arr)
        arr = arr.copy()
        for j, block in self._unit_blocks:
            b = arr[block]
            norm2 = float(np.dot(b, b))
            if abs(norm2 - 1.0) > 2e-3:  # (‖b‖ off 1 by more than 1e-3)
                raise NonFiniteError(
                    f"{what}: joint '{self.model.names[j]}' needs a unit quaternion / (cos, sin) pair, norm is {math.sqrt(norm2):.6g}"
                )
            if norm2 != 1.0:
                b /= math.sqrt(norm2)
        return arr

    def check_v(self, v, what: str = "v") -> np.ndarray:
        """Validated float copy of a tangent vector (size nv, finite)."""
        return as_vector(v, self.nv, what)

    def neutral(self) -> np.ndarray:
        return pin.neutral(self.model)

    def random_configuration(self, rng: np.random.Generator | None = None, margin: float = 0.0, clip: float = np.pi) -> np.ndarray:
        """Uniform configuration within the limits.

        Bounded coordinates are drawn in [lower, upper] clipped to +-`clip` and shrunk by
        the fraction `margin` of their range; unbounded revolute/continuous joints in
        [-clip, clip]; free-flyer and planar positions in [-1, 1] m with a uniform rotation.
        """
        if not isinstance(rng, np.random.Generator):
            rng = np.random.default_rng(check_rng(rng))
        margin = check_positive(margin, "margin", allow_zero=True)
        if margin >= 0.5:
            raise InvalidSettingError(f"margin is a fraction of each range kept free at both ends: in [0, 0.5), got {margin!r}")
        clip = check_positive(clip, "clip (rad, m)")
        q = pin.neutral(self.model)
        for j in range(1, self.model.njoints):
            jm = self.model.joints[j]
            iq, nq = jm.idx_q, jm.nq
            if jm.shortname() == "JointModelFreeFlyer":
                q[iq:iq + 3] = rng.uniform(-1, 1, 3)
                quat = rng.normal(size=4)
                q[iq + 3:iq + 7] = quat / np.linalg.norm(quat)
            elif jm.shortname() == "JointModelPlanar":  # x, y, cos θ, sin θ
                a = rng.uniform(-np.pi, np.pi)
                q[iq:iq + 4] = *rng.uniform(-1, 1, 2), np.cos(a), np.sin(a)
            elif nq == 2 and jm.nv == 1:  # continuous
                a = rng.uniform(-clip, clip)
                q[iq:iq + 2] = np.cos(a), np.sin(a)
            elif nq == jm.nv:
                lo = np.maximum(self.model.lowerPositionLimit[iq:iq + nq], -clip)
                hi = np.minimum(self.model.upperPositionLimit[iq:iq + nq], clip)
                span = hi - lo
                q[iq:iq + nq] = rng.uniform(lo + margin * span, hi - margin * span)
        return q

    def configuration(self, joints: dict[str, object], base=None) -> np.ndarray:
        """A configuration q (size nq) from joint names: ``{"elbow_joint": 1.2, ...}``.

        Joints not named keep their value in `base` (default: the home posture). A joint's value
        is read by its type, from its sizes: a 1-dof joint takes a number (rad or m); a joint whose
        q is not a vector space (continuous, planar, spherical, free flyer) takes either its nq
        coordinates as Pinocchio stores them (cos/sin, a unit quaternion x y z w) or nv numbers
        with its rotation as an angle or a rotation vector (rad): the angle of a continuous joint,
        (x, y, θ) of a planar one, (x, y, z, rotation vector) of a free flyer. A free flyer also
        takes a pinocchio.SE3. Unknown names are answered with the closest joint names.
        """
        if not isinstance(joints, Mapping):
            raise InvalidSettingError(f"configuration takes a dict joint name -> value, got {type(joints).__name__}")
        q = self.home if base is None else self.check_q(base, "base configuration")
        model = self.model
        units = dict(self._unit_blocks)
        for name, value in dict(joints).items():
            j = self.joint_id(name)
            jm = model.joints[j]
            what = f"value of joint '{name}'"
            if isinstance(value, pin.SE3):
                if jm.shortname() != "JointModelFreeFlyer":
                    raise DimensionError(f"{what} is an SE3, but the joint is not a free flyer ({jm.shortname()})")
                value = pin.SE3ToXYZQUAT(value)
            arr = as_vector(value, None, what) if np.ndim(value) else as_vector([value], 1, what)
            if arr.size == jm.nq:
                q[jm.idx_q:jm.idx_q + jm.nq] = arr
            elif arr.size == jm.nv and j in units:  # linear coordinates, then an angle or a rotation vector
                lead = jm.nv - (units[j].stop - units[j].start - 1)
                q[jm.idx_q:jm.idx_q + lead] = arr[:lead]
                angle = arr[lead:]
                q[units[j]] = [math.cos(angle[0]), math.sin(angle[0])] if angle.size == 1 \
                    else pin.Quaternion(pin.exp3(angle)).coeffs()
            else:
                sizes = f"{jm.nq}" if jm.nq == jm.nv else f"{jm.nq} (coordinates) or {jm.nv} (with angles)"
                raise DimensionError(f"{what} has {arr.size} numbers; the joint ({jm.shortname()}) takes {sizes}")
        return self.check_q(q, "configuration")

    def clip_to_limits(self, q: np.ndarray) -> np.ndarray:
        """Project the bounded coordinates of `q` onto their limits (in place, returned)."""
        if not (isinstance(q, np.ndarray) and q.dtype == np.float64 and q.shape == (self.nq,)):
            raise DimensionError(f"clip_to_limits works in place on a float array of shape ({self.nq},), got {_describe(q)}")
        lim = self.limits
        # np.minimum / np.maximum: np.clip's wrapper costs about 8 µs, a closed-form solve's tenth
        q[lim.q_index] = np.minimum(np.maximum(q[lim.q_index], lim.lower), lim.upper)
        return q

    def within_limits(self, q: np.ndarray, tol: float = 0.0) -> bool:
        q = self.check_q(q)
        lim = self.limits
        x = q[lim.q_index]
        return bool(np.all(x >= lim.lower - tol) and np.all(x <= lim.upper + tol))

    def limit_violations(self, q: np.ndarray, tol: float = 0.0) -> list[str]:
        """The coordinates of `q` outside their position limits by more than `tol` (rad or m), as
        ``"joint = value not in [lower, upper]"`` texts (empty when q is within the limits)."""
        lim = self.limits
        x = q[lim.q_index]
        out = np.flatnonzero((x < lim.lower - tol) | (x > lim.upper + tol))
        if not out.size:
            return []
        joint_of_q = np.repeat(np.arange(self.model.njoints), list(self.model.nqs))
        names = [self.model.names[int(joint_of_q[i])] for i in lim.q_index[out]]
        return [f"{n} = {x[k]:.6g} not in [{lim.lower[k]:.6g}, {lim.upper[k]:.6g}]" for n, k in zip(names, out)]

    def integrate(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """q ⊕ dq on the configuration manifold (dq in the tangent space, rad or m)."""
        return pin.integrate(self.model, self.check_q(q), self.check_v(dq, "dq"))

    def difference(self, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
        """q1 ⊖ q0: the tangent vector taking q0 to q1."""
        return pin.difference(self.model, self.check_q(q0, "q0"), self.check_q(q1, "q1"))

    # ------------------------------------------------------------------ kinematics
    def update(self, q: np.ndarray, copy: bool = True, jacobians: bool = True) -> "Robot":
        """Forward kinematics and joint Jacobians at `q` (cached).

        A frame's placement is computed when asked for (``frame_placement``, the tasks): a
        step reads a few of Talos' 121 frames. The centre of mass and its Jacobian are
        computed on first request after an update.
        `q` is assumed valid here (hot path); public entry points validate with check_q.
        ``copy=False`` keeps `q` itself as ``robot.q`` (for callers that own it and never
        modify it, like the solvers after check_q). ``jacobians=False``: joint placements only
        (about a third of the cost on Talos), for residual-only evaluations
        (``Task.residual``); Jacobians read afterwards are stale until a full update.
        """
        key = q.tobytes()
        if key == self._q_key or (not jacobians and key == self._placements_key):
            return self
        if jacobians:
            pin.computeJointJacobians(self.model, self.data, q)
        else:
            pin.forwardKinematics(self.model, self.data, q)
        self._q = np.array(q, dtype=float) if copy else q
        self._q_key = key if jacobians else None
        self._placements_key = key
        self._com_valid = False
        return self

    @property
    def q(self) -> np.ndarray:
        """Configuration of the last update."""
        if self._q is None:
            raise RuntimeError("Robot.update(q) has not been called yet")
        return self._q

    def frame_placement(self, frame: int | str) -> pin.SE3:
        """oMf: pose of the frame in the world at the last update (a reference into the robot's
        data, placed now: copy it, ``pin.SE3(...)``, to keep it past the next update)."""
        fid = frame if isinstance(frame, (int, np.integer)) else self.frame_id(frame)
        pin.updateFramePlacement(self.model, self.data, fid)
        return self.data.oMf[fid]

    def frame_jacobian(self, frame: int | str, reference: pin.ReferenceFrame = LWA) -> np.ndarray:
        """6 x nv frame Jacobian [linear; angular] at the last update.

        ``LOCAL_WORLD_ALIGNED`` (default): velocity of the frame origin and angular velocity,
        both in world axes. ``LOCAL``: both in the frame's own axes.
        """
        fid = frame if isinstance(frame, (int, np.integer)) else self.frame_id(frame)
        return pin.getFrameJacobian(self.model, self.data, fid, reference)

    def _update_com(self) -> None:
        if not self._com_valid:
            self._com_jacobian = pin.jacobianCenterOfMass(self.model, self.data, self.q, False)
            self._com_valid = True

    def com(self) -> np.ndarray:
        """Centre of mass in the world (m) at the last update."""
        self._update_com()
        return self.data.com[0]

    def com_jacobian(self) -> np.ndarray:
        """3 x nv Jacobian of the centre of mass (world axes)."""
        self._update_com()
        return self._com_jacobian

    def frame_pose(self, q, frame: str | int) -> pin.SE3:
        """World pose of `frame` at configuration `q` (a copy)."""
        q = self.check_q(q)
        fid = self.frame_id(frame)
        self.update(q)
        return pin.SE3(pin.updateFramePlacement(self.model, self.data, fid))

    # ------------------------------------------------------------------ obstacles (the robot's world)
    def add_obstacle(self, name: str, geometry, placement: pin.SE3) -> None:
        """Add a convex coal shape (Sphere, Box, Capsule, Cylinder, Convex...) at `placement` (world ← obstacle)."""
        self.obstacles.add(name, geometry, placement)

    def move_obstacle(self, name: str, placement: pin.SE3) -> None:
        """New pose of obstacle `name` (world ← obstacle); cheap enough for every control step."""
        self.obstacles.move(name, placement)

    def remove_obstacle(self, name: str) -> None:
        self.obstacles.remove(name)

    def copy(self) -> "Robot":
        """An independent Robot over the same (immutable) model, with its own data."""
        other = Robot.__new__(Robot)
        other.__dict__.update(self.__dict__)
        other.data = self.model.createData()
        other._q = None
        other._q_key = other._placements_key = None
        other._com_valid = False
        return other

    def __repr__(self) -> str:
        return f"Robot('{self.name}', nq={self.nq}, nv={self.nv}, floating_base={self.has_floating_base})"


def as_robot(robot, what: str = "robot") -> Robot:
    """`robot` if it is a Robot; else an error saying how to make one (not Pinocchio's or an AttributeError)."""
    if not isinstance(robot, Robot):
        hint = " (load it: ik_toolkit.load_robot(name))" if isinstance(robot, str) else ""
        raise InvalidSettingError(f"{what} must be an ik_toolkit Robot, got {type(robot).__name__}{hint}")
    return robot


def load_robot(name: str) -> Robot:
    """Load a catalog robot by name: ``"ur5"``, ``"panda"``, ``"talos"``."""
    spec = catalog.get_spec(check_name(name, "robot name"))
    root = catalog.example_robot_data_dir()
    srdf = root / spec.srdf if spec.srdf else None
    return Robot.from_urdf(
        root / spec.urdf,
        srdf=srdf,
        floating_base=spec.floating_base,
        package_dirs=catalog.package_dirs(),
        name=spec.name,
        postures=spec.postures,
        end_effectors=spec.end_effectors,
        home=spec.home,
        collision_geometry=spec.collision_geometry,
    )


def _describe(x) -> str:
    return f"shape {x.shape}, dtype {x.dtype}" if isinstance(x, np.ndarray) else type(x).__name__


def _unit_norm_block(jm) -> slice | None:
    """The coordinates of a joint that must have unit norm (quaternion or cos/sin pair)."""
    if jm.nq == jm.nv:
        return None
    size = 4 if jm.shortname() in ("JointModelFreeFlyer", "JointModelSpherical") else 2
    return slice(jm.idx_q + jm.nq - size, jm.idx_q + jm.nq)


def _joint_limits(model: pin.Model) -> JointLimits:
    q_idx, v_idx, lo, hi = [], [], [], []
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.nq != jm.nv:
            continue  # continuous joints, free flyers, spherical: no position bounds
        for k in range(jm.nq):
            iq, iv = jm.idx_q + k, jm.idx_v + k
            low, up = model.lowerPositionLimit[iq], model.upperPositionLimit[iq]
            if abs(low) < _INFINITE and abs(up) < _INFINITE and low < up:
                q_idx.append(iq)
                v_idx.append(iv)
                lo.append(low)
                hi.append(up)
    return JointLimits(np.array(q_idx, dtype=int), np.array(v_idx, dtype=int), np.array(lo), np.array(hi))


def _srdf_postures(model: pin.Model, srdf: str) -> dict[str, np.ndarray]:
    """The SRDF's group states. The file is parsed first: a damaged SRDF is an error now
    (Pinocchio would return no posture without a word). Joints of a state that the model lacks
    are skipped, as Pinocchio does (example-robot-data pairs full-body SRDFs with partial URDFs)."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(srdf).getroot()
    except (ET.ParseError, OSError) as exc:
        raise FileFormatError(f"SRDF {srdf} cannot be read: {exc}") from exc
    if root.find("group_state") is None:
        return {}
    # loadReferenceConfigurations writes into model.referenceConfigurations: use a copy so
    # the caller's model is left untouched.
    scratch = pin.Model(model)
    try:
        pin.loadReferenceConfigurations(scratch, srdf, False)
    except Exception as exc:  # Pinocchio's message, with the file named
        raise FileFormatError(f"SRDF {srdf}: its group states cannot be loaded: {exc}") from exc
    return {str(e.key()): np.array(e.data(), dtype=float) for e in scratch.referenceConfigurations}
