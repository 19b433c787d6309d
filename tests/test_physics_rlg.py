"""RLG error model against analytic cases, allantools, and scipy's ODE solver for lock-in.

Allan-deviation conventions (IEEE Std 952): angle random walk N gives sigma = N / sqrt(tau);
quantization of the angle to steps q is white phase noise of coefficient Q = q / sqrt(12) and gives
sigma = sqrt(3) Q / tau; flicker rate noise of bias instability B (two-sided PSD B^2 / (2 pi f))
has the floor sqrt(2 ln 2 / pi) B = 0.664 B; rate random walk K gives sigma = K sqrt(tau / 3).
"""

import math

import allantools
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sim.physics.noise import FLICKER_FLOOR, FlickerRate, linear_recurrence
from sim.physics.rlg import RlgModel, RlgParams

DEG = math.pi / 180.0


def run_constant(params, dt, n, seed, rate=0.0, input_rate=0.0):
    model = RlgModel(params, rng=np.random.default_rng(seed))
    return model.extra_angle(np.full(n, dt), np.full(n, rate), np.full(n, rate),
                             np.full(n, input_rate))


def oadev(angles, dt, taus):
    phase = np.concatenate(([0.0], np.cumsum(angles)))
    t, dev, _, _ = allantools.oadev(phase, rate=1.0 / dt, data_type="phase",
                                    taus=np.asarray(taus, dtype=float))
    assert t == pytest.approx(taus)
    return dev


def log_slope(taus, devs):
    return np.polyfit(np.log(taus), np.log(devs), 1)[0]


# -- deterministic errors ---------------------------------------------------------------------

def test_ideal_gyro_measures_the_input_only():
    model = RlgModel(RlgParams(), rng=np.random.default_rng(0))
    dt = np.array([0.5, 1e-3, 0.072, 2.0])
    r0 = np.array([3.0, 3.0, 3.0, -3.0])
    r1 = np.array([3.0, 2.0, -3.0, -3.0])
    inp = np.array([1e-5, -2e-5, 3e-5, 0.0])
    assert model.extra_angle(dt, r0, r1, inp) == pytest.approx(inp * dt, rel=1e-12, abs=1e-20)


def test_bias_adds_bias_times_dt():
    bias = 0.005 * DEG / 3600
    extra = run_constant(RlgParams(bias=bias), 0.25, 8, 0, rate=math.pi)
    assert extra == pytest.approx(np.full(8, bias * 0.25), rel=1e-9)


def test_scale_factor_and_asymmetry_forward_back_totals():
    k, a = 20e-6, 3e-6
    model = RlgModel(RlgParams(scale_factor_error=k, scale_factor_asymmetry=a),
                     rng=np.random.default_rng(0))
    w, eps, t = math.pi, 1e-5, 4.0
    fwd = model.extra_angle(np.full(4, t / 4), np.full(4, w), np.full(4, w), np.full(4, eps)).sum()
    back = model.extra_angle(np.full(4, t / 4), np.full(4, -w), np.full(4, -w),
                             np.full(4, eps)).sum()
    # K+ = 1 + k + a forward, K- = 1 + k - a backward, on the total rate table + input.
    assert fwd == pytest.approx((k + a) * w * t + (1 + k + a) * eps * t, rel=1e-9)
    assert back == pytest.approx(-(k - a) * w * t + (1 + k - a) * eps * t, rel=1e-9)
    assert fwd + back == pytest.approx(2 * a * w * t + 2 * (1 + k) * eps * t, rel=1e-9)


def test_asymmetry_through_a_reversal_step():
    # One step with the total rate linear from +u0 to -u1: the asymmetry acts on |u|.
    k, a = 10e-6, 4e-6
    model = RlgModel(RlgParams(scale_factor_error=k, scale_factor_asymmetry=a),
                     rng=np.random.default_rng(0))
    dt, r0, r1, eps = 0.072, math.pi, -math.pi, 2e-5
    u0, u1 = r0 + eps, r1 + eps
    t0 = dt * u0 / (u0 - u1)  # zero crossing
    abs_integral = 0.5 * u0 * t0 + 0.5 * (-u1) * (dt - t0)
    want = k * (0.5 * (r0 + r1) + eps) * dt + eps * dt + a * abs_integral
    got = model.extra_angle(np.array([dt]), np.array([r0]), np.array([r1]), np.array([eps]))[0]
    assert got == pytest.approx(want, rel=1e-9)


def test_bad_arguments():
    model = RlgModel(RlgParams(), rng=np.random.default_rng(0))
    with pytest.raises(ValueError):
        model.extra_angle(np.array([0.0]), np.zeros(1), np.zeros(1), np.zeros(1))
    with pytest.raises(ValueError):
        model.extra_angle(np.ones((2, 2)), np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError):
        RlgParams(arw=-1.0)
    with pytest.raises(ValueError):
        RlgParams(quad_skew=0.5)


# -- noise against allantools -------------------------------------------------------------------

