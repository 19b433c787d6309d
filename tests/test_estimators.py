"""host.estimators against independent references: analytic dwells (tests/test_samples.py's
synth_records), eqs. 10-11 taken literally, the twin's accumulator model (bit-exact sums), a
dense-matrix GLS, and Monte-Carlo scatter for the sigmas."""

import math

import numpy as np
import pytest

from contract.accumulator import RECORD_FLAG_NAMES, N_MAX
from contract.record import RECORD_DTYPE
from host.estimators import (NoiseModel, estimate_noise, ordinary_average, moving_average,
                             interpolated_average, optimal, default_m, quantization_term,
                             moving_average_weights, gateware_sums, rate_from_gateware_sums,
                             weights_variance, QUANTIZATION_VAR, ESTIMATORS)
from host.samples import samples_from_records, k_from_fixed
from sim.accumulator_model import accumulate
from test_samples import synth_records

CPR = 16384
Q = 0.6 / 3600 * math.pi / 180          # rad per count
CLOCK = 100e6


def samples_of(rec):
    return samples_from_records(rec, bias_cpr=CPR)


# --- exact cases --------------------------------------------------------------------------

@pytest.mark.parametrize("k", [None, 2_160_000.0])
def test_all_exact_without_quantization(k):
    """Integer K, whole counts per sample, marks on ticks, angles at x.5: every estimator gives
    the true rate (to float rounding), with K given or self-calibrated."""
    rec, _ = synth_records(k_true=2_160_000.0, period=2e8, tau=2e7, rate=5e-8, phase0=0.5,
                           t_frac=0.0, cycles=2, t0=2**64 - 10**9, rlg0=2**31 - 10**6)
    sm = samples_of(rec)
    noise = NoiseModel(white_var=QUANTIZATION_VAR, rw_var=1e-12)
    for name, fn in ESTIMATORS.items():
        est = fn(sm, k=k, q=Q, clock_hz=CLOCK, noise=noise)
        assert est.counts_per_tick == pytest.approx(5e-8, rel=1e-9), name
        assert est.rate == pytest.approx(5e-8 * Q * CLOCK, rel=1e-9)
        assert est.sigma == pytest.approx(est.sigma_counts_per_tick * Q * CLOCK)
        assert est.used == len(sm) and est.left_out == 0 and est.k_calibrated == (k is None)
        assert est.k == pytest.approx(2_160_000.0, abs=1e-6)


