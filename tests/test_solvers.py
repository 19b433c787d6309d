"""host.solvers and host.units against analytic cases, the paper's formulas (eqs. 3-8) and
Monte-Carlo; the eq. 8 check runs the whole chain (records -> ordinary average -> solver)."""

import math

import numpy as np
import pytest

from host.estimators import ordinary_average, QUANTIZATION_VAR, NoiseModel
from host.samples import samples_from_records
from host.solvers import (LatitudeError, horizontal_earth_rate, two_position, n_position,
                          two_position_from_estimates,
                          sigma_gyro, sigma_azimuth_eq6, sigma_azimuth_eq8, eq8_terms)
from host.units import (OMEGA_E, DEG, ARCSEC, deg_per_h, from_deg_per_h, format_dms,
                        format_arcsec, parse_angle, wrap_2pi, wrap_pi, arcsec, from_arcmin,
                        counts_per_tick_to_rad_s)
from test_samples import synth_records

LAT = 28.2 * DEG
OMEGA_H = OMEGA_E * math.cos(LAT)


def ang_err(a, b):
    return abs(wrap_pi(a - b))


def rates(az0, p, bias=0.0):
    return [bias + OMEGA_H * math.cos(az0 + pi) for pi in p]


# --- units ---------------------------------------------------------------------------------

def test_units():
    # DESIGN §1: Earth rate at 28.2° is 13.256 °/h horizontally
    assert deg_per_h(OMEGA_H) == pytest.approx(13.256, abs=5e-4)
    assert from_deg_per_h(1.0) == pytest.approx(math.pi / 180 / 3600)
    assert arcsec(1 * DEG) == pytest.approx(3600) and from_arcmin(1.0) == pytest.approx(60 * ARCSEC)
    assert counts_per_tick_to_rad_s(2.0, q=3.0, clock_hz=5.0) == 30.0
    assert format_dms(12 * DEG + 3 * from_arcmin(1) + 4.5 * ARCSEC) == "12°03′04.5″"
    assert format_dms(59.96 * ARCSEC) == "0°01′00.0″"               # rounding carries
    assert format_dms(-(5 * ARCSEC)) == "-0°00′05.0″"
    assert format_dms(-1 * ARCSEC, wrap=True, decimals=0) == "359°59′59″"
    assert format_dms(2 * math.pi - 0.01 * ARCSEC, wrap=True) == "0°00′00.0″"
    assert format_arcsec(15.26 * ARCSEC) == "15.3″"
    for text, value in [("12.5", 12.5), ("12°30′", 12.5), ("12d30m36s", 12.51),
                        ("-0°00′05″", -5 / 3600), ("270", 270.0), ('1°2\'3"', 1 + 2 / 60 + 3 / 3600)]:
        assert parse_angle(text) == pytest.approx(value * DEG), text
    for bad in ("abc", "12°61′", "1.5°30′"):
        with pytest.raises(ValueError):
            parse_angle(bad)
    assert wrap_2pi(-1e-18) == 0.0 and wrap_2pi(-0.5) == pytest.approx(2 * math.pi - 0.5)
    arr = wrap_2pi(np.array([-0.5, 7.0]))
    assert arr == pytest.approx([2 * math.pi - 0.5, 7.0 - 2 * math.pi])


# --- two positions -------------------------------------------------------------------------

def test_two_position_exact_all_quadrants():
    """Any azimuth, platform angles off 180° by up to ±3°, any bias: exact with the measured
    angles; the branch from a hint within a quarter of the distance between the branches."""
    rng = np.random.default_rng(20)
    done = 0
    while done < 500:
        az0 = float(rng.uniform(0, 2 * math.pi))
        p1 = float(rng.uniform(0, 2 * math.pi))
        p2 = p1 + math.pi + float(rng.uniform(-3, 3)) * DEG
        mid = az0 + (p1 + p2) / 2
        if abs(math.cos(mid)) < 0.2:
            continue                    # both positions near north/south: branches merge
        sep = ang_err(math.pi - 2 * mid, 0.0)          # az0 of the other branch is this away
        hint = az0 + float(rng.uniform(-0.25, 0.25)) * sep
        bias = float(rng.normal(0, 1e-6))
        w1, w2 = rates(az0, [p1, p2], bias)
        sol = two_position(w1, w2, p1=p1, p2=p2, latitude=LAT, az0_hint=hint)
        assert ang_err(sol.azimuth, az0) < 1e-9
        assert 0 <= sol.azimuth < 2 * math.pi
        assert ang_err(sol.headings[0], az0 + p1) < 1e-9
        assert ang_err(sol.headings[1], az0 + p2) < 1e-9
        assert sol.bias == pytest.approx(bias, abs=1e-15)
        assert not sol.clipped and sol.sigma_azimuth is None
        done += 1


