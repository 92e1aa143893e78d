"""Motion profiles MP: [0, 1] → [0, 1] with MP(0) = 0 and MP(1) = 1 (Toussaint, slides 41-43).

An interpolation between x0 and x_T over a duration T reads ``x(t) = x0 + MP(t/T) (x_T − x0)``,
so ``ẋ = MP'(s)/T · (x_T − x0)`` and ``ẍ = MP''(s)/T² · (x_T − x0)``. Each profile gives MP,
MP' and MP'' (dimensionless, per unit of s) and their peaks ``peak_velocity = max |MP'|`` and
``peak_acceleration = max |MP''|``, which is all that time scaling needs:
the fastest duration under |ẋ| ≤ v and |ẍ| ≤ a is ``max(MP'_max |Δ|/v, √(MP''_max |Δ|/a))``.

Outside [0, 1], s is clipped: the motion rests at its end values (zero derivatives).

- :data:`linear` (ramp) MP = s: constant velocity, infinite acceleration at both ends.
- :data:`sine` MP = ½[1 − cos πs]: Toussaint's compromise between peak velocity and acceleration.
- :data:`quintic` MP = 10s³ − 15s⁴ + 6s⁵: minimum jerk, zero velocity and acceleration at the ends.
- :class:`Trapezoidal`: constant acceleration, cruise, constant deceleration (bang-coast-bang);
  :meth:`Trapezoidal.fastest` picks the shape that is fastest under velocity and
  acceleration bounds.
"""

from __future__ import annotations

import numpy as np

from .errors import InvalidSettingError, NonFiniteError, check_positive, unknown_name

__all__ = ["Profile", "Linear", "Sine", "Quintic", "Trapezoidal", "linear", "ramp", "sine", "quintic",
           "trapezoidal", "get_profile"]


