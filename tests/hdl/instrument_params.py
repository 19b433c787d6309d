"""Parameters of the full-board bench (tb_instrument.py), in one place for runner and bench."""

from dataclasses import replace

from hdl.instrument import InstrumentParams
from contract.params import CoreParams

#: The board as the bench builds it: a fast UART (4 clock cycles per bit) and short filters.
PARAMS = InstrumentParams(
    clock_hz=100_000_000,
    baud=25_000_000,
    core=CoreParams(rlg_hold=2, bias_hold=3, plat_hold=3, fifo_depth=8),
    step_width=4,
    board_flags=2,                     # BoardFlag.RTL
    build_hash=0x0123_4567_89AB_CDEF,
)

#: The same board in the form the iCE40 build uses (hdl.top: no pipeline stages for fast
#: clocks), its UART at 8 clock cycles per bit, the fastest its counters in block RAM allow
#: (hdl.instrument RAM_COUNTERS).
SMALL_PARAMS = replace(
    PARAMS, baud=12_500_000,
    core=replace(PARAMS.core, record_stage=False, mark_lookahead=False,
                         decoder_one_adder=True, record_lanes=True),
    acc_registered_operand=False, motion_registered_ramp=False, motion_config_stages=0,
    link_one_buffer=True, regs_rw_ram=True)
#: The forms the bench runs: name -> parameters.
FORMS = {"fast": PARAMS, "small": SMALL_PARAMS}

#: The bench's instrument: bias-encoder counts per revolution, ticks per bias count, ticks per
#: RLG count (at the table's rate), RLG counts per table revolution.
BIAS_CPR = 40
BIAS_GAP = 100
RLG_GAP = 10
RLG_PER_REV = BIAS_CPR * BIAS_GAP // RLG_GAP
#: Counts the table coasts past the mark when the sequencer reverses it.
OVERRUN = 3
#: Bad frames sent through the UART pins (the link bench sends 10 000 at byte level).
BAD_FRAMES = 300