def test_two_position_paper_eq3_and_default_branch():
    """With p2 = p1 + 180° the heading at position 1 is eq. 3's arccos((w1 - w2) / 2 Omega_h);
    without a hint the branch puts position 1 in the eastern half."""
    for h1_deg in (1, 30, 89.5, 90, 95, 150, 179):
        h1 = h1_deg * DEG
        p1 = 40 * DEG
        az0 = h1 - p1
        w1, w2 = rates(az0, [p1, p1 + math.pi], bias=3e-7)
        sol = two_position(w1, w2, p1=p1, p2=p1 + math.pi, latitude=LAT)
        assert sol.headings[0] == pytest.approx(math.acos((w1 - w2) / (2 * OMEGA_H)), abs=1e-9)
        assert ang_err(sol.azimuth, az0) < 1e-9
    # position 1 actually west: the default gives the mirror image about north-south
    h1 = 250 * DEG
    w1, w2 = rates(h1, [0.0, math.pi])
    sol = two_position(w1, w2, p1=0.0, p2=math.pi, latitude=LAT)
    assert sol.headings[0] == pytest.approx(110 * DEG)
    sol = two_position(w1, w2, p1=0.0, p2=math.pi, latitude=LAT, az0_hint=240 * DEG)
    assert sol.headings[0] == pytest.approx(250 * DEG)


def test_assumed_180_costs_half_the_error():
    """A move of 180° + e taken as 180° puts the azimuth off by e/2 (to second order in e)."""
    for e_deg in (-0.5, 0.05, 0.2, 1.0):
        e = e_deg * DEG
        p1, az0 = 10 * DEG, 80 * DEG                           # position 1 points east
        w1, w2 = rates(az0, [p1, p1 + math.pi + e])
        exact = two_position(w1, w2, p1=p1, p2=p1 + math.pi + e, latitude=LAT)
        assumed = two_position(w1, w2, p1=p1, p2=p1 + math.pi, latitude=LAT)
        assert ang_err(exact.azimuth, az0) < 1e-12
        assert wrap_pi(assumed.azimuth - az0) == pytest.approx(e / 2, rel=1e-3, abs=1e-12)


def test_eq4_eq5_derivative():
    """d(h1)/d(w1) = -1 / (2 Omega_h sin h1) (eq. 4), = -1 / (2 Omega_h) at east (eq. 5)."""
    for h1_deg in (60, 85, 90, 100, 120):
        h1 = h1_deg * DEG
        w1, w2 = rates(h1, [0.0, math.pi])
        dw = 1e-10
        hp = two_position(w1 + dw, w2, p1=0.0, p2=math.pi, latitude=LAT).headings[0]
        hm = two_position(w1 - dw, w2, p1=0.0, p2=math.pi, latitude=LAT).headings[0]
        deriv = wrap_pi(hp - hm) / (2 * dw)
        assert deriv == pytest.approx(-1 / (2 * OMEGA_H * math.sin(h1)), rel=1e-5)
        sol = two_position(w1, w2, p1=0.0, p2=math.pi, latitude=LAT, sigma_w1=1e-8, sigma_w2=1e-8)
        assert sol.sigma_azimuth == pytest.approx(
            sigma_azimuth_eq6(1e-8, latitude=LAT) / math.sin(h1), rel=1e-9)


