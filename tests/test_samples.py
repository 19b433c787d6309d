"""host.samples: sample building, validity, interpolation, K calibration, dwell selection.

The references are analytic: :func:`synth_records` below builds the records a rate-biased RLG
gives from a continuous RLG angle (exact integers, known truth), independently of host code.
It is also used by tests/test_estimators.py and tests/test_solvers.py.

synth_records: the table turns ``turns`` revolutions forward (``period`` ticks each), reverses
in ``tau`` ticks (the mark is crossed forward, then backward ``tau`` later; the table adds
nothing), turns back, reverses again: a cycle of 2*(turns + 1) samples. The RLG angle (counts,
continuous) is ``rho = k_true * theta + phi``, ``theta`` the table angle in revolutions and
``phi`` the input angle, growing at a constant rate within each sample (``rate`` counts per tick
plus a random walk of ``rw_var`` counts^2 per tick drawn per sample). Records hold what the
gateware latches: ``t_mark`` the first tick at or after the crossing,
``rlg_mark = floor(rho(t_mark))``, the last two reference edges (at rho = 1 mod 4) sampled
before ``t_mark``, ``rlg_ref`` the position of the later one.
"""
import math

import numpy as np

from contract.record import RECORD_DTYPE


def direction_pattern(turns, cycles, *, roll=0):
    """Per sample: table share s and the table direction at its closing mark."""
    s = ([1] * turns + [0] + [-1] * turns + [0]) * cycles
    end_dir = ([1] * turns + [-1] + [-1] * turns + [1]) * cycles
    if roll:
        s = s[roll:] + s[:roll]
        end_dir = end_dir[roll:] + end_dir[:roll]
    return np.array(s), np.array(end_dir)


def synth_records(*, turns=8, cycles=3, roll=0, k_true=2_160_000.37, period=2e8, tau=7.2e6,
                  rate=1.1e-7, rw_var=0.0, phase0=0.3, t_frac=0.123456, t0=1000, rlg0=0, seq0=0,
                  bias_cpr=16384, rng=None, extra_rates=None):
    """(records, truth): RECORD_DTYPE records of one dwell (mark 0 first) and the true values:
    ``T`` mark times (ticks from t0, float), ``rho`` RLG angles at the marks (counts, without
    rlg0), ``phi`` input angles at the marks, ``s``, ``d`` (true durations), ``rates`` (per
    sample)."""
    s, end_dir = direction_pattern(turns, cycles, roll=roll)
    n = len(s)
    d = np.where(s != 0, period, tau).astype(np.float64)
    rates = np.full(n, float(rate))
    if extra_rates is not None:
        rates = rates + extra_rates
    if rw_var > 0:
        rates = rates + rng.normal(0.0, 1.0, n) * np.sqrt(rw_var * d) / d
    T = np.concatenate([[0.0], np.cumsum(d)]) + t_frac
    phi = np.concatenate([[0.0], np.cumsum(rates * d)])
    theta = np.concatenate([[0.0], np.cumsum(s)])
    rho = k_true * theta + phi + phase0
    # the table's direction around each mark: mark 0 is crossed in sample 0's starting direction
    mark_dir = np.concatenate([[s[0] if s[0] != 0 else -end_dir[0]], end_dir])
    table_rate = k_true / period
    r_before = np.concatenate([[rates[0]], rates])
    r_after = np.concatenate([rates, [rates[-1]]])
    rec = np.zeros(n + 1, dtype=RECORD_DTYPE)
    for k in range(n + 1):
        dirk = int(mark_dir[k])
        rb = dirk * table_rate + r_before[k]
        ra = dirk * table_rate + r_after[k]
        t_mark = math.ceil(T[k])
        rho_mark = rho[k] + ra * (t_mark - T[k])
        t_lim = t_mark - 1
        rho_lim = rho[k] - rb * (T[k] - t_lim)
        if dirk > 0:
            e1 = 4 * math.floor((rho_lim - 1) / 4) + 1
        else:
            e1 = 4 * math.ceil((rho_lim - 1) / 4) + 1
        e0 = e1 - 4 * dirk
        t_e1 = T[k] - (rho[k] - e1) / rb
        t_e0 = T[k] - (rho[k] - e0) / rb
        rec[k]["seq"] = (seq0 + k) % 2**32
        rec[k]["t_mark"] = (t0 + t_mark) % 2**64
        rec[k]["t_ref1"] = (t0 + math.ceil(t_e1)) % 2**64
        rec[k]["t_ref0"] = (t0 + math.ceil(t_e0)) % 2**64
        rec[k]["rlg_mark"] = (rlg0 + math.floor(rho_mark) + 2**31) % 2**32 - 2**31
        rec[k]["rlg_ref"] = (rlg0 + e1 + 2**31) % 2**32 - 2**31
        rec[k]["bias_delta"] = (s[k - 1] if k else 1) * bias_cpr
        rec[k]["dir"] = rec[k]["ref_dir0"] = rec[k]["ref_dir1"] = int(dirk > 0)
        rec[k]["plat_homed"] = 1
        rec[k]["seq_state"] = 1 if dirk > 0 else 2
    truth = {"T": T, "rho": rho, "phi": phi, "s": s, "d": d, "rates": rates}
    return rec, truth


