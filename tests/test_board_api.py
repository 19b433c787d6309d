"""host.board against the fake board (in process): identification and its mismatch errors,
registers by name, configuration units, bias, platform, accumulator, records, faults, status."""

import numpy as np
import pytest

from contract.accumulator import FRAC_BITS
from contract.protocol import PROTOCOL_VERSION
from contract.record import record_from_int, record_to_int
from contract.registers import REGISTERS, MAGIC, GATEWARE_VERSION, BoardFlag, FaultBit
from host.board import Board, PlatformProfile, open_board, fault_error
from host.errors import (ProtocolMismatch, GatewareMismatch, NoBoard, LinkTimeout, BiasFault,
                         PlatformFault, EStop, RecordLoss, DeviceFault)
from host.link import Link
from host.transport import DeviceTransport
from sim.accumulator_model import moving_average_literal
from sim.doubles.fake_board import FakeBoard
from sim.doubles.usb_ftdi import emulated_usb


def board_of(fake=None, **kw):
    fake = fake or FakeBoard(**kw)
    return open_board(device=fake), fake


def test_identify():
    b, fake = board_of(clock_hz=48_000_000, build_hash=0xFEED_0000_BEEF_0001)
    info = b.info
    assert (info.magic, info.protocol_version, info.clock_hz) == (MAGIC, PROTOCOL_VERSION, 48_000_000)
    assert info.gateware_version == (GATEWARE_VERSION >> 16, GATEWARE_VERSION & 0xFFFF)
    assert info.build_hash == 0xFEED_0000_BEEF_0001 and info.simulated and not info.rtl
    assert b.identify(expected_build_hash=0xFEED_0000_BEEF_0001) == info


@pytest.mark.parametrize("kw, error", [
    ({"protocol_version": PROTOCOL_VERSION + 1}, ProtocolMismatch),
    ({"magic": 0x1234_5678}, GatewareMismatch),
    ({"gateware_version": GATEWARE_VERSION + (1 << 16)}, GatewareMismatch),
    ({"gateware_version": GATEWARE_VERSION - 1}, GatewareMismatch),
])
def test_identify_mismatches(kw, error):
    with pytest.raises(error) as exc:
        open_board(device=FakeBoard(**kw))
    assert exc.value.exit_code == error.exit_code


def test_build_hash_mismatch():
    with pytest.raises(GatewareMismatch, match="build hash"):
        open_board(device=FakeBoard(build_hash=1), expected_build_hash=2)


def test_no_board_without_url_or_usb_devices():
    with emulated_usb(), pytest.raises(NoBoard):
        open_board()


def test_wide_registers_are_split_into_words():
    b, fake = board_of()
    b.write_reg("ACC_K", -3)                       # 48-bit signed
    assert fake.regfile["ACC_K"] == (1 << 48) - 3
    k = REGISTERS["ACC_K"].address
    assert b.link.read(k, 2) == [0xFFFF_FFFD, 0xFFFF]
    assert b.read_reg("ACC_K") == -3
    fake.ident["BUILD_HASH"] = 0x0102_0304_0506_0708
    assert b.read_reg("BUILD_HASH") == 0x0102_0304_0506_0708
    with pytest.raises(ValueError):
        b.write_reg("ACC_K", 1 << 47)
    with pytest.raises(ValueError):
        b.write_reg("MAGIC", 1)


def test_burst_reads_equal_single_reads():
    b, fake = board_of()
    b.configure(bias_turns=5, acc_n=100, acc_m=7, bias_cpr=4096, mark_pos=12)
    names = ["BIAS_CPR", "MARK_POS", "STREAM_CTRL", "BIAS_TURNS", "ACC_N", "ACC_M", "ACC_K",
             "CLOCK_HZ", "BUILD_HASH"]
    together = b.read_regs(names)
    assert together == {n: b.read_reg(n) for n in names}
    assert (together["BIAS_CPR"], together["MARK_POS"], together["ACC_N"]) == (4096, 12, 100)


