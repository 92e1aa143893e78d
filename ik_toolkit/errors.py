"""Exceptions and input validation shared by the whole toolkit.

Every public entry point validates its input with these helpers *before* touching any
state, so a refused call leaves robots, tasks and solvers exactly as they were.
"""

from __future__ import annotations

import difflib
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
    """An array of the wrong shape."""


class NonFiniteError(IKToolkitError):
    """NaN or inf where a finite number is required."""


class InvalidSettingError(IKToolkitError):
    """A setting outside its admissible range (negative weight, dt <= 0, ...)."""


class NoAnalyticFamilyError(IKToolkitError):
    """Closed-form IK asked of a chain whose axes do not decompose (the message says why)."""


def unknown_name(kind: str, name: str, candidates: Iterable[str], aliases: dict[str, str] | None = None) -> UnknownNameError:
    """Build an error naming `name` and suggesting the closest of `candidates`.

    aliases: other accepted names -> what they stand for (e.g. a robot's role ``tool`` -> its
    frame), suggested as ``tool (= panda_hand_tcp)``.
    """
    aliases = aliases or {}
    candidates = list(candidates) + [a for a in aliases if a not in candidates]
    close = difflib.get_close_matches(name, candidates, n=5, cutoff=0.4)
    if not close:  # substring matches help for long URDF names ("gripper" -> "gripper_right_base_link")
        close = [c for c in candidates if name.lower() in c.lower()][:5]
    close = [f"{c} (= {aliases[c]})" if c in aliases else c for c in close
             if not (c in aliases and aliases[c] in close)]  # (a role next to its own frame says nothing more)
    hint = f"; closest: {', '.join(close)}" if close else f"; known: {', '.join(candidates[:20])}"
    return UnknownNameError(f"unknown {kind} '{name}'{hint}")


def as_vector(value, size: int | None, what: str) -> np.ndarray:
    """A finite float vector of length `size` (any length if None), always a copy.

    Copying matters: Pinocchio returns live views (``oMf.translation``) that would otherwise
    keep moving after being stored as a target.
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DimensionError(f"{what} must be a numeric vector, got {type(value).__name__}") from exc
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


def check_positive(value: float, what: str, allow_zero: bool = False) -> float:
    """Return `value` as float after checking it is finite and > 0 (>= 0 with allow_zero)."""
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidSettingError(f"{what} must be a number, got {value!r}") from exc
    if not np.isfinite(x) or x < 0 or (x == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise InvalidSettingError(f"{what} must be finite and {bound}, got {value!r}")
    return x


def check_weight(value, size: int, what: str) -> np.ndarray:
    """A scalar or per-row weight, broadcast to `size` rows, finite and >= 0."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(size, float(arr))
    if arr.shape != (size,):
        raise DimensionError(f"{what} has shape {arr.shape}, expected a scalar or ({size},)")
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


def as_rotation(target, what: str) -> np.ndarray:
    """A 3x3 rotation from an SE3, a pin.Quaternion or a matrix."""
    if isinstance(target, pin.SE3):
        return as_se3(target, what).rotation.copy()
    if isinstance(target, pin.Quaternion):
        target = target.matrix()
    R = np.asarray(target, dtype=float)
    if R.shape != (3, 3):
        raise DimensionError(f"{what} must be a 3x3 rotation, SE3 or Quaternion, got shape {R.shape}")
    return as_se3(pin.SE3(R, np.zeros(3)), what).rotation.copy()


class OutsideLimitsError(IKToolkitError):
    """A configuration outside the joint position limits where the caller asked to refuse one."""


class ConventionWarning(UserWarning):
    """A valid setting that reads like another library's convention (e.g. Pink's per-step gains)."""
