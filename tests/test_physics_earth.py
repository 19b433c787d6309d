"""Earth rate: the constant against the sidereal day, the projection against hand cases."""

import math

import numpy as np
import pytest

from sim.physics.earth import OMEGA_E, axis_vector, earth_rate, earth_rate_ned

DEG = math.pi / 180.0
ARCSEC = DEG / 3600.0
DEG_PER_H = DEG / 3600.0


def test_omega_e_is_one_turn_per_sidereal_day():
    # 366.2422 turns relative to the stars in 365.2422 mean solar days of 86400 s.
    sidereal_day = 86400.0 * 365.2422 / 366.2422
    assert sidereal_day == pytest.approx(86164.09, abs=0.01)
    assert OMEGA_E == pytest.approx(2.0 * math.pi / sidereal_day, rel=2e-7)


def test_design_magnitudes_at_28_2_degrees():
    # DESIGN.md section 1: 13.256 deg/h horizontal component; 1" near east is 6.4e-5 deg/h.
    lat = 28.2 * DEG
    assert earth_rate(latitude=lat, heading=0.0) / DEG_PER_H == pytest.approx(13.256, abs=1e-3)
    near_east = earth_rate(latitude=lat, heading=90 * DEG - ARCSEC) - earth_rate(
        latitude=lat, heading=90 * DEG)
    assert near_east / DEG_PER_H == pytest.approx(6.43e-5, rel=2e-3)


@pytest.mark.parametrize("lat_deg", [0.0, 28.2, -45.0, 89.0])
def test_level_axis_hand_cases(lat_deg):
    lat = lat_deg * DEG
    horizontal = OMEGA_E * math.cos(lat)
    headings = np.array([0.0, 90.0, 180.0, 270.0, 60.0]) * DEG
    got = earth_rate(latitude=lat, heading=headings)
    want = [horizontal, 0.0, -horizontal, 0.0, horizontal * 0.5]
    assert got == pytest.approx(want, abs=1e-18)


def test_vertical_and_elevated_axis():
    lat = 28.2 * DEG
    # Axis straight up sees the vertical component Omega sin(lat) (northern hemisphere: up).
    assert earth_rate(latitude=lat, heading=0.0, elevation=90 * DEG) == pytest.approx(
        OMEGA_E * math.sin(lat), rel=1e-12)
    # Axis north raised by e: Omega (cos lat cos e + sin lat sin e) = Omega cos(lat - e).
    e = 3.0 * DEG
    assert earth_rate(latitude=lat, heading=0.0, elevation=e) == pytest.approx(
        OMEGA_E * math.cos(lat - e), rel=1e-12)
    # East axis raised by e sees only the vertical part.
    assert earth_rate(latitude=lat, heading=90 * DEG, elevation=e) == pytest.approx(
        OMEGA_E * math.sin(lat) * math.sin(e), rel=1e-9)


def test_earth_rate_vector():
    lat = 30.0 * DEG
    v = earth_rate_ned(lat)
    assert np.linalg.norm(v) == pytest.approx(OMEGA_E)
    assert v[1] == 0.0 and v[2] < 0  # points north and up in the northern hemisphere


def test_platform_tilt_hand_cases():
    lat = 28.2 * DEG
    tau = 0.5 * DEG
    # Platform axis leaning north by tau: the north-pointing axis dips by tau.
    assert earth_rate(latitude=lat, heading=0.0, tilt=tau, tilt_azimuth=0.0) == pytest.approx(
        OMEGA_E * math.cos(lat + tau), rel=1e-12)
    # Leaning north: an east-pointing axis stays level and east.
    assert earth_rate(latitude=lat, heading=90 * DEG, tilt=tau,
                      tilt_azimuth=0.0) == pytest.approx(0.0, abs=1e-18)
    # Leaning east: the east-pointing axis dips by tau and sees -Omega sin(lat) sin(tau).
    assert earth_rate(latitude=lat, heading=90 * DEG, tilt=tau,
                      tilt_azimuth=90 * DEG) == pytest.approx(
        -OMEGA_E * math.sin(lat) * math.sin(tau), rel=1e-9)


def test_tilted_axes_are_unit_and_in_the_tilted_plane():
    tau, az = 2.0 * DEG, 33.0 * DEG
    up = np.array([math.sin(tau) * math.cos(az), math.sin(tau) * math.sin(az), -math.cos(tau)])
    v = axis_vector(np.linspace(0, 2 * math.pi, 13), tilt=tau, tilt_azimuth=az)
    assert np.linalg.norm(v, axis=1) == pytest.approx(np.ones(13))
    assert v @ up == pytest.approx(np.zeros(13), abs=1e-15)
    # Straight up in the platform frame is the platform's axis.
    assert axis_vector(0.0, elevation=90 * DEG, tilt=tau, tilt_azimuth=az) == pytest.approx(up)