def test_configure_units():
    b, fake = board_of(clock_hz=50_000_000)
    b.configure(bias_mark_timeout=1.5, acc_k=2_160_000.25,
                platform=PlatformProfile(v_max=2000.0, v_approach=100.0, accel=4000.0,
                                         steps_per_count=0.5, tolerance=3, settle=0.2,
                                         timeout=12.0, follow_steps=40, dir_invert=True))
    r = fake.regfile
    assert r["BIAS_MARK_TIMEOUT"] == 75_000_000
    assert r["ACC_K"] == 2_160_000 * 2 ** 16 + 2 ** 14
    # NCO increments: steps per tick x 2^32; acceleration: steps per tick^2 x 2^48
    assert r["PLAT_V_MAX"] == round(2000 * 2 ** 32 / 50e6)
    assert r["PLAT_V_APPROACH"] == round(100 * 2 ** 32 / 50e6)
    assert r["PLAT_ACCEL"] == round(4000 * 2 ** 48 / 50e6 ** 2)
    assert (r["PLAT_TOLERANCE"], r["PLAT_SETTLE"], r["PLAT_TIMEOUT"]) == (3, 10_000_000, 600_000_000)
    assert (r["PLAT_FOLLOW_STEPS"], r["PLAT_CONFIG"]) == (40, 1)


def test_record_stream_follows_the_bias_sequence():
    b, fake = board_of(rev_time=0.5)
    b.configure(bias_turns=3)
    b.stream(True)
    b.bias_start()
    recs = b.collect(20)
    assert recs.size >= 20
    assert np.all(np.diff(recs["seq"].astype(np.int64)) == 1) and b.seq_gaps == 0
    # first mark 0; then 3 forward revolutions, a reversal (0), 3 backward, ...
    cpr = 16384
    expected = [0] + ([cpr] * 3 + [0] + [-cpr] * 3 + [0]) * 3
    assert list(recs["bias_delta"][:20]) == expected[:20]
    assert recs["first"][0] == 1 and not recs["first"][1:].any()
    # the table's share cancels over whole bias cycles: RLG gain = input counts only
    ticks = np.diff(recs["t_mark"].astype(np.int64))
    assert np.all(np.abs(ticks - 50_000_000) <= 100)


def test_accumulator_matches_the_literal_moving_average():
    b, fake = board_of(rev_time=0.25)
    n, m, k = 12, 4, 2_160_000
    b.configure(bias_turns=2, acc_n=n, acc_m=m, acc_k=k)
    b.stream(True)
    b.bias_start()
    b.acc_start()
    acc = b.acc_wait(timeout=30.0)
    recs = b.collect(n + 1, max_idle=5.0)
    assert acc.done and not acc.busy and acc.count == n
    dwell = [record_from_int(record_to_int({name: int(r[name]) for name in recs.dtype.names}))
             for r in recs if r["seq"] >= acc.first_seq][:n + 1]
    ref = moving_average_literal(dwell, n=n, m=m, k_fixed=k << FRAC_BITS)
    assert (acc.sum_a, acc.sum_d) == (ref["sum_a"], ref["sum_d"])
    assert acc.end_a - acc.start_a == ref["moving_a"] and acc.end_d - acc.start_d == ref["moving_d"]
    # 22 input counts per revolution of 0.25 s: 88 counts/s, 8.8e-7 counts per tick
    assert acc.moving_rate == pytest.approx(22 / 25e6, rel=0.1)


def test_accumulator_wait_times_out_in_board_time():
    b, fake = board_of()
    b.acc_start()                                  # the bias table is not running: no marks
    with pytest.raises(LinkTimeout, match="board time"):
        b.acc_wait(timeout=0.5)
    assert fake.now / fake.clock_hz >= 0.5


