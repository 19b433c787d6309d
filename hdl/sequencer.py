"""Bias sequencer: runs the rate-bias table forward and backward, reversing at the mark.

Reversal rule. While running, the sequencer counts the mark crossings whose direction equals the
commanded direction since the last direction change (or since ``start``). The first of them is
the *turnaround crossing*: after a reversal, the table coasts a little past the mark, turns, and
crosses the mark in the new direction (after ``start``, the first crossing in the forward
direction). At the ``turns + 1``-th such crossing the direction is toggled, so between the
turnaround crossing and the reversal crossing the table turns exactly ``turns`` whole
revolutions, and every direction change happens at the mark::

    start   fwd#1 ... fwd#(turns+1)=reverse   bwd#1 ... bwd#(turns+1)=reverse   fwd#1 ...
            |<--- turns revolutions --->|     |<--- turns revolutions --->|

Crossings against the commanded direction (the table still coasting the old way) are not
counted but do restart the mark timeout. ``turns`` = 0 is taken as 1. If ``turns`` is lowered
below the crossings already counted, the next counted crossing reverses.

Cycle conventions (all outputs are registers): the inputs of cycle ``n`` are sampled by the edge
that ends it and the outputs show the result from cycle ``n + 1``. Priority within one cycle:
fault > ``clear`` > ``stop`` > ``start`` > ``mark``; ``start`` together with ``stop`` is ignored.

Mark timeout: the ticks since the last mark (any direction) or since ``start`` are counted; with
``mark_timeout = T`` != 0, a fault is latched if no mark arrives in the ``T`` cycles after the
one in which ``start`` (or the last mark) was sampled; a mark in the ``T``-th cycle is in time.
While ``mark_timeout`` is 0 the count is held as if a mark had just arrived.
"""

from amaranth import Module, Signal, Cat, Mux
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from contract.params import TURNS_WIDTH, TIMEOUT_WIDTH, REVERSALS_WIDTH
from contract.states import SeqState

__all__ = ["BiasSequencer"]


