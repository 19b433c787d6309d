"""Runs the input-conditioning cocotb bench (tb_conditioning.py) under Verilator, one pytest
test per cocotb test. One design holds every lane of :data:`block_params.COND_LANES`, so the
bench costs one Verilator build."""

import pytest
from amaranth import Module
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from hdl.conditioning import LineConditioner, GlitchFilter
from runner import Bench, cocotb_tests
from block_params import COND_LANES

pytestmark = pytest.mark.cocotb


class ConditioningLanes(wiring.Component):
    """Independent lanes side by side: ``pin_<name>`` -> LineConditioner or GlitchFilter ->
    ``o_<name>``."""

    def __init__(self, lanes):
        self.lanes = lanes
        ports = {}
        for name, _, _ in lanes:
            ports[f"pin_{name}"] = In(1)
            ports[f"o_{name}"] = Out(1)
        super().__init__(ports)

    def elaborate(self, platform):
        m = Module()
        for name, hold, synchronized in self.lanes:
            if synchronized:
                m.submodules[name] = block = LineConditioner(hold=hold)
                m.d.comb += block.pin.eq(getattr(self, f"pin_{name}"))
            else:
                m.submodules[name] = block = GlitchFilter(hold=hold)
                m.d.comb += block.i.eq(getattr(self, f"pin_{name}"))
            m.d.comb += getattr(self, f"o_{name}").eq(block.o)
        return m


@pytest.fixture(scope="module")
def conditioning_bench():
    return Bench("conditioning_lanes", ConditioningLanes(COND_LANES),
                 config={"lanes": [list(lane) for lane in COND_LANES]})


@pytest.mark.parametrize("case", cocotb_tests("tb_conditioning"))
def test_conditioning(conditioning_bench, case):
    conditioning_bench.run("tb_conditioning", testcase=case)
