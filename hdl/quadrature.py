"""x4 quadrature decoder with index, reference-edge strobe and illegal-transition accounting.

Channel convention (:mod:`contract.quadrature`, shared with the twin): counting up, A leads B,
and the states run (A,B) = (0,0) → (1,0) → (1,1) → (0,1) → (0,0). The *reference edge* is the
edge between (0,0) and (1,0): A rising when counting up, A falling (with B low) when counting
down, i.e. the same point of the fringe pattern in both directions. Its canonical count is the
count on the (1,0) side.
"""

from amaranth import Module, Signal, Cat, Mux, signed
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from contract.params import COUNT_WIDTH, ERROR_COUNTER_WIDTH
from contract.quadrature import REF_PHASE

__all__ = ["QuadratureDecoder", "DecoderEvents"]


def DecoderEvents(width=COUNT_WIDTH, init=0):
    """Signature of what a decoder tells the revolution latch each cycle (decoder side: Out).

    ``count`` is the position (counts, wrapping); ``inc``/``dec`` strobe when it stepped up/down
    in this cycle, ``ref`` when the step crossed the reference edge, ``index`` when the index
    rose, ``illegal`` when both channels changed at once.
    """
    return wiring.Signature({
        "count": Out(signed(width), init=init),
        "inc": Out(1), "dec": Out(1), "ref": Out(1), "index": Out(1), "illegal": Out(1),
    })


class QuadratureDecoder(wiring.Component):
    """x4 decoder of conditioned A/B (and optional index Z) levels.

    All outputs are registered and aligned: in the cycle a strobe is high, ``count`` already
    shows the new position. A transition in which both channels changed between two samples is
    illegal: the count is left alone, ``illegal`` strobes, ``errors`` increments (wrapping) and
    ``error`` is set until ``clear``.

    Ports
    -----
    a, b, z : In(1)
        Conditioned channel and index levels.
    enable : In(1)
        Count and strobe only while high; the previous state tracks the inputs regardless.
    load, load_value : In(1), In(signed(width))
        When ``load`` is high the count of this cycle is taken to be ``load_value``; a step in
        the same cycle is applied on top of it.
    clear : In(1)
        Clears the sticky ``error`` flag (a new illegal transition in the same cycle wins).
    events : Out(DecoderEvents(width))
        Count and per-cycle strobes, see :func:`DecoderEvents`.
    errors : Out(error_width)
        Number of illegal transitions, wrapping.
    error : Out(1)
        Sticky: an illegal transition happened since the last ``clear``.

    ``one_adder``: the count's step (+1, -1 or 0; ``up`` and ``down`` never come together) is
    added as one operand, ``down`` in every bit but the lowest, ``up | down`` there, in place
    of adding ``up`` and subtracting ``down`` (about 30 iCE40 cells fewer; same counts).
    """

    def __init__(self, *, width=COUNT_WIDTH, init=0, error_width=ERROR_COUNTER_WIDTH, errors_init=0,
                 one_adder=False):
        self.width = width
        self.init = init
        self.one_adder = one_adder
        super().__init__({
            "a": In(1), "b": In(1), "z": In(1),
            "enable": In(1),
            "load": In(1), "load_value": In(signed(width)),
            "clear": In(1),
            "events": Out(DecoderEvents(width, init)),
            "errors": Out(error_width, init=errors_init),
            "error": Out(1),
        })

    def elaborate(self, platform):
        m = Module()

        prev = Signal(2)        # gray-decoded state seen in the previous cycle
        z_prev = Signal()
        now = Signal(2)         # contract.quadrature.quadrature_phase of the levels
        m.d.comb += now.eq(Cat(self.a ^ self.b, self.b))
        diff = Signal(2)
        m.d.comb += diff.eq(now - prev)

        up = Signal()
        down = Signal()
        bad = Signal()
        m.d.comb += [
            up.eq(self.enable & (diff == 1)),
            down.eq(self.enable & (diff == 3)),
            bad.eq(self.enable & (diff == 2)),
        ]

        ev = self.events
        base = Mux(self.load, self.load_value, ev.count)
        m.d.sync += [
            prev.eq(now),
            z_prev.eq(self.z),
            ev.count.eq(base + Cat(up | down, down.replicate(self.width - 1)) if self.one_adder
                        else base + up - down),
            ev.inc.eq(up),
            ev.dec.eq(down),
            ev.ref.eq((up & (now == REF_PHASE)) | (down & (prev == REF_PHASE))),
            ev.index.eq(self.enable & self.z & ~z_prev),
            ev.illegal.eq(bad),
        ]
        with m.If(bad):
            m.d.sync += [self.errors.eq(self.errors + 1), self.error.eq(1)]
        with m.Elif(self.clear):
            m.d.sync += self.error.eq(0)
        return m