class BiasSequencer(wiring.Component):
    """Drives the bias motor's enable and direction.

    Ports
    -----
    mark, mark_dir : In(1)
        One-cycle strobe: the table crossed its revolution mark; ``mark_dir`` is the direction
        of that crossing (1 = forward), valid with ``mark``.
    start, stop, clear : In(1)
        One-cycle commands: start forward from IDLE; stop (motor off, back to IDLE; the host
        then waits for the table to coast down); clear a fault (back to IDLE unless an e-stop
        or a drive fault is still asserted, which latches again).
    turns : In(8)
        Whole revolutions per direction between reversals, e.g. 8; 0 is taken as 1.
    mark_timeout : In(32)
        Ticks without a mark, while running, after which a fault is latched; 0 disables.
    estop, drive_fault : In(1)
        Levels, already synchronised. Either latches a fault in any state, IDLE included.
    motor_en, motor_dir : Out(1)
        Motor enable; commanded direction (1 = forward), held while the motor is off.
    state : Out(SeqState)
        :class:`contract.states.SeqState` (3 bits: the enum's shape, which Amaranth takes from
        its values).
    turn : Out(8)
        Mark crossings counted in the commanded direction since the last direction change
        (1 after the turnaround crossing, ``turns`` + 1 triggers the reversal and resets it to 0).
    fault : Out(1)
        Sticky until a successful ``clear``.
    fault_cause : Out(3)
        Sticky causes, OR-ed while in FAULT: bit 0 mark timeout, 1 e-stop, 2 drive fault.
    reversals : Out(16)
        Direction changes since reset, wrapping.
    """

    def __init__(self, *, reversals_init=0):
        super().__init__({
            "mark": In(1), "mark_dir": In(1),
            "start": In(1), "stop": In(1), "clear": In(1),
            "turns": In(TURNS_WIDTH), "mark_timeout": In(TIMEOUT_WIDTH),
            "estop": In(1), "drive_fault": In(1),
            "motor_en": Out(1), "motor_dir": Out(1),
            "state": Out(SeqState), "turn": Out(TURNS_WIDTH),
            "fault": Out(1), "fault_cause": Out(3),
            "reversals": Out(REVERSALS_WIDTH, init=reversals_init),
        })

    def elaborate(self, platform):
        m = Module()
        state = self.state
        timer = Signal(TIMEOUT_WIDTH)

        running = Signal()
        timed_out = Signal()
        level_causes = Signal(3)
        causes = Signal(3)
        turns_eff = Signal(TURNS_WIDTH)
        m.d.comb += [
            running.eq((state == SeqState.FORWARD) | (state == SeqState.BACKWARD)),
            timed_out.eq(running & ~self.mark & (self.mark_timeout != 0)
                         & (timer >= self.mark_timeout)),
            level_causes.eq(Cat(0, self.estop, self.drive_fault)),
            causes.eq(level_causes | timed_out),
            turns_eff.eq(Mux(self.turns == 0, 1, self.turns)),
        ]

        def enter_fault(c):
            m.d.sync += [state.eq(SeqState.FAULT), self.motor_en.eq(0), self.fault.eq(1),
                         self.fault_cause.eq(self.fault_cause | c)]

        # Ticks since the last mark: read only while running, so kept apart from the state
        # machine's priorities (1 in every other state, so a run starts from 1), and no
        # enable waits for the timeout comparator.
        with m.If(running):
            m.d.sync += timer.eq(Mux(self.mark | (self.mark_timeout == 0), 1, timer + 1))
        with m.Else():
            m.d.sync += timer.eq(1)

        with m.Switch(state):
            with m.Case(SeqState.FAULT):
                with m.If(self.clear):
                    m.d.sync += [self.fault_cause.eq(level_causes),
                                 self.fault.eq(level_causes != 0)]
                    with m.If(level_causes == 0):
                        m.d.sync += state.eq(SeqState.IDLE)
                with m.Else():
                    m.d.sync += self.fault_cause.eq(self.fault_cause | level_causes)

            with m.Case(SeqState.FORWARD, SeqState.BACKWARD):
                # Priority: a fault cause, stop, then the mark. A mark cycle is never a timeout
                # (``timed_out`` includes ~mark), so there the causes are the levels alone: the
                # timeout's wide comparator then lies on no path into the reversal logic.
                with m.If(self.mark):
                    with m.If(level_causes != 0):
                        enter_fault(level_causes)
                    with m.Elif(self.stop):
                        m.d.sync += [state.eq(SeqState.IDLE), self.motor_en.eq(0)]
                    with m.Else():
                        with m.If(self.mark_dir == self.motor_dir):
                            with m.If(self.turn >= turns_eff):
                                m.d.sync += [
                                    self.motor_dir.eq(~self.motor_dir),
                                    state.eq(Mux(self.motor_dir, SeqState.BACKWARD,
                                                 SeqState.FORWARD)),
                                    self.turn.eq(0),
                                    self.reversals.eq(self.reversals + 1),
                                ]
                            with m.Else():
                                m.d.sync += self.turn.eq(self.turn + 1)
                with m.Elif(causes != 0):
                    enter_fault(causes)
                with m.Elif(self.stop):
                    m.d.sync += [state.eq(SeqState.IDLE), self.motor_en.eq(0)]

            with m.Default():       # IDLE (and any unused encoding)
                # not running: no timeout, the causes are the levels alone
                with m.If(level_causes != 0):
                    enter_fault(level_causes)
                with m.Elif(self.start & ~self.stop):
                    m.d.sync += [state.eq(SeqState.FORWARD), self.motor_en.eq(1),
                                 self.motor_dir.eq(1), self.turn.eq(0)]
                with m.Elif(state != SeqState.IDLE):
                    m.d.sync += state.eq(SeqState.IDLE)
        return m
