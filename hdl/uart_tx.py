"""8N1 UART transmitter (bring-up link to the board's USB-UART bridge)."""

from amaranth import Module, Signal, Cat
from amaranth.lib import wiring, stream
from amaranth.lib.wiring import In, Out

__all__ = ["UARTTransmitter"]


class UARTTransmitter(wiring.Component):
    """Sends each byte of ``data`` as one 8N1 frame on ``tx``.

    A frame is a start bit (0), the eight data bits LSB first and a stop bit (1), each held for
    exactly ``divisor`` system clock cycles, so the bit rate is ``f_clk / divisor`` bit/s and a
    byte takes ``10 * divisor`` cycles. The next byte is accepted during the last cycle of the
    stop bit, so back-to-back bytes leave no idle gap between frames. ``tx`` is driven from a
    register and idles high.

    Parameters
    ----------
    divisor : int
        Clock cycles per bit, at least 1 (e.g. ``round(f_clk / 3e6)`` for 3 Mbaud).

    Ports
    -----
    data : In(stream.Signature(8))
        Bytes to send; a byte is taken when ``valid`` and ``ready`` are both high.
    tx : Out(1, init=1)
        Serial output, idle high.
    """
    data: In(stream.Signature(8))
    tx: Out(1, init=1)

    def __init__(self, *, divisor):
        if not isinstance(divisor, int) or divisor < 1:
            raise ValueError(f"divisor must be a positive integer of clock cycles, not {divisor!r}")
        self.divisor = divisor
        super().__init__()

    def elaborate(self, platform):
        m = Module()

        timer = Signal(range(self.divisor))  # cycles left in the current bit, minus one
        bits = Signal(range(11))              # bits left in the frame, the current one included
        shreg = Signal(9, init=0x1FF)         # the bits after the current one, LSB next; 1 = idle

        idle = bits == 0
        last_cycle = (bits == 1) & (timer == 0)   # final cycle of the stop bit
        m.d.comb += self.data.ready.eq(idle | last_cycle)

        with m.If(self.data.valid & self.data.ready):
            m.d.sync += [
                self.tx.eq(0),                              # start bit
                shreg.eq(Cat(self.data.payload, 1)),        # data bits, then the stop bit
                bits.eq(10),
                timer.eq(self.divisor - 1),
            ]
        with m.Elif(~idle):
            with m.If(timer == 0):
                m.d.sync += [
                    self.tx.eq(shreg[0]),
                    shreg.eq(Cat(shreg[1:], 1)),
                    bits.eq(bits - 1),
                    timer.eq(self.divisor - 1),
                ]
            with m.Else():
                m.d.sync += timer.eq(timer - 1)
        return m
