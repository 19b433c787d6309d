"""The host's own find procedure driving the real gateware in Verilator (tb_find_rtl.py,
scenario find_rtl_params.py): coarse find, then the east-west two-position fine find, on the
board wired to the instrument emulator, with the RLG input rate from the twin's physics.

Checks: (a) the azimuth the host computes is within 4 sigma of the truth, sigma from eqs. 6-7
with the scenario's random walk and count quantization (find_rtl_check.reference_sigma; the
host's own sigma must agree with it within the moving average's gain), and the coarse find
(two positions, the gyro's bias taken as 0: host.coarse) lands within 2 degrees; (b) the board model (:class:`sim.instrument_model.InstrumentModel`)
replaying the logged inputs gives the RTL's records field for field, and the host received
exactly the records the board sent; the bias drive and platform steps match too.
"""

import math

import pytest

from find_rtl_check import run_bench, compare, summary
import find_rtl_params as P

pytestmark = pytest.mark.cocotb


@pytest.fixture(scope="module")
def find_log():
    return run_bench(coarse=True, estimator="moving")


@pytest.fixture(scope="module")
def checked(find_log):
    return compare(find_log)


def test_find_azimuth_within_sigma(find_log, checked):
    s = summary(find_log, checked)
    print(f"\nRTL find: azimuth {math.degrees(s['azimuth']):.5f}°, truth "
          f"{math.degrees(s['truth']):.5f}°, error {math.degrees(s['error']) * 3600:.1f}″, "
          f"σ (eqs. 6-7) {math.degrees(s['sigma']) * 3600:.1f}″, host σ "
          f"{math.degrees(s['sigma_host']) * 3600:.1f}″; {s['sim_s']:.2f} s simulated in "
          f"{s['wall_s']:.0f} s wall = {s['sim_s_per_wall_s']:.4f} simulated s per wall s")
    res = find_log["host"]["result"]
    assert res["board_info"] == {"clock_hz": P.CLOCK_HZ, "rtl": True}
    assert res["true_azimuth"] == P.TRUE_AZIMUTH
    assert abs(s["error"]) < 4 * s["sigma"], s
    # the host's own sigma (the moving average under its noise model) is at least the
    # reference's random-walk part (about 0.7 of it here) and above the reference by no more
    # than its trapezoidal weights' 10 % on that part (find_rtl_check's doc)
    assert 0.4 * s["sigma"] < s["sigma_host"] < 1.1 * s["sigma"], s
    coarse_err = (res["coarse_azimuth"] - P.TRUE_AZIMUTH + math.pi) % (2 * math.pi) - math.pi
    # the coarse find neglects the bias: B/Omega_h = 150/20000 rad = 0.43° here, plus noise
    assert abs(coarse_err) < math.radians(2.0), math.degrees(coarse_err)
    # every fine sample with the platform still was used: no loss, no flags
    assert res["samples_left_out"] == [0, 0], res["left_out_reasons"]
    assert res["link"]["records_missing"] == 0 and res["link"]["crc_errors"] == 0
    # the board's accumulator (the RTL's) gave the host's sums of the same records, both dwells
    print("gateware check:", res["gateware_check"])
    assert [c["status"] for c in res["gateware_check"]] == ["match", "match"], res["gateware_check"]


def test_find_records_match_model(find_log, checked):
    c = checked
    log = find_log
    assert not log["faults"], log["faults"]
    assert not c["mismatch"], c["mismatch"][:5]
    # the run does what a find does: reversals, platform moves, records while moving
    rtl = c["rtl"]
    assert len(rtl) >= 60, len(rtl)
    assert sum(r["bias_delta"] == 0 and not r["first"] for r in rtl) >= 10
    assert any(r["plat_moving"] for r in rtl)
    assert len({r["plat_pos"] for r in rtl if not r["plat_moving"]}) >= 4   # 2 coarse + 2 fine
    # the host received every record the board sent until it stopped reading
    assert len(c["host"]) >= len(rtl) - 3
    # a 90° coarse move, the move to east or west, the 180° move: over 768 steps at 1024 per turn
    assert c["drive_ok"] and c["steps_ok"] and c["steps"] > 700
