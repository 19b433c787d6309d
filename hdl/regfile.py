"""The register file, generated from the register map (:mod:`hdl.registers`).

Each register becomes a port named after it in lower case: ``ro`` registers are inputs (status
from the gateware), ``rw`` registers outputs holding what the host wrote, ``cmd`` registers outputs
pulsing for one cycle per write. The link reaches them through a word bus.
"""

from amaranth import Module, Signal, Cat, Mux, Array
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from .registers import REGISTERS, Access

__all__ = ["RegisterFile", "port_name", "READ_LATENCY"]

#: Cycles from ``r_en`` to ``r_data``.
READ_LATENCY = 2


def port_name(reg):
    """The register file's port for register ``reg``."""
    return reg.name.lower()


class RegisterFile(wiring.Component):
    """Registers of ``regs`` on a 32-bit word bus.

    Bus ports
    ---------
    addr : In(range(regs.size))
        Word address.
    r_en : In(1)
        Read strobe: ``r_data`` holds the word two cycles later (:data:`READ_LATENCY`). Reading the first word of a wide
        ``ro`` register latches its other words in the (single, shared) shadow, which later reads
        of that register return until the first word of another wide register is read.
    r_data : Out(32)
        Read data, :data:`READ_LATENCY` cycles after ``r_en``.
    w_en, w_data : In(1), In(32)
        Write strobe and data: ``rw`` words take the data (bits beyond the width are dropped),
        ``cmd`` registers pulse the written bits in the next cycle, ``ro`` words ignore it.
    """

    def __init__(self, *, regs=REGISTERS):
        self.regs = regs
        members = {
            "addr": In(range(regs.size)), "r_en": In(1), "r_data": Out(32),
            "w_en": In(1), "w_data": In(32),
        }
        for reg in regs:
            if reg.access is Access.RO:
                members[port_name(reg)] = In(reg.width)
            elif reg.access is Access.RW:
                members[port_name(reg)] = Out(reg.width, init=reg.reset)
            else:
                members[port_name(reg)] = Out(reg.width)
        super().__init__(members)

    def elaborate(self, platform):
        m = Module()
        for reg in self.regs:
            if reg.access is Access.CMD:
                m.d.sync += getattr(self, port_name(reg)).eq(0)

        # One shadow for all wide ro registers: reading the first word of one latches its other
        # words and makes it the shadow's owner; reading a later word of the owner returns the
        # shadow, of any other register the live value.
        wide = [reg for reg in self.regs if reg.access is Access.RO and reg.words > 1]
        shadow = Signal(32 * max((reg.words - 1 for reg in wide), default=1))
        owner = Signal(range(len(wide) + 1), init=len(wide))

        # Reads in two stages: a 16-word group's mux, then the group.
        words = {}
        for reg in self.regs:
            if reg.access is Access.CMD:
                continue
            port = getattr(self, port_name(reg))
            padded = Cat(port, Signal(reg.words * 32 - reg.width))
            for k in range(reg.words):
                live = padded[32 * k:32 * (k + 1)]
                if reg in wide and k > 0:
                    live = Mux(owner == wide.index(reg), shadow[32 * (k - 1):32 * k], live)
                words[reg.address + k] = live
        n_groups = (self.regs.size + 15) // 16
        groups = [Signal(32, name=f"group{g}") for g in range(n_groups)]
        high = Signal(range(n_groups))
        with m.If(self.r_en):
            m.d.sync += high.eq(self.addr[4:])
            for g, group in enumerate(groups):
                with m.Switch(self.addr[:4]):
                    for i in range(16):
                        if 16 * g + i in words:
                            with m.Case(i):
                                m.d.sync += group.eq(words[16 * g + i])
                    with m.Default():
                        m.d.sync += group.eq(0)
            for reg in wide:
                with m.If(self.addr == reg.address):
                    port = getattr(self, port_name(reg))
                    m.d.sync += [shadow.eq(port[32:]), owner.eq(wide.index(reg))]
        m.d.sync += self.r_data.eq(Array(groups)[high])

        with m.If(self.w_en):
            with m.Switch(self.addr):
                for reg in self.regs:
                    port = getattr(self, port_name(reg))
                    if reg.access is Access.RO:
                        continue
                    for k in range(reg.words):
                        lo, hi = 32 * k, min(32 * (k + 1), reg.width)
                        with m.Case(reg.address + k):
                            m.d.sync += port[lo:hi].eq(self.w_data[:hi - lo])
        return m
