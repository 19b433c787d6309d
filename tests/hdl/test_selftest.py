"""The self-test board (hdl.selftest.SelftestBoard) in Verilator, found by the host's own find
(tb_selftest.py, scenario selftest_params.py).

Checks: (a) the host knows it found a self-test board and gives back the emulated azimuth
(contract.selftest.TRUE_AZIMUTH) within a tolerance derived independently of the host's
estimators: 4 sigma of the count quantisation at the fine dwells' ends (eqs. 6-7 with no random
walk, as find_rtl_check.reference_sigma: ``Q = sqrt(2/12) q`` per dwell of ``t`` seconds) plus the
rate table's rounding bound (contract.selftest.azimuth_quantisation); (b) the rate the table gave
the emulator, at every change, is the bit-exact model's (contract.selftest.reference_rates) for
the emulator's platform count; (c) the board model, given the model's rates and the logged
commands, latches the RTL's records field for field, and the bias drive and platform steps
match.
"""

import json
import math
import time

import pytest

from contract import selftest as ST
from contract.params import OMEGA_E
from hdl.selftest import SelftestBoard
from runner import Bench, cocotb_tests
from twin_top import TWIN_PROBES
from find_rtl_check import compare, cycle_ticks
import selftest_params as P

pytestmark = pytest.mark.cocotb


def run_bench():
    t0 = time.perf_counter()
    bench = Bench("selftest", SelftestBoard(params=P.PARAMS, instrument=P.SPEC), probes=TWIN_PROBES)
    build_s = time.perf_counter() - t0
    path = bench.build_dir / "selftest_log.json"
    bench.config = {"log": str(path)}
    path.unlink(missing_ok=True)
    for case in cocotb_tests("tb_selftest"):
        bench.run("tb_selftest", testcase=case)
    if not path.exists():
        raise RuntimeError(f"the bench wrote no log ({path}): see the simulator's output")
    log = json.loads(path.read_text())
    log["build_s"] = build_s
    return log


@pytest.fixture(scope="module")
def selftest_log():
    return run_bench()


def bias_start(log):
    """The first tick the bench saw ``bias_en`` high."""
    return next(t for t, en, _ in log["drive"] if en)


def model_rates(log):
    """The rate changes of the model (contract.selftest.reference_rates) for the logged
    platform counts and the first bias start."""
    return ST.reference_rates(P.ENTRIES, P.SHIFT, log["plat"], bias_start(log))


def _changes(pairs):
    """``pairs`` with the entries that repeat their predecessor's value left out."""
    out = []
    for t, v in pairs:
        if not out or out[-1][1] != v:
            out.append((t, v))
    return out


def test_selftest_find_gives_the_emulated_azimuth(selftest_log):
    log = selftest_log
    res = log["host"]["result"]
    assert res is not None, log["host"]["error"]
    assert res["board_info"] == {"clock_hz": P.CLOCK_HZ, "rtl": True, "selftest": True}
    test = res["selftest"]
    assert (test["emulated_azimuth"], test["emulated_latitude"]) == (ST.TRUE_AZIMUTH, ST.LATITUDE)
    assert res["latitude"] == ST.LATITUDE
    err = (res["azimuth"] - ST.TRUE_AZIMUTH + math.pi) % (2 * math.pi) - math.pi
    assert test["error_angle"] == pytest.approx(err, abs=1e-12)
    t_cycle = cycle_ticks(log["records"]) / P.CLOCK_HZ
    q = P.SPEC.q * math.sqrt(2.0 / 12.0)
    var = [(q / (c * t_cycle)) ** 2 for c in res["cycles_per_position"]]
    sigma = math.sqrt(sum(var)) / (2 * OMEGA_E * math.cos(ST.LATITUDE))
    tol = 4 * sigma + ST.azimuth_quantisation(P.SPEC, P.CLOCK_HZ)
    print(f"\nself-test find: error {math.degrees(err) * 3600:.2f}″, tolerance "
          f"{math.degrees(tol) * 3600:.2f}″ (σ quantisation {math.degrees(sigma) * 3600:.2f}″), "
          f"host σ {math.degrees(res['azimuth_sigma']) * 3600:.2f}″, host tolerance "
          f"{math.degrees(test['tolerance_angle']) * 3600:.2f}″ passed={test['passed']}; bias "
          f"{res['gyro_bias']:.4g} rad/s against {ST.BIAS:.4g}; {log['ticks'] / P.CLOCK_HZ:.2f} s "
          f"simulated in {log['wall_s']:.0f} s, build {log['build_s']:.0f} s")
    assert abs(err) < tol
    assert test["passed"]
    # the coarse find neglects the bias: B / Omega_h = 0.86° here
    coarse_err = (res["coarse_azimuth"] - ST.TRUE_AZIMUTH + math.pi) % (2 * math.pi) - math.pi
    assert abs(coarse_err) < math.radians(2.0), math.degrees(coarse_err)
    assert res["homing"] is not None
    assert res["link"]["records_missing"] == 0 and res["link"]["crc_errors"] == 0


def test_selftest_rate_is_the_reference_model(selftest_log):
    log = selftest_log
    rtl = _changes(log["rates"])
    model = model_rates(log)
    assert len(log["plat"]) > 500 and len(model) > 500   # homing, coarse and fine moves
    assert rtl == model[:len(rtl)] and len(model) - len(rtl) <= 1, \
        next(((a, b) for a, b in zip(rtl, model) if a != b), (len(rtl), len(model)))


def test_selftest_records_match_model(selftest_log):
    log = selftest_log
    c = compare(log, emulator=P.EMU_PARAMS, rates=model_rates(log))
    assert not log["faults"], log["faults"]
    assert not c["mismatch"], c["mismatch"][:5]
    assert len(c["rtl"]) >= 60 and any(r["plat_moving"] for r in c["rtl"])
    assert c["drive_ok"] and c["steps_ok"]
