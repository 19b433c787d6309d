"""Frame layer of the link in gateware: byte stuffing, CRC, frame boundaries (see
contract.protocol). The CRC is ``amaranth.lib.crc``'s, of the contract's algorithm
(:data:`contract.protocol.CRC_ALGORITHM`), one byte per cycle."""

from amaranth import Module, Signal, Mux
from amaranth.lib import wiring, stream, data, crc
from amaranth.lib.wiring import In, Out

from contract.protocol import FLAG, ESC, ESC_XOR, MIN_CONTENT, MAX_CONTENT, CRC_ALGORITHM

__all__ = ["CRC_PARAMETERS", "CONTENT_LAYOUT", "FRAME_EVENTS", "Deframer", "Framer", "BUFFER_DEPTH"]

#: The frame CRC over bytes (CRC-16/CCITT-FALSE): a good frame's content, its CRC included,
#: leaves the residue (0) in the register, ``match_detected``.
CRC_PARAMETERS = crc.Algorithm(**CRC_ALGORITHM)(data_width=8)

#: A content byte on its way to the framer; ``last`` marks the frame's last content byte
#: (the framer appends the CRC after it).
CONTENT_LAYOUT = data.StructLayout({"data": 8, "last": 1})
#: The deframer's counted events (:class:`Deframer` ``events``), one bit per counter.
FRAME_EVENTS = data.StructLayout({"frames_ok": 1, "crc_errors": 1, "framing_errors": 1,
                                  "busy_drops": 1})
#: Bytes the receive buffer holds (a frame content longer than MAX_CONTENT is dropped anyway).
BUFFER_DEPTH = 256
assert MAX_CONTENT <= BUFFER_DEPTH


class Deframer(wiring.Component):
    """Unstuffs received bytes, checks each frame's length and CRC, and stores good content in
    the receive buffer for the command executor.

    While ``hold`` is high the buffer belongs to the executor: nothing is written to it, and a
    frame completing then is dropped and counted in ``busy_drops``.

    Ports
    -----
    rx : In(stream.Signature(8))
        Bytes from the UART (always ready).
    buf_addr, buf_data, buf_en : Out(8), Out(8), Out(1)
        Receive-buffer write port.
    hold : In(1)
        The executor owns the buffer.
    frame_valid : Out(1)
        Strobe: a good frame of ``frame_len`` content bytes (CRC included) is in the buffer
        (two cycles after its closing flag was on ``rx``).
    frame_len : Out(9)
    frames_ok, crc_errors, framing_errors, busy_drops : Out(32)
        Wrapping counters of good frames, frames with a bad CRC, frames too short / too long /
        badly escaped, and good frames dropped because the executor was busy.
    events : Out(FRAME_EVENTS)
        One-cycle strobes, one per counter: high in the cycle the counter of the same name is
        incremented (its new value shows in the next). For a counter kept elsewhere (the
        register file's ``counters``, the iCE40's); the counters unused are then optimised away.
    """
    rx: In(stream.Signature(8))
    buf_addr: Out(8)
    buf_data: Out(8)
    buf_en: Out(1)
    hold: In(1)
    frame_valid: Out(1)
    frame_len: Out(9)
    frames_ok: Out(32)
    crc_errors: Out(32)
    framing_errors: Out(32)
    busy_drops: Out(32)
    events: Out(FRAME_EVENTS)

    def elaborate(self, platform):
        m = Module()
        length = Signal(9)
        escaped = Signal()
        bad = Signal()          # bad escape or overflow seen in this frame
        m.submodules.crc = fcs = CRC_PARAMETERS.create()    # of the frame's content so far
        byte = Signal(8)

        m.d.comb += [self.rx.ready.eq(1), byte.eq(Mux(escaped, self.rx.payload ^ ESC_XOR, self.rx.payload))]
        m.d.sync += [self.frame_valid.eq(0), self.buf_en.eq(0)]

        # A flag ends the frame: its checks go into registers, and the verdict (a counter, or
        # ``frame_valid``) follows in the next cycle, so that no comparator feeds the counters'
        # enables. (Bytes come at most one per cycle; a flag in the verdict's cycle is judged in
        # the cycle after.)
        end, end_idle, end_framing, end_crc = Signal(), Signal(), Signal(), Signal()
        end_len = Signal(9)
        m.d.sync += end.eq(0)
        ev = self.events
        with m.If(end):
            with m.If(end_idle):
                pass                                                # idle fill
            with m.Elif(end_framing):
                m.d.comb += ev.framing_errors.eq(1)
            with m.Elif(end_crc):
                m.d.comb += ev.crc_errors.eq(1)
            with m.Elif(self.hold):
                m.d.comb += ev.busy_drops.eq(1)
            with m.Else():
                m.d.comb += ev.frames_ok.eq(1)
                m.d.sync += [self.frame_valid.eq(1), self.frame_len.eq(end_len)]
        for name in FRAME_EVENTS.members:
            counter = getattr(self, name)
            with m.If(getattr(ev, name)):
                m.d.sync += counter.eq(counter + 1)

        with m.If(self.rx.valid):
            with m.If(self.rx.payload == FLAG):
                m.d.comb += fcs.start.eq(1)
                m.d.sync += [length.eq(0), escaped.eq(0), bad.eq(0),
                             end.eq(1), end_len.eq(length),
                             end_idle.eq((length == 0) & ~bad & ~escaped),
                             end_framing.eq(bad | escaped | (length < MIN_CONTENT)
                                            | (length > MAX_CONTENT)),
                             end_crc.eq(~fcs.match_detected)]
            with m.Elif(~escaped & (self.rx.payload == ESC)):
                m.d.sync += escaped.eq(1)
            with m.Else():
                m.d.sync += escaped.eq(0)
                with m.If(escaped & (byte != FLAG) & (byte != ESC)):
                    m.d.sync += bad.eq(1)
                with m.If(length > MAX_CONTENT):
                    m.d.sync += bad.eq(1)
                with m.Else():
                    m.d.sync += length.eq(length + 1)
                    m.d.comb += [fcs.valid.eq(1), fcs.data.eq(byte)]
                    with m.If(~self.hold):
                        m.d.sync += [self.buf_addr.eq(length), self.buf_data.eq(byte),
                                     self.buf_en.eq(1)]
        return m


