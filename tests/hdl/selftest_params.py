"""The scaled scenario of the self-test bench (tb_selftest.py): the self-test board
(:class:`hdl.selftest.SelftestBoard`: instrument, emulator and rate table on one chip) in
Verilator, found by the host's own find procedure over the UART pins.

The board and the emulated instrument are those of the gateware-in-the-loop find
(find_rtl_params.py: a 1 MHz board, a table turning once per 50 ms with a 5 ms ramp, 256
bias-encoder counts, an RLG of 3000 counts per revolution, two turns each way, a platform
encoder of 1024 counts moved one count per step), with the RLG input rate from the board's own
table instead of the bench's physics. The truth is the self-test's (contract.selftest: azimuth,
latitude, bias); only the pulse equivalent is scaled (find_rtl_params' scaling: the horizontal
Earth rate is 20000 counts/s), so the host computes with the real Earth rate in rad/s. No noise:
the find's error is the count quantisation at the dwells' ends and the table's rounding. The
platform starts a few counts before its index, so the host's homing turns it onto it first.
"""

from dataclasses import replace

from contract.registers import BoardFlag
from contract.selftest import SelftestInstrument, rate_table
from host.selftest import instrument as host_instrument
import find_rtl_params as F

CLOCK_HZ = F.CLOCK_HZ

#: The board: the find bench's, flagged as a self-test board (and RTL).
PARAMS = replace(F.PARAMS, board_flags=int(BoardFlag.SELFTEST | BoardFlag.RTL),
                 build_hash=0x7365_6C66_0000_0001)

#: The emulated instrument (scaled as find_rtl_params'); it starts 8 counts before the index.
SPEC = SelftestInstrument(
    q=F.Q_HOST, rlg_cpr=F.EMU_PARAMS.rlg_cpr, bias_cpr_log2=F.EMU_PARAMS.bias_cpr_log2,
    table_rate=CLOCK_HZ / F.REV_TICKS, table_accel=CLOCK_HZ / F.REV_TICKS / (F.RAMP_TICKS / CLOCK_HZ),
    turns=F.INSTRUMENT.turns, plat_cpr_log2=F.EMU_PARAMS.plat_cpr_log2,
    plat_start=(1 << F.EMU_PARAMS.plat_cpr_log2) - 8,
    move_time=F.INSTRUMENT.move_time, samples=F.INSTRUMENT.samples)
EMU_PARAMS = SPEC.emulator_params(CLOCK_HZ)
ENTRIES, SHIFT = rate_table(SPEC, CLOCK_HZ)

#: What the host is told of the instrument (the self-test's description of SPEC).
INSTRUMENT = host_instrument(SPEC)
SAMPLES = F.SAMPLES
IDLE_TICKS = F.IDLE_TICKS
DRAIN_TICKS = F.DRAIN_TICKS