class Profile:
    """Base class: subclasses implement ``_position``, ``_velocity`` and ``_acceleration`` on s ∈ [0, 1].

    Attributes:
        name: short name.
        peak_velocity: max over [0, 1] of |MP'(s)|.
        peak_acceleration: max over [0, 1] of |MP''(s)| (inf for the ramp).
    """

    name = "profile"
    peak_velocity = 1.0
    peak_acceleration = np.inf

    def __call__(self, s):
        """MP(s); s scalar or array, clipped to [0, 1]."""
        x, scalar = _as_parameter(s)
        return _shape(self._position(np.clip(x, 0.0, 1.0)), scalar)

    def velocity(self, s):
        """MP'(s) = dMP/ds (zero outside [0, 1])."""
        x, scalar = _as_parameter(s)
        return _shape(np.where((x >= 0) & (x <= 1), self._velocity(np.clip(x, 0.0, 1.0)), 0.0), scalar)

    def acceleration(self, s):
        """MP''(s) = d²MP/ds² (zero outside [0, 1])."""
        x, scalar = _as_parameter(s)
        return _shape(np.where((x >= 0) & (x <= 1), self._acceleration(np.clip(x, 0.0, 1.0)), 0.0), scalar)

    def duration(self, velocity: float, acceleration: float = np.inf) -> float:
        """Shortest duration T (s) of a unit move with |ṡ| ≤ velocity (1/s) and |s̈| ≤ acceleration (1/s²).

        For a move of Δ with per-coordinate bounds v_i, a_i use velocity = min v_i/|Δ_i| and
        acceleration = min a_i/|Δ_i|.
        """
        velocity = check_positive(velocity, "velocity bound (1/s)")
        acceleration = _check_bound(acceleration, "acceleration bound (1/s²)")
        if np.isinf(self.peak_acceleration) and np.isfinite(acceleration):
            raise InvalidSettingError(f"the {self.name} profile has infinite acceleration at its ends: "
                                      "it cannot respect an acceleration bound; use sine, quintic or trapezoidal")
        return float(max(self.peak_velocity / velocity, np.sqrt(self.peak_acceleration / acceleration)))

    def _position(self, s: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _velocity(self, s: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _acceleration(self, s: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class Linear(Profile):
    """Ramp MP(s) = s: MP' = 1, MP'' = 0 inside, with velocity jumps (infinite acceleration) at the ends."""

    name = "linear"
    peak_velocity = 1.0
    peak_acceleration = np.inf

    def _position(self, s):
        return s

    def _velocity(self, s):
        return np.ones_like(s)

    def _acceleration(self, s):
        return np.zeros_like(s)


class Sine(Profile):
    """MP(s) = ½[1 − cos πs]; MP' = (π/2) sin πs (peak π/2), MP'' = (π²/2) cos πs (peak π²/2)."""

    name = "sine"
    peak_velocity = np.pi / 2
    peak_acceleration = np.pi ** 2 / 2

    def _position(self, s):
        return 0.5 * (1.0 - np.cos(np.pi * s))

    def _velocity(self, s):
        return 0.5 * np.pi * np.sin(np.pi * s)

    def _acceleration(self, s):
        return 0.5 * np.pi ** 2 * np.cos(np.pi * s)


class Quintic(Profile):
    """Minimum jerk MP = 10s³ − 15s⁴ + 6s⁵; MP' = 30s²(1−s)² (peak 15/8), MP'' = 60s(1−s)(1−2s) (peak 10/√3)."""

    name = "quintic"
    peak_velocity = 15.0 / 8.0
    peak_acceleration = 10.0 / np.sqrt(3.0)

    def _position(self, s):
        return s ** 3 * (10.0 + s * (-15.0 + 6.0 * s))

    def _velocity(self, s):
        return 30.0 * s ** 2 * (1.0 - s) ** 2

    def _acceleration(self, s):
        return 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s)


class Trapezoidal(Profile):
    """Trapezoidal velocity: accelerate during a fraction f of the time, cruise, decelerate during f.

    With v = 1/(1 − f) (peak MP') and a = v/f (|MP''| on the ramps):
    MP = a s²/2 for s < f, v (s − f/2) while cruising, 1 − a (1 − s)²/2 for s > 1 − f.

    Args:
        accel_fraction: f in (0, ½]; ½ is the triangular (bang-bang) profile. The default 1/3
            splits the motion into equal accelerating, cruising and braking thirds.
    """

    name = "trapezoidal"

    def __init__(self, accel_fraction: float = 1.0 / 3.0):
        f = check_positive(accel_fraction, "Trapezoidal accel_fraction")
        if f > 0.5:
            raise InvalidSettingError(f"Trapezoidal accel_fraction must lie in (0, 0.5], got {accel_fraction}")
        self.accel_fraction = f
        self.peak_velocity = 1.0 / (1.0 - f)
        self.peak_acceleration = self.peak_velocity / f

    @classmethod
    def fastest(cls, velocity: float, acceleration: float) -> tuple["Trapezoidal", float]:
        """The minimum-time trapezoid of a unit move and its duration T (s).

        Bounds on the normalised rate: |ṡ| ≤ velocity (1/s), |s̈| ≤ acceleration (1/s²).
        If the cruise speed is reached (velocity² < acceleration): T = 1/v + v/a and
        f = (v/a)/T; otherwise the triangle T = 2/√a, f = ½.
        """
        v = check_positive(velocity, "velocity bound (1/s)")
        a = check_positive(acceleration, "acceleration bound (1/s²)")
        if v * v < a:  # then f = v²/(a + v²) < ½
            return cls(v * v / (a + v * v)), 1.0 / v + v / a
        return cls(0.5), 2.0 / np.sqrt(a)

    def _position(self, s):
        f, v, a = self.accel_fraction, self.peak_velocity, self.peak_acceleration
        return np.where(s < f, 0.5 * a * s ** 2, np.where(s > 1.0 - f, 1.0 - 0.5 * a * (1.0 - s) ** 2, v * (s - 0.5 * f)))

    def _velocity(self, s):
        f, v, a = self.accel_fraction, self.peak_velocity, self.peak_acceleration
        return np.where(s < f, a * s, np.where(s > 1.0 - f, a * (1.0 - s), v))

    def _acceleration(self, s):
        f, a = self.accel_fraction, self.peak_acceleration
        return np.where(s < f, a, np.where(s > 1.0 - f, -a, 0.0))

    def __repr__(self) -> str:
        return f"Trapezoidal(accel_fraction={self.accel_fraction:.6g})"


linear = Linear()
ramp = linear
sine = Sine()
quintic = Quintic()
trapezoidal = Trapezoidal()

_BY_NAME = {"linear": linear, "ramp": linear, "sine": sine, "quintic": quintic, "minimum_jerk": quintic,
            "trapezoidal": trapezoidal}


def get_profile(profile: Profile | str) -> Profile:
    """A Profile from an instance or a name: linear (ramp), sine, quintic (minimum_jerk), trapezoidal."""
    if isinstance(profile, Profile):
        return profile
    if isinstance(profile, str) and profile in _BY_NAME:
        return _BY_NAME[profile]
    raise unknown_name("motion profile", str(profile), _BY_NAME)


def _as_parameter(s) -> tuple[np.ndarray, bool]:
    try:
        x = np.asarray(s, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidSettingError(f"profile parameter s must be numeric, got {type(s).__name__}") from exc
    if not np.all(np.isfinite(x)):
        raise NonFiniteError("profile parameter s contains NaN or inf")
    return x, x.ndim == 0


def _shape(value: np.ndarray, scalar: bool):
    return float(value) if scalar else value


def _check_bound(value: float, what: str) -> float:
    """A bound > 0 that may be inf (no bound)."""
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidSettingError(f"{what} must be a number, got {value!r}") from exc
    if np.isnan(x) or x <= 0:
        raise InvalidSettingError(f"{what} must be > 0 (inf for none), got {value!r}")
    return x
