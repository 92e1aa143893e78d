"""Exceptions and input validation shared by the whole toolkit.

Every public entry point validates its input with these helpers *before* touching any
state, so a refused call leaves robots, tasks and solvers exactly as they were.
"""

from __future__ import annotations

import difflib
import math
import numbers
from typing import Iterable

import numpy as np
import pinocchio as pin


class IKToolkitError(ValueError):
    """Base class of the errors raised for bad input."""


class UnknownNameError(IKToolkitError, KeyError):
    """A frame, joint, robot or obstacle name that does not exist."""

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return str(self.args[0]) if self.args else ""


class DimensionError(IKToolkitError):
    """An array of the wrong shape, or not an array of real numbers (strings, None, complex)."""


class NonFiniteError(IKToolkitError):
    """NaN or inf where a finite number is required."""


class InvalidSettingError(IKToolkitError):
    """A setting outside its admissible range (negative weight, dt <= 0, ...) or of the wrong kind."""


class WorkersLostError(RuntimeError):
    """The processes or cluster workers doing the work are gone (not bad input: no IKToolkitError)."""


class FileFormatError(IKToolkitError):
    """A file that cannot be read as what it should be (damaged, truncated, another format)."""


class NoAnalyticFamilyError(IKToolkitError):
    """Closed-form IK asked of a chain whose axes do not decompose (the message says why)."""


def unknown_name(kind: str, name: str, candidates: Iterable[str], aliases: dict[str, str] | None = None) -> UnknownNameError:
    """Build an error naming `name` and suggesting the closest of `candidates`.

    aliases: other accepted names -> what they stand for (e.g. a robot's role ``tool`` -> its
    frame), suggested as ``tool (= panda_hand_tcp)``.
    """
    aliases = aliases or {}
    name = str(name)
    candidates = [str(c) for c in candidates]
    candidates += [a for a in aliases if a not in candidates]
    close = difflib.get_close_matches(name, candidates, n=5, cutoff=0.4)
    if not close:  # substring matches help for long URDF names ("gripper" -> "gripper_right_base_link")
        close = [c for c in candidates if name.lower() in c.lower()][:5]
    close = [f"{c} (= {aliases[c]})" if c in aliases else c for c in close
             if not (c in aliases and aliases[c] in close)]  # (a role next to its own frame says nothing more)
    hint = f"; closest: {', '.join(close)}" if close else f"; known: {', '.join(candidates[:20])}"
    return UnknownNameError(f"unknown {kind} '{name}'{hint}")


def as_array(value, what: str) -> np.ndarray:
    """`value` as a float array (always a copy), refusing what numpy would silently turn into
    numbers or fail on with its own message: None, strings, booleans, complex numbers, objects."""
    if value is None or isinstance(value, (str, bytes)):
        raise DimensionError(f"{what} must be numbers, got {type(value).__name__}")
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nested sequences
        raise DimensionError(f"{what} must be a numeric array, got a ragged {type(value).__name__}") from exc
    if raw.dtype.kind not in "fiu":
        kind = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "strings"}.get(raw.dtype.kind, "objects")
        if raw.dtype.kind != "O" or not _all_real(raw):
            raise DimensionError(f"{what} must be real numbers, got {kind} ({type(value).__name__})")
    try:
        return np.array(raw, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DimensionError(f"{what} must be real numbers, got {type(value).__name__}") from exc


def _all_real(raw: np.ndarray) -> bool:
    """An object array of real numbers (numpy scalars mixed with floats)."""
    return all(isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_)) for x in raw.ravel())


def as_vector(value, size: int | None, what: str) -> np.ndarray:
    """A finite float vector of length `size` (any length if None), always a copy.

    Copying matters: Pinocchio returns live views (``oMf.translation``) that would otherwise
    keep moving after being stored as a target.
    """
    arr = as_array(value, what)
    if arr.ndim == 0 and size == 1:
        arr = arr.reshape(1)
    if arr.ndim != 1 or (size is not None and arr.shape[0] != size):
        expected = f"({size},)" if size is not None else "a 1-D vector"
        raise DimensionError(f"{what} has shape {arr.shape}, expected {expected}")
    if not np.all(np.isfinite(arr)):
        raise NonFiniteError(f"{what} contains NaN or inf: {arr}")
    return arr


def check_choice(value, choices: Iterable[str], what: str) -> str:
    """`value` if it is one of `choices`, else an error naming `what` and the choices."""
    choices = tuple(choices)
    if not isinstance(value, str) or value not in choices:
        raise InvalidSettingError(f"unknown {what} {value!r}; choose one of {', '.join(choices)}")
    return value


def as_matrix(value, what: str) -> np.ndarray:
    """A finite 2-D float array (a Jacobian: a 1-D array is one row), always a copy."""
    arr = as_array(value, what)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2:
        raise DimensionError(f"{what} has shape {arr.shape}, expected a 2-D matrix")
    if not np.all(np.isfinite(arr)):
        raise NonFiniteError(f"{what} contains NaN or inf")
    return arr


def as_real(value, what: str) -> float:
    """A real number as float: ints, floats, numpy scalars and 0-d arrays; not a bool or a string
    (``float("0.01")`` and ``float(True)`` would otherwise pass)."""
    if type(value) is float:  # the common case, without the ABC check (hot in solve_ik's closed form)
        return value
    if isinstance(value, (bool, np.bool_)) or not (isinstance(value, numbers.Real) or _real_0d(value)):
        raise InvalidSettingError(f"{what} must be a number, got {value!r} ({type(value).__name__})")
    return float(value)


def _real_0d(value) -> bool:
    return isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "fiu"


