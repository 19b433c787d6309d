"""The board's side of the framed protocol: command executor, record and fault frames, and the
arbiter in front of the framer (see contract.protocol and docs/protocol.md).

The board executes one command at a time: the executor reads the command from the receive
buffer, performs it on the register bus, writes the response content into the transmit buffer,
and takes no new command until that response has been sent. A good frame that completes while it
is busy is dropped and counted (``busy_drops``); the host sends one command and waits.

Resends: the executor keeps the tag of the last command it executed (``last_tag``, reset 0,
which no command uses; a command answered with an ERROR leaves it). A WRITE with that tag is the
host resending a command whose response was lost: it is acknowledged as usual, its register
writes (and so its command strobes) are not done again, and it is counted (``resends``). READ
and STREAM are executed again.
"""

from amaranth import Module, Signal, Cat, Const, Mux
from amaranth.lib import wiring, stream, memory, data
from amaranth.lib.wiring import In, Out

from contract.protocol import PROTOCOL_VERSION, FrameType, ErrorCode, MAX_BURST
from contract.record import RECORD_BYTES
from contract.registers import REGISTERS
from .framing import CONTENT_LAYOUT, FRAME_EVENTS, Deframer, Framer, BUFFER_DEPTH
from .record import RECORD_LAYOUT
from .regfile import READ_LATENCY

assert READ_LATENCY == 4, "the executor's READ_WAIT states assume a read latency of 4"

__all__ = ["Link", "LINK_EVENTS", "LINK_COUNTERS"]

#: The link's counted events (:class:`Link` ``events``), one bit per counter: the deframer's,
#: then the executor's.
LINK_EVENTS = data.StructLayout({**FRAME_EVENTS.members, "error_responses": 1, "resends": 1})
#: The register of each counter (contract.registers), by event name.
LINK_COUNTERS = {name: f"LINK_{name.upper()}" for name in LINK_EVENTS.members}