# --------------------------------------------------------------------------------------------
# tests

import pytest

from host.samples import (Reason, samples_from_records, interpolated_mark_angle, calibrate_k,
                          still_runs, select_dwell, dwell_records, cycle_length, platform_angle,
                          k_from_fixed, k_to_fixed)

CPR = 16384


def test_differences_wrap_and_directions():
    """d_rlg modulo 2**32, durations modulo 2**64, s from bias_delta, by hand."""
    rec = np.zeros(4, dtype=RECORD_DTYPE)
    rec["seq"] = [2**32 - 2, 2**32 - 1, 0, 1]
    rec["t_mark"] = np.array([2**64 - 10, 2**64 - 3, 5, 105], dtype=np.uint64)
    rec["rlg_mark"] = [2**31 - 4, -2**31 + 6, 2**31 + 6 - 2_000_000, 2**31 + 6 - 2_000_000]
    rec["bias_delta"] = [0, CPR, -CPR, 0]
    sm = samples_from_records(rec, bias_cpr=CPR)
    assert sm.d_rlg.tolist() == [10, -2_000_000, 0]
    assert sm.duration.tolist() == [7, 8, 100]
    assert sm.s.tolist() == [1, -1, 0]
    assert sm.valid.all() and sm.left_out() == {}
    assert sm.seq.tolist() == [2**32 - 1, 0, 1]


@pytest.mark.parametrize("field, reason", [
    ("first", Reason.FIRST), ("lost", Reason.LOST), ("rlg_err", Reason.RLG_ERR),
    ("bias_err", Reason.BIAS_ERR), ("plat_err", Reason.PLAT_ERR), ("rlg_stale", Reason.RLG_STALE)])
def test_flag_reasons(field, reason):
    rec, _ = synth_records(cycles=1)
    rec[5][field] = 1
    sm = samples_from_records(rec, bias_cpr=CPR)
    assert sm.reasons[4] == reason and np.count_nonzero(~sm.valid) == 1
    assert sm.reason_names(4) == (reason.name.lower(),)
    assert sm.left_out() == {reason.name.lower(): 1}


def test_moving_gap_and_bias_delta_reasons():
    rec, _ = synth_records(cycles=2)
    rec[3]["plat_moving"] = 1                   # leaves out samples 2 and 3 (both ends)
    rec[10]["bias_delta"] = CPR - 1             # sample 9
    rec = np.delete(rec, 14)                    # a lost record: sample 13 spans a seq gap
    sm = samples_from_records(rec, bias_cpr=CPR)
    assert [i for i in range(len(sm)) if not sm.valid[i]] == [2, 3, 9, 13]
    assert sm.reasons[2] == sm.reasons[3] == Reason.PLAT_MOVING
    assert sm.reasons[9] == Reason.BIAS_DELTA and sm.reasons[13] == Reason.SEQ_GAP
    assert sm.left_out() == {"plat_moving": 2, "bias_delta": 1, "seq_gap": 1}
    assert [(r.start, r.stop) for r in still_runs(sm)] == [(0, 2), (4, len(sm))]
    ex = sm.exclude(np.arange(len(sm)) == 0)
    assert ex.reasons[0] == Reason.EXCLUDED and ex.left_out()["excluded"] == 1