def check_positive(value: float, what: str, allow_zero: bool = False) -> float:
    """Return `value` as float after checking it is a finite number > 0 (>= 0 with allow_zero)."""
    x = value if type(value) is float else as_real(value, what)  # (the common case first: solve_ik's hot path)
    if not math.isfinite(x) or x < 0 or (x == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise InvalidSettingError(f"{what} must be finite and {bound}, got {value!r}")
    return x


def check_fraction(value: float, what: str) -> float:
    """A number in (0, 1]."""
    x = check_positive(value, what)
    if x > 1:
        raise InvalidSettingError(f"{what} must lie in (0, 1], got {value!r}")
    return x


def check_int(value, what: str, minimum: int | None = None) -> int:
    """An integer (Python or numpy, not a bool), at least `minimum` when given."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise InvalidSettingError(f"{what} must be an integer, got {value!r} ({type(value).__name__})")
    if minimum is not None and value < minimum:
        raise InvalidSettingError(f"{what} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_flag(value, what: str) -> bool:
    """True or False (numpy's too); not a string such as "no", which would read as True."""
    if not isinstance(value, (bool, np.bool_)):
        raise InvalidSettingError(f"{what} must be True or False, got {value!r} ({type(value).__name__})")
    return bool(value)


def check_name(value, what: str) -> str:
    """A non-empty string."""
    if not isinstance(value, str) or not value:
        raise InvalidSettingError(f"{what} must be a non-empty string, got {value!r} ({type(value).__name__})")
    return value


def check_rng(rng, what: str = "rng"):
    """A random seed numpy accepts: None, an integer >= 0, a SeedSequence, a BitGenerator or a Generator
    (checked now, not at the first restart that draws from it)."""
    if rng is None or isinstance(rng, (np.random.SeedSequence, np.random.BitGenerator, np.random.Generator)):
        return rng
    check_int(rng, what, minimum=0)
    return rng


def as_list(value, what: str, item: str = "items") -> list:
    """A list from a list, tuple or other iterable of `item`s; None, a string, a dict or a scalar is refused."""
    if value is None or isinstance(value, (str, bytes, dict)) or not hasattr(value, "__iter__"):
        raise InvalidSettingError(f"{what} must be a list of {item}, got {type(value).__name__}")
    return list(value)


def check_instance(value, kind: type, what: str):
    """`value` if it is a `kind` (a Robot, a Task ...), else an error naming what was given."""
    if not isinstance(value, kind):
        raise InvalidSettingError(f"{what} must be {_article(kind.__name__)} {kind.__name__}, got {type(value).__name__}")
    return value


def _article(word: str) -> str:
    return "an" if word[:1].upper() in "AEIOU" else "a"


def check_weight(value, size: int, what: str) -> np.ndarray:
    """A scalar, one-element or per-row weight, broadcast to `size` rows, finite and >= 0."""
    arr = as_array(value, what)
    if arr.ndim == 0 or arr.shape == (1,):  # shape (1,) broadcasts, as in mink
        arr = np.full(size, float(arr.reshape(-1)[0]))
    if arr.shape != (size,):
        raise DimensionError(f"{what} has shape {arr.shape}, expected a scalar, (1,) or ({size},)")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise InvalidSettingError(f"{what} must be finite and >= 0, got {arr}")
    return arr


def as_se3(target, what: str) -> pin.SE3:
    """Validate an SE3 target (finite, proper rotation)."""
    if isinstance(target, np.ndarray) and target.shape == (4, 4):
        target = pin.SE3(target)
    if not isinstance(target, pin.SE3):
        raise DimensionError(f"{what} must be a pinocchio.SE3 or a 4x4 matrix, got {type(target).__name__}")
    if not (np.all(np.isfinite(target.rotation)) and np.all(np.isfinite(target.translation))):
        raise NonFiniteError(f"{what} contains NaN or inf")
    R = target.rotation
    if np.linalg.norm(R.T @ R - np.eye(3)) > 1e-6 or np.linalg.det(R) < 0:
        raise InvalidSettingError(f"{what} rotation is not a proper rotation matrix")
    return pin.SE3(target)


def _unit_quaternion(quat: pin.Quaternion, what: str) -> pin.Quaternion:
    """`quat` if its norm is 1 (to 1e-6): Pinocchio turns a zero or scaled quaternion into a
    rotation without a word (the zero one into the identity)."""
    norm = quat.norm()
    if not np.isfinite(norm):
        raise NonFiniteError(f"{what}: quaternion contains NaN or inf")
    if abs(norm - 1.0) > 1e-6:
        raise InvalidSettingError(f"{what}: quaternion (x, y, z, w) = {quat.coeffs()} has norm {norm:.6g}, not 1: "
                                  "normalise it (a zero quaternion is no rotation)")
    return quat


def as_rotation(target, what: str) -> np.ndarray:
    """A 3x3 rotation from an SE3, a unit pin.Quaternion or a matrix."""
    if isinstance(target, pin.SE3):
        return as_se3(target, what).rotation.copy()
    if isinstance(target, pin.Quaternion):
        target = _unit_quaternion(target, what).matrix()
    R = as_array(target, what)
    if R.shape != (3, 3):
        raise DimensionError(f"{what} must be a 3x3 rotation, SE3 or Quaternion, got shape {R.shape}")
    return as_se3(pin.SE3(R, np.zeros(3)), what).rotation.copy()


class OutsideLimitsError(IKToolkitError):
    """A configuration outside the joint position limits where the caller asked to refuse one."""


class ConventionWarning(UserWarning):
    """A valid setting that reads like another library's convention (e.g. Pink's per-step gains)."""
