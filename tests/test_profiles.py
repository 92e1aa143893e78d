"""Motion profiles: boundary conditions, derivatives, peaks and the minimum-time trapezoid."""

import numpy as np
import pytest

import ik_toolkit as ikt
from ik_toolkit import profiles
from ik_toolkit.errors import InvalidSettingError, NonFiniteError, UnknownNameError

ALL = [profiles.linear, profiles.sine, profiles.quintic, profiles.trapezoidal, profiles.Trapezoidal(0.1),
       profiles.Trapezoidal(0.5)]
S = np.linspace(0.0, 1.0, 2001)


def test_profiles_is_a_module_attribute():
    assert ikt.profiles is profiles
    assert ikt.profiles.get_profile("sine") is profiles.sine
    assert profiles.get_profile("ramp") is profiles.linear
    assert profiles.get_profile("minimum_jerk") is profiles.quintic


@pytest.mark.parametrize("mp", ALL, ids=repr)
def test_boundary_conditions_and_monotonicity(mp):
    assert mp(0.0) == pytest.approx(0.0, abs=1e-15)
    assert mp(1.0) == pytest.approx(1.0, abs=1e-15)
    values = mp(S)
    assert values.shape == S.shape
    assert np.all(np.diff(values) >= -1e-15)
    assert values.min() >= 0.0 and values.max() <= 1.0 + 1e-15


@pytest.mark.parametrize("mp", ALL, ids=repr)
def test_derivatives_match_finite_differences(mp):
    h = 1e-6
    s = np.linspace(0.01, 0.99, 97)
    s = s[np.abs(s - 0.5) > 1e-3]  # keep away from kinks of the trapezoids
    if isinstance(mp, profiles.Trapezoidal):
        f = mp.accel_fraction
        s = s[(np.abs(s - f) > 1e-3) & (np.abs(s - 1 + f) > 1e-3)]
    np.testing.assert_allclose(mp.velocity(s), (mp(s + h) - mp(s - h)) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(mp.acceleration(s), (mp.velocity(s + h) - mp.velocity(s - h)) / (2 * h), atol=1e-5)
    # the velocity integrates back to MP(1) − MP(0) = 1
    assert np.trapezoid(mp.velocity(S), S) == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("mp", ALL, ids=repr)
def test_peaks_are_the_maxima(mp):
    assert np.abs(mp.velocity(S)).max() == pytest.approx(mp.peak_velocity, rel=1e-5)
    if np.isfinite(mp.peak_acceleration):
        assert np.abs(mp.acceleration(S)).max() == pytest.approx(mp.peak_acceleration, rel=1e-5)


def test_closed_forms():
    # Toussaint: MP_sin(s) = ½[1 − cos πs]
    np.testing.assert_allclose(profiles.sine(S), 0.5 * (1 - np.cos(np.pi * S)))
    np.testing.assert_allclose(profiles.linear(S), S)
    assert profiles.sine.velocity(0.5) == pytest.approx(np.pi / 2)
    assert profiles.sine.acceleration(0.0) == pytest.approx(np.pi ** 2 / 2)
    # minimum jerk: rest-to-rest with zero acceleration at both ends
    for s in (0.0, 1.0):
        assert profiles.quintic.velocity(s) == 0.0
        assert profiles.quintic.acceleration(s) == pytest.approx(0.0, abs=1e-12)
        assert profiles.sine.velocity(s) == pytest.approx(0.0, abs=1e-12)
    assert profiles.quintic(0.5) == pytest.approx(0.5)
    assert profiles.quintic.peak_velocity == 1.875
    # the 1/3-1/3-1/3 trapezoid cruises at 1.5 and accelerates at 4.5
    assert profiles.trapezoidal.peak_velocity == pytest.approx(1.5)
    assert profiles.trapezoidal.peak_acceleration == pytest.approx(4.5)
    assert profiles.trapezoidal.velocity(0.5) == pytest.approx(1.5)
    assert profiles.trapezoidal.acceleration(0.1) == pytest.approx(4.5)
    assert profiles.trapezoidal.acceleration(0.9) == pytest.approx(-4.5)


def test_outside_the_unit_interval_the_motion_rests():
    s = np.array([-0.5, 1.5])
    for mp in ALL:
        np.testing.assert_array_equal(mp(s), [0.0, 1.0])
        np.testing.assert_array_equal(mp.velocity(s), [0.0, 0.0])
        np.testing.assert_array_equal(mp.acceleration(s), [0.0, 0.0])
    assert isinstance(profiles.sine(0.3), float)


def test_duration_under_bounds():
    # move 2 rad with v ≤ 1 rad/s, a ≤ 2 rad/s²: bounds per unit of s are V = 0.5, A = 1
    assert profiles.sine.duration(0.5, 1.0) == pytest.approx(max(np.pi / 2 / 0.5, np.sqrt(np.pi ** 2 / 2)))
    assert profiles.linear.duration(0.5) == pytest.approx(2.0)
    with pytest.raises(InvalidSettingError, match="infinite acceleration"):
        profiles.linear.duration(0.5, 1.0)
    with pytest.raises(InvalidSettingError, match="velocity bound"):
        profiles.sine.duration(0.0)


def test_fastest_trapezoid():
    # cruise reached: T = 1/V + V/A, the accelerating fraction (V/A)/T
    mp, T = profiles.Trapezoidal.fastest(1.0, 4.0)
    assert T == pytest.approx(1.25)
    assert mp.accel_fraction == pytest.approx(0.2)
    assert mp.peak_velocity / T == pytest.approx(1.0)
    assert mp.peak_acceleration / T ** 2 == pytest.approx(4.0)
    assert mp.duration(1.0, 4.0) == pytest.approx(T)
    # velocity bound out of reach: the triangle T = 2/√A
    mp, T = profiles.Trapezoidal.fastest(10.0, 4.0)
    assert mp.accel_fraction == 0.5 and T == pytest.approx(1.0)
    assert mp.peak_velocity / T == pytest.approx(2.0) and mp.peak_velocity / T <= 10.0
    # and no other shape of the same family is faster under the same bounds
    for f in np.linspace(0.05, 0.5, 10):
        assert profiles.Trapezoidal(f).duration(1.0, 4.0) >= 1.25 - 1e-12


def test_bad_input():
    with pytest.raises(UnknownNameError, match="closest: sine"):
        profiles.get_profile("sinus")
    with pytest.raises(InvalidSettingError, match="accel_fraction"):
        profiles.Trapezoidal(0.7)
    with pytest.raises(InvalidSettingError, match="accel_fraction"):
        profiles.Trapezoidal(0.0)
    with pytest.raises(NonFiniteError):
        profiles.sine(np.nan)
    with pytest.raises(InvalidSettingError):
        profiles.sine("half")
