"""8N1 UART: transmitter and receiver for the link to the board's USB-UART bridge.

A frame is one start bit (0), eight data bits LSB first and one stop bit (1); the line idles
high. Both ends count time in system clock cycles: ``divisor`` cycles per bit, so the bit rate
is ``f_clk / divisor`` bit/s. The divisor is an integer, so the bit rate is only as exact as
``f_clk / divisor`` allows; for the default 3 Mbaud at a 100 MHz system clock the divisor is
``round(100e6 / 3e6) = 33``, i.e. 3.0303 Mbaud, +1.0 % from nominal (within the receiver's
tolerance, see :class:`UARTReceiver`).
"""

from amaranth import Module, Signal, Cat
from amaranth.lib import wiring, stream, cdc
from amaranth.lib.wiring import In, Out

from contract.params import SYNC_STAGES

__all__ = ["UARTTransmitter", "UARTReceiver", "MIN_DIVISOR"]

#: Smallest supported divisor, clock cycles per bit.
MIN_DIVISOR = 4


def _check_divisor(divisor):
    if not isinstance(divisor, int) or isinstance(divisor, bool) or divisor < MIN_DIVISOR:
        raise ValueError(f"divisor must be an integer of at least {MIN_DIVISOR} clock cycles "
                         f"per bit, not {divisor!r}")
    return divisor


class UARTTransmitter(wiring.Component):
    """Sends each byte of ``data`` as one 8N1 frame on ``tx``.

    Every bit, the stop bit included, is held for exactly ``divisor`` system clock cycles, so a
    frame takes ``10 * divisor`` cycles. ``tx`` is driven from a register: the start bit of a byte
    begins on the clock edge that takes the byte. The next byte is taken during the last cycle
    of the stop bit, so back-to-back bytes follow each other with no idle gap, at exactly
    ``f_clk / (10 * divisor)`` bytes per second.

    ``data.ready`` depends only on the transmitter's state, never on ``data.valid`` (the
    :mod:`amaranth.lib.stream` rules allow the reverse only).

    Parameters
    ----------
    divisor : int
        System clock cycles per bit, at least :data:`MIN_DIVISOR` (4). 3 Mbaud at 100 MHz is
        divisor 33 (3.03 Mbaud, +1 %).

    Ports
    -----
    data : In(stream.Signature(8))
        Bytes to send; a byte is taken on a clock edge where ``valid`` and ``ready`` are both
        high. ``ready`` is high while idle and in the last cycle of each stop bit.
    tx : Out(1, init=1)
        Serial output, idle high.
    busy : Out(1)
        High from the cycle after a byte is taken to the last cycle of its stop bit (and so
        continuously across back-to-back frames); low while the line is idle.
    """
    data: In(stream.Signature(8))
    tx: Out(1, init=1)
    busy: Out(1)

    def __init__(self, *, divisor):
        self.divisor = _check_divisor(divisor)
        super().__init__()

    def elaborate(self, platform):
        m = Module()

        timer = Signal(range(self.divisor))   # cycles left in the current bit, minus one
        bits = Signal(range(11))              # bits left in the frame, the current one included
        shreg = Signal(9, init=0x1FF)         # the bits after the current one, next in bit 0

        idle = bits == 0
        last_cycle = (bits == 1) & (timer == 0)   # final cycle of the stop bit
        m.d.comb += [
            self.data.ready.eq(idle | last_cycle),
            self.busy.eq(~idle),
        ]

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


