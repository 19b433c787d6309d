"""Cocotb bench of the counters kept in the register file's memory (hdl.regfile ``counters``, the
iCE40's link counters), against a model of what each read may return.

The model: a counter's value is its reset value plus the strobes of cycles before the read's
``r_en``; a read may miss the last few (the increments are read-modify-writes in the cycles the
bus leaves free) but never sees a value the counter did not have (one half old, the other new)
and loses none: after the bus and the strobes go quiet, every counter is exact. The rw registers
read back what was written, the other registers their patterns, whatever the counters do.
"""

import random

import cocotb
from cocotb.triggers import FallingEdge, RisingEdge

from contract.registers import REGISTERS, Access
from hdl.instrument import RAM_COUNTERS
from hdl.regfile import READ_LATENCY, count_spacing, count_latency
from tb_common import ClockedTB, bench_config
from block_params import COUNT_SEED, COUNT_CYCLES, COUNT_STROBE_P, COUNT_BUS_P
from link_harness import CONSTANTS, ro_value
from regfile_harness import COUNTER_STROBES, counter_init

CFG = bench_config()
INIT = counter_init(CFG["below_wrap"])
#: Bus operations come this many cycles apart or more (the link's: seven and nine).
BUS_GAP = 7
#: Two strobes of one bit come at least this many cycles apart, and a read may miss the
#: strobes of that many cycles before its ``r_en`` (hdl.regfile.count_spacing), no more.
SPACING = MISS_CYCLES = count_spacing(len(COUNTER_STROBES))
#: With the bus idle and nothing else counted, a read this many cycles after a strobe sees it.
LATENCY = count_latency(len(COUNTER_STROBES))
RW = [reg for reg in REGISTERS if reg.access is Access.RW]


def field_mask(name, field):
    reg = REGISTERS[name]
    if field is None:
        return 0, (1 << reg.width) - 1
    f = reg.field(field)
    return f.offset, (1 << f.width) - 1


class CounterTB(ClockedTB):
    """Drives the bus and the strobes from the middle of each cycle; keeps the model."""
    clock_impl = "gpi"

    def __init__(self, dut):
        super().__init__(dut)
        for port in ("r_en", "w_en", "addr", "w_data", "inc"):
            getattr(dut, port).value = 0
        self.reset_model()

    def reset_model(self):
        self.strobes = [[] for _ in COUNTER_STROBES]     # cycles of each bit's strobes
        self.rw = {reg.name: reg.reset for reg in RW}
        self.cycle = 0

    async def reset(self):
        """Reset again (the memory keeps its contents; the counters must read their reset
        values again)."""
        self.dut.rst.value = 1
        await RisingEdge(self.dut.clk)
        await RisingEdge(self.dut.clk)
        await FallingEdge(self.dut.clk)
        self.dut.rst.value = 0
        self.reset_model()

    def counted(self, b, before):
        """Bit ``b``'s strobes in cycles before ``before``."""
        return sum(1 for c in self.strobes[b] if c < before)

    def field_value(self, b, n):
        name, field = COUNTER_STROBES[b]
        shift, mask = field_mask(name, field)
        return ((INIT[name] >> shift) + n) & mask

    def check_counter(self, name, t, value, *, exact=False):
        """A read of counter ``name`` with ``r_en`` in cycle ``t`` returned ``value``."""
        for b, (reg_name, field) in enumerate(COUNTER_STROBES):
            if reg_name != name:
                continue
            shift, mask = field_mask(name, field)
            got = (value >> shift) & mask
            latest = self.counted(b, t)
            allowed = {self.field_value(b, n)
                       for n in range(latest if exact else self.counted(b, t - MISS_CYCLES),
                                      latest + 1)}
            assert got in allowed, (f"{name}.{field} read at cycle {t}: {got:#x}, expected one of "
                                    f"{sorted(hex(v) for v in allowed)}")

    def check_read(self, reg_addr, t, value, *, exact=False):
        reg = next(r for r in REGISTERS if r.address <= reg_addr < r.address + r.words)
        k = reg_addr - reg.address
        if reg.name in RAM_COUNTERS:
            self.check_counter(reg.name, t, value, exact=exact)
        elif reg.access is Access.RW:
            assert value == (self.rw[reg.name] >> 32 * k) & 0xFFFF_FFFF, (reg.name, hex(value))
        elif reg.access is Access.RO:
            expect = (ro_value(reg) >> 32 * k) & 0xFFFF_FFFF
            assert value == expect, (reg.name, hex(value), hex(expect))

    async def run(self, rng, cycles, *, strobe_p, bus_p, reads, writes=()):
        """``cycles`` cycles of random strobes and bus operations on ``reads`` (addresses) and
        ``writes`` (rw registers); checks every read."""
        dut = self.dut
        last = [-10**9] * len(COUNTER_STROBES)
        last_op = -10**9
        pending = {}                       # cycle of r_data -> (address, r_en cycle)
        hold = None
        for c in range(cycles):
            await FallingEdge(dut.clk)
            self.cycle = c
            if c in pending:
                addr, t = pending.pop(c)
                self.check_read(addr, t, int(dut.r_data.value))
            bits = 0
            for b in range(len(COUNTER_STROBES)):
                if strobe_p and c - last[b] >= SPACING and rng.random() < strobe_p:
                    bits |= 1 << b
                    last[b] = c
                    self.strobes[b].append(c)
            dut.inc.value = bits
            dut.r_en.value = 0
            dut.w_en.value = 0
            if hold is not None:           # the cycle after a write: addr and w_data held
                hold = None
            elif c - last_op >= BUS_GAP and reads and rng.random() < bus_p:
                last_op = c
                if writes and rng.random() < 0.3:
                    reg = rng.choice(writes)
                    value = rng.getrandbits(32)
                    dut.addr.value, dut.w_data.value, dut.w_en.value = reg.address, value, 1
                    if reg.words == 1:
                        self.rw[reg.name] = value & ((1 << reg.width) - 1)
                    else:
                        self.rw[reg.name] = ((self.rw[reg.name] & ~0xFFFF_FFFF) | value) \
                            & ((1 << reg.width) - 1)
                    hold = c
                else:
                    addr = rng.choice(reads)
                    dut.addr.value, dut.r_en.value = addr, 1
                    pending[c + READ_LATENCY] = (addr, c)
        dut.inc.value = 0
        dut.r_en.value = 0
        dut.w_en.value = 0

    async def play(self, strobes, reads):
        """Apply ``strobes`` (cycle -> ``inc`` bits) and ``reads`` (cycle of ``r_en`` ->
        address) from cycle 0 (now); returns cycle of ``r_en`` -> the word read."""
        dut = self.dut
        end = max([*strobes, *reads]) + READ_LATENCY + 1
        got = {}
        for c in range(end):
            await FallingEdge(dut.clk)
            if c - READ_LATENCY in reads:
                got[c - READ_LATENCY] = int(dut.r_data.value)
            dut.inc.value = strobes.get(c, 0)
            dut.r_en.value = int(c in reads)
            if c in reads:
                dut.addr.value = reads[c]
        dut.inc.value = 0
        dut.r_en.value = 0
        self.cycle += end
        return got

    async def read(self, addr):
        """One read, the bus otherwise idle; returns (value, r_en cycle)."""
        dut = self.dut
        await FallingEdge(dut.clk)
        self.cycle += 1
        t = self.cycle
        dut.addr.value, dut.r_en.value = addr, 1
        await FallingEdge(dut.clk)
        dut.r_en.value = 0
        for _ in range(READ_LATENCY - 1):
            await FallingEdge(dut.clk)
        self.cycle += READ_LATENCY
        return int(dut.r_data.value), t

    async def settle_and_check_all(self):
        """The bus and the strobes quiet: every counter exact."""
        for _ in range(MISS_CYCLES):
            await FallingEdge(self.dut.clk)
        self.cycle += MISS_CYCLES
        for name in RAM_COUNTERS:
            value, t = await self.read(REGISTERS[name].address)
            self.check_counter(name, t, value, exact=True)


