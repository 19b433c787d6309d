"""The find at the limit where users stand: the reversals' lock-in step in the noise model, a 1σ
that matches the scatter off east, and no bias from the platform encoder.

References: synthetic records with known lock-in steps (:func:`tests.test_samples.synth_records`,
built without host code), the twin's own platform angle (its trajectory, not the encoder), and
the scatter of finds against the twin's truth.
"""

import math

import numpy as np
import pytest

from host import estimators as est
from host.coarse import FINE_TURNS
from host.noise import pooled_noise, residual_stats, interpolation_var
from host.procedures import find
from host.samples import platform_angle, samples_from_records
from host.session import Instrument, Session
from host.board import open_board
from host.units import ARCSEC
import sim.twin
from tests.test_samples import synth_records

RW_VAR = 2.25e-12           # counts^2 per tick: the paper preset's ARW at 0.6" and 100 MHz
STEP_SD = 0.08              # counts: a reversal's lock-in step, as the twin's Adler model gives
TRUE_RATE = 1.1e-7          # counts per tick


def _dwell(rng, *, turns=1, cycles=12):
    s = np.array(([1] * turns + [0] + [-1] * turns + [0]) * cycles)
    extra = np.where(s == 0, rng.normal(0.0, STEP_SD, len(s)) / 7.2e6, 0.0)
    rec, _ = synth_records(turns=turns, cycles=cycles, rate=TRUE_RATE, rw_var=RW_VAR, rng=rng,
                           extra_rates=extra, t_frac=float(rng.uniform(0, 1)),
                           phase0=float(rng.uniform(0, 4)))
    return samples_from_records(rec, bias_cpr=16384)


def test_reversal_samples_have_their_own_variance():
    """Lock-in steps at the reversals (s = 0): the pooled noise model measures their variance,
    and the GLS that uses it is at its 1σ; the GLS that weighs reversal samples as ordinary ones
    is both worse and overconfident."""
    rng = np.random.default_rng(7)
    err = {"aware": [], "ordinary": []}
    sig = {"aware": [], "ordinary": []}
    rev = []
    for _ in range(120):
        pair = [_dwell(rng), _dwell(rng)]
        stats = [residual_stats(s) for s in pair]
        noise = pooled_noise(stats, interpolated=True)
        rev.append(noise.rev_var)
        plain = est.NoiseModel(white_var=noise.white_var, rw_var=noise.rw_var, rev_var=0.0)
        for name, model in (("aware", noise), ("ordinary", plain)):
            e = est.optimal(pair[0], noise=model, interpolated=True)
            err[name].append(e.counts_per_tick - TRUE_RATE)
            sig[name].append(e.sigma_counts_per_tick)
    assert np.mean(rev) == pytest.approx(STEP_SD ** 2, rel=0.15)
    rms = {k: math.sqrt(np.mean(np.square(v))) for k, v in err.items()}
    ratio = {k: math.sqrt(np.mean(np.square(sig[k]))) / rms[k] for k in err}
    assert 0.85 < ratio["aware"] < 1.2, ratio
    assert rms["ordinary"] > 1.3 * rms["aware"], rms
    assert ratio["ordinary"] < 0.7, ratio


