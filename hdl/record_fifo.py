"""The record FIFO in lanes (the iCE40's): the record FIFO of :class:`amaranth.lib.fifo.SyncFIFOBuffered`,
its entries kept in 16-bit lanes, one memory (block RAM) each, so that a reader can have one lane
of the record at a time picked by the memories themselves instead of by a multiplexer.

Lane ``j`` holds bits ``16 j .. 16 j + 15`` of every entry. Its read port reads the entry at the
head of the FIFO while ``lane_sel[j]`` is high, and otherwise a row of the upper half of its
memory, which is never written: 0. With every lane selected (``lane_sel``'s reset value)
``r_data`` is the whole head record, and the FIFO is SyncFIFOBuffered's: the same ``w_rdy``,
``r_rdy`` and ``level`` in every cycle, and ``r_data`` the same while ``r_rdy`` is high. A reader
that selects one lane sees that lane in ``r_data`` the cycle after (the memories' read register)
and 0 in every other lane; the OR of the lanes is then the lane read (hdl.link ``record_lanes``).

The memories are named ``storage`` (hdl.toolchain ``YOSYS_AFTER_READ``): no read of an entry in
the cycle it is written matters. The head entry is never written while ``r_rdy`` is high (the
FIFO keeps it out of the ``depth - 1`` entries the writes fill), and an entry written is read
only from the cycle after.
"""

from amaranth import Module, Signal, Cat, Mux, Elaboratable
from amaranth.lib import wiring, memory
from amaranth.lib.wiring import In, Out

__all__ = ["LANE_WIDTH", "lane_count", "LaneFIFO"]

#: Bits per lane (a block RAM's width on the iCE40).
LANE_WIDTH = 16


def lane_count(width):
    """Lanes of a ``width``-bit entry."""
    return -(-width // LANE_WIDTH)


class _Lane(Elaboratable):
    """One lane's memory (its own module, so that its memory is named ``storage``)."""

    def __init__(self, width, addr_bits):
        self.memory = memory.Memory(shape=width, depth=2 << addr_bits, init=[])
        self.w_port = self.memory.write_port()
        self.r_port = self.memory.read_port(domain="sync")

    def elaborate(self, platform):
        m = Module()
        m.submodules.storage = self.memory
        return m


class LaneFIFO(wiring.Component):
    """A first-in first-out queue of ``width``-bit entries, ``depth`` of them, in lanes.

    Ports
    -----
    w_data, w_en, w_rdy, r_data, r_en, r_rdy, level
        As :class:`amaranth.lib.fifo.SyncFIFOBuffered`'s (``r_data`` as the module doc says).
    lane_sel : In(lane_count(width))
        The lanes of ``r_data`` that read the head entry (reset: all).
    """

    def __init__(self, *, width, depth):
        if depth < 2:
            raise ValueError(f"depth must be at least 2, not {depth}")
        self.width, self.depth = width, depth
        self.lanes = lane_count(width)
        super().__init__({
            "w_data": In(width), "w_en": In(1), "w_rdy": Out(1),
            "r_data": Out(width), "r_en": In(1), "r_rdy": Out(1),
            "level": Out(range(depth + 1)),
            "lane_sel": In(self.lanes, init=(1 << self.lanes) - 1),
        })

    def elaborate(self, platform):
        m = Module()
        inner_depth = self.depth - 1       # the entries the writes fill; the head is the other
        inner_level = Signal(range(inner_depth + 1))
        do_write, do_inner_read = Signal(), Signal()
        m.d.comb += [
            self.w_rdy.eq(inner_level != inner_depth),
            do_write.eq(self.w_rdy & self.w_en),
            do_inner_read.eq((inner_level != 0) & (~self.r_rdy | self.r_en)),
            self.level.eq(inner_level + self.r_rdy),
        ]

        def incr(ptr):
            return Mux(ptr == self.depth - 1, 0, ptr + 1)

        produce, consume, head = (Signal(range(self.depth), name=n)
                                  for n in ("produce", "consume", "head"))
        head_next = Signal.like(head)
        m.d.comb += head_next.eq(Mux(do_inner_read, consume, head))
        with m.If(do_write):
            m.d.sync += produce.eq(incr(produce))
        with m.If(do_inner_read):
            m.d.sync += [consume.eq(incr(consume)), head.eq(consume)]
        with m.If(do_write & ~do_inner_read):
            m.d.sync += inner_level.eq(inner_level + 1)
        with m.If(do_inner_read & ~do_write):
            m.d.sync += inner_level.eq(inner_level - 1)
        with m.If(do_inner_read):
            m.d.sync += self.r_rdy.eq(1)
        with m.Elif(self.r_en):
            m.d.sync += self.r_rdy.eq(0)

        data = []
        for j in range(self.lanes):
            lo, hi = LANE_WIDTH * j, min(LANE_WIDTH * (j + 1), self.width)
            lane = m.submodules[f"lane{j}"] = _Lane(hi - lo, len(head))
            m.d.comb += [
                lane.w_port.addr.eq(produce), lane.w_port.data.eq(self.w_data[lo:hi]),
                lane.w_port.en.eq(do_write),
                lane.r_port.addr.eq(Cat(head_next, ~self.lane_sel[j])),
            ]
            data.append(lane.r_port.data)
        m.d.comb += self.r_data.eq(Cat(*data))
        return m
