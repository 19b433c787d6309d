"""Test-only design: the register file in the iCE40's form (rw copy, constants, the instrument's
counters in its memory), every other ro register fed a pattern (:func:`link_harness.ro_value`)."""

from amaranth import Module
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from contract.registers import REGISTERS, Access
from hdl.instrument import RAM_COUNTERS, COUNTER_STROBES
from hdl.regfile import RegisterFile, port_name
from link_harness import CONSTANTS, ro_value


def counter_init(below_wrap):
    """Each counter's reset value, ``below_wrap`` counts below its wrap (each field's)."""
    init = {}
    for name in RAM_COUNTERS:
        reg = REGISTERS[name]
        if reg.fields:
            init[name] = sum(((1 << f.width) - below_wrap) << f.offset for f in reg.fields)
        else:
            init[name] = (1 << reg.width) - below_wrap
    return init


class CounterHarness(wiring.Component):
    """Ports: the register file's bus (``addr``, ``r_en``, ``r_data``, ``w_en``, ``w_data``) and
    ``inc``, the counters' strobes in :data:`COUNTER_STROBES` order."""

    def __init__(self, *, below_wrap):
        self.below_wrap = below_wrap
        super().__init__({
            "addr": In(range(REGISTERS.size)), "r_en": In(1), "r_data": Out(32),
            "w_en": In(1), "w_data": In(32), "inc": In(len(COUNTER_STROBES)),
        })

    def elaborate(self, platform):
        m = Module()
        constants = {name: ro_value(REGISTERS[name]) for name in CONSTANTS}
        m.submodules.regs = regs = RegisterFile(
            rw_ram=True, constants=constants, counters=RAM_COUNTERS,
            counters_init=counter_init(self.below_wrap))
        m.d.comb += [regs.addr.eq(self.addr), regs.r_en.eq(self.r_en),
                     self.r_data.eq(regs.r_data), regs.w_en.eq(self.w_en),
                     regs.w_data.eq(self.w_data)]
        bit = 0
        for name in RAM_COUNTERS:
            port = getattr(regs, f"{port_name(REGISTERS[name])}_inc")
            m.d.comb += port.eq(self.inc[bit:bit + len(port)])
            bit += len(port)
        for reg in REGISTERS:
            if (reg.access is Access.RO and reg.name not in constants
                    and reg.name not in RAM_COUNTERS):
                m.d.comb += getattr(regs, port_name(reg)).eq(ro_value(reg))
        return m