class UARTReceiver(wiring.Component):
    """Receives 8N1 frames from the asynchronous line ``rx`` into the stream ``data``.

    ``rx`` passes through its own :data:`~contract.params.SYNC_STAGES`-flip-flop synchronizer (reset
    high, the idle level); the receiver works on the synchronized line. Let ``D = divisor`` and
    ``H = D // 2``; times are in system clock cycles from the *start edge*, the first cycle in
    which the line is seen low while the receiver is idle.

    - **Start bit.** The line is sampled again ``H`` cycles after the start edge (mid-bit). If
      it is high again, the pulse was a glitch and the receiver goes back to looking for a
      start edge. A low pulse of at most ``H`` cycles (shorter than half a bit) is always
      ignored; one of more than ``H + 1`` cycles is always taken as a start bit.
    - **Data and stop bits** are sampled every ``D`` cycles after that: data bit ``k`` (0..7,
      LSB first) ``H + (k + 1) * D`` cycles after the start edge, the stop bit ``H + 9 * D``.
      As the start edge is seen at the first clock edge after the pin falls, every sample shows
      the pin ``H`` to ``H + 1`` cycles into its bit: within half a cycle of mid-bit for an odd
      ``D``, up to one cycle after it for an even ``D``.
    - **Re-synchronisation.** After the mid-stop-bit sample the receiver looks for a new start
      edge; every frame is timed from its own start edge, so a bit-rate error never accumulates
      past one frame. The sender's bit period may then differ from ``D`` cycles by
      ``-(D - H - 1) / (10 * D)`` to ``+H / (9 * D)`` (less its edge jitter, as a fraction of a
      bit): -2.5 % .. +5.6 % at D = 4, -4.4 % .. +5.6 % at D = 16, -4.8 % .. +5.4 % at D = 33.
    - **Framing error.** A low stop bit drops the byte, pulses ``frame_error`` for one cycle and
      increments ``frame_errors``; the receiver then waits for the line to be high before
      looking for the next start edge, so a break (the line held low for any time) is one
      error.
    - **Overrun.** A received byte is put on ``data`` (``valid`` high, ``payload`` held) until
      taken. If the next byte completes (good stop bit) while the previous one is still
      untaken -- ``valid`` high and ``ready`` low in that cycle -- the new byte is dropped,
      ``overrun`` pulses for one cycle and ``overruns`` increments; the waiting byte stays.
      A byte taken in the very cycle the next one completes is not an overrun.
    - **Latency.** For a line driven from a register on the same clock (a start bit that
      begins at a clock edge), ``valid`` rises ``SYNC_STAGES + 1 + H + 9 * D`` cycles after
      that edge.

    ``data.valid`` is a register and never depends on ``data.ready``.

    Parameters
    ----------
    divisor : int
        System clock cycles per bit, at least :data:`MIN_DIVISOR` (4; the receiver's tolerance
        to the sender's bit rate narrows to -2.5 % there). 3 Mbaud at 100 MHz is divisor 33
        (3.03 Mbaud, +1 %).
    counters_init : int
        Reset value of ``frame_errors`` and ``overruns`` (production builds use 0; benches start
        them near the wrap).

    Ports
    -----
    rx : In(1)
        Serial input, asynchronous to the system clock, idle high.
    data : Out(stream.Signature(8))
        Received bytes; ``valid`` rises just after the middle of the stop bit (see *Latency*)
        and stays high until a cycle with ``ready`` high.
    frame_error : Out(1)
        One-cycle strobe: a frame ended with a low stop bit, or a break began (the byte was
        dropped).
    overrun : Out(1)
        One-cycle strobe: a byte completed while the previous one had not been taken (the new
        byte was dropped).
    frame_errors : Out(16)
        Count of framing errors, wrapping modulo 2**16.
    overruns : Out(16)
        Count of overruns, wrapping modulo 2**16.
    """

    def __init__(self, *, divisor, counters_init=0):
        self.divisor = _check_divisor(divisor)
        if not 0 <= counters_init < 1 << 16:
            raise ValueError(f"counters_init must be 0..65535, not {counters_init!r}")
        self.counters_init = counters_init
        super().__init__({
            "rx": In(1),
            "data": Out(stream.Signature(8)),
            "frame_error": Out(1),
            "overrun": Out(1),
            "frame_errors": Out(16, init=counters_init),
            "overruns": Out(16, init=counters_init),
        })

    def elaborate(self, platform):
        m = Module()
        divisor = self.divisor
        half = divisor // 2

        line = Signal(init=1)     # the synchronized line
        m.submodules.sync = cdc.FFSynchronizer(self.rx, line, init=1, stages=SYNC_STAGES)

        timer = Signal(range(divisor))   # cycles to the next sample, minus one
        bit = Signal(range(8))           # data bits received so far in this frame
        shreg = Signal(8)                # data bits, the latest in bit 7

        m.d.sync += [self.frame_error.eq(0), self.overrun.eq(0)]
        with m.If(self.data.ready):
            m.d.sync += self.data.valid.eq(0)     # taken (or nothing was waiting)

        with m.If(timer != 0):
            m.d.sync += timer.eq(timer - 1)

        with m.FSM():
            with m.State("IDLE"):
                with m.If(~line):                          # start edge
                    m.d.sync += timer.eq(half - 1)
                    m.next = "START"
            with m.State("START"):
                with m.If(timer == 0):                     # middle of the start bit
                    with m.If(line):
                        m.next = "IDLE"                    # shorter than half a bit: a glitch
                    with m.Else():
                        m.d.sync += [timer.eq(divisor - 1), bit.eq(0)]
                        m.next = "DATA"
            with m.State("DATA"):
                with m.If(timer == 0):                     # middle of a data bit
                    m.d.sync += [shreg.eq(Cat(shreg[1:], line)), timer.eq(divisor - 1),
                                 bit.eq(bit + 1)]
                    with m.If(bit == 7):
                        m.next = "STOP"
            with m.State("STOP"):
                with m.If(timer == 0):                     # middle of the stop bit
                    with m.If(line):
                        with m.If(self.data.valid & ~self.data.ready):
                            m.d.sync += [self.overrun.eq(1), self.overruns.eq(self.overruns + 1)]
                        with m.Else():
                            m.d.sync += [self.data.payload.eq(shreg), self.data.valid.eq(1)]
                        m.next = "IDLE"
                    with m.Else():
                        m.d.sync += [self.frame_error.eq(1),
                                     self.frame_errors.eq(self.frame_errors + 1)]
                        m.next = "BREAK"
            with m.State("BREAK"):
                with m.If(line):                           # the line is back to idle
                    m.next = "IDLE"
        return m