def test_interpolation_against_true_angle():
    """The interpolated angle at each mark is the true RLG angle at the crossing to well below
    one count (the tick quantization of t_mark and t_ref is ~0.01 count at 92 ticks/count)."""
    rng = np.random.default_rng(1)
    for trial in range(20):
        rec, truth = synth_records(cycles=2, roll=int(rng.integers(0, 18)),
                                   phase0=float(rng.random()), rate=float(rng.normal(0, 1e-6)),
                                   rlg0=int(rng.integers(-2**31, 2**31)), t0=2**64 - 10**9)
        frac, ok = interpolated_mark_angle(rec)
        assert ok.all()
        rel = ((rec["rlg_ref"].astype(np.int64) - rec["rlg_ref"][0]) + 2**31) % 2**32 - 2**31
        got = rel + frac - frac[0]
        want = truth["rho"] - truth["rho"][0]
        err = np.abs(got - want)
        assert err.max() < 0.03, (trial, err.max())
        # and the integer count at the mark is the floor of the true angle at t_mark
        assert np.all(np.abs(rel + frac - (rec["rlg_mark"] - rec["rlg_ref"][0] + 0.5)) < 1.1)


def test_interpolation_edge_just_after_the_mark():
    """A reference edge a tick after t_mark (it reached the latch first): extrapolated back."""
    rec = np.zeros(1, dtype=RECORD_DTYPE)
    rec["t_ref0"], rec["t_ref1"], rec["t_mark"] = 1000, 1370, 1369
    rec["rlg_ref"], rec["rlg_mark"] = 4001, 4000
    rec["ref_dir0"] = rec["ref_dir1"] = 1
    frac, ok = interpolated_mark_angle(rec)
    assert ok[0] and frac[0] == pytest.approx(-4 / 370)
    rec["ref_dir0"] = rec["ref_dir1"] = 0                 # counting down: 4001 + 4/370
    rec["rlg_mark"] = 4001
    frac, ok = interpolated_mark_angle(rec)
    assert ok[0] and frac[0] == pytest.approx(4 / 370)


