"""The simulated board at full physical scale: its records against independent expectations
(table kinematics, Earth rate, the sequencer's reversal rule), determinism, the accumulator
registers against the host's reimplementation, and FIFO loss with the stream off."""

import math

import numpy as np
import pytest

from contract.accumulator import FRAC_BITS
from contract.registers import Command
from host.board import open_board
from host.estimators import gateware_sums
from host.samples import k_to_fixed
from sim.physics.earth import OMEGA_E
from sim.twin import make_board

#: A platform fine enough for the tests and quick (steps per count <= 1 as the emulator needs).
FAST_PLATFORM = {"platform.encoder_cpr_log2": "19", "platform.gear_ratio": "180"}


def _board(preset="paper", seed=3, **extra):
    dev = make_board(preset, seed=seed, overrides={**FAST_PLATFORM, **extra})
    return dev, open_board(device=dev)


def _records(board, n, turns=8):
    board.configure(bias_turns=turns, bias_cpr=16384, mark_pos=0)
    board.stream(True)
    board.bias_start()
    return board.collect(n)


def test_identifies_as_simulated():
    dev, b = _board()
    assert b.info.simulated and not b.info.rtl
    assert b.info.clock_hz == 100_000_000


def test_records_follow_the_table_and_the_sequencer():
    """Durations are one revolution at 180 deg/s; bias_delta follows 8 turns each way with a 0
    sample at each reversal; the revolution's RLG share is 2.16 M counts."""
    dev, b = _board("ideal")
    recs = _records(b, 60)[:60]
    assert np.all(np.diff(recs["seq"].astype(np.int64)) == 1)
    delta = recs["bias_delta"][1:]
    assert set(np.unique(delta)) <= {0, 16384, -16384}
    # reversal rule: after the first reversal, runs of 8 revolutions separated by one 0 sample
    zeros = np.nonzero(delta == 0)[0]
    assert len(zeros) >= 3 and np.all(np.diff(zeros) == 9)
    full = np.nonzero(delta != 0)[0]
    d = np.diff(recs["t_mark"].astype(np.int64))[full]
    assert np.all(np.abs(d - 200_000_000) <= 2)            # 2 s at 100 MHz, within a tick or two
    rlg = np.diff(recs["rlg_mark"].astype(np.int64))[full]
    share = np.sign(delta[full]) * 2_160_000
    # ideal preset: zero azimuth 0, so the input is the Earth rate at the platform's heading 0
    preset = dev.model.twin.preset
    w = OMEGA_E * math.cos(preset.site.latitude) * math.cos(preset.site.zero_azimuth)
    expected = w * 2.0 / dev.model.twin.q_rad
    assert np.all(np.abs((rlg - share) - expected) <= 1.5)


def test_same_seed_same_records_other_seed_different():
    a = _records(_board(seed=7)[1], 20)[:20]
    b = _records(_board(seed=7)[1], 20)[:20]
    c = _records(_board(seed=8)[1], 20)[:20]
    assert np.array_equal(a, b)
    assert not np.array_equal(a["rlg_mark"], c["rlg_mark"])


def test_accumulator_registers_equal_host_sums():
    """ACC_* read over the protocol equal the host's own exact sums on the same records."""
    dev, b = _board(seed=5)
    k = 2_160_000.0
    b.configure(bias_turns=8, bias_cpr=16384, mark_pos=0, acc_n=30, acc_m=10, acc_k=k)
    b.stream(True)
    b.bias_start()
    b.collect(3)
    b.acc_start()
    acc = b.acc_wait(timeout=200.0)
    assert acc.done and acc.count == 30
    recs = np.concatenate([b.link.take_records(), b.collect(1)])
    first = np.nonzero(recs["seq"] == acc.first_seq)[0][0]
    arr = recs[first:first + 31]
    sums = gateware_sums(arr, n=30, m=10, k_fixed=k_to_fixed(k), bias_cpr=16384)
    for name in ("sum_a", "sum_d", "start_a", "end_a", "start_d", "end_d"):
        assert getattr(acc, name) == sums[name], name
    assert arr["seq"][0] == acc.first_seq


def test_stream_off_fills_fifo_then_counts_losses():
    dev, b = _board(seed=2)
    b.configure(bias_turns=8, bias_cpr=16384, mark_pos=0)
    b.bias_start()
    dev.run_for(40 * 200_000_000)            # 40 revolutions with nobody reading
    assert b.read_reg("LOST_TOTAL") > 0
    fifo = (b.read_reg("CORE_STATUS") >> 8) & 0xFF
    assert fifo == dev.model.fifo_depth
    b.stream(True)
    recs = b.collect(dev.model.fifo_depth + 1)
    lost = recs[recs["lost"] == 1]
    assert len(lost) == 1
    gap = int(lost["seq"][0]) - int(recs["seq"][lost_index(recs)]) - 1
    assert gap == lost["lost_count"][0]


def lost_index(recs):
    return int(np.nonzero(recs["lost"] == 1)[0][0]) - 1


def test_platform_move_settles_at_target_and_records_flag_it():
    dev, b = _board(seed=4)
    from host.procedures import Instrument
    inst = Instrument.from_preset(dev.model.twin.preset)
    b.configure(bias_turns=8, bias_cpr=16384, mark_pos=0)
    b.set_platform_profile(inst.profile())
    b.stream(True)
    b.bias_start()
    b.collect(2)
    target = inst.plat_cpr // 4
    pos = b.move_platform(target, timeout=60)
    assert abs(pos - target) <= 1
    recs = np.concatenate([b.link.take_records(), b.collect(3)])
    still = recs[recs["plat_moving"] == 0]
    assert abs(int(still["plat_pos"][-1]) - target) <= 1


def test_estop_cuts_a_fast_move_short():
    """An e-stop in the middle of a (fast) platform move stops the platform where it is and the
    controller reports the fault, as the gateware would."""
    dev, b = _board(seed=6)
    from host.procedures import Instrument
    from contract.registers import Command
    inst = Instrument.from_preset(dev.model.twin.preset)
    b.configure(bias_turns=8, bias_cpr=16384, mark_pos=0)
    b.set_platform_profile(inst.profile())
    b.write_reg("PLAT_TARGET", inst.plat_cpr // 2)
    b.write_reg("PLAT_MOVE_STEPS", round(inst.plat_cpr // 2 * inst.steps_per_count))
    b.command(Command.PLAT_GO)
    dev.run_for(3 * 100_000_000)                  # 3 s into the 8-s move
    dev.model.set_inputs(estop=1)
    dev.run_for(1000)
    where = b.read_reg("PLAT_COUNT")
    assert 0 < where < inst.plat_cpr // 2 - 1000
    st = b.platform_state()
    assert st["fault"] and not st["moving"]
    dev.run_for(5 * 100_000_000)
    assert b.read_reg("PLAT_COUNT") == where