class Link(wiring.Component):
    """Protocol engine between the UART and the register file.

    Ports
    -----
    rx : In(stream.Signature(8))
        Bytes from the UART receiver.
    tx : Out(stream.Signature(8))
        Bytes to the UART transmitter.
    addr, r_en, r_data, w_en, w_data
        Register bus (see :class:`hdl.regfile.RegisterFile`; read data four cycles after r_en),
        driven from registers.
    records : In(stream.Signature(RECORD_LAYOUT))
        Latched records; taken and sent as RECORD frames while ``stream_enable`` is high.
    stream_enable : In(1)
        STREAM_CTRL bit 0.
    fault_event : In(1)
        Strobe: send a FAULT frame carrying ``fault_status``.
    fault_status : In(32)
    frames_ok, crc_errors, framing_errors, busy_drops, error_responses, resends : Out(32)
        Wrapping counters.
    events : Out(LINK_EVENTS)
        One-cycle strobes, one per counter: high in the cycle the counter of the same name is
        incremented. For the counters kept in the register file's block RAM instead (the
        iCE40's, hdl.regfile ``counters``); the counters above are then unused, and removed
        by synthesis.
    rec_lanes : Out(24)
        Only with ``record_lanes`` (the iCE40's): the record's 16-bit lane the frame is at, one
        hot (0 between them). ``records.payload`` is then read as the record FIFO in lanes
        gives it (:class:`hdl.record_fifo.LaneFIFO`): the selected lane, the cycle after, and
        0 in every other; the byte is picked from the OR of the lanes. The frames are the
        same, byte for byte and cycle for cycle on the wire (a byte waits a cycle more in the
        link, which holds three ahead of the UART).

    With ``one_buffer`` (the iCE40's, one block RAM fewer) the receive and the transmit buffer
    are the two halves of one memory: the deframer writes the receive half only while the
    executor is idle (``hold`` low), the executor reads it and writes the transmit half only
    while busy, and the transmit half is read only while the response is sent (the executor
    then reads nothing), so the one write port and the one read port are never wanted twice at
    once; the same frames, cycle for cycle. No copies then: the length is ``frame_len`` (set only
    while idle), a byte sent the memory's read data (``idx`` holds while it is offered).

    With ``held_bus`` (the iCE40's) ``addr`` holds from one read or write to the next and
    ``w_data`` is the executor's word register (a STREAM's enable bit) instead of a register of
    its own: both hold for the cycle after ``w_en``, which the register file's rw copy (hdl.regfile
    ``rw_ram``) writes its high half in. Writes reach the register file in the same cycles.
    """

    def __init__(self, *, regs=REGISTERS, record_lanes=False, one_buffer=False, held_bus=False):
        self.regs = regs
        self.record_lanes = record_lanes
        self.one_buffer = one_buffer
        self.held_bus = held_bus
        lanes = {"rec_lanes": Out(RECORD_BYTES // 2)} if record_lanes else {}
        super().__init__({
            **lanes,
            "rx": In(stream.Signature(8)), "tx": Out(stream.Signature(8)),
            "addr": Out(range(regs.size)), "r_en": Out(1), "r_data": In(32),
            "w_en": Out(1), "w_data": Out(32),
            "records": In(stream.Signature(RECORD_LAYOUT)), "stream_enable": In(1),
            "fault_event": In(1), "fault_status": In(32),
            "frames_ok": Out(32), "crc_errors": Out(32), "framing_errors": Out(32),
            "busy_drops": Out(32), "error_responses": Out(32), "resends": Out(32),
            "events": Out(LINK_EVENTS),
        })

    def elaborate(self, platform):
        m = Module()
        regs = self.regs
        stream_addr = regs["STREAM_CTRL"].address

        m.submodules.deframer = deframer = Deframer()
        m.submodules.framer = framer = Framer()
        wiring.connect(m, wiring.flipped(self.rx), deframer.rx)
        # The arbiter below feeds the framer directly (the framer's ``content.ready`` comes from
        # flip-flops); the framer's wire bytes pass one register (``tx.valid`` and ``tx.payload``
        # from flip-flops; ``framer.tx.ready`` is that register being empty).
        tx_full = Signal()
        m.d.comb += [framer.tx.ready.eq(~tx_full), self.tx.valid.eq(tx_full)]
        with m.If(framer.tx.valid & ~tx_full):
            m.d.sync += [tx_full.eq(1), self.tx.payload.eq(framer.tx.payload)]
        with m.Elif(self.tx.ready):
            m.d.sync += tx_full.eq(0)
        m.d.comb += [
            self.frames_ok.eq(deframer.frames_ok), self.crc_errors.eq(deframer.crc_errors),
            self.framing_errors.eq(deframer.framing_errors), self.busy_drops.eq(deframer.busy_drops),
        ]
        for name in FRAME_EVENTS.members:
            m.d.comb += getattr(self.events, name).eq(getattr(deframer.events, name))

        if self.one_buffer:
            rx_w, rx_r, tx_w, tx_r = self._one_buffer(m)
        else:
            m.submodules.rxbuf = rxbuf = memory.Memory(shape=8, depth=BUFFER_DEPTH, init=[])
            m.submodules.txbuf = txbuf = memory.Memory(shape=8, depth=BUFFER_DEPTH, init=[])
            rx_w = rxbuf.write_port()
            rx_r = rxbuf.read_port()
            tx_w = txbuf.write_port()
            tx_r = txbuf.read_port()
        m.d.comb += [rx_w.addr.eq(deframer.buf_addr), rx_w.data.eq(deframer.buf_data),
                     rx_w.en.eq(deframer.buf_en)]

        # ---------------- command executor ----------------
        busy = Signal()
        m.d.comb += deframer.hold.eq(busy)
        length = deframer.frame_len if self.one_buffer else Signal(9)
        hdr = Signal(48)                 # content bytes 0..5
        version, ftype, tag = hdr[0:8], hdr[8:16], hdr[16:24]
        base = hdr[24:40]
        count = hdr[40:48]
        rd_idx = Signal(9)               # next receive-buffer byte to read
        got = Signal(4)                  # header bytes captured
        word = Signal(32)
        bus_addr = Signal(range(regs.size + MAX_BURST))   # register address of word k
        k = Signal(range(MAX_BURST + 1)) # words done
        nb = Signal(3)                   # cycles (WRITE_FETCH) or bytes (READ_DATA) of the word done
        out_len = Signal(9)              # response bytes written
        err_code = Signal(8)
        send_last = Signal(9)            # index of the response's last byte
        send_go = Signal()
        send_busy = Signal()

        m.d.comb += [rx_r.addr.eq(rd_idx), tx_w.addr.eq(out_len)]
        # the receive buffer's read data passes a register (the block RAM's clock-to-out then
        # ends in a flip-flop): byte ``a`` is on ``rx_byte`` two cycles after ``rd_idx`` = a
        rx_byte = Signal(8)
        m.d.sync += rx_byte.eq(rx_r.data)
        # the register bus leaves through one register stage (its decode then starts from
        # flip-flops): reads and writes reach the register file one cycle after the executor
        bus = wiring.Signature({"addr": Out(range(regs.size)), "r_en": Out(1), "w_en": Out(1),
                                "w_data": Out(32)}).create(path=("bus",))
        if self.held_bus:                # see the class doc; w_data below, with the executor
            with m.If(bus.r_en | bus.w_en):
                m.d.sync += self.addr.eq(bus.addr)
            m.d.sync += [self.r_en.eq(bus.r_en), self.w_en.eq(bus.w_en)]
        else:
            m.d.sync += [self.addr.eq(bus.addr), self.r_en.eq(bus.r_en), self.w_en.eq(bus.w_en),
                         self.w_data.eq(bus.w_data)]

        def emit(value):
            m.d.comb += [tx_w.data.eq(value), tx_w.en.eq(1)]
            m.d.sync += out_len.eq(out_len + 1)

        # the header's checks, registered in CHECK (DECODE then starts from flip-flops)
        version_ok, burst_ok, addr_ok = Signal(), Signal(), Signal()
        len_read, len_write, len_stream = Signal(), Signal(), Signal()
        is_read, is_write, is_stream = Signal(), Signal(), Signal()
        last_tag = Signal(8)             # tag of the last command executed (0: none yet)
        is_resend = Signal()             # this frame's tag is last_tag
        if self.held_bus:
            # what WRITE_WORD (word) and DECODE (a STREAM's bit) put on the bus, from the
            # registers themselves: word holds for the two cycles after WRITE_WORD, hdr and
            # is_stream for the whole command
            m.d.comb += self.w_data.eq(Mux(is_stream, hdr[24], word))

        with m.FSM(name="executor"):
            with m.State("IDLE"):
                with m.If(deframer.frame_valid):
                    m.d.sync += [busy.eq(1), rd_idx.eq(0), got.eq(0), out_len.eq(0), k.eq(0), nb.eq(0)]
                    if not self.one_buffer:
                        m.d.sync += length.eq(deframer.frame_len)
                    m.next = "HEADER"
            with m.State("HEADER"):
                # byte rd_idx - 2 is on rx_byte
                m.d.sync += rd_idx.eq(rd_idx + 1)
                with m.If(rd_idx >= 2):
                    m.d.sync += [hdr.eq(Cat(hdr[8:], rx_byte)), got.eq(got + 1)]
                with m.If(got == 5):
                    m.next = "CHECK"
            with m.State("CHECK"):
                m.d.sync += [
                    version_ok.eq(version == PROTOCOL_VERSION),
                    burst_ok.eq((count != 0) & (count <= MAX_BURST)),
                    addr_ok.eq((base + count) <= regs.size),
                    len_read.eq(length == 8), len_write.eq(length == 8 + 4 * count),
                    len_stream.eq(length == 6),
                    is_read.eq(ftype == FrameType.READ), is_write.eq(ftype == FrameType.WRITE),
                    is_stream.eq(ftype == FrameType.STREAM),
                    is_resend.eq(tag == last_tag),
                ]
                m.next = "DECODE"
            with m.State("DECODE"):
                with m.If(~version_ok):
                    m.d.sync += err_code.eq(ErrorCode.BAD_VERSION)
                    m.next = "ERROR"
                with m.Elif(is_read):
                    with m.If(~len_read):
                        m.d.sync += err_code.eq(ErrorCode.BAD_LENGTH)
                        m.next = "ERROR"
                    with m.Elif(~burst_ok):
                        m.d.sync += err_code.eq(ErrorCode.BAD_COUNT)
                        m.next = "ERROR"
                    with m.Elif(~addr_ok):
                        m.d.sync += err_code.eq(ErrorCode.BAD_ADDRESS)
                        m.next = "ERROR"
                    with m.Else():
                        m.d.sync += [bus_addr.eq(base), last_tag.eq(tag)]
                        m.next = "ACK_HEADER"
                with m.Elif(is_write):
                    with m.If(~len_write):
                        m.d.sync += err_code.eq(ErrorCode.BAD_LENGTH)
                        m.next = "ERROR"
                    with m.Elif(~burst_ok):
                        m.d.sync += err_code.eq(ErrorCode.BAD_COUNT)
                        m.next = "ERROR"
                    with m.Elif(~addr_ok):
                        m.d.sync += err_code.eq(ErrorCode.BAD_ADDRESS)
                        m.next = "ERROR"
                    with m.Else():
                        m.d.sync += [rd_idx.eq(6), bus_addr.eq(base), last_tag.eq(tag)]
                        with m.If(is_resend):
                            m.d.comb += self.events.resends.eq(1)
                            m.d.sync += self.resends.eq(self.resends + 1)
                        m.next = "WRITE_FETCH"
                with m.Elif(is_stream):
                    with m.If(~len_stream):
                        m.d.sync += err_code.eq(ErrorCode.BAD_LENGTH)
                        m.next = "ERROR"
                    with m.Else():
                        m.d.sync += last_tag.eq(tag)
                        m.d.comb += [bus.addr.eq(stream_addr), bus.w_en.eq(1),
                                     bus.w_data.eq(hdr[24])]
                        m.next = "STREAM_ACK"
                with m.Else():
                    m.d.sync += err_code.eq(ErrorCode.UNKNOWN_COMMAND)
                    m.next = "ERROR"

            with m.State("WRITE_FETCH"):
                # four data bytes of word k from the buffer (two cycles of read latency: the
                # byte of address rd_idx is on rx_byte when nb has advanced by two)
                m.d.sync += [rd_idx.eq(rd_idx + 1), nb.eq(nb + 1)]
                with m.If(nb >= 2):
                    m.d.sync += word.eq(Cat(word[8:], rx_byte))
                with m.If(nb == 5):
                    m.d.sync += [rd_idx.eq(rd_idx - 1), nb.eq(0)]
                    m.next = "WRITE_WORD"
            with m.State("WRITE_WORD"):
                # a resend is acknowledged without its writes
                m.d.comb += [bus.addr.eq(bus_addr), bus.w_en.eq(~is_resend), bus.w_data.eq(word)]
                m.d.sync += [k.eq(k + 1), bus_addr.eq(bus_addr + 1)]
                with m.If(k + 1 == count):
                    m.next = "ACK_HEADER"
                with m.Else():
                    m.next = "WRITE_FETCH"

            with m.State("ACK_HEADER"):
                # version, type | 0x80, tag, addr lo, addr hi, count
                resp = Cat(Const(PROTOCOL_VERSION, 8), ftype | 0x80, tag, base, count)
                with m.Switch(out_len):
                    for i in range(6):
                        with m.Case(i):
                            emit(resp[8 * i:8 * i + 8])
                with m.If(out_len == 5):
                    m.d.sync += k.eq(0)
                    m.next = "READ_ADDR"
                    with m.If(is_write):
                        m.next = "SEND"
            with m.State("READ_ADDR"):
                m.d.comb += [bus.addr.eq(bus_addr), bus.r_en.eq(1)]
                m.d.sync += [nb.eq(0), bus_addr.eq(bus_addr + 1)]
                m.next = "READ_WAIT"
            with m.State("READ_WAIT"):   # the bus register, then READ_LATENCY (4) cycles
                m.next = "READ_WAIT2"
            with m.State("READ_WAIT2"):
                m.next = "READ_WAIT3"
            with m.State("READ_WAIT3"):
                m.next = "READ_WAIT4"
            with m.State("READ_WAIT4"):
                m.next = "READ_DATA"
            with m.State("READ_DATA"):
                # the word's bytes leave from its low byte, shifted down as in WRITE_FETCH
                with m.If(nb == 0):
                    m.d.sync += word.eq(self.r_data)
                    emit(self.r_data[:8])
                with m.Else():
                    m.d.sync += word.eq(Cat(word[8:], rx_byte))
                    emit(word[8:16])
                m.d.sync += nb.eq(nb + 1)
                with m.If(nb == 3):
                    m.d.sync += k.eq(k + 1)
                    with m.If(k + 1 == count):
                        m.next = "SEND"
                    with m.Else():
                        m.next = "READ_ADDR"

            with m.State("STREAM_ACK"):
                resp = Cat(Const(PROTOCOL_VERSION, 8), Const(FrameType.STREAM_ACK, 8), tag,
                           hdr[24], Const(0, 7))
                with m.Switch(out_len):
                    for i in range(4):
                        with m.Case(i):
                            emit(resp[8 * i:8 * i + 8])
                with m.If(out_len == 3):
                    m.next = "SEND"

            with m.State("ERROR"):
                resp = Cat(Const(PROTOCOL_VERSION, 8), Const(FrameType.ERROR, 8), tag, err_code, ftype)
                with m.Switch(out_len):
                    for i in range(5):
                        with m.Case(i):
                            emit(resp[8 * i:8 * i + 8])
                with m.If(out_len == 4):
                    m.d.comb += self.events.error_responses.eq(1)
                    m.d.sync += self.error_responses.eq(self.error_responses + 1)
                    m.next = "SEND"

            with m.State("SEND"):
                m.d.comb += send_go.eq(1)
                m.d.sync += send_last.eq(out_len - 1)
                m.next = "SENDING"
            with m.State("SENDING"):
                with m.If(~send_busy & ~send_go):
                    m.d.sync += busy.eq(0)
                    m.next = "IDLE"

        # ---------------- response source: the transmit buffer ----------------
        resp_src = stream.Signature(CONTENT_LAYOUT).create()
        idx = Signal(9)
        fetched = Signal(2)          # 0: address set, 1: memory output valid, 2: byte registered
        started = Signal()
        m.d.comb += [tx_r.addr.eq(idx), send_busy.eq(started)]
        if self.one_buffer:
            m.d.comb += self._tx_reading.eq(started)
        with m.If(send_go):
            m.d.sync += [started.eq(1), idx.eq(0), fetched.eq(0)]
        byte = tx_r.data if self.one_buffer else Signal(8)   # (one_buffer: see the class doc)
        with m.Elif(started):
            with m.If(fetched == 0):
                m.d.sync += fetched.eq(1)                    # tx_r.data holds byte idx next cycle
            with m.Elif(fetched == 1):
                m.d.sync += fetched.eq(2)
                if not self.one_buffer:
                    m.d.sync += byte.eq(tx_r.data)
            with m.Else():
                m.d.comb += [resp_src.valid.eq(1), resp_src.payload.data.eq(byte),
                             resp_src.payload.last.eq(idx == send_last)]
                with m.If(resp_src.ready):
                    m.d.sync += [idx.eq(idx + 1), fetched.eq(0)]
                    with m.If(idx == send_last):
                        m.d.sync += started.eq(0)

        # ---------------- record and fault frames: one byte source ----------------
        # A frame's byte ``i`` is byte ``i`` of version, type, 0 and the body: the record on the
        # record FIFO's output (which holds still until it is popped) or the fault status copied
        # when the frame began. Each byte is picked into a register (``rf_byte``) before it is
        # offered, so the byte multiplexer ends in flip-flops.
        rf_fault = Signal()                         # this frame is a FAULT frame
        nbytes = 3 + RECORD_BYTES
        rf_hot = Signal(nbytes, init=1)             # one-hot index of the byte in (or next in) rf_byte
        rf_full = Signal()                          # rf_byte holds the byte of rf_hot
        rf_byte, rf_last = Signal(8), Signal()
        fault_pending = Signal()
        fault_value = Signal(32)                    # status of the latest fault event
        fault_sent = Signal(32)                     # ... copied when its frame begins
        rec_bytes = Cat(Const(PROTOCOL_VERSION, 8), Const(FrameType.RECORD, 8), Const(0, 8),
                        self.records.payload.as_value())
        fault_bytes = Cat(Const(PROTOCOL_VERSION, 8), Const(FrameType.FAULT, 8), Const(0, 8),
                          fault_sent)
        frame_bytes = Cat(Mux(rf_fault, fault_bytes, rec_bytes[:len(fault_bytes)]),
                          rec_bytes[len(fault_bytes):])
        if self.record_lanes:
            picked, last, at_start, take, may_pick = self._lane_bytes(m, rf_fault, fault_sent,
                                                                       rf_full)
        else:
            # an AND-OR multiplexer on the one-hot index (fewer iCE40 cells than a binary one)
            terms = [Mux(rf_hot[j], frame_bytes[8 * j:8 * j + 8], 0) for j in range(nbytes)]
            while len(terms) > 1:                   # a balanced OR tree
                terms = [terms[i] | terms[i + 1] if i + 1 < len(terms) else terms[i]
                         for i in range(0, len(terms), 2)]
            picked = terms[0]
            last = Mux(rf_fault, rf_hot[2 + 4], rf_hot[2 + RECORD_BYTES])
            at_start, may_pick = [rf_hot.eq(1)], ~rf_full

            def take():
                m.d.sync += rf_hot.eq(rf_hot << 1)
        with m.If(may_pick):
            m.d.sync += [rf_byte.eq(picked), rf_full.eq(1), rf_last.eq(last)]
        # The record is popped in the cycle after its last byte was taken (from a register, so
        # that none of the arbiter's logic reaches the record FIFO's); in that cycle no frame
        # starts on it.
        popping = Signal()
        m.d.sync += popping.eq(0)
        m.d.comb += self.records.ready.eq(popping)
        with m.If(self.fault_event):
            m.d.sync += [fault_pending.eq(1), fault_value.eq(self.fault_status)]

        # ---------------- arbiter: one whole frame at a time ----------------
        # priority: response, fault, record; the owner is kept one-hot in flip-flops
        own_resp, own_rf = Signal(), Signal()
        rec_ready = self.stream_enable & self.records.valid & ~popping
        with m.If(~own_resp & ~own_rf):
            with m.If(resp_src.valid):
                m.d.sync += own_resp.eq(1)
            with m.Elif(fault_pending | rec_ready):
                m.d.sync += [own_rf.eq(1), rf_fault.eq(fault_pending), rf_full.eq(0), *at_start]
                with m.If(fault_pending):
                    m.d.sync += fault_sent.eq(fault_value)
                    with m.If(~self.fault_event):
                        m.d.sync += fault_pending.eq(0)
        content = framer.content
        with m.If(own_resp):
            m.d.comb += [content.valid.eq(resp_src.valid), content.payload.eq(resp_src.payload),
                         resp_src.ready.eq(content.ready)]
            with m.If(resp_src.valid & content.ready & resp_src.payload.last):
                m.d.sync += own_resp.eq(0)
        with m.Else():
            m.d.comb += [content.valid.eq(own_rf & rf_full), content.payload.data.eq(rf_byte),
                         content.payload.last.eq(rf_last)]
            with m.If(own_rf & rf_full & content.ready):
                m.d.sync += rf_full.eq(0)
                take()
                with m.If(rf_last):
                    m.d.sync += [own_rf.eq(0), popping.eq(~rf_fault)]
        return m

    def _one_buffer(self, m):
        """``one_buffer``: the receive buffer (addresses 0..255) and the transmit buffer (256..)
        in one memory. Returns ports with the two buffers' ``addr``, ``data`` and ``en``: the
        write port is the transmit buffer's when it writes, else the receive buffer's; the read
        port reads the transmit buffer while ``_tx_reading``, else the receive buffer."""
        # named ``storage`` (hdl.toolchain ``YOSYS_AFTER_READ``): a byte read in the cycle it is
        # written is never used (the receive half is written only while the executor is idle,
        # the transmit half only before it is read)
        m.submodules.storage = buf = memory.Memory(shape=8, depth=2 * BUFFER_DEPTH, init=[])
        w, r = buf.write_port(), buf.read_port()
        abits = (BUFFER_DEPTH - 1).bit_length()
        port = wiring.Signature({"addr": Out(abits), "data": Out(8), "en": Out(1)})
        rx_w, tx_w = port.create(path=("rx_w",)), port.create(path=("tx_w",))
        rx_r, tx_r = port.create(path=("rx_r",)), port.create(path=("tx_r",))
        self._tx_reading = Signal()
        m.d.comb += [
            w.en.eq(rx_w.en | tx_w.en),
            w.addr.eq(Mux(tx_w.en, Cat(tx_w.addr, 1), Cat(rx_w.addr, 0))),
            w.data.eq(Mux(tx_w.en, tx_w.data, rx_w.data)),
            r.addr.eq(Mux(self._tx_reading, Cat(tx_r.addr, 1), Cat(rx_r.addr, 0))),
            rx_r.data.eq(r.data), tx_r.data.eq(r.data),
        ]
        return rx_w, rx_r, tx_w, tx_r

    def _lane_bytes(self, m, rf_fault, fault_sent, rf_full):
        """``record_lanes``: a frame's bytes from the record FIFO's lanes (see ``rec_lanes``).
        The position is kept as the header byte (one-hot), the record lane (one-hot, 0 in the
        header and in FAULT frames: ``rec_lanes`` itself), the fault status' half-word and the
        byte of the lane. A lane's data comes the cycle after it is selected: the byte after
        header byte 2 or after the high byte of a lane waits a cycle (``wait``). Returns the
        byte, whether it is the last, a frame start's statements, what a byte taken does, and
        when a byte may be picked."""
        n = RECORD_BYTES // 2
        hdr = Signal(3, init=1)
        lane, flane, half, wait = Signal(n), Signal(2), Signal(), Signal()
        m.d.comb += self.rec_lanes.eq(lane)
        payload = self.records.payload.as_value()
        terms = [payload[16 * l:16 * l + 16] for l in range(n)]
        terms += [Mux(flane[l], fault_sent[16 * l:16 * l + 16], 0) for l in range(2)]
        while len(terms) > 1:                       # a balanced OR tree
            terms = [terms[i] | terms[i + 1] if i + 1 < len(terms) else terms[i]
                     for i in range(0, len(terms), 2)]
        picked = (Mux(half, terms[0][8:], terms[0][:8]) | Mux(hdr[0], PROTOCOL_VERSION, 0)
                  | Mux(hdr[1], Mux(rf_fault, FrameType.FAULT, FrameType.RECORD), 0))
        last = half & Mux(rf_fault, flane[1], lane[-1])
        body = ~hdr.any()
        m.d.sync += wait.eq(0)

        def take():
            m.d.sync += [hdr.eq(hdr << 1), wait.eq(hdr[2] | (body & half))]
            with m.If(hdr[2]):
                m.d.sync += [lane.eq(~rf_fault), flane.eq(rf_fault)]
            with m.Elif(body):
                m.d.sync += half.eq(~half)
                with m.If(half):
                    m.d.sync += [lane.eq(lane << 1), flane.eq(flane << 1)]

        at_start = [hdr.eq(1), lane.eq(0), flane.eq(0), half.eq(0)]
        return picked, last, at_start, take, ~rf_full & ~wait
