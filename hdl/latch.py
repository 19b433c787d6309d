"""Revolution latch: one record per crossing of the bias-table mark.

The mark is one canonical bias-encoder position, counted from the first index pulse: the edge
between phase ``mark_pos - 1`` and ``mark_pos`` of the revolution (phase 0 is the state in which
the index first rose). Crossing it upwards and crossing it downwards are the same edge, so a
record is latched at every crossing in either direction, chatter included. The bias count stored
for a crossing is always the count on the ``mark_pos`` side, so the difference between two
crossings (``bias_delta``) is exactly +/- counts per revolution, or 0 across a reversal.

Timestamps are referred to the pins: ``t_mark`` and ``t_ref*`` are the tick in which the new level
was first sampled by the synchronizer, so the two inputs' different filter delays do not enter.
RLG reference edges are "before" the mark when they reached the latch in an earlier cycle.
"""

from amaranth import Module, Signal, Cat, Mux, signed
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from contract.params import (TIMEBASE_WIDTH, COUNT_WIDTH, PHASE_WIDTH, SEQ_WIDTH, LOST_COUNT_WIDTH,
                             LOST_TOTAL_WIDTH)
from .quadrature import DecoderEvents
from .record import RECORD_LAYOUT

__all__ = ["RevolutionLatch"]


