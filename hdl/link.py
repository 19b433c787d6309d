"""The board's side of the framed protocol: command executor, record and fault frames, and the
arbiter in front of the framer (see hdl.protocol and docs/protocol.md).

The board executes one command at a time: the executor reads the command from the receive
buffer, performs it on the register bus, writes the response content into the transmit buffer,
and takes no new command until that response has been sent. A good frame that completes while it
is busy is dropped and counted (``busy_drops``); the host sends one command and waits.
"""

from amaranth import Module, Signal, Cat, Const, Mux
from amaranth.lib import wiring, stream, memory, fifo
from amaranth.lib.wiring import In, Out

from .framing import CONTENT_LAYOUT, Deframer, Framer, BUFFER_DEPTH
from .protocol import PROTOCOL_VERSION, FrameType, ErrorCode, MAX_BURST
from .record import RECORD_LAYOUT, RECORD_BYTES
from .registers import REGISTERS
from .regfile import READ_LATENCY

assert READ_LATENCY == 4, "the executor's READ_WAIT states assume a read latency of 4"

__all__ = ["Link"]


class _ShiftSource(wiring.Component):
    """Sends one frame content held in a shift register: ``load`` takes ``value`` (``nbytes``
    bytes, first byte in the low bits) when the source is idle."""

    def __init__(self, nbytes):
        self.nbytes = nbytes
        super().__init__({
            "load": In(1), "value": In(8 * nbytes), "busy": Out(1),
            "content": Out(stream.Signature(CONTENT_LAYOUT)),
        })

    def elaborate(self, platform):
        m = Module()
        shift = Signal(8 * self.nbytes)
        left = Signal(range(self.nbytes + 1))
        m.d.comb += [
            self.busy.eq(left != 0),
            self.content.valid.eq(left != 0),
            self.content.payload.data.eq(shift[:8]),
            self.content.payload.last.eq(left == 1),
        ]
        with m.If(self.content.valid & self.content.ready):
            m.d.sync += [shift.eq(shift >> 8), left.eq(left - 1)]
        with m.Elif(self.load & (left == 0)):
            m.d.sync += [shift.eq(self.value), left.eq(self.nbytes)]
        return m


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
    frames_ok, crc_errors, framing_errors, busy_drops, error_responses : Out(32)
        Wrapping counters.
    """

    def __init__(self, *, regs=REGISTERS, pick_ahead=True):
        #: For fast clocks: pick a record's bytes a cycle ahead into registers (16 flip-flops
        #: and a second byte multiplexer), so that the record's wide byte multiplexer ends in
        #: flip-flops instead of the content FIFO's write data. Same bytes, same cycles.
        self.regs = regs
        self.pick_ahead = pick_ahead
        super().__init__({
            "rx": In(stream.Signature(8)), "tx": Out(stream.Signature(8)),
            "addr": Out(range(regs.size)), "r_en": Out(1), "r_data": In(32),
            "w_en": Out(1), "w_data": Out(32),
            "records": In(stream.Signature(RECORD_LAYOUT)), "stream_enable": In(1),
            "fault_event": In(1), "fault_status": In(32),
            "frames_ok": Out(32), "crc_errors": Out(32), "framing_errors": Out(32),
            "busy_drops": Out(32), "error_responses": Out(32),
        })

    def elaborate(self, platform):
        m = Module()
        regs = self.regs
        stream_addr = regs["STREAM_CTRL"].address

        m.submodules.deframer = deframer = Deframer()
        m.submodules.framer = framer = Framer()
        wiring.connect(m, wiring.flipped(self.rx), deframer.rx)
        # small FIFOs before and after the framer keep the valid/ready paths short
        m.submodules.content_fifo = content_fifo = fifo.SyncFIFOBuffered(width=CONTENT_LAYOUT.size,
                                                                         depth=4)
        m.submodules.wire_fifo = wire_fifo = fifo.SyncFIFOBuffered(width=8, depth=4)
        m.d.comb += [
            framer.content.valid.eq(content_fifo.r_rdy),
            framer.content.payload.eq(content_fifo.r_data),
            content_fifo.r_en.eq(framer.content.ready),
            wire_fifo.w_en.eq(framer.tx.valid), wire_fifo.w_data.eq(framer.tx.payload),
            framer.tx.ready.eq(wire_fifo.w_rdy),
            self.tx.valid.eq(wire_fifo.r_rdy), self.tx.payload.eq(wire_fifo.r_data),
            wire_fifo.r_en.eq(self.tx.ready),
        ]
        m.d.comb += [
            self.frames_ok.eq(deframer.frames_ok), self.crc_errors.eq(deframer.crc_errors),
            self.framing_errors.eq(deframer.framing_errors), self.busy_drops.eq(deframer.busy_drops),
        ]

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
        length = Signal(9)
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
        send_len = Signal(9)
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
        m.d.sync += [self.addr.eq(bus.addr), self.r_en.eq(bus.r_en), self.w_en.eq(bus.w_en),
                     self.w_data.eq(bus.w_data)]

        def emit(value):
            m.d.comb += [tx_w.data.eq(value), tx_w.en.eq(1)]
            m.d.sync += out_len.eq(out_len + 1)

        # the header's checks, registered in CHECK (DECODE then starts from flip-flops)
        version_ok, burst_ok, addr_ok = Signal(), Signal(), Signal()
        len_read, len_write, len_stream = Signal(), Signal(), Signal()
        is_read, is_write, is_stream = Signal(), Signal(), Signal()

        with m.FSM(name="executor"):
            with m.State("IDLE"):
                with m.If(deframer.frame_valid):
                    m.d.sync += [busy.eq(1), length.eq(deframer.frame_len), rd_idx.eq(0), got.eq(0),
                                 out_len.eq(0), k.eq(0), nb.eq(0)]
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
                        m.d.sync += bus_addr.eq(base)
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
                        m.d.sync += [rd_idx.eq(6), bus_addr.eq(base)]
                        m.next = "WRITE_FETCH"
                with m.Elif(is_stream):
                    with m.If(~len_stream):
                        m.d.sync += err_code.eq(ErrorCode.BAD_LENGTH)
                        m.next = "ERROR"
                    with m.Else():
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
                m.d.comb += [bus.addr.eq(bus_addr), bus.w_en.eq(1), bus.w_data.eq(word)]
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
                with m.If(nb == 0):
                    m.d.sync += word.eq(self.r_data)
                    emit(self.r_data[:8])
                with m.Else():
                    emit(word.word_select(nb, 8))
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
                    m.d.sync += self.error_responses.eq(self.error_responses + 1)
                    m.next = "SEND"

            with m.State("SEND"):
                m.d.comb += send_go.eq(1)
                m.d.sync += send_len.eq(out_len)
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
        with m.If(send_go):
            m.d.sync += [started.eq(1), idx.eq(0), fetched.eq(0)]
        byte = Signal(8)
        with m.Elif(started):
            with m.If(fetched == 0):
                m.d.sync += fetched.eq(1)                    # tx_r.data holds byte idx next cycle
            with m.Elif(fetched == 1):
                m.d.sync += [byte.eq(tx_r.data), fetched.eq(2)]
            with m.Else():
                m.d.comb += [resp_src.valid.eq(1), resp_src.payload.data.eq(byte),
                             resp_src.payload.last.eq(idx + 1 == send_len)]
                with m.If(resp_src.ready):
                    m.d.sync += [idx.eq(idx + 1), fetched.eq(0)]
                    with m.If(idx + 1 == send_len):
                        m.d.sync += started.eq(0)

        # ---------------- record and fault frames ----------------
        # records: bytes picked from the FIFO's output, which holds still until popped
        rec_src = stream.Signature(CONTENT_LAYOUT).create()
        rec_idx = Signal(range(3 + RECORD_BYTES))
        last_idx = 2 + RECORD_BYTES
        if self.pick_ahead:
            # the index after rec_idx (wrapping) and whether rec_idx is the last, in registers
            # of their own, so that the byte multiplexers' selects come from flip-flops
            rec_idx1 = Signal(range(3 + RECORD_BYTES), init=1)
            rec_last = Signal()
        else:
            rec_last = rec_idx == last_idx
        rec_bytes = Cat(Const(PROTOCOL_VERSION, 8), Const(FrameType.RECORD, 8), Const(0, 8),
                        self.records.payload.as_value())
        advance = rec_src.valid & rec_src.ready
        # The record is popped in the cycle after its last byte (from a register, so that
        # none of the content FIFO's and the arbiter's logic reaches the record FIFO's); in
        # that cycle no frame starts on it.
        popping = Signal()
        m.d.sync += popping.eq(advance & rec_last)
        m.d.comb += [
            rec_src.valid.eq(self.stream_enable & self.records.valid & ~popping),
            rec_src.payload.last.eq(rec_last),
            self.records.ready.eq(popping),
        ]
        if self.pick_ahead:
            # Both candidates of the next cycle's byte, picked from registers only: the byte of
            # this index and that of the next; the next cycle takes one by whether this one
            # advanced. (The first three bytes are constants, so a record that has just come
            # is read from the FIFO's output only from the cycle after, when it holds still.)
            this_byte, next_byte, advanced = Signal(8), Signal(8), Signal()
            m.d.sync += [this_byte.eq(rec_bytes.word_select(rec_idx, 8)),
                         next_byte.eq(rec_bytes.word_select(rec_idx1, 8)),
                         advanced.eq(advance)]
            m.d.comb += rec_src.payload.data.eq(Mux(advanced, next_byte, this_byte))
        else:
            m.d.comb += rec_src.payload.data.eq(rec_bytes.word_select(rec_idx, 8))
        with m.If(advance):
            m.d.sync += rec_idx.eq(Mux(rec_last, 0, rec_idx + 1))
            if self.pick_ahead:
                m.d.sync += [rec_idx1.eq(Mux(rec_idx1 == last_idx, 0, rec_idx1 + 1)),
                             rec_last.eq(rec_idx1 == last_idx)]
        m.submodules.fault_src = fault_src = _ShiftSource(3 + 4)
        fault_pending = Signal()
        fault_value = Signal(32)
        with m.If(self.fault_event):
            m.d.sync += [fault_pending.eq(1), fault_value.eq(self.fault_status)]
        with m.Elif(fault_pending & ~fault_src.busy):
            m.d.sync += fault_pending.eq(0)
        m.d.comb += [
            fault_src.value.eq(Cat(Const(PROTOCOL_VERSION, 8), Const(FrameType.FAULT, 8), Const(0, 8),
                                   fault_value)),
            fault_src.load.eq(fault_pending),
        ]

        # ---------------- arbiter: one whole frame at a time ----------------
        sources = [resp_src, fault_src.content, rec_src]
        owner = Signal(range(len(sources) + 1), init=len(sources))   # len(sources): nobody
        with m.If(owner == len(sources)):
            for i, src in reversed(list(enumerate(sources))):
                with m.If(src.valid):
                    m.d.sync += owner.eq(i)
        for i, src in enumerate(sources):
            with m.If(owner == i):
                m.d.comb += [content_fifo.w_en.eq(src.valid),
                             content_fifo.w_data.eq(src.payload.as_value()),
                             src.ready.eq(content_fifo.w_rdy)]
                with m.If(src.valid & content_fifo.w_rdy & src.payload.last):
                    m.d.sync += owner.eq(len(sources))
        return m
