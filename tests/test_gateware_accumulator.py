"""The gateware accumulator in use (issue 16, ``host/gateware_check.py``): every fine dwell of a
find runs the board's accumulator and the host compares its sums with its own of the same
records; a mismatch is a fault in the result and exit code 11; ``--estimator gateware`` is the
board's moving average; a dwell stopped early is "not checked", never a mismatch."""

import dataclasses
import json
import math

import pytest

from host import api
from host.board import Board
from host.cli import main
from host.errors import AccumulatorMismatch, FindFailed
from host import gateware_check as gw

EAST = math.radians(42.75)          # platform angle of east for the paper preset


def _find(seed=3, **kw):
    with api.open_twin(seed=seed) as s:
        return api.find(s, **kw)


def _flip_sum_a(monkeypatch):
    """Board.acc_read with one bit of ``sum_a`` flipped (the board's accumulator faulty)."""
    real = Board.acc_read

    def corrupt(self):
        acc = real(self)
        return dataclasses.replace(acc, sum_a=acc.sum_a ^ (1 << 20))
    monkeypatch.setattr(Board, "acc_read", corrupt)


def test_a_twin_find_matches_at_both_positions():
    res = _find(samples=16, east_angle=EAST)
    checks = res["gateware_check"]
    assert [c["status"] for c in checks] == ["match", "match"]
    assert [c["position"] for c in checks] == [1, 2]
    assert all(c["samples"] == 16 and 1 <= c["m"] <= 16 for c in checks)   # optimal: N = revs
    assert "gateware_fault" not in res


def test_a_whole_cycle_find_checks_the_whole_dwell_and_says_so_in_text_and_json(capsys):
    assert main(["find", "--sim", "--seed", "3", "--estimator", "moving", "-N", "16",
                 "--east", "42.75"]) == 0
    out = capsys.readouterr().out
    assert "gateware accumulator: both positions match the host's sums" in out
    assert main(["find", "--sim", "--seed", "3", "--estimator", "moving", "-N", "16",
                 "--east", "42.75", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [c["status"] for c in doc["gateware_check"]] == ["match", "match"]
    assert [c["samples"] for c in doc["gateware_check"]] == doc["samples_used"]   # 18: the dwell


def test_corrupted_sums_are_a_mismatch_in_the_result(monkeypatch):
    _flip_sum_a(monkeypatch)
    res = _find(samples=16, east_angle=EAST)
    checks = res["gateware_check"]
    assert [c["status"] for c in checks] == ["mismatch", "mismatch"]
    assert "sum_a" in checks[0]["reason"]
    assert "position 1 and position 2" in res["gateware_fault"]
    assert math.isfinite(res["azimuth"])            # the host's azimuth, from the records


def test_corrupted_sums_exit_11_with_the_result_and_a_warning(monkeypatch, capsys):
    _flip_sum_a(monkeypatch)
    code = main(["find", "--sim", "--seed", "3", "-N", "16", "--east", "42.75", "--json"])
    cap = capsys.readouterr()
    assert code == AccumulatorMismatch.exit_code == 11
    doc = json.loads(cap.out)
    assert doc["ok"] and "gateware_fault" in doc and math.isfinite(doc["azimuth_rad"])
    assert "nf-host: warning: the gateware accumulator's sums differ" in cap.err
    assert main(["find", "--sim", "--seed", "3", "-N", "16", "--east", "42.75"]) == 11
    assert "WARNING: the gateware accumulator's sums differ" in capsys.readouterr().out


def test_gateware_estimator_fails_on_a_mismatch(monkeypatch):
    _flip_sum_a(monkeypatch)
    with pytest.raises(AccumulatorMismatch, match="fine position 1"):
        _find(estimator="gateware", samples=16, east_angle=EAST)


@pytest.mark.parametrize("coarse", [False, True])
def test_gateware_estimator_equals_the_software_moving_average(coarse):
    """Same seed, same dwells: the board's moving average at the dwell's K is the software's
    (the raw rate at ACC_K differs by (K - ACC_K) * sum s_i w_i / sum w_i d_i: kept in details)."""
    kw = dict(samples=32) if coarse else dict(samples=32, east_angle=EAST)
    soft = _find(estimator="moving", **kw)
    board = _find(estimator="gateware", **kw)
    assert board["estimator"] == "gateware" and soft["estimator"] == "moving"
    assert board["azimuth"] == pytest.approx(soft["azimuth"], abs=1e-9)
    assert board["rates"] == pytest.approx(soft["rates"], rel=1e-9, abs=1e-15)
    assert board["rate_sigmas"] == soft["rate_sigmas"]
    assert [c["status"] for c in board["gateware_check"]] == ["match", "match"]


def test_board_rate_at_acc_k_is_the_moving_average_at_that_k():
    """Without re-referencing K, the board's rate is the software moving average with K fixed at
    ACC_K, to rounding (the sums are those of eqs. 10-11)."""
    from host import estimators as est
    from host.samples import k_from_fixed
    seen = []
    real = gw.gateware_estimates

    def spy(ests, smps, accs, checks, *, inst, clock_hz):
        out = real(ests, smps, accs, checks, inst=inst, clock_hz=clock_hz)
        for e, smp, c in zip(out, smps, checks):
            k = k_from_fixed(gw.k_to_fixed(c["k"]))
            ref = est.moving_average(smp, m=c["m"], k=k, q=inst.q, clock_hz=clock_hz)
            seen.append((e.details["rate_at_acc_k"], ref.rate))
        return out
    mp = pytest.MonkeyPatch()
    mp.setattr(gw, "gateware_estimates", spy)
    try:
        _find(estimator="gateware", samples=16, east_angle=EAST)
    finally:
        mp.undo()
    assert len(seen) >= 2
    for raw, ref in seen:
        assert raw == pytest.approx(ref, rel=1e-9)


def test_target_sigma_stop_is_not_checked_never_a_mismatch():
    res = _find(estimator="moving", samples=64, east_angle=EAST,
                target_sigma=math.radians(60 / 3600))          # 60″: reached early
    assert res["revolutions_per_position"][0] < 64
    checks = res["gateware_check"]
    assert {c["status"] for c in checks} == {"not checked"}
    assert all("the dwell ended after" in c["reason"] for c in checks)
    assert "gateware_fault" not in res


def test_gateware_estimator_refuses_a_dwell_the_board_did_not_finish():
    with pytest.raises(FindFailed, match="not done"):
        _find(estimator="gateware", samples=64, east_angle=EAST,
              target_sigma=math.radians(60 / 3600))


def test_gateware_dwell_longer_than_the_accumulator_is_a_usage_error(capsys):
    assert main(["find", "--sim", "--estimator", "gateware", "-N", "600"]) == 2
    assert "more than the gateware accumulator's 511" in capsys.readouterr().err


def test_optimal_dwell_longer_than_n_max_checks_its_first_n_max():
    n, m = gw.accumulator_plan(600, estimator="optimal", moving_points=None)
    assert (n, m) == (511, gw.est.default_m(511))


def test_lost_records_are_not_checked(monkeypatch):
    """Records missing from the dwell: the host cannot reproduce the sums: "not checked"."""
    def lossy(records, *, first_seq, n):
        raise ValueError("records of the dwell are not consecutive (records lost)")
    monkeypatch.setattr(gw, "dwell_records", lossy)
    res = _find(samples=16, east_angle=EAST)
    assert {c["status"] for c in res["gateware_check"]} == {"not checked"}
    assert "records lost" in res["gateware_check"][0]["reason"]