def test_ordinary_is_end_points():
    """Over whole cycles the table's shares cancel: the ordinary average is
    (rlg_N - rlg_0) / (t_N - t_0) whatever K is."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        rec, truth = synth_records(phase0=float(rng.random()), rate=float(rng.normal(0, 1e-6)),
                                   roll=int(rng.integers(0, 18)), rlg0=2**31 - 3 * 10**6)
        sm = samples_of(rec)
        want = (((int(rec["rlg_mark"][-1]) - int(rec["rlg_mark"][0]) + 2**31) % 2**32 - 2**31)
                / (int(rec["t_mark"][-1]) - int(rec["t_mark"][0])))
        for k in (None, 2_160_000.37, 2_160_003.0):
            assert ordinary_average(sm, k=k).counts_per_tick == pytest.approx(want, rel=1e-12,
                                                                              abs=1e-18)
        t_total = truth["T"][-1] - truth["T"][0]
        assert abs(want - truth["rates"][0]) * t_total < 1.05     # at most one count


def test_left_out_samples():
    rec, _ = synth_records(cycles=2)
    rec[4]["rlg_err"] = 1
    rec[9]["plat_moving"] = 1
    sm = samples_of(rec)
    est = moving_average(sm, k=2_160_000.37)
    assert est.used == len(sm) - 3 and est.left_out == 3
    assert est.left_out_reasons == {"rlg_err": 1, "plat_moving": 2}
    assert est.details["n"] == len(sm) - 3 and est.details["m"] == default_m(len(sm) - 3)
    assert est.rate is None


# --- moving average -----------------------------------------------------------------------

def random_records(rng, count, *, dt=None, cpr=CPR):
    """Records with RLG counts and ticks near their wraps, random directions and durations."""
    rec = np.zeros(count, dtype=RECORD_DTYPE)
    t = int(rng.integers(0, 2**64, dtype=np.uint64))
    rlg = int(rng.integers(-2**31, 2**31))
    for i in range(count):
        s = int(rng.choice([1, -1, 0])) if i else 0
        t += dt if dt is not None else 200_000_000 + int(rng.integers(-10**6, 10**6))
        rlg += s * 2_160_000 + int(rng.integers(-3000, 3000))
        rec[i]["seq"] = i
        rec[i]["t_mark"] = t % 2**64
        rec[i]["rlg_mark"] = (rlg + 2**31) % 2**32 - 2**31
        rec[i]["bias_delta"] = s * cpr
    return rec


def test_moving_average_literal_eqs_10_11():
    """Equal durations: w = (F_1 + ... + F_M) / (M dT), F_j = (A_j + ... + A_(j+L-1)) / L."""
    rng = np.random.default_rng(4)
    dt = 200_000_000
    for n, m in [(48, 16), (48, 1), (48, 48), (54, 18), (7, 3), (200, 67), (30, 29)]:
        rec = random_records(rng, n + 1, dt=dt)
        k = 2_160_000 + float(rng.random())
        sm = samples_of(rec)
        a = [float(sm.d_rlg[i]) - float(sm.s[i]) * k for i in range(n)]
        big_l = n - m + 1
        f = [sum(a[j:j + big_l]) / big_l for j in range(m)]
        want = sum(f) / (m * dt)
        got = moving_average(sm, m=m, k=k).counts_per_tick
        assert got == pytest.approx(want, rel=1e-9, abs=1e-15), (n, m)
    # unequal durations: the same windows, angle over time
    rec = random_records(rng, 61)
    sm = samples_of(rec)
    n, m, k = 60, 20, 2_160_000.25
    a = sm.d_rlg - sm.s * k
    big_l = n - m + 1
    num = sum(a[j:j + big_l].sum() for j in range(m))
    den = sum(sm.duration[j:j + big_l].sum() for j in range(m))
    assert moving_average(sm, m=m, k=k).counts_per_tick == pytest.approx(num / den, rel=1e-9)


def test_window_counts():
    for n in range(1, 40):
        for m in range(1, n + 1):
            big_l = n - m + 1
            lit = np.zeros(n, dtype=int)
            for j in range(m):
                lit[j:j + big_l] += 1
            assert np.array_equal(moving_average_weights(n, m), lit)


def _as_dicts(rec):
    return [{name: int(r[name]) for name in RECORD_DTYPE.names} for r in rec]


@pytest.mark.slow
def test_gateware_sums_bit_exact_against_model():
    """gateware_sums == sim.accumulator_model.accumulate on 1200 random dwells: N, M, K random
    (incl. bad parameters and partial dwells), counts and ticks near their wraps, random flags."""
    rng = np.random.default_rng(5)
    flag_names = RECORD_FLAG_NAMES
    for trial in range(1200):
        n = int(rng.integers(1, 65)) if trial % 10 else int(rng.integers(1, N_MAX + 1))
        m = int(rng.integers(1, n + 1))
        if trial % 97 == 0:
            m = n + 1 if n < N_MAX else 0                          # out of range
        count = n + 1 - (int(rng.integers(0, n + 1)) if trial % 13 == 0 else 0) \
            + int(rng.integers(0, 3))
        rec = random_records(rng, max(count, 0))
        if trial % 3 == 0 and len(rec):
            i = int(rng.integers(0, len(rec)))
            rec[i][flag_names[int(rng.integers(0, len(flag_names)))]] = 1
        if trial % 7 == 0 and len(rec) > 1:
            rec[int(rng.integers(1, len(rec)))]["bias_delta"] = int(rng.integers(-CPR, CPR))
        k_fixed = int(rng.integers(-2**47, 2**47)) if trial % 2 else \
            int(2_160_000.37 * 2**16) + int(rng.integers(-2**20, 2**20))
        got = gateware_sums(rec, n=n, m=m, k_fixed=k_fixed, bias_cpr=CPR)
        want = accumulate(_as_dicts(rec), n=n, m=m, k_fixed=k_fixed, bias_cpr=CPR)
        assert got == want, (trial, n, m)


def test_moving_average_matches_gateware_rates():
    rng = np.random.default_rng(6)
    for n, m in [(48, 16), (54, 18), (100, 1), (511, 170)]:
        rec = random_records(rng, n + 1)
        k_fixed = int(2_160_000.37 * 2**16)
        sums = gateware_sums(rec, n=n, m=m, k_fixed=k_fixed, bias_cpr=CPR)
        rates = rate_from_gateware_sums(sums, q=Q, clock_hz=CLOCK)
        sm = samples_of(rec)
        k = k_from_fixed(k_fixed)
        assert moving_average(sm, m=m, k=k).counts_per_tick == pytest.approx(rates["moving"],
                                                                             rel=1e-11)
        assert ordinary_average(sm, k=k).counts_per_tick == pytest.approx(rates["ordinary"],
                                                                          rel=1e-11)
        assert rates["moving_rad_s"] == pytest.approx(rates["moving"] * Q * CLOCK)


def test_default_m_minimises_quantization():
    for n in range(1, 300):
        terms = [quantization_term(n, m) for m in range(1, n + 1)]
        best = int(np.argmin(terms)) + 1
        assert quantization_term(n, default_m(n)) == pytest.approx(terms[best - 1], rel=1e-12)
        assert abs(default_m(n) - (n + 1) / 3) < 1
    assert default_m(48) == 16 and quantization_term(48) == pytest.approx(math.sqrt(2))
    # the closed form against the weights' variance with equal durations (white noise only)
    dt = 1000.0
    noise = NoiseModel(white_var=1.0, rw_var=0.0)
    for n, m in [(48, 16), (48, 40), (10, 1), (10, 10), (31, 7)]:
        counts = moving_average_weights(n, m).astype(float)
        g = counts / (counts.sum() * dt)
        var = weights_variance(g, np.full(n, dt), noise)
        assert math.sqrt(var) == pytest.approx(quantization_term(n, m) / (n * dt), rel=1e-12)


# --- sigmas against Monte-Carlo ---------------------------------------------------------------

def test_sigmas_against_monte_carlo():
    """Predicted sigma (true noise model) vs the scatter of 400 dwells with random sub-count
    phases and rates, quantization and random walk. The sample sd of 400 errors has a relative
    sd of about 1/sqrt(2*400) = 3.5 %; the tolerance is 12 % (the quantization is uniform, not
    Gaussian, and its mark errors are independent only on average over random rates)."""
    rng = np.random.default_rng(7)
    rw_var = 0.002 / 2e8                      # 0.002 counts^2 per 2-s revolution
    true_noise = NoiseModel(white_var=QUANTIZATION_VAR, rw_var=rw_var)
    # the interpolation's mark error, ~0.01 count (one tick in t_ref and t_mark at 92 ticks per
    # count); the random walk dominates the interpolated estimate anyway
    interp_noise = NoiseModel(white_var=1e-4, rw_var=rw_var)
    methods = {
        "ordinary": lambda sm: ordinary_average(sm, noise=true_noise),
        "moving": lambda sm: moving_average(sm, noise=true_noise),
        "moving_k": lambda sm: moving_average(sm, k=k_true, noise=true_noise),
        "optimal": lambda sm: optimal(sm, noise=true_noise),
        "interpolated": lambda sm: interpolated_average(sm, noise=interp_noise),
    }
    errs = {name: [] for name in methods}
    sig = {name: [] for name in methods}
    for _ in range(400):
        k_true = 2_160_000 + float(rng.random())
        rate = float(rng.uniform(-3e-7, 3e-7))
        rec, _ = synth_records(k_true=k_true, rate=rate, rw_var=rw_var, rng=rng,
                               phase0=float(rng.random()), roll=int(rng.integers(0, 18)))
        sm = samples_of(rec)
        for name, fn in methods.items():
            est = fn(sm)
            errs[name].append(est.counts_per_tick - rate)
            sig[name].append(est.sigma_counts_per_tick)
    for name in methods:
        emp = float(np.sqrt(np.mean(np.square(errs[name]))))
        pred = float(np.sqrt(np.mean(np.square(sig[name]))))
        assert emp == pytest.approx(pred, rel=0.12), (name, emp, pred)
    rms = {name: float(np.sqrt(np.mean(np.square(e)))) for name, e in errs.items()}
    # the expected order: interpolation removes the quantization, GLS beats the averages
    assert rms["interpolated"] < rms["optimal"] < rms["moving"] < rms["ordinary"]


def test_interpolated_recovers_sub_count_rate():
    """Constant rates of a fraction of a count per dwell, no noise: the interpolated estimator's
    error is far below the ordinary one's (which is the end points' count quantization)."""
    rng = np.random.default_rng(8)
    e_ord, e_int = [], []
    for _ in range(60):
        rate = float(rng.uniform(0.05, 0.95)) / 1.1e10       # 0.05..0.95 count per dwell
        rec, truth = synth_records(rate=rate, phase0=float(rng.random()),
                                   k_true=2_160_000 + float(rng.random()))
        sm = samples_of(rec)
        t_total = truth["T"][-1] - truth["T"][0]
        e_ord.append((ordinary_average(sm).counts_per_tick - rate) * t_total)
        e_int.append((interpolated_average(sm).counts_per_tick - rate) * t_total)
    rms_ord = float(np.sqrt(np.mean(np.square(e_ord))))
    rms_int = float(np.sqrt(np.mean(np.square(e_int))))
    assert rms_ord > 0.2                       # whole counts: about sqrt(1/6) of a count
    assert rms_int < 0.02 and rms_int < rms_ord / 20, (rms_ord, rms_int)


def dithered_records(rng, *, cycles, rw_var, k_true=2_160_000.37, rate=1e-7, period=2e8,
                     tau=7.2e6, turns=8):
    """Records whose mark errors are white by construction: the count at mark k is
    floor(x_k + U_k), U_k uniform in [0, 1) and independent (unbiased dither: the error has mean
    0, variance frac(x)(1 - frac(x)), 1/6 on average), x_k the RLG angle with a random walk."""
    s = np.array(([1] * turns + [0] + [-1] * turns + [0]) * cycles)
    d = np.where(s != 0, period, tau)
    walk = rng.normal(0.0, 1.0, len(s)) * np.sqrt(rw_var * d)
    x = np.concatenate([[0.0], np.cumsum(s * k_true + rate * d + walk)]) + rng.random()
    rec = np.zeros(len(s) + 1, dtype=RECORD_DTYPE)
    rec["seq"] = np.arange(len(rec))
    rec["t_mark"] = np.concatenate([[0], np.cumsum(d)]).astype(np.uint64) + np.uint64(77)
    rec["rlg_mark"] = np.floor(x + rng.random(len(x))).astype(np.int64)
    rec["bias_delta"] = np.concatenate([[CPR], s * CPR])
    return rec


def test_estimate_noise_recovers_model():
    """Method of moments where the model holds (independent dithered mark errors, 4 dwells of
    720 samples): white within 12 %, random walk within 20 % (a variance from ~2900 residuals
    has a relative sd of ~3 %, the white part is a difference of two moments)."""
    rng = np.random.default_rng(9)
    rw_var = 0.1 / 2e8
    got = [estimate_noise(samples_of(dithered_records(rng, cycles=40, rw_var=rw_var)))
           for _ in range(4)]
    assert np.mean([g.white_var for g in got]) == pytest.approx(1 / 6, rel=0.12)
    assert np.mean([g.rw_var for g in got]) == pytest.approx(rw_var, rel=0.20)
    fixed = estimate_noise(samples_of(dithered_records(rng, cycles=2, rw_var=rw_var)),
                           white_var=1 / 6, k=2_160_000.37)
    assert fixed.white_var == 1 / 6 and fixed.rw_var > 0
    # the estimators' default for whole counts: white fixed at 1/12, the random walk estimated
    rec = dithered_records(rng, cycles=40, rw_var=rw_var)
    est = ordinary_average(samples_of(rec))
    assert est.noise.white_var == QUANTIZATION_VAR
    assert est.noise.rw_var == pytest.approx(estimate_noise(samples_of(rec),
                                                            white_var=QUANTIZATION_VAR).rw_var)


# --- GLS against a dense reference ----------------------------------------------------------

def dense_gls(y, d, s, use, noise, k):
    """Brute force: the marks' covariance (random walk min(t_a, t_b) plus white), the
    increments' covariance by the difference matrix, then the normal equations in full."""
    n = len(y)
    t = np.concatenate([[0.0], np.cumsum(d)])
    cov_marks = noise.rw_var * np.minimum.outer(t, t) + noise.white_var * np.eye(n + 1)
    diff = np.zeros((n, n + 1))
    diff[np.arange(n), np.arange(n)] = -1
    diff[np.arange(n), np.arange(n) + 1] = 1
    cov = (diff @ cov_marks @ diff.T)[np.ix_(use, use)]
    if k is None:
        x = np.column_stack([d, s])[use]
        target = y[use]
    else:
        x = d[use][:, None]
        target = (y - s * k)[use]
    ci = np.linalg.inv(cov)
    f = x.T @ ci @ x
    beta = np.linalg.solve(f, x.T @ ci @ target)
    return beta[0], math.sqrt(np.linalg.inv(f)[0, 0])


def test_optimal_against_dense_gls():
    rng = np.random.default_rng(10)
    for trial in range(40):
        n = int(rng.integers(4, 14))
        rec = random_records(rng, n + 1)
        for _ in range(int(rng.integers(0, 3))):
            rec[int(rng.integers(1, n + 1))]["rlg_err"] = 1       # gaps in the used samples
        sm = samples_of(rec)
        if np.count_nonzero(sm.valid) < 3 or not (np.any(sm.s[sm.valid] > 0)
                                                 and np.any(sm.s[sm.valid] < 0)):
            continue
        noise = NoiseModel(white_var=float(rng.uniform(0, 0.2)),
                           rw_var=float(rng.uniform(0, 1e-9)) * (trial % 3 != 0))
        if noise.white_var == 0 and noise.rw_var == 0:
            continue
        for k in (None, 2_160_000.3):
            est = optimal(sm, k=k, noise=noise)
            w, sigma = dense_gls(sm.d_rlg.astype(float), sm.duration.astype(float),
                                 sm.s.astype(float), sm.valid, noise, k)
            assert est.counts_per_tick == pytest.approx(w, rel=1e-7, abs=1e-16), trial
            assert est.sigma_counts_per_tick == pytest.approx(sigma, rel=1e-6), trial
