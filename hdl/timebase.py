"""Free-running time base: the one clock every latched event is stamped with."""

from amaranth import Module
from amaranth.lib import wiring
from amaranth.lib.wiring import Out

from contract.params import TIMEBASE_WIDTH

__all__ = ["Timebase"]


class Timebase(wiring.Component):
    """Counter of system clock cycles since reset, wrapping at ``2**width``.

    Ports
    -----
    now : Out(width)
        Ticks (one per system clock cycle) since reset, plus ``init``.
    """

    def __init__(self, *, width=TIMEBASE_WIDTH, init=0):
        super().__init__({"now": Out(width, init=init)})

    def elaborate(self, platform):
        m = Module()
        m.d.sync += self.now.eq(self.now + 1)
        return m
