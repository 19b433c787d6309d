"""Cocotb bench of the free-running time base (:class:`hdl.timebase.Timebase`): in cycle ``c``
after reset it shows ``(init + c) mod 2**width``, also across the wrap.

Long stretches are crossed with ``await Timer`` jumps (the clock is the simulator-side GPI clock,
so no Python runs per cycle); only the cycles around the wrap are awaited one by one.
"""

import random

import cocotb
from cocotb.triggers import RisingEdge, FallingEdge, ReadOnly

from tb_common import ClockedTB, PERIOD_NS, bench_config
from block_params import TB_LONG_CYCLES, TB_SEED

CFG = bench_config()
WIDTH, INIT = CFG["width"], CFG["init"]
MASK = (1 << WIDTH) - 1
WRAP_TICK = (1 << WIDTH) - INIT          # the cycle in which the value is 0 again


def expected(tick):
    return (INIT + tick) & MASK


class TimebaseTB(ClockedTB):
    clock_impl = "gpi"

    async def value_at(self, tick):
        """``now`` in the middle of cycle ``tick``."""
        await self.until_tick(tick)
        await ReadOnly()
        return int(self.dut.now.value)


@cocotb.test()
async def long_run_across_wrap(dut):
    """Over TB_LONG_CYCLES cycles, crossed in Timer jumps of irregular length, the value equals
    init + cycles at every stop, before and after the wrap."""
    assert 0 < WRAP_TICK < TB_LONG_CYCLES
    rng = random.Random(TB_SEED)
    stops = {0, 1, 2, 3, WRAP_TICK - 1, WRAP_TICK, WRAP_TICK + 1, TB_LONG_CYCLES}
    stops |= {rng.randrange(TB_LONG_CYCLES) for _ in range(60)}
    tb = TimebaseTB(dut)
    await tb.start()
    seen = []
    for tick in sorted(stops):
        value = await tb.value_at(tick)
        assert value == expected(tick), f"tick {tick}: expected {expected(tick):#x}, got {value:#x}"
        seen.append(value)
    assert seen[0] == INIT and min(seen) == 0 and max(seen) == MASK
    assert cocotb.utils.get_sim_time("ns") - tb.t0_ns == TB_LONG_CYCLES * PERIOD_NS


@cocotb.test()
async def every_cycle_around_wrap(dut):
    """One jump to just before the wrap, then cycle by cycle through it: +1 every cycle,
    MAX -> 0 exactly at init + cycles = 2**width."""
    tb = TimebaseTB(dut)
    await tb.start()
    first = WRAP_TICK - 40
    value = await tb.value_at(first)
    assert value == expected(first)
    values = [value]
    for _ in range(80):
        await RisingEdge(dut.clk)
        await ReadOnly()
        values.append(int(dut.now.value))
    assert values == [expected(first + k) for k in range(81)]
    assert values[38:41] == [MASK - 1, MASK, 0]
    assert all(b == (a + 1) & MASK for a, b in zip(values, values[1:]))


@cocotb.test()
async def reset_restarts_from_init(dut):
    """A reset in mid-run holds the value at init while it lasts; counting then starts again
    from init, cycle for cycle."""
    tb = TimebaseTB(dut)
    await tb.start()
    assert await tb.value_at(5000) == expected(5000)
    await FallingEdge(dut.clk)               # middle of cycle 5001
    dut.rst.value = 1
    during = []
    for _ in range(3):
        await RisingEdge(dut.clk)
        await ReadOnly()
        during.append(int(dut.now.value))
    assert during == [INIT] * 3, during
    await FallingEdge(dut.clk)               # middle of cycle 5004: release, as after start()
    dut.rst.value = 0
    tb.t0_ns = cocotb.utils.get_sim_time("ns")
    for tick in (0, 1, 2, 777, 12_345):
        assert await tb.value_at(tick) == expected(tick), tick
