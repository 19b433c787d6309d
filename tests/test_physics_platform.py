"""Platform and bias-table mechanics against hand-computed values and numerical integration."""

import math
import warnings

import numpy as np
import pytest

from sim.physics import table
from sim.physics.platform import PlatformModel, PlatformParams
from sim.physics.table import TableParams

DEG = math.pi / 180.0
ARCSEC = DEG / 3600.0


def model(**kw):
    return PlatformModel(PlatformParams(**kw), zero_azimuth=47.25 * DEG)


# -- platform -----------------------------------------------------------------------------------

def test_steps_to_angle_and_back():
    m = model()  # 200 full steps x 16 microsteps x 90:1
    assert m.params.steps_per_rev == 288000
    assert m.steps_to_angle(288000) == pytest.approx(2 * math.pi)
    assert m.steps_to_angle(-144000) == pytest.approx(-math.pi)
    steps = np.array([0, 1, 12345, -7, 288000 * 3 + 5])
    assert np.array_equal(m.angle_to_steps(m.steps_to_angle(steps)), steps)


def test_encoder_counts_and_index():
    m = model(index_pos=100)
    count = 2.0 * math.pi / 2**21
    assert m.params.counts_per_rev == 2**21
    assert count / ARCSEC == pytest.approx(0.618, abs=1e-3)
    angles = np.array([0.0, 0.5 * count, 1.5 * count, -0.5 * count, math.pi, 2 * math.pi])
    assert m.encoder_position(angles).tolist() == [100, 100, 101, 99, 2**20 + 100, 2**21 + 100]
    assert m.index_high(np.array([100, 101, 2**21 + 100, 99])).tolist() == [True, False, True,
                                                                           False]
    # Fractional positions (the emulator's 2^-32-count accumulator) back to angles.
    assert m.counts_to_angle(np.array([100.0, 101.5, 2**20 + 100])) == pytest.approx(
        [0.0, 1.5 * count, math.pi])
    assert m.params.counts_per_step == pytest.approx(2**21 / 288000)
    assert m.encoder_position(m.steps_to_angle(288000 // 4) + 1e-12) == 2**19 + 100


def test_graduation_error_is_a_sum_of_harmonics():
    m = model(graduation=((1, 2.0 * ARCSEC, 0.0), (3, 1.0 * ARCSEC, math.pi / 2)))
    a = np.array([0.0, math.pi / 2, math.pi, 1.0])
    want = 2.0 * ARCSEC * np.sin(a) + 1.0 * ARCSEC * np.cos(3 * a)
    assert m.graduation_error(a) == pytest.approx(want, abs=1e-18)
    assert model().graduation_error(a) == pytest.approx(np.zeros(4))
    with pytest.raises(ValueError):
        PlatformParams(graduation=((0, 1.0, 0.0),))


def test_settling_rings_after_the_last_move():
    amp, tau, f = 3.0 * ARCSEC, 0.3, 4.0
    m = model(settle_amplitude=amp, settle_time_constant=tau, settle_frequency=f)
    ends, dirs = [10.0, 30.0], [1, -1]
    t = np.array([5.0, 10.0, 10.25, 10.125, 29.9, 30.0, 30.25])
    got = m.settling(t, ends, dirs)
    ring = lambda s: amp * math.exp(-s / tau) * math.cos(2 * math.pi * f * s)  # noqa: E731
    want = [0.0, amp, ring(0.25), ring(0.125), ring(19.9), -amp, -ring(0.25)]
    assert got == pytest.approx(want, abs=1e-20)
    # One period later the ring has decayed by exp(-1 / (f tau)).
    assert m.settling(10.5, ends) / m.settling(10.25, ends) == pytest.approx(
        math.exp(-0.25 / tau))
    assert m.settling(t, []) == pytest.approx(np.zeros(t.size))


def test_no_ring_long_before_the_first_move_ends():
    """A time far before the first move's end (the status read while a long move runs): zero,
    and no overflow in exp() of the negative age (warnings are errors in the tests)."""
    m = model(settle_amplitude=3.0 * ARCSEC, settle_time_constant=0.01, settle_frequency=4.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert m.settling(np.array([0.0, 5.0]), [1000.0]) == pytest.approx([0.0, 0.0])


def test_heading_composition():
    m = model(graduation=((1, 1.0 * ARCSEC, 0.0),), settle_amplitude=2.0 * ARCSEC)
    a = m.steps_to_angle(144000)  # 180 degrees
    h = m.heading(20.0, a, move_ends=[20.0])
    want = 47.25 * DEG + math.pi + 1.0 * ARCSEC * math.sin(math.pi) + 2.0 * ARCSEC
    assert h == pytest.approx(want, abs=1e-12)
    # Wrapped into [0, 2 pi).
    assert m.heading(0.0, 320.0 * DEG) == pytest.approx(
        (47.25 + 320.0 - 360.0) * DEG + 1.0 * ARCSEC * math.sin(320.0 * DEG), abs=1e-12)
    assert 0 <= m.heading(0.0, -47.25 * DEG) < 2 * math.pi


# -- bias table ---------------------------------------------------------------------------------

def test_table_magnitudes():
    p = TableParams()
    assert p.counts_per_rev == 16384
    assert p.revolution_time == pytest.approx(2.0)
    assert p.reversal_time == pytest.approx(2 * 180.0 / 5000.0)
    assert p.overshoot / DEG == pytest.approx(180.0**2 / (2 * 5000.0))
    assert p.cycle_time == pytest.approx(2 * (16.0 + 0.072))


def test_reversal_leaves_and_returns_to_the_mark():
    p = TableParams()
    tr = p.reversal_time
    assert table.reversal_angle(0.0, p) == 0.0
    assert table.reversal_angle(tr, p) == pytest.approx(0.0, abs=1e-12)
    assert table.reversal_angle(tr / 2, p) == pytest.approx(p.overshoot)
    assert table.reversal_angle(tr / 2, p, direction=-1) == pytest.approx(-p.overshoot)
    assert table.reversal_rate(np.array([0.0, tr / 2, tr]), p) == pytest.approx(
        [p.rate, 0.0, -p.rate], abs=1e-12)


def test_profile_rate_integrates_to_angle():
    p = TableParams(turns=2)
    t = np.linspace(0.0, 2.5 * p.cycle_time, 400001)
    rate, angle = table.profile(t, p)
    # Trapezoid integral of the rate against the returned angle.
    integral = np.concatenate(([0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))))
    assert np.max(np.abs(angle - integral)) < 1e-5
    # At the mark (a multiple of 2 pi) after each half cycle; turns revolutions at the top.
    half = p.cycle_time / 2
    r, a = table.profile(np.array([half, 2 * half, 4 * p.revolution_time / 2]), p)
    assert a == pytest.approx([2 * 2 * math.pi, 0.0, 2 * 2 * math.pi], abs=1e-9)
    assert r == pytest.approx([-p.rate, p.rate, p.rate], abs=1e-9)


def test_table_encoder_and_ripple():
    p = TableParams(index_pos=5, ripple_amplitude=0.1 * DEG, ripple_harmonic=2,
                    ripple_phase=30 * DEG)
    count = 2 * math.pi / 16384
    assert table.encoder_position(np.array([0.5, 5.5, -0.5]) * count, p).tolist() == [0, 5, -1]
    assert table.index_high(np.array([5, 16389, 4]), p).tolist() == [True, True, False]
    assert table.ripple_rate(0.25 * math.pi, p) == pytest.approx(0.1 * DEG * math.sin(
        0.5 * math.pi + 30 * DEG))
    with pytest.raises(ValueError):
        TableParams(index_pos=16384)
