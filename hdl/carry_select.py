"""The moving-average accumulator's wide adder (:mod:`hdl.accumulator`), in the two forms of its
two FPGAs: ``res = x + y + cin`` over 96 bits, with no carry from bit 63 into bit 64 when
``split`` (the accumulator's prev step, which adds the t and rlg lanes apart). ``x``, ``y``,
``cin`` and ``split`` come from flip-flops in both forms.
"""

from amaranth import Signal, Cat, Mux

__all__ = ["add_with_carry", "two_cycle_carry_select", "one_cycle_split_carry"]


def add_with_carry(p, q, c):
    """``p + q + c`` as one adder: (2p + c) + (2q + c) = 2 (p + q + c). Written as ``p + q + c``,
    Yosys chains a second adder (an incrementer) behind the first."""
    return (Cat(c, p) + Cat(c, q))[1:]


def two_cycle_carry_select(m, res, x, y, cin, split, *, split_at, lane=32):
    """The ECP5's form, for 100 MHz and more: carry select over two cycles.

    The add cycle: each ``lane``-bit lane's sums go straight into flip-flops, lane 0 with its
    carry out, the others both without and with a carry-in, so each path there is flip-flop ->
    one carry chain -> flip-flop. The next cycle (the accumulator's write cycle): ``res`` (comb)
    picks each lane by the carry out of the lane below (the lane at ``split_at`` by ``cin`` when
    ``split``), a few LUT levels from flip-flops. ``res`` is thus valid one cycle after ``x``
    and ``y``."""
    width = len(res)
    lanes = [(a, min(a + lane, width)) for a in range(0, width, lane)]
    l0_q = Signal(lane + 1)                  # lane 0 and its carry out, from the add cycle
    split_q, cin_q = Signal(), Signal()
    m.d.sync += [l0_q.eq(add_with_carry(x[:lane], y[:lane], cin)), split_q.eq(split),
                 cin_q.eq(cin)]
    carry = l0_q[lane]
    outs = [l0_q[:lane]]
    for i, (a, b) in enumerate(lanes[1:], 1):
        lane_width = b - a + (b < width)     # with its carry out, but for the top lane
        plain = Signal(lane_width, name=f"lane{i}_0_q")
        plus1 = Signal(lane_width, name=f"lane{i}_1_q")
        m.d.sync += [plain.eq(x[a:b] + y[a:b]), plus1.eq(add_with_carry(x[a:b], y[a:b], 1))]
        c_in = Mux(split_q, cin_q, carry) if a == split_at else carry
        picked = Signal(lane_width, name=f"lane{i}")
        m.d.comb += picked.eq(Mux(c_in, plus1, plain))
        outs.append(picked[:b - a])
        carry = picked[-1]
    m.d.comb += res.eq(Cat(*outs))


def one_cycle_split_carry(m, res, x, y, cin, split, *, split_at):
    """The iCE40's form, in one cycle (``res`` comb of ``x`` and ``y``): the low lane's carry
    selects the high lane's sum, worked out both without and with a carry-in, so the longest
    carry chain is the low lane's ``split_at`` bits, not all 96 (the block RAM's output and 96
    bits of carry would not fit in a 48 MHz cycle: 44 MHz routed; 58 MHz so, for about 190 more
    cells)."""
    lo = Signal(split_at + 1)
    hi0, hi1 = Signal(len(res) - split_at), Signal(len(res) - split_at)
    m.d.comb += [
        lo.eq(x[:split_at] + y[:split_at] + cin),
        hi0.eq(x[split_at:] + y[split_at:]),
        hi1.eq(add_with_carry(x[split_at:], y[split_at:], 1)),
        res.eq(Cat(lo[:split_at], Mux(Mux(split, cin, lo[-1]), hi1, hi0))),
    ]
