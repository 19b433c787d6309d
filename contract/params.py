"""Widths, pin names and elaboration parameters of the acquisition board, shared by the gateware,
its models and the host."""

from dataclasses import dataclass, asdict

__all__ = ["CoreParams", "TIMEBASE_WIDTH", "COUNT_WIDTH", "PHASE_WIDTH", "SEQ_WIDTH",
           "ERROR_COUNTER_WIDTH", "LOST_COUNT_WIDTH", "LOST_TOTAL_WIDTH", "SYNC_STAGES",
           "TURNS_WIDTH", "TIMEOUT_WIDTH", "REVERSALS_WIDTH", "PIN_NAMES", "BAUD", "velocity_cap",
           "OMEGA_E"]

#: Earth's sidereal rotation rate (WGS 84 / IERS), rad/s: the host's solution, the twin's
#: physics and the self-test board's rate table all take it from here.
OMEGA_E = 7.2921150e-5

#: Width of the free-running time base, in bits (ticks of the system clock).
TIMEBASE_WIDTH = 64
#: Width of the RLG, bias-encoder and platform-encoder counts, in bits (two's complement, wrapping).
COUNT_WIDTH = 32
#: Width of the bias-table phase counter (position within one revolution), in bits.
PHASE_WIDTH = 24
#: Width of the record sequence number, in bits (wrapping).
SEQ_WIDTH = 32
#: Width of each decoder's illegal-transition counter, in bits (wrapping).
ERROR_COUNTER_WIDTH = 16
#: Width of the per-record count of records lost before it, in bits (saturating).
LOST_COUNT_WIDTH = 8
#: Width of the total lost-record counter (LOST_TOTAL), in bits (wrapping).
LOST_TOTAL_WIDTH = 32
#: Flip-flops in each input synchronizer.
SYNC_STAGES = 2

#: Bias sequencer: width of ``turns`` and ``turn`` (revolutions per direction), bits.
TURNS_WIDTH = 8
#: Bias sequencer: width of the mark timeout, bits (ticks).
TIMEOUT_WIDTH = 32
#: Bias sequencer: width of the reversal counter, bits (wrapping).
REVERSALS_WIDTH = 16

#: Asynchronous acquisition inputs of the core, in the order the benches drive them.
PIN_NAMES = ("rlg_a", "rlg_b", "bias_a", "bias_b", "bias_z", "plat_a", "plat_b", "plat_z")

#: The board's UART bit rate, bit/s (8N1).
BAUD = 3_000_000


def velocity_cap(step_width):
    """Largest NCO increment (steps per tick x 2**32) the platform motion controller uses: a
    carry at most every ``2 * step_width`` ticks."""
    return (1 << 32) // (2 * step_width)


@dataclass(frozen=True)
class CoreParams:
    """Elaboration-time parameters of :class:`hdl.core.AcquisitionCore`.

    The ``*_hold`` values are glitch-filter hold times in system clock cycles: a level must
    be stable that many cycles before it is passed on (1 = no filtering). The ``*_init``
    values are reset values of the counters; production builds use 0, the benches start
    them near wrap-around.
    """
    #: Glitch-filter hold of the RLG A/B lines, cycles.
    rlg_hold: int = 2
    #: Glitch-filter hold of the bias-table encoder A/B/Z lines, cycles.
    bias_hold: int = 4
    #: Glitch-filter hold of the platform encoder A/B/Z lines, cycles.
    plat_hold: int = 4
    #: Record FIFO depth, records.
    fifo_depth: int = 16
    #: Reset value of the time base, ticks.
    timebase_init: int = 0
    #: Reset value of the RLG count.
    rlg_init: int = 0
    #: Reset value of the bias-encoder count.
    bias_init: int = 0
    #: Reset value of the platform-encoder count.
    plat_init: int = 0
    #: Reset value of the record sequence number.
    seq_init: int = 0
    #: Reset value of the record-loss counter.
    lost_init: int = 0
    #: Reset value of the illegal-transition counters.
    errors_init: int = 0
    #: Register the record between the latch and the FIFO (for fast clocks): the FIFO takes a
    #: record the cycle after its crossing. Without it (fewer flip-flops) the FIFO takes it in
    #: the crossing's cycle; ``mark`` and ``mark_record`` are the same either way.
    record_stage: bool = True
    #: Work out the mark crossing from the present phase and registered constants (for fast
    #: clocks; hdl.latch ``lookahead``); without it the next phase is compared (fewer cells).
    mark_lookahead: bool = True
    #: Count each decoder's step with one adder (hdl.quadrature ``one_adder``: fewer iCE40
    #: cells, the same counts).
    decoder_one_adder: bool = False
    #: Keep the record FIFO in 16-bit lanes, one block RAM each, read one lane at a time by the
    #: link (hdl.record_fifo, hdl.link ``record_lanes``: the memories pick a record's bytes in
    #: place of a 48-way byte multiplexer; fewer iCE40 cells, the same frames).
    record_lanes: bool = False

    def __post_init__(self):
        for name in ("rlg_hold", "bias_hold", "plat_hold"):
            if not 1 <= getattr(self, name) <= 255:
                raise ValueError(f"{name} must be 1..255 cycles, not {getattr(self, name)}")
        if self.fifo_depth < 2:
            raise ValueError("fifo_depth must be at least 2 records")

    @property
    def startup_cycles(self):
        """Cycles after reset during which the decoders only track their inputs, not count."""
        return SYNC_STAGES + 2 + max(self.rlg_hold, self.bias_hold, self.plat_hold)

    def latency(self, hold):
        """Cycles from a pin level being sampled to the decoder showing it, for filter ``hold``."""
        return SYNC_STAGES + hold + 1

    def as_dict(self):
        return asdict(self)