def test_eq6_monte_carlo():
    """sigma of the azimuth from eq. 6 vs 20 000 noisy pairs near east. The sample sd of 20 000
    has a relative sd of 0.5 %; tolerance 3 %."""
    rng = np.random.default_rng(21)
    sig1, sig2 = 2e-9, 3e-9
    az0, p1, p2 = 88 * DEG, 1.5 * DEG, 181.6 * DEG
    w1, w2 = rates(az0, [p1, p2], bias=2e-7)
    n1 = rng.normal(0, sig1, 20000)
    n2 = rng.normal(0, sig2, 20000)
    err = [wrap_pi(two_position(w1 + a, w2 + b, p1=p1, p2=p2, latitude=LAT).azimuth - az0)
           for a, b in zip(n1, n2)]
    sol = two_position(w1, w2, p1=p1, p2=p2, latitude=LAT, sigma_w1=sig1, sigma_w2=sig2)
    assert np.std(err) == pytest.approx(sol.sigma_azimuth, rel=0.03)
    # at 89.55° the 1/sin factor of eq. 4 is 1.00003: eq. 6 itself
    assert np.std(err) == pytest.approx(sigma_azimuth_eq6(sig1, sig2, latitude=LAT), rel=0.03)


def test_eq8_through_the_chain_monte_carlo():
    """Records with count quantization and angle random walk at two positions (3 bias cycles,
    ~96 s each), the ordinary average, the exact solver: the azimuth's scatter over 600 finds
    against eq. 8 with B = 0, Q = sqrt(2/12) count (two end points) and the random walk.
    A common random bias (it cancels) spreads the sub-count phases so that the end points'
    rounding errors are uniform. Sample sd of 600: relative sd ~3 %; tolerance 10 %."""
    rng = np.random.default_rng(22)
    q = 0.6 * ARCSEC
    clock = 100e6
    rw_var = 1e-11                                   # counts^2 per tick
    az0, p1, p2 = 80 * DEG, 10 * DEG, 190.02 * DEG
    err, t_dwell, sig_data = [], [], []
    to_counts = 1 / (q * clock)
    for _ in range(600):
        bias = float(rng.uniform(-1, 1)) * 5 / 9.6e9 / to_counts    # +-5 counts per dwell
        w = rates(az0, [p1, p2], bias)
        got = []
        for wi in w:
            rec, truth = synth_records(rate=wi * to_counts, rw_var=rw_var, rng=rng,
                                       phase0=float(rng.random()),
                                       k_true=2_160_000 + float(rng.random()))
            est = ordinary_average(samples_from_records(rec, bias_cpr=16384), q=q, clock_hz=clock)
            got.append(est)
            t_dwell.append((truth["T"][-1] - truth["T"][0]) / clock)
        sol = two_position(got[0].rate, got[1].rate, p1=p1, p2=p2, latitude=LAT)
        err.append(wrap_pi(sol.azimuth - az0))
        est_last = got
        sig_data.append(two_position_from_estimates(got[0], got[1], p1=p1, p2=p2,
                                                    latitude=LAT).sigma_azimuth)
    # the same find from the estimates, sigma from each dwell's own residuals: near eq. 8
    sol = two_position_from_estimates(est_last[0], est_last[1], p1=p1, p2=p2, latitude=LAT)
    assert sol.azimuth == two_position(est_last[0].rate, est_last[1].rate, p1=p1, p2=p2,
                                       latitude=LAT).azimuth
    noise = NoiseModel(white_var=QUANTIZATION_VAR, rw_var=rw_var)
    terms = eq8_terms(noise, q=q, clock_hz=clock, n=54)
    assert terms["quantization"] == pytest.approx(math.sqrt(2 / 12) * q)
    pred = sigma_azimuth_eq8(bias=0.0, total_time=2 * float(np.mean(t_dwell)), latitude=LAT,
                             **terms)
    assert float(np.std(err)) == pytest.approx(pred, rel=0.10)
    # the dwells' own sigma (white 1/12, random walk from the residuals) is conservative: one
    # dwell's residuals cannot tell a random walk of 1 % of their variance from the rounding
    # (whose variance depends on the dwell's sub-count step), so the estimate errs high
    own = math.sqrt(np.mean(np.square(sig_data)))
    assert 0.95 * pred < own < 3.5 * pred
    # with the noise model given (e.g. from an Allan calibration) the sigma is eq. 8's
    given = NoiseModel.from_arw(math.sqrt(rw_var * clock) * q, q=q, clock_hz=clock)
    assert given.rw_var == pytest.approx(rw_var) and given.white_var == QUANTIZATION_VAR
    # eq. 8 is eq. 6 with eq. 7 at t = T/2
    t = float(np.mean(t_dwell))
    assert pred == pytest.approx(sigma_azimuth_eq6(sigma_gyro(bias=0.0, t=t, **terms),
                                                   latitude=LAT), rel=1e-12)