class Framer(wiring.Component):
    """Turns frame content into wire bytes: opening flag, stuffed content, the CRC (most
    significant byte first, stuffed), closing flag.

    Ports
    -----
    content : In(stream.Signature(CONTENT_LAYOUT))
        Content bytes; ``last`` on the final one.
    tx : Out(stream.Signature(8))
        Wire bytes to the UART.
    """
    content: In(stream.Signature(CONTENT_LAYOUT))
    tx: Out(stream.Signature(8))

    def elaborate(self, platform):
        m = Module()
        m.submodules.crc = fcs = CRC_PARAMETERS.create()    # of the content sent so far
        esc_sent = Signal()
        cur = Signal(8)           # byte to send in this state (before stuffing)
        need_esc = Signal()       # ... which is a flag or an escape
        m.d.comb += need_esc.eq((cur == FLAG) | (cur == ESC))
        # A content byte is taken into a holding register first, so that ``content.ready``
        # comes from flip-flops and the content's multiplexers end in flip-flops: one byte per
        # two cycles at least, far more than the UART takes.
        held, held_data, held_last = Signal(), Signal(8), Signal()

        def send_stuffed(on_done):
            """Offer ``cur`` (as ESC, cur ^ 0x20 if needed); run ``on_done`` once it is out."""
            m.d.comb += [
                self.tx.valid.eq(1),
                self.tx.payload.eq(Mux(need_esc & ~esc_sent, ESC, Mux(need_esc, cur ^ ESC_XOR, cur))),
            ]
            with m.If(self.tx.ready):
                with m.If(need_esc & ~esc_sent):
                    m.d.sync += esc_sent.eq(1)
                with m.Else():
                    m.d.sync += esc_sent.eq(0)
                    on_done()

        with m.FSM():
            with m.State("IDLE"):
                with m.If(self.content.valid):
                    m.d.comb += [self.tx.valid.eq(1), self.tx.payload.eq(FLAG)]
                    with m.If(self.tx.ready):
                        m.d.comb += fcs.start.eq(1)
                        m.next = "DATA"
            with m.State("DATA"):
                m.d.comb += cur.eq(held_data)
                with m.If(~held):
                    # data and last are taken whatever ``valid`` (they matter only once held)
                    m.d.comb += self.content.ready.eq(1)
                    m.d.sync += [held.eq(self.content.valid),
                                 held_data.eq(self.content.payload.data),
                                 held_last.eq(self.content.payload.last)]
                with m.Else():
                    def done():
                        m.d.sync += held.eq(0)
                        m.d.comb += [fcs.valid.eq(1), fcs.data.eq(cur)]
                        with m.If(held_last):
                            m.next = "CRC_HI"
                    send_stuffed(done)
            with m.State("CRC_HI"):
                m.d.comb += cur.eq(fcs.crc[8:])
                send_stuffed(lambda: setattr(m, "next", "CRC_LO"))
            with m.State("CRC_LO"):
                m.d.comb += cur.eq(fcs.crc[:8])
                send_stuffed(lambda: setattr(m, "next", "CLOSE"))
            with m.State("CLOSE"):
                m.d.comb += [self.tx.valid.eq(1), self.tx.payload.eq(FLAG)]
                with m.If(self.tx.ready):
                    m.next = "IDLE"
        return m
