"""Acquisition core: conditioning, three x4 decoders, time base, revolution latch and record FIFO."""

from amaranth import Module, Signal, signed
from amaranth.lib import wiring, stream, fifo
from amaranth.lib.wiring import In, Out

from contract.params import (CoreParams, TIMEBASE_WIDTH, COUNT_WIDTH, PHASE_WIDTH, SEQ_WIDTH,
                             ERROR_COUNTER_WIDTH, LOST_TOTAL_WIDTH, PIN_NAMES)
from .conditioning import LineConditioner
from .quadrature import QuadratureDecoder
from .timebase import Timebase
from .latch import RevolutionLatch
from .record import RECORD_LAYOUT
from .record_fifo import LaneFIFO, lane_count

__all__ = ["AcquisitionCore"]


class AcquisitionCore(wiring.Component):
    """What the board latches once per bias-table revolution.

    Ports
    -----
    rlg_a, rlg_b : In(1)
        RLG beat-fringe quadrature pair (asynchronous).
    bias_a, bias_b, bias_z : In(1)
        Bias-table encoder quadrature pair and index (asynchronous).
    plat_a, plat_b, plat_z : In(1)
        Platform encoder quadrature pair and index (asynchronous).
    bias_cpr : In(24)
        Bias-encoder counts per revolution (x4), e.g. 16384.
    mark_pos : In(24)
        Mark position within the revolution, counts from the index.
    plat_moving : In(1)
        Platform motion in progress (from the motion controller).
    seq_state : In(3)
        Bias sequencer state (from the sequencer).
    clear_errors : In(1)
        Clears the decoders' sticky error flags.
    records : Out(stream.Signature(RECORD_LAYOUT))
        Latched records, oldest first.
    mark, mark_record : Out(1), Out(RECORD_LAYOUT)
        Strobe and record of every mark crossing, FIFO or not (one cycle after the crossing).
    sample, sample_record : Out(1), Out(RECORD_LAYOUT)
        The same, as early as the FIFO's write port has them: with ``record_stage`` the same
        as ``mark``, ``mark_record``; without, in the crossing's cycle (one cycle before
        ``mark``) and with no flip-flops of their own (for the accumulator, which keeps its own
        copy of what it needs).
    timebase : Out(64)
        Ticks since reset.
    rlg_count, bias_count, plat_count : Out(signed(32))
        Live decoder counts.
    rlg_errors, bias_errors, plat_errors : Out(16)
        Illegal transitions per decoder since reset, wrapping.
    error_flags : Out(3)
        Sticky illegal-transition flags: bit 0 RLG, 1 bias encoder, 2 platform encoder.
    lost_total : Out(32)
        Records lost to a full FIFO since reset, wrapping.
    index_seen, plat_homed : Out(1)
        Bias / platform index seen since reset.
    phase : Out(24)
        Bias-table phase, counts from the index.
    seq : Out(32)
        Sequence number of the next mark.
    fifo_level : Out(range(fifo_depth + 1))
        Records waiting in the FIFO.
    record_lanes : In(24)
        Only with ``record_lanes``: the lanes of ``records.payload`` that show the record, the
        cycle after (:class:`hdl.record_fifo.LaneFIFO`; reset: all of them).
    """

    def __init__(self, *, params=CoreParams()):
        self.params = params
        super().__init__({
            **{name: In(1) for name in PIN_NAMES},
            "bias_cpr": In(PHASE_WIDTH), "mark_pos": In(PHASE_WIDTH),
            "plat_moving": In(1), "seq_state": In(3), "clear_errors": In(1),
            "records": Out(stream.Signature(RECORD_LAYOUT)),
            "mark": Out(1), "mark_record": Out(RECORD_LAYOUT),
            "sample": Out(1), "sample_record": Out(RECORD_LAYOUT),
            "timebase": Out(TIMEBASE_WIDTH),
            "rlg_count": Out(signed(COUNT_WIDTH)),
            "bias_count": Out(signed(COUNT_WIDTH)),
            "plat_count": Out(signed(COUNT_WIDTH)),
            "rlg_errors": Out(ERROR_COUNTER_WIDTH),
            "bias_errors": Out(ERROR_COUNTER_WIDTH),
            "plat_errors": Out(ERROR_COUNTER_WIDTH),
            "error_flags": Out(3),
            "lost_total": Out(LOST_TOTAL_WIDTH),
            "index_seen": Out(1), "plat_homed": Out(1),
            "phase": Out(PHASE_WIDTH),
            "seq": Out(SEQ_WIDTH),
            "fifo_level": Out(range(params.fifo_depth + 1)),
            **({"record_lanes": In(lane_count(RECORD_LAYOUT.size),
                                   init=(1 << lane_count(RECORD_LAYOUT.size)) - 1)}
               if params.record_lanes else {}),
        })

    def elaborate(self, platform):
        p = self.params
        m = Module()

        holds = {"rlg": p.rlg_hold, "bias": p.bias_hold, "plat": p.plat_hold}
        lines = {}
        for name in PIN_NAMES:
            cond = LineConditioner(hold=holds[name.split("_")[0]])
            m.submodules[f"cond_{name}"] = cond
            m.d.comb += cond.pin.eq(getattr(self, name))
            lines[name] = cond.o

        # Decoders count only once the synchronizers and filters hold real input levels.
        startup = Signal(range(p.startup_cycles + 1))
        enable = Signal()
        m.d.comb += enable.eq(startup == p.startup_cycles)
        with m.If(~enable):
            m.d.sync += startup.eq(startup + 1)

        inits = {"rlg": p.rlg_init, "bias": p.bias_init, "plat": p.plat_init}
        decoders = {}
        for group in ("rlg", "bias", "plat"):
            dec = QuadratureDecoder(init=inits[group], errors_init=p.errors_init,
                                    one_adder=p.decoder_one_adder)
            m.submodules[f"dec_{group}"] = dec
            m.d.comb += [
                dec.a.eq(lines[f"{group}_a"]),
                dec.b.eq(lines[f"{group}_b"]),
                dec.enable.eq(enable),
                dec.clear.eq(self.clear_errors),
            ]
            if f"{group}_z" in lines:
                m.d.comb += dec.z.eq(lines[f"{group}_z"])
            decoders[group] = dec

        m.submodules.timebase = timebase = Timebase(init=p.timebase_init)
        m.submodules.latch = latch = RevolutionLatch(
            rlg_latency=p.latency(p.rlg_hold), bias_latency=p.latency(p.bias_hold),
            seq_init=p.seq_init, lost_init=p.lost_init, stage=p.record_stage,
            lookahead=p.mark_lookahead)
        for group, dec in decoders.items():
            # (not wiring.connect: the counts' reset values differ from the latch's port defaults)
            port = getattr(latch, group)
            m.d.comb += [getattr(port, name).eq(getattr(dec.events, name))
                         for name in dec.events.signature.members]
        m.d.comb += [
            latch.now.eq(timebase.now),
            latch.bias_cpr.eq(self.bias_cpr),
            latch.mark_pos.eq(self.mark_pos),
            latch.plat_moving.eq(self.plat_moving),
            latch.seq_state.eq(self.seq_state),
            decoders["plat"].load.eq(latch.plat_load),
            decoders["plat"].load_value.eq(0),
        ]

        if p.record_lanes:
            m.submodules.fifo = rec_fifo = LaneFIFO(width=RECORD_LAYOUT.size, depth=p.fifo_depth)
            m.d.comb += rec_fifo.lane_sel.eq(self.record_lanes)
        else:
            m.submodules.fifo = rec_fifo = fifo.SyncFIFOBuffered(width=RECORD_LAYOUT.size,
                                                                 depth=p.fifo_depth)
        if p.record_stage:
            # Room next cycle for one more, counting the record in the stage: ``occupied``
            # is kept equal to ``rec_fifo.level + latch.rec_en`` (the FIFO's level moves by its
            # writes, which rec_rdy never refuses, minus its reads) in a register of its own,
            # so that only its top bit lies between the FIFO and the latch's decision.
            occupied = Signal(range(p.fifo_depth + 2))
            read = rec_fifo.r_rdy & rec_fifo.r_en
            m.d.sync += occupied.eq(occupied + latch.rec_taken - read)
            m.d.comb += latch.rec_rdy.eq(occupied < p.fifo_depth)
        else:
            m.d.comb += latch.rec_rdy.eq(rec_fifo.w_rdy)    # room now
        m.d.comb += [
            rec_fifo.w_data.eq(latch.rec_data.as_value()),
            rec_fifo.w_en.eq(latch.rec_en),
            self.records.payload.eq(rec_fifo.r_data),
            self.records.valid.eq(rec_fifo.r_rdy),
            rec_fifo.r_en.eq(self.records.ready),
            self.fifo_level.eq(rec_fifo.level),
        ]

        m.d.comb += [
            self.timebase.eq(timebase.now),
            self.rlg_count.eq(decoders["rlg"].events.count),
            self.bias_count.eq(decoders["bias"].events.count),
            self.plat_count.eq(decoders["plat"].events.count),
            self.rlg_errors.eq(decoders["rlg"].errors),
            self.bias_errors.eq(decoders["bias"].errors),
            self.plat_errors.eq(decoders["plat"].errors),
            self.error_flags.eq(decoders["rlg"].error | (decoders["bias"].error << 1)
                                | (decoders["plat"].error << 2)),
            self.lost_total.eq(latch.lost_total),
            self.index_seen.eq(latch.index_seen),
            self.plat_homed.eq(latch.plat_homed),
            self.phase.eq(latch.phase),
            self.seq.eq(latch.seq),
            self.mark.eq(latch.mark),
            self.mark_record.eq(latch.mark_record),
            self.sample.eq(latch.rec_mark),
            self.sample_record.eq(latch.rec_data),
        ]
        return m