# --- N positions ---------------------------------------------------------------------------

@pytest.mark.parametrize("az0_deg", [10, 100, 190, 280, 359.9, 0.0])
def test_n_position_exact_quadrants(az0_deg):
    az0 = az0_deg * DEG
    for p in ([0, 120, 240], [7, 97, 187, 277], [0, 45, 90, 135, 180, 225, 270, 315], [0, 60, 200]):
        pr = np.array(p, dtype=float) * DEG
        sol = n_position(rates(az0, pr, bias=4e-7), pr, latitude=LAT)
        assert ang_err(sol.azimuth, az0) < 1e-9 and 0 <= sol.azimuth < 2 * math.pi
        assert sol.bias == pytest.approx(4e-7, abs=1e-14)
        assert sol.omega_h == pytest.approx(OMEGA_H, rel=1e-9)
        assert sol.omega_h_expected == pytest.approx(OMEGA_H)
        assert np.allclose(wrap_pi(sol.headings - (az0 + pr)), 0, atol=1e-9)
        assert (sol.sigma_azimuth_scatter is None) == (len(p) == 3)


def test_n_position_sigma_monte_carlo():
    """sigma from sigma_w against 4000 noisy 4-position fits (relative sd of the sd 1.1 %,
    tolerance 5 %), and the residual-scatter sigma's mean square against it (8 positions)."""
    rng = np.random.default_rng(23)
    az0, sig = 200 * DEG, 3e-7
    p = np.array([0, 90, 180, 270]) * DEG
    clean = np.array(rates(az0, p))
    err = [wrap_pi(n_position(clean + rng.normal(0, sig, 4), p).azimuth - az0)
           for _ in range(4000)]
    sol = n_position(clean, p, sigma_w=sig)
    assert np.std(err) == pytest.approx(sol.sigma_azimuth, rel=0.05)
    # sigma = sig / (Omega_h * sqrt(N/2)) for equally spaced positions
    assert sol.sigma_azimuth == pytest.approx(sig / (OMEGA_H * math.sqrt(2)), rel=1e-9)
    p8 = np.arange(8) * 45 * DEG
    clean8 = np.array(rates(az0, p8))
    sc = [n_position(clean8 + rng.normal(0, sig, 8), p8).sigma_azimuth_scatter
          for _ in range(2000)]
    want = n_position(clean8, p8, sigma_w=sig).sigma_azimuth
    assert math.sqrt(np.mean(np.square(sc))) == pytest.approx(want, rel=0.05)


def test_n_position_degenerate():
    with pytest.raises(ValueError):
        n_position([1e-5, 2e-5], [0.0, 1.0])
    with pytest.raises(ValueError, match="distinct"):
        n_position([1e-5, 2e-5, 3e-5], [0.5, 0.5, 0.5])


def test_latitude_check():
    assert horizontal_earth_rate(85 * DEG) == pytest.approx(OMEGA_E * math.cos(85 * DEG))
    assert horizontal_earth_rate(-85 * DEG) > 0
    for bad in (85.01 * DEG, -89 * DEG, 90.0, float("nan")):
        with pytest.raises(LatitudeError, match="85"):
            horizontal_earth_rate(bad)
    with pytest.raises(LatitudeError):
        two_position(1e-6, -1e-6, p1=0.0, p2=math.pi, latitude=86 * DEG)
    with pytest.raises(LatitudeError):
        n_position([1e-5, 2e-5, 3e-5], [0.0, 2.0, 4.0], latitude=-1.5)
    with pytest.raises(ValueError, match="apart"):
        two_position(1e-6, -1e-6, p1=1.0, p2=1.0 + 0.5 * DEG, latitude=LAT)
    sol = two_position(3 * OMEGA_H, -3 * OMEGA_H, p1=0.0, p2=math.pi, latitude=LAT)
    assert sol.clipped and sol.sine == pytest.approx(3.0)