def counter_addresses():
    return [REGISTERS[name].address for name in RAM_COUNTERS]


@cocotb.test()
async def reads_after_reset_are_reset_values(dut):
    """Before any strobe every counter reads its reset value; so do the constants and the rw
    registers."""
    tb = CounterTB(dut)
    await tb.start()
    for name in RAM_COUNTERS + CONSTANTS + tuple(reg.name for reg in RW):
        reg = REGISTERS[name]
        for k in range(reg.words):
            value, t = await tb.read(reg.address + k)
            tb.check_read(reg.address + k, t, value, exact=True)


@cocotb.test()
async def random_strobes_and_bus(dut):
    """COUNT_CYCLES cycles of strobes at their closest spacing (at random: all eight at once
    often, each bit as often as allowed) and bus operations
    seven cycles apart or more (reads of every register, writes of the rw ones): every read is a
    value the register had; none is lost; then again after a reset, from the reset values."""
    rng = random.Random(COUNT_SEED)
    tb = CounterTB(dut)
    await tb.start()
    reads = [reg.address + k for reg in REGISTERS if reg.access is not Access.CMD
             for k in range(reg.words)]
    reads += counter_addresses() * 6           # the counters more often
    for _ in range(2):
        await tb.run(rng, COUNT_CYCLES, strobe_p=COUNT_STROBE_P, bus_p=COUNT_BUS_P,
                     reads=reads, writes=RW)
        await tb.settle_and_check_all()
        assert all(len(s) > CFG["below_wrap"] for s in tb.strobes), "no counter wrapped"
        await tb.reset()


@cocotb.test()
async def a_read_at_every_offset_from_a_carry(dut):
    """The increment that carries into the high half (and wraps it), read with ``r_en`` at every
    cycle from two before its strobe to well after, the bus otherwise idle: the old value or the
    new, never one half of each; the new one from count_latency cycles on."""
    tb = CounterTB(dut)
    await tb.start()
    below = CFG["below_wrap"]
    for name in ("LINK_FRAMES_OK", "LINK_RESENDS"):    # the first 32-bit counter, the last
        b = next(i for i, (n, _) in enumerate(COUNTER_STROBES) if n == name)
        addr = REGISTERS[name].address
        for offset in range(-2, LATENCY + 4):
            await tb.reset()
            strobes = [2 + i * SPACING for i in range(below)]   # the last one carries
            t = strobes[-1] + offset
            values = await tb.play({c: 1 << b for c in strobes}, {t: addr})
            tb.strobes[b] = strobes
            old, new = tb.field_value(b, below - 1), tb.field_value(b, below)
            got = values[t]
            allowed = {old} if offset < 0 else {new} if offset >= LATENCY else {old, new}
            assert got in allowed, (name, offset, hex(got), [hex(v) for v in allowed])
            assert (old >> 16) != (new >> 16)