def test_platform_move_settles_at_target():
    b, fake = board_of(move_time=2.0)
    b.configure(platform=PlatformProfile(v_max=1e4, v_approach=500, accel=2e4, steps_per_count=0.25))
    t0 = fake.now
    assert b.move_platform(-52_000) == -52_000
    assert fake.regfile["PLAT_MOVE_STEPS"] & 0xFFFF_FFFF == (-13_000) & 0xFFFF_FFFF
    assert (fake.now - t0) / fake.clock_hz >= 2.0
    st = b.platform_state()
    assert st["settled"] and st["state"] == "DONE" and not st["fault"]


def test_platform_that_never_settles_faults():
    b, fake = board_of()
    fake.plat_stuck = True
    with pytest.raises(PlatformFault):
        b.move_platform(1000)


def test_estop_during_a_move():
    b, fake = board_of(move_time=5.0)
    b.move_platform(1000, wait=False)
    fake.set_estop(True)
    with pytest.raises(EStop) as exc:
        b.wait_settled(timeout=10.0)
    assert exc.value.status & FaultBit.ESTOP
    b.clear_faults()                             # the e-stop is a level: the fault stays
    assert "ESTOP" in b.status()["faults"]
    fake.set_estop(False)
    b.clear_faults()
    assert b.status()["faults"] == []


def test_bias_drive_fault_frame_raises_bias_fault():
    b, fake = board_of(rev_time=0.5)
    b.stream(True)
    b.bias_start()
    next(b.iter_records())
    fake.set_drive_fault(bias=True)
    with pytest.raises(BiasFault) as exc:
        for _ in b.iter_records():
            pass
    assert exc.value.status & FaultBit.BIAS_DRIVE and exc.value.status & FaultBit.BIAS_FAULT
    assert b.status()["bias"]["state"] == "FAULT"


def test_record_loss_when_the_fifo_overflows():
    b, fake = board_of(rev_time=0.1, fifo_depth=4)
    b.bias_start()                                 # stream off: records wait in the FIFO
    b.acc_start()
    with pytest.raises(LinkTimeout):
        b.acc_wait(timeout=1.0)                    # 10 marks pass; N = 48 is not reached
    assert b.read_reg("LOST_TOTAL") >= 5
    b.stream(True)
    with pytest.raises(RecordLoss):
        for _ in b.iter_records(strict=True):
            pass


def test_iter_records_times_out_without_records():
    b, fake = board_of()
    b.stream(True)
    with pytest.raises(LinkTimeout, match="no records"):
        next(b.iter_records(max_idle=1.0))


def test_fault_error_classes():
    assert type(fault_error(FaultBit.ESTOP | FaultBit.PLAT_FAULT)) is EStop
    assert type(fault_error(FaultBit.PLAT_DRIVE)) is PlatformFault
    assert type(fault_error(FaultBit.BIAS_FAULT)) is BiasFault
    assert type(fault_error(FaultBit.RECORD_LOST)) is RecordLoss
    assert type(fault_error(1 << 20)) is DeviceFault


def test_status_summary():
    b, fake = board_of()
    b.configure(bias_turns=4)
    s = b.status()
    assert s["board"]["simulated"] and s["bias"]["state"] == "IDLE" and s["bias"]["turns"] == 4
    assert s["platform"]["state"] == "IDLE" and s["faults"] == []
    assert 0 < s["board_link"]["frames_ok"] <= fake.link.frames_ok
    assert s["host_link"]["timeouts"] == 0
    b.bias_start()
    assert b.status()["bias"]["state"] == "FORWARD" and b.status()["bias"]["motor_enable"]


def test_board_flags_rtl():
    b, _ = board_of(board_flags=BoardFlag.SIMULATED | BoardFlag.RTL)
    assert b.info.rtl and b.info.simulated


def test_board_needs_identify_for_units():
    b = Board(Link(DeviceTransport(FakeBoard())))
    with pytest.raises(Exception, match="identify"):
        b.ticks(1.0)
