"""Input conditioning: two-flip-flop synchronizer and glitch filter for each asynchronous input."""

from amaranth import Module, Signal
from amaranth.lib import wiring, cdc
from amaranth.lib.wiring import In, Out

from contract.params import SYNC_STAGES

__all__ = ["GlitchFilter", "LineConditioner"]


class GlitchFilter(wiring.Component):
    """Passes a level on once it has been stable for ``hold`` consecutive cycles.

    A pulse of ``hold`` cycles or more comes out delayed by exactly ``hold`` cycles; a shorter
    one is removed. ``hold=1`` is a plain register.

    Ports
    -----
    i : In(1)
        Synchronous input level.
    o : Out(1)
        Filtered level (reset 0).
    """
    i: In(1)
    o: Out(1)

    def __init__(self, *, hold):
        if hold < 1:
            raise ValueError(f"hold must be at least 1 cycle, not {hold}")
        self.hold = hold
        super().__init__()

    def elaborate(self, platform):
        m = Module()
        run = Signal(range(self.hold))  # cycles the input has differed from the output, minus one
        with m.If(self.i == self.o):
            m.d.sync += run.eq(0)
        with m.Elif(run == self.hold - 1):
            m.d.sync += [self.o.eq(self.i), run.eq(0)]
        with m.Else():
            m.d.sync += run.eq(run + 1)
        return m


class LineConditioner(wiring.Component):
    """One asynchronous input line: a two-flip-flop synchronizer followed by a glitch filter.

    The output lags the pin by ``SYNC_STAGES + hold`` cycles.

    Ports
    -----
    pin : In(1)
        Asynchronous input level.
    o : Out(1)
        Conditioned, synchronous level.
    """
    pin: In(1)
    o: Out(1)

    def __init__(self, *, hold):
        self.hold = hold
        super().__init__()

    def elaborate(self, platform):
        m = Module()
        synced = Signal()
        m.submodules.sync = cdc.FFSynchronizer(self.pin, synced, stages=SYNC_STAGES)
        m.submodules.filter = filt = GlitchFilter(hold=self.hold)
        m.d.comb += [filt.i.eq(synced), self.o.eq(filt.o)]
        return m
