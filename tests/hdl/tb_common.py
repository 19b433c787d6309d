"""Cocotb side helpers shared by the benches: clock and reset, pin driver, record monitor.

Ticks count clock cycles from the release of reset, as in :mod:`sim.core_model`: a pin level for
tick ``n`` is applied in the middle of cycle ``n`` and sampled by the edge that ends it.
"""

import json
import os

import cocotb
from cocotb.clock import Clock
from cocotb.triggers import RisingEdge, FallingEdge, Timer, ReadOnly

PERIOD_NS = 10


def bench_config():
    """The JSON configuration the pytest side passed to this bench."""
    return json.loads(os.environ.get("NF_BENCH_CONFIG", "{}"))


class ClockedTB:
    """Clock, synchronous reset and the tick <-> simulation-time mapping of one DUT.

    ``clock_impl``: cocotb's clock implementation (None: its default, a Python coroutine per
    edge; ``"gpi"``: toggled in the simulator interface, no Python per edge, for benches whose
    own writes all come in the middle of a cycle)."""
    clock_impl = None

    def __init__(self, dut):
        self.dut = dut
        self.t0_ns = None     # middle of cycle 0

    async def start(self, reset_cycles=4):
        dut = self.dut
        dut.rst.value = 1
        Clock(dut.clk, PERIOD_NS, unit="ns", impl=self.clock_impl).start()
        for _ in range(reset_cycles):
            await RisingEdge(dut.clk)
        await FallingEdge(dut.clk)   # middle of cycle 0: the last edge still saw reset
        dut.rst.value = 0
        self.t0_ns = cocotb.utils.get_sim_time("ns")

    def tick_now(self):
        """The tick whose cycle the simulation is in (rounded to the cycle's middle)."""
        return round((cocotb.utils.get_sim_time("ns") - self.t0_ns) / PERIOD_NS)

    async def until_tick(self, tick):
        """Wait until the middle of cycle ``tick``."""
        target = self.t0_ns + tick * PERIOD_NS
        now = cocotb.utils.get_sim_time("ns")
        if target < now:
            raise AssertionError(f"tick {tick} is in the past")
        if target > now:
            await Timer(target - now, unit="ns")

    async def cycles(self, n):
        for _ in range(n):
            await RisingEdge(self.dut.clk)


class PinDriver:
    """Applies ``{pin: [(tick, level)]}`` changes (and synchronous inputs) at their ticks,
    waking only when something changes."""

    def __init__(self, tb, changes):
        self.tb = tb
        events = {}
        for name, trans in changes.items():
            for tick, level in trans:
                events.setdefault(tick, []).append((name, level))
        self.events = sorted(events.items())

    @property
    def last_tick(self):
        return self.events[-1][0] if self.events else 0

    async def run(self):
        dut = self.tb.dut
        for tick, changes in self.events:
            await self.tb.until_tick(tick)
            for name, level in changes:
                getattr(dut, name).value = level


async def uart_send(pin, data, *, bit_ns):
    """Drive ``pin`` with ``data`` as 8N1 UART bytes, ``bit_ns`` per bit."""
    for byte in data:
        for bit in [0] + [(byte >> i) & 1 for i in range(8)] + [1]:
            pin.value = bit
            await Timer(bit_ns, unit="ns")


async def uart_receive(line, *, bit_ns):
    """The next 8N1 byte on ``line``: waits for its start bit, samples mid-bit; a low stop bit
    fails the bench."""
    await FallingEdge(line)
    await Timer(bit_ns * 1.5, unit="ns")
    byte = 0
    for i in range(8):
        byte |= int(line.value) << i
        await Timer(bit_ns, unit="ns")
    assert int(line.value) == 1, "stop bit low on the board's TX"
    return byte


class StreamMonitor:
    """Collects the payloads of a ``valid``/``ready`` stream whose ``ready`` the bench drives.

    Wakes on ``valid`` rising and then follows the stream cycle by cycle while it stays valid.
    The bench must change ``ready`` only in the middle of a cycle (as :class:`PinDriver` does).
    ``decode`` turns the payload integer into a transaction.
    """

    def __init__(self, tb, prefix, decode):
        self.tb = tb
        self.valid = getattr(tb.dut, f"{prefix}__valid")
        self.ready = getattr(tb.dut, f"{prefix}__ready")
        self.payload = getattr(tb.dut, f"{prefix}__payload")
        self.decode = decode
        self.items = []

    async def run(self):
        clk = self.tb.dut.clk
        while True:
            # Sample in the middle of the cycle, after the bench's own writes of that instant:
            # what is valid and ready now transfers at the coming rising edge.
            await FallingEdge(clk)
            await ReadOnly()
            if not int(self.valid.value):
                await RisingEdge(self.valid)
                continue
            if int(self.ready.value):
                self.items.append(self.decode(int(self.payload.value)))


class StrobeMonitor:
    """Collects ``(tick, decode(value))`` for every cycle in which the 1-bit ``strobe`` is high.

    Samples in the middle of each cycle; wakes on ``strobe`` rising and then follows it cycle by
    cycle while it stays high.
    """

    def __init__(self, tb, strobe, value, decode):
        self.tb = tb
        self.strobe = getattr(tb.dut, strobe)
        self.value = getattr(tb.dut, value)
        self.decode = decode
        self.items = []

    async def run(self):
        clk = self.tb.dut.clk
        while True:
            await FallingEdge(clk)
            await ReadOnly()
            if not int(self.strobe.value):
                await RisingEdge(self.strobe)
                continue
            self.items.append((self.tb.tick_now(), self.decode(int(self.value.value))))