class RevolutionLatch(wiring.Component):
    """Detects the mark crossings and assembles the records.

    Parameters
    ----------
    rlg_latency, bias_latency : int
        Cycles from an RLG / bias-encoder pin to its decoder's outputs; subtracted from the time
        base so that timestamps refer to the pins.
    stage : bool
        Register the record in front of the FIFO (see ``rec_data``).
    lookahead : bool
        Work out whether the next phase is at the mark from the present phase and registered
        constants, so that no comparator follows the phase arithmetic (for fast clocks);
        without it the next phase is compared (fewer logic cells). Same behaviour, except that
        the constants follow ``bias_cpr`` and ``mark_pos`` two cycles late instead of one.

    Ports
    -----
    now : In(64)
        Time base, ticks.
    rlg, bias, plat : In(DecoderEvents)
        The three decoders' counts and strobes.
    bias_cpr : In(24)
        Bias-encoder counts per revolution (x4).
    mark_pos : In(24)
        Phase of the mark within the revolution, counts from the index, 0..bias_cpr-1.
    plat_moving : In(1)
        Platform motion in progress (copied into the record).
    seq_state : In(3)
        Bias sequencer state (copied into the record).
    rec_data, rec_en, rec_rdy : Out(RECORD_LAYOUT), Out(1), In(1)
        Record write port (to the FIFO). With ``stage`` (the default) registered: a record
        latched in cycle ``m`` is written in cycle ``m + 1``, and ``rec_rdy`` says in cycle
        ``m`` whether the FIFO will take a record in cycle ``m + 1``. Without ``stage`` the
        record is written in cycle ``m`` and ``rec_rdy`` says whether the FIFO takes it then.
        A record latched while ``rec_rdy`` is low is lost, counted, and flagged on the next
        record written.
    rec_taken : Out(1)
        A record is latched in this cycle and taken (``rec_rdy`` high): with ``stage``, it is
        the ``rec_en`` of the next cycle.
    plat_load : Out(1)
        Zero the platform count in this cycle (first platform index).
    mark, mark_record : Out(1), Out(RECORD_LAYOUT)
        Strobe, one cycle after every mark crossing, with its record, whether or not the FIFO
        took it (for the sequencer and the accumulator).
    rec_mark : Out(1)
        Strobe: ``rec_data`` holds a mark's record, whether or not the FIFO takes it. With
        ``stage`` it is ``mark`` (and ``rec_data`` is ``mark_record``); without, it comes in the
        crossing's cycle, a cycle before ``mark``, and ``rec_data`` has no flip-flops of its
        own: a consumer that keeps what it needs saves a copy of the record (the iCE40's
        accumulator).
    index_seen, plat_homed : Out(1)
        The bias / platform index has been seen since reset.
    phase : Out(24)
        Bias-table phase within the revolution, counts from the index.
    seq : Out(32)
        Sequence number the next mark will get.
    lost_total : Out(32)
        Records lost because the FIFO was full, since reset (wrapping).
    """

    def __init__(self, *, rlg_latency, bias_latency, seq_init=0, lost_init=0, stage=True,
                 lookahead=True):
        self.rlg_latency = rlg_latency
        self.bias_latency = bias_latency
        self.stage = stage
        self.lookahead = lookahead
        super().__init__({
            "now": In(TIMEBASE_WIDTH),
            "rlg": In(DecoderEvents()), "bias": In(DecoderEvents()), "plat": In(DecoderEvents()),
            "bias_cpr": In(PHASE_WIDTH), "mark_pos": In(PHASE_WIDTH),
            "plat_moving": In(1), "seq_state": In(3),
            "rec_data": Out(RECORD_LAYOUT), "rec_en": Out(1), "rec_rdy": In(1),
            "rec_taken": Out(1), "rec_mark": Out(1), "plat_load": Out(1),
            "mark": Out(1), "mark_record": Out(RECORD_LAYOUT),
            "index_seen": Out(1), "plat_homed": Out(1),
            "phase": Out(PHASE_WIDTH),
            "seq": Out(SEQ_WIDTH, init=seq_init),
            "lost_total": Out(LOST_TOTAL_WIDTH, init=lost_init),
        })

    def elaborate(self, platform):
        m = Module()
        rlg, bias, plat = self.rlg, self.bias, self.plat

        # --- RLG reference edges (the last two, strictly before this cycle) ---
        t_ref0 = Signal(TIMEBASE_WIDTH)
        t_ref1 = Signal(TIMEBASE_WIDTH)
        rlg_ref = Signal(signed(COUNT_WIDTH))
        ref_dir0 = Signal()
        ref_dir1 = Signal()
        ref_since_mark = Signal()
        with m.If(rlg.ref):
            m.d.sync += [
                t_ref0.eq(t_ref1), ref_dir0.eq(ref_dir1),
                t_ref1.eq(self.now - self.rlg_latency),
                ref_dir1.eq(rlg.inc),
                # canonical count: the (1,0) side of the edge
                rlg_ref.eq(rlg.count + rlg.dec),
            ]

        # --- bias-table phase and mark detection ---
        last_phase = Signal(PHASE_WIDTH)
        before_mark = Signal(PHASE_WIDTH)
        at_before_mark = Signal()
        at_mark = Signal()
        phase = self.phase
        # Constants derived from the (quasi-static) configuration inputs, registered: they follow
        # the inputs one cycle late.
        before_mark_in = Mux(self.mark_pos == 0, self.bias_cpr - 1, self.mark_pos - 1)
        last_in = self.bias_cpr - 1
        if self.lookahead:
            # two stages: the inputs' first derivations, registered; the constants from those
            # (they follow the inputs two cycles late)
            bm1, last1, mark1 = Signal(PHASE_WIDTH), Signal(PHASE_WIDTH), Signal(PHASE_WIDTH)
            m.d.sync += [bm1.eq(before_mark_in), last1.eq(last_in), mark1.eq(self.mark_pos)]
            before_mark_in, last_in, mark_in = bm1, last1, mark1
            derived = {
                "before_mark_m1": before_mark_in - 1, "before_mark_p1": before_mark_in + 1,
                "mark": mark_in, "mark_m1": mark_in - 1, "mark_p1": mark_in + 1,
            }
            flags = {
                "last_is_before_mark": last_in == before_mark_in, "last_is_mark": last_in == mark_in,
                "zero_is_before_mark": before_mark_in == 0, "zero_is_mark": mark_in == 0,
            }
            consts = {}
            for name, value in {**derived, **flags}.items():
                consts[name] = Signal(1 if name in flags else PHASE_WIDTH, name=name)
                m.d.sync += consts[name].eq(value)
            m.d.sync += [last_phase.eq(last_in), before_mark.eq(before_mark_in)]

            wrap_up = Signal()
            wrap_down = Signal()
            m.d.comb += [wrap_up.eq(phase >= last_phase), wrap_down.eq(phase == 0)]
            with m.If(bias.index & ~self.index_seen):
                m.d.sync += [phase.eq(0), self.index_seen.eq(1)]
            with m.Elif(bias.inc):
                m.d.sync += phase.eq(Mux(wrap_up, 0, phase + 1))
            with m.Elif(bias.dec):
                m.d.sync += phase.eq(Mux(wrap_down, last_phase, phase - 1))

            # Whether the next phase is just below the mark / on it, worked out from the present
            # phase (modulo 2**24, exactly as the update above) so that no comparator follows the
            # phase arithmetic and none lies on the path into the record.
            def next_phase_equals(target, target_m1, target_p1, zero_is, last_is):
                cond = Signal()
                with m.If(bias.index & ~self.index_seen):
                    m.d.comb += cond.eq(zero_is)
                with m.Elif(bias.inc):
                    m.d.comb += cond.eq(Mux(wrap_up, zero_is, phase == target_m1))
                with m.Elif(bias.dec):
                    m.d.comb += cond.eq(Mux(wrap_down, last_is, phase == target_p1))
                with m.Else():
                    m.d.comb += cond.eq(phase == target)
                return cond

            c = consts
            m.d.sync += [
                at_before_mark.eq(next_phase_equals(before_mark, c["before_mark_m1"], c["before_mark_p1"],
                                                    c["zero_is_before_mark"], c["last_is_before_mark"])),
                at_mark.eq(next_phase_equals(c["mark"], c["mark_m1"], c["mark_p1"],
                                             c["zero_is_mark"], c["last_is_mark"])),
            ]
        else:
            mark_r = Signal(PHASE_WIDTH)
            m.d.sync += [last_phase.eq(last_in), before_mark.eq(before_mark_in),
                         mark_r.eq(self.mark_pos)]
            nxt = Signal(PHASE_WIDTH)
            # phase + 1 or phase - 1 (inc and dec never come together) from one adder
            stepped = Signal(PHASE_WIDTH)
            m.d.comb += [nxt.eq(phase),
                         stepped.eq(phase + Cat(1, self.bias.dec.replicate(PHASE_WIDTH - 1)))]
            with m.If(self.bias.index & ~self.index_seen):
                m.d.comb += nxt.eq(0)
                m.d.sync += self.index_seen.eq(1)
            with m.Elif(self.bias.inc):
                m.d.comb += nxt.eq(Mux(phase >= last_phase, 0, stepped))
            with m.Elif(self.bias.dec):
                m.d.comb += nxt.eq(Mux(phase == 0, last_phase, stepped))
            # the same registers as above: whether the next phase is just below the mark / on it
            m.d.sync += [phase.eq(nxt), at_before_mark.eq(nxt == before_mark),
                         at_mark.eq(nxt == mark_r)]

        mark_up = Signal()
        mark_down = Signal()
        mark = Signal()
        m.d.comb += [
            mark_up.eq(self.index_seen & bias.inc & at_before_mark),
            mark_down.eq(self.index_seen & bias.dec & at_mark),
            mark.eq(mark_up | mark_down),
        ]

        # --- platform homing on its first index ---
        m.d.comb += self.plat_load.eq(plat.index & ~self.plat_homed)
        with m.If(plat.index):
            m.d.sync += self.plat_homed.eq(1)

        # --- things accumulated between records ---
        # The canonical count of a crossing is bias.count + mark_down; the record's bias_delta is
        # that of this crossing less that of the previous one.
        have_prev = Signal()
        delta = Signal(signed(COUNT_WIDTH))
        if self.lookahead:
            # both candidate deltas computed in parallel (prev_canon_m1 = prev_canon - 1), one
            # picked: no carry chain after mark_down
            prev_canon = Signal(signed(COUNT_WIDTH))
            prev_canon_m1 = Signal(signed(COUNT_WIDTH))
            m.d.comb += delta.eq(Mux(mark_down, bias.count - prev_canon_m1, bias.count - prev_canon))
            with m.If(mark):
                m.d.sync += [prev_canon.eq(Mux(mark_down, bias.count + 1, bias.count)),
                             prev_canon_m1.eq(Mux(mark_down, bias.count, bias.count - 1))]
        else:
            # fewer cells: the previous canonical count kept negated, so that each is one adder
            # with mark_down (or its complement) as the carry in:
            # -(count + md) = ~count + (1 - md), and delta = count + md + that (written as
            # (2a + c + 2b + c) / 2: as a + b + c Yosys would chain a second adder)
            neg_prev = Signal(COUNT_WIDTH)
            m.d.comb += delta.eq((Cat(mark_down, bias.count) + Cat(mark_down, neg_prev))[1:])
            with m.If(mark):
                m.d.sync += neg_prev.eq(~bias.count + ~mark_down)
        pend_rlg_err = Signal()
        pend_bias_err = Signal()
        pend_plat_err = Signal()
        pend_lost = Signal(LOST_COUNT_WIDTH)
        rlg_err = pend_rlg_err | rlg.illegal
        bias_err = pend_bias_err | bias.illegal
        plat_err = pend_plat_err | plat.illegal

        rec = Signal(RECORD_LAYOUT)
        m.d.comb += [
            rec.seq.eq(self.seq),
            rec.t_mark.eq(self.now - self.bias_latency),
            rec.t_ref0.eq(t_ref0),
            rec.t_ref1.eq(t_ref1),
            rec.rlg_mark.eq(rlg.count),
            rec.rlg_ref.eq(rlg_ref),
            rec.bias_delta.eq(Mux(have_prev, delta, 0)),
            rec.plat_pos.eq(plat.count),
            rec.flags.dir.eq(mark_up),
            rec.flags.first.eq(~have_prev),
            rec.flags.lost.eq(pend_lost != 0),
            rec.flags.rlg_err.eq(rlg_err),
            rec.flags.bias_err.eq(bias_err),
            rec.flags.plat_err.eq(plat_err),
            rec.flags.rlg_stale.eq(~ref_since_mark),
            rec.flags.plat_moving.eq(self.plat_moving),
            rec.flags.plat_homed.eq(self.plat_homed),
            rec.flags.ref_dir0.eq(ref_dir0),
            rec.flags.ref_dir1.eq(ref_dir1),
            rec.flags.seq_state.eq(self.seq_state),
            rec.flags.lost_count.eq(pend_lost),
        ]
        written = mark & self.rec_rdy
        m.d.comb += self.rec_taken.eq(written)
        m.d.sync += self.mark.eq(mark)
        if self.stage:
            # One register stage between the latch and the FIFO: ``rec_rdy`` must say whether
            # there is room for a record in the next cycle, counting the one this stage writes.
            m.d.sync += [self.rec_en.eq(written), self.rec_data.eq(rec)]
            m.d.comb += [self.mark_record.eq(self.rec_data), self.rec_mark.eq(self.mark)]
        else:
            # The FIFO takes the record straight away; only what reads ``mark_record`` keeps
            # flip-flops of it (the rest have no load).
            m.d.comb += [self.rec_en.eq(written), self.rec_data.eq(rec), self.rec_mark.eq(mark)]
            m.d.sync += self.mark_record.eq(rec)

        with m.If(mark):
            m.d.sync += [
                self.seq.eq(self.seq + 1),
                have_prev.eq(1),
                ref_since_mark.eq(rlg.ref),
            ]
        with m.Elif(rlg.ref):
            m.d.sync += ref_since_mark.eq(1)

        with m.If(written):
            m.d.sync += [pend_rlg_err.eq(0), pend_bias_err.eq(0), pend_plat_err.eq(0), pend_lost.eq(0)]
        with m.Else():
            m.d.sync += [
                pend_rlg_err.eq(rlg_err), pend_bias_err.eq(bias_err), pend_plat_err.eq(plat_err),
            ]
            with m.If(mark):
                m.d.sync += self.lost_total.eq(self.lost_total + 1)
                with m.If(pend_lost != (1 << LOST_COUNT_WIDTH) - 1):
                    m.d.sync += pend_lost.eq(pend_lost + 1)
        return m