def test_interpolation_refused():
    rec, _ = synth_records(cycles=1)
    rec[2]["ref_dir0"] ^= 1                     # edges in different directions
    rec[4]["rlg_stale"] = 1
    rec[6]["rlg_ref"] += 8                      # inconsistent with rlg_mark
    rec[8]["t_ref0"] = rec[8]["t_ref1"]         # no period
    rec[10]["t_ref1"] = rec[10]["t_ref0"] - np.uint64(2000)   # long extrapolation
    _, ok = interpolated_mark_angle(rec)
    assert [i for i in range(len(rec)) if not ok[i]] == [2, 4, 6, 8, 10]
    sm = samples_from_records(rec, bias_cpr=CPR)
    bad = [i for i in range(len(sm)) if not sm.interp_ok[i]]
    assert bad == [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
    assert sm.left_out(sm.interp_ok) == {"rlg_stale": 1, "no_interpolation": 9}


def test_calibrate_k_exact_without_quantization():
    """Integer K, integer counts per sample, marks on ticks: d_rlg = s*K + w*d exactly."""
    rec, truth = synth_records(k_true=2_160_000.0, period=2e8, tau=2e7, rate=5e-8,
                               phase0=0.5, t_frac=0.0, cycles=2)
    sm = samples_from_records(rec, bias_cpr=CPR)
    assert np.array_equal(sm.d_rlg, np.round(truth["s"] * 2_160_000.0 + truth["rates"] *
                                             truth["d"]).astype(np.int64))
    cal = calibrate_k(sm)
    assert cal.k == pytest.approx(2_160_000.0, abs=1e-6)
    assert cal.rate == pytest.approx(5e-8, rel=1e-9)
    assert cal.residual_rms < 1e-6 and cal.used == len(sm)
    assert np.dot(cal.weights, sm.d_rlg) == pytest.approx(cal.k, abs=1e-6)
    assert cal.k_fixed == 2_160_000 * 2**16


def test_calibrate_k_with_quantization():
    rng = np.random.default_rng(2)
    errs = []
    for _ in range(30):
        k_true = 2_160_000 + float(rng.random())
        rec, _ = synth_records(k_true=k_true, phase0=float(rng.random()),
                               rate=float(rng.uniform(-2e-7, 2e-7)), cycles=3)
        sm = samples_from_records(rec, bias_cpr=CPR)
        cal = calibrate_k(sm)
        errs.append(cal.k - k_true)
        assert abs(cal.k - k_true) < 5 * cal.sigma_k + 1e-3
        icl = calibrate_k(sm, interpolated=True)
        assert abs(icl.k - k_true) < 0.01
    # quantization of whole forward / backward runs: error ~ 0.3 / 8 / sqrt(runs)
    assert np.std(errs) < 0.1


def test_fixed_point_k():
    assert k_from_fixed(k_to_fixed(2_160_000.37)) == pytest.approx(2_160_000.37, abs=2**-17)
    assert k_to_fixed(-1.5) == -98304 and k_from_fixed(98304) == 1.5


def test_select_dwell_whole_cycles():
    rec, truth = synth_records(cycles=3, roll=5)
    sm = samples_from_records(rec, bias_cpr=CPR)
    assert cycle_length(8) == 18
    dw = select_dwell(sm, turns=8)
    assert len(dw) == 54 and np.array_equal(dw.s, sm.s)
    dw2 = select_dwell(sm, turns=8, start=3, cycles=2)
    assert len(dw2) == 36 and np.array_equal(dw2.d_rlg, sm.d_rlg[3:39])
    assert len(dw2.records) == 37 and dw2.records[0]["seq"] == rec[3]["seq"]
    fwd = select_dwell(sm, turns=8, anchor="forward")
    # roll 5: 3 forward, reversal, 8 backward, reversal (index 12), then forward from 13
    assert fwd.records[0]["seq"] == rec[13]["seq"] and len(fwd) == 36
    assert np.count_nonzero(fwd.s == 1) == np.count_nonzero(fwd.s == -1) == 16
    with pytest.raises(ValueError, match="whole cycles"):
        select_dwell(sm, turns=8, cycles=4)
    with pytest.raises(ValueError, match="periodic"):
        select_dwell(sm, turns=7)


def test_dwell_records_and_platform_angle():
    rec, _ = synth_records(cycles=1, seq0=2**32 - 3)
    out = dwell_records(rec, first_seq=2**32 - 1, n=10)
    assert len(out) == 11 and out[0]["seq"] == 2**32 - 1 and out[1]["seq"] == 0
    with pytest.raises(ValueError):
        dwell_records(rec, first_seq=5, n=20)
    with pytest.raises(ValueError, match="consecutive"):
        dwell_records(np.delete(rec, 4), first_seq=2**32 - 3, n=10)
    cpr = 2**21
    rec["plat_pos"] = cpr // 4 + np.array([0, 1, -1] * 6 + [0])[:len(rec)]
    # count c is the angle between the encoder's edges c and c + 1: its middle, c + 1/2
    half = np.pi / cpr
    assert platform_angle(rec, plat_cpr=cpr) == pytest.approx(np.pi / 2 + half, abs=1e-9)
    rec["plat_pos"] = np.where(np.arange(len(rec)) % 2, -2, 0)    # across the zero: near 2*pi
    ang = platform_angle(samples_from_records(rec, bias_cpr=CPR), plat_cpr=cpr)
    assert ang == pytest.approx(2 * np.pi - np.pi * 2 / cpr * 18 / 19 + half, abs=1e-9)


def test_dwell_start_after_a_turns_change_but_not_after_lost_records():
    """host.dwell.dwell_start: a half cycle short of BIAS_TURNS (the count changed while it
    ran) moves a dwell's start past it; one short because records were lost in it does not
    (else every dwell on a lossy link waits for a half cycle without a loss)."""
    from host.dwell import dwell_start
    rec, _ = synth_records(turns=8, cycles=3)
    sm = samples_from_records(rec, bias_cpr=CPR)
    assert dwell_start(sm, 8) == 0
    short = np.delete(rec, [20, 21])        # two revolutions of the second cycle never ran...
    short["seq"] = np.arange(len(short))    # ...and no record is missing
    sm = samples_from_records(short, bias_cpr=CPR)
    z = np.nonzero(sm.s == 0)[0]
    assert dwell_start(sm, 8) == z[np.nonzero(z > 18)[0][0]]   # at the reversal ending it
    lossy = np.delete(rec, [4, 22, 31, 40])  # a lost record in four half cycles
    sm = samples_from_records(lossy, bias_cpr=CPR)
    assert np.count_nonzero(sm.reasons & Reason.SEQ_GAP) == 4
    assert dwell_start(sm, 8) == 0