def test_fine_turns_bring_the_gls_to_the_arw_limit():
    """The fine dwells' bias cycle (host.coarse.FINE_TURNS) against one turn each way, at the
    same dwell time (40 revolutions): a reversal's lock-in step leaves its sample nearly no
    weight, so each half cycle pays two interpolated end points of its own. The GLS 1σ under
    the true noise over the ARW limit ``sqrt(rw/T)`` (T the dwell's duration): within 4 % at
    FINE_TURNS, more than 6 % above it at one turn; the errors' scatter agrees."""
    rng = np.random.default_rng(11)

    def over_limit(turns):
        sig, err = [], []
        for _ in range(60):
            smp = _dwell(rng, turns=turns, cycles=20 // turns)
            model = est.NoiseModel(white_var=interpolation_var(smp), rw_var=RW_VAR,
                                   rev_var=STEP_SD ** 2)
            e = est.optimal(smp, noise=model, interpolated=True)
            limit = math.sqrt(RW_VAR / float(smp.duration.sum()))
            sig.append(e.sigma_counts_per_tick / limit)
            err.append((e.counts_per_tick - TRUE_RATE) / limit)
        return math.sqrt(np.mean(np.square(sig))), math.sqrt(np.mean(np.square(err)))

    fine, one = over_limit(FINE_TURNS), over_limit(1)
    assert fine[0] < 1.04 and one[0] > 1.06, (fine, one)
    assert 0.8 < fine[1] < 1.25, fine


def test_reversal_term_enters_linear_estimators_sigma():
    """weights_variance: a reversal sample's weight carries rev_var, an ordinary one's does not."""
    g = np.array([0.5, 0.25, 0.25])
    d = np.array([2e8, 7.2e6, 2e8])
    s = np.array([1, 0, -1])
    base = est.NoiseModel(white_var=0.0, rw_var=0.0, rev_var=0.0)
    with_rev = est.NoiseModel(white_var=0.0, rw_var=0.0, rev_var=0.01)
    assert est.weights_variance(g, d, base, s) == 0.0
    assert est.weights_variance(g, d, with_rev, s) == pytest.approx(0.01 * 0.25 ** 2)


def test_platform_angle_has_no_bias_against_the_twin():
    """The host's platform angle of a dwell against the twin's true platform angle (its
    trajectory, 2^-32 count) after moves to random angles: the mean difference is within a
    tenth of a count of zero (taking the count itself, the floor of the angle, was -1/2)."""
    dev = sim.twin.make_board("paper", seed=3)
    board = open_board(device=dev)
    inst = Instrument.from_preset(dev.model.twin.preset)
    session = Session(board, inst, latitude=dev.model.twin.preset.site.latitude)
    rng = np.random.default_rng(3)
    diffs = []
    try:
        board.configure(bias_turns=1, bias_cpr=inst.bias_cpr, mark_pos=0, acc_k=inst.rlg_cpr)
        board.set_platform_profile(inst.profile())
        board.stream(True)
        board.bias_start()
        for a in rng.uniform(0, 2 * math.pi, 16):
            session.move_to(float(a))
            session.take()
            recs = session.wait_records(3)[-2:]
            host = platform_angle(recs, plat_cpr=inst.plat_cpr)
            true = np.mean([dev.model.plat.pi(int(t)) for t in recs["t_mark"]]) / 2 ** 32
            diff = (host / (2 * math.pi) * inst.plat_cpr - true + inst.plat_cpr / 2) \
                % inst.plat_cpr - inst.plat_cpr / 2
            diffs.append(diff)
    finally:
        board.close()
    assert abs(np.mean(diffs)) < 0.15, diffs


@pytest.mark.slow
def test_sigma_matches_the_scatter_off_east():
    """Fine finds with position 1 at random offsets within ±1° of the true east and random true
    azimuths, lock-in on, fixed seeds: the reported 1σ (measured on the data, not the preset's
    ARW) matches the rms error, and the mean error is within 3 standard errors of 0."""
    rng = np.random.default_rng(11)
    errs, sigmas = [], []
    for i in range(24):
        az = float(rng.uniform(0, 360))
        east = math.radians((90 - az) % 360 + rng.uniform(-1, 1))
        res = find(sim=True, seed=200 + i, settings={"site.zero_azimuth": str(az)},
                   east_angle=east, samples=16)
        errs.append(res["error_angle"])
        sigmas.append(res["azimuth_sigma"])
    errs, sigmas = np.array(errs), np.array(sigmas)
    rms = math.sqrt(np.mean(errs ** 2))
    ratio = math.sqrt(np.mean(sigmas ** 2)) / rms
    assert 0.7 < ratio < 1.4, (ratio, rms / ARCSEC)
    assert abs(errs.mean()) < 3 * errs.std(ddof=1) / math.sqrt(len(errs))


def test_joint_solve_is_two_position_for_the_pair_and_uses_more_positions():
    """Exact rates: with the fine pair alone the weighted solve is eq. 3's exact answer; with
    coarse positions added it stays there, and its 1σ is the pair's eq. 6 or smaller."""
    from host.solvers import two_position, joint_solve, horizontal_earth_rate
    lat = math.radians(28.2)
    om = horizontal_earth_rate(lat)
    az, bias = math.radians(123.4), 2e-7
    p = np.array([math.radians(-33.4 + 0.7), math.radians(146.6 + 0.7), 0.3, 0.3 + math.pi / 2])
    w = bias + om * np.cos(az + p)
    sw = np.array([1e-9, 1e-9, 3e-9, 3e-9])
    pair = two_position(w[0], w[1], p1=p[0], p2=p[1], latitude=lat, sigma_w1=sw[0],
                        sigma_w2=sw[1], az0_hint=az)
    assert pair.azimuth == pytest.approx(az, abs=1e-12)
    both = joint_solve(pair, w[:2], p[:2], sw[:2], latitude=lat)
    assert both.azimuth == pytest.approx(az, abs=1e-12)
    assert both.sigma_azimuth == pytest.approx(pair.sigma_azimuth, rel=1e-9)
    more = joint_solve(pair, w, p, sw, latitude=lat)
    assert more.azimuth == pytest.approx(az, abs=1e-12) and more.bias == pytest.approx(bias)
    assert more.sigma_azimuth < pair.sigma_azimuth


def test_coarse_azimuth_exact_without_bias():
    from host.coarse import coarse_azimuth, nearer_of_east_west
    from host.solvers import horizontal_earth_rate
    lat = math.radians(28.2)
    om = horizontal_earth_rate(lat)
    for az in np.radians([0.0, 47.25, 181.0, 300.0]):
        p = [0.4, 0.4 + math.pi / 2]
        w = [om * math.cos(az + a) for a in p]
        assert coarse_azimuth(w, p, latitude=lat) == pytest.approx(az % (2 * math.pi), abs=1e-12)
    # east of a platform zero at 47.25° is at platform angle 42.75°, west at 222.75°
    assert nearer_of_east_west(math.radians(47.25), math.radians(10)) == pytest.approx(
        math.radians(42.75))
    assert nearer_of_east_west(math.radians(47.25), math.radians(200)) == pytest.approx(
        math.radians(222.75))