def test_angle_random_walk_allan_deviation():
    arw = 1e-6  # rad/sqrt(s)
    dt = 0.1
    taus = np.array([0.1, 0.3, 1.0, 3.0, 10.0])
    dev = oadev(run_constant(RlgParams(arw=arw), dt, 2**16, 1, rate=math.pi), dt, taus)
    assert dev / (arw / np.sqrt(taus)) == pytest.approx(np.ones(taus.size), abs=0.1)
    assert log_slope(taus, dev) == pytest.approx(-0.5, abs=0.05)


def test_quantization_allan_deviation():
    q = 1e-6  # rad per count
    dt = 1.0
    # Enough angle random walk that the sub-count position at each sample is random
    # (sigma per sample 0.6 q), then floor the cumulative angle to counts.
    arw = 0.6 * q / math.sqrt(dt)
    angles = run_constant(RlgParams(arw=arw), dt, 2**16, 2, rate=1e-3)
    true_phase = np.concatenate(([0.0], np.cumsum(angles + 1e-3 * dt)))
    counted = np.floor(true_phase / q) * q
    taus = np.array([1.0, 2.0, 4.0, 8.0, 16.0])
    qcoef = q / math.sqrt(12.0)
    _, dev_q, _, _ = allantools.oadev(counted - true_phase, rate=1 / dt, data_type="phase",
                                      taus=taus)
    assert dev_q / (math.sqrt(3.0) * qcoef / taus) == pytest.approx(np.ones(taus.size), abs=0.1)
    assert log_slope(taus, dev_q) == pytest.approx(-1.0, abs=0.05)
    # The counted angle: quantization and angle random walk add in variance.
    _, dev, _, _ = allantools.oadev(counted, rate=1 / dt, data_type="phase", taus=taus)
    want = np.sqrt(3.0 * qcoef**2 / taus**2 + arw**2 / taus)
    assert dev / want == pytest.approx(np.ones(taus.size), abs=0.1)


def test_bias_instability_floor():
    b = 1e-6  # rad/s
    params = RlgParams(bias_instability=b, bi_tau_min=10.0, bi_tau_max=1e5)
    taus = np.array([100.0, 200.0, 500.0, 1000.0])
    devs = np.array([oadev(run_constant(params, 1.0, 2**17, seed, rate=math.pi), 1.0, taus)
                     for seed in range(4)])
    # The floor holds for 10 tau_min < tau < tau_max / 10; 4 runs of 36 h, 15 % tolerance.
    mean = devs.mean(axis=0)
    assert mean / (FLICKER_FLOOR * b) == pytest.approx(np.ones(taus.size), abs=0.15)
    assert abs(log_slope(taus, mean)) < 0.1


def test_rate_random_walk_slope():
    k = 1e-7  # rad/s/sqrt(s)
    taus = np.array([10.0, 30.0, 100.0, 300.0])
    devs = np.array([oadev(run_constant(RlgParams(rrw=k), 1.0, 2**16, seed), 1.0, taus)
                     for seed in range(4)])
    mean = devs.mean(axis=0)
    assert log_slope(taus, mean) == pytest.approx(0.5, abs=0.1)
    assert mean / (k * np.sqrt(taus / 3.0)) == pytest.approx(np.ones(taus.size), abs=0.15)


def test_flicker_does_not_depend_on_the_step_partition():
    kwargs = dict(tau_min=1.0, tau_max=1e3, per_decade=2)
    a = FlickerRate(1e-6, rng=np.random.default_rng(3), **kwargs).angle(np.full(1000, 0.37))
    split = FlickerRate(1e-6, rng=np.random.default_rng(3), **kwargs)
    b = np.concatenate([split.angle(np.full(37, 1.0)) for _ in range(10)])
    assert a.sum() == pytest.approx(b.sum(), rel=1e-9)
    assert np.cumsum(a)[99::100] == pytest.approx(np.cumsum(b)[36::37], rel=1e-9)


def test_linear_recurrence_matches_a_loop():
    rng = np.random.default_rng(4)
    a = np.exp(-rng.uniform(0, 3, 3000))  # total decay ~4500 e-folds: many blocks
    e = rng.standard_normal(3000)
    want, x = [], 0.7
    for ai, ei in zip(a, e):
        x = ai * x + ei
        want.append(x)
    assert linear_recurrence(a, e, 0.7) == pytest.approx(np.array(want), rel=1e-9, abs=1e-12)


# -- lock-in (Adler equation) -------------------------------------------------------------------

LOCK = 0.05 * DEG  # rad/s


def lockin_params(**kw):
    return RlgParams(lock_in=LOCK, **kw)


@pytest.mark.parametrize("steps", [1, 1000])
def test_constant_rate_above_lock_in_beats_at_sqrt(steps):
    params = lockin_params()
    rate, t = 3.0 * LOCK, 10.0
    extra = run_constant(params, t / steps, steps, 0, rate=rate)
    mean_rate = rate + extra.sum() / t
    # Bounded oscillation: within one fringe over the run.
    assert mean_rate == pytest.approx(math.sqrt(rate**2 - LOCK**2), abs=params.fringe / t)
    assert mean_rate < rate - 0.05 * LOCK


def test_fine_integration_at_constant_rate_beats_at_sqrt():
    # A tiny slope forces the RK4 path: the same analytic mean rate.
    params = lockin_params()
    model = RlgModel(params, rng=np.random.default_rng(0))
    rate, t = 2.0 * LOCK, 2.0
    extra = model.extra_angle(np.full(2, t / 2), np.full(2, rate), np.full(2, rate * (1 + 1e-12)),
                              np.zeros(2))
    assert rate + extra.sum() / t == pytest.approx(math.sqrt(rate**2 - LOCK**2),
                                                   abs=params.fringe / t)


@pytest.mark.parametrize("slope", [0.0, 1e-12])
def test_below_lock_in_the_gyro_locks(slope):
    params = lockin_params()
    model = RlgModel(params, rng=np.random.default_rng(0))
    rate, t = 0.5 * LOCK, 1.0
    extra = model.extra_angle(np.full(4, t), np.full(4, rate), np.full(4, rate * (1 + slope)),
                              np.zeros(4))
    measured = extra + rate * t
    # Locked: the fringe stays put (after a transient of less than a fringe).
    assert abs(measured.sum()) < params.fringe
    assert measured[1:] == pytest.approx(np.zeros(3), abs=1e-6 * params.fringe)
    # At the locked phase d = L sin(psi).
    assert math.sin(model.phase) == pytest.approx(0.5, abs=1e-6)


def adler_reference(params, phase, r0, r1, span):
    """Phase advance over a linear sweep by scipy's DOP853 at tight tolerance."""
    g = 2.0 * math.pi / params.fringe
    sol = solve_ivp(lambda t, y: g * (r0 + (r1 - r0) * t / span - params.lock_in * np.sin(y)),
                    (0.0, span), [phase], method="DOP853", rtol=1e-12, atol=1e-12)
    return sol.y[0, -1] - phase


def sweep(params, phase, r0, r1, span, steps):
    model = RlgModel(params, rng=np.random.default_rng(0), phase=phase)
    rates = np.linspace(r0, r1, steps + 1)
    extra = model.extra_angle(np.full(steps, span / steps), rates[:-1], rates[1:], np.zeros(steps))
    return extra.sum()


@pytest.mark.parametrize("steps", [1, 9, 36])
def test_linear_sweep_through_zero_converges_and_matches_scipy(steps):
    r0, r1 = 6.0 * DEG, -6.0 * DEG  # a reversal's middle at 5000 deg/s^2
    span = (r0 - r1) / (5000.0 * DEG)
    coarse, fine = lockin_params(), lockin_params(adler_substep=0.25)
    fringe = coarse.fringe
    a = sweep(coarse, 0.3, r0, r1, span, steps)
    b = sweep(fine, 0.3, r0, r1, span, steps)
    assert abs(a - b) < 1e-5 * fringe  # halving the sub-step
    g = 2.0 * math.pi / fringe
    effect = adler_reference(coarse, 0.3, r0, r1, span) / g - 0.5 * (r0 + r1) * span
    assert abs(effect) > 0.01 * fringe  # lock-in matters here
    assert a == pytest.approx(effect, abs=1e-4 * fringe)


@pytest.mark.parametrize("phase", [-2.0, 0.0, 1.0, 3.0])
def test_whole_reversal_in_one_step_matches_scipy(phase):
    # From +20 to -20 deg/s: closed form outside the band, RK4 inside.
    params = lockin_params()
    r0, r1 = 20.0 * DEG, -20.0 * DEG
    span = (r0 - r1) / (5000.0 * DEG)
    g = 2.0 * math.pi / params.fringe
    effect = adler_reference(params, phase, r0, r1, span) / g - 0.5 * (r0 + r1) * span
    assert sweep(params, phase, r0, r1, span, 1) == pytest.approx(effect, abs=1e-4 * params.fringe)


def test_state_continues_across_calls():
    params = lockin_params(scale_factor_error=5e-6, scale_factor_asymmetry=1e-6)
    t = np.linspace(0.0, 0.2, 201)
    rate = np.where(t < 0.1, math.pi, math.pi - 5000 * DEG * (t - 0.1))
    rate = np.maximum(rate, -math.pi)
    inp = np.full(200, 3e-5)
    whole = RlgModel(params, rng=np.random.default_rng(0), phase=0.4).extra_angle(
        np.diff(t), rate[:-1], rate[1:], inp)
    split = RlgModel(params, rng=np.random.default_rng(0), phase=0.4)
    parts = [split.extra_angle(np.diff(t[i:j + 1]), rate[i:j], rate[i + 1:j + 1], inp[i:j])
             for i, j in ((0, 77), (77, 150), (150, 200))]
    assert np.concatenate(parts) == pytest.approx(whole, rel=1e-9, abs=1e-15)
    assert split.time == pytest.approx(0.2)
