"""Model of the board's protocol engine (:class:`hdl.link.Link`): the same frames in give the
same response bytes out and the same counters. Commands are executed at once (the model has no
notion of the gateware's busy time).

Resends: the tag of the last command executed (not answered with an ERROR) is kept
(``last_tag``, 0 at reset); a WRITE with that tag is acknowledged without its register writes and
counted (``resends``)."""

import struct

from contract.protocol import (PROTOCOL_VERSION, MAX_BURST, FrameType, ErrorCode, Deframer,
                               encode_frame)
from contract.record import encode_record
from contract.registers import REGISTERS

__all__ = ["LinkModel"]


class LinkModel:
    """Executes commands on a :class:`sim.regfile_model.RegisterFileModel`."""

    def __init__(self, regfile, *, regs=REGISTERS):
        self.regfile = regfile
        self.regs = regs
        self.deframer = Deframer()
        self.error_responses = 0
        self.resends = 0
        self.last_tag = 0

    # counters with the gateware's names
    @property
    def frames_ok(self):
        return self.deframer.frames_ok

    @property
    def crc_errors(self):
        return self.deframer.crc_errors

    @property
    def framing_errors(self):
        return self.deframer.framing_errors

    def feed(self, data):
        """Response wire bytes for the received bytes ``data``."""
        out = b""
        for frame in self.deframer.feed(data):
            out += self.execute(frame)
        return out

    def execute(self, frame):
        length = len(frame.body) + 5
        body = frame.body
        ftype = int(frame.type)
        resend = frame.tag == self.last_tag

        def error(code):
            self.error_responses += 1
            return encode_frame(FrameType.ERROR, frame.tag, bytes([code, ftype]))

        if frame.version != PROTOCOL_VERSION:
            return error(ErrorCode.BAD_VERSION)
        if ftype in (FrameType.READ, FrameType.WRITE):
            if length < 8:      # (the gateware's count would come from the CRC or stale bytes)
                return error(ErrorCode.BAD_LENGTH)
            base, count = struct.unpack_from("<HB", body)
            expected = 8 if ftype == FrameType.READ else 8 + 4 * count
            if length != expected:
                return error(ErrorCode.BAD_LENGTH)
            if not 1 <= count <= MAX_BURST:
                return error(ErrorCode.BAD_COUNT)
            if base + count > self.regs.size:
                return error(ErrorCode.BAD_ADDRESS)
            head = struct.pack("<HB", base, count)
            self.last_tag = frame.tag
            if ftype == FrameType.READ:
                words = [self.regfile.read_word(base + k) for k in range(count)]
                return encode_frame(FrameType.READ_DATA, frame.tag,
                                    head + struct.pack(f"<{count}I", *words))
            if resend:
                self.resends += 1
                return encode_frame(FrameType.WRITE_ACK, frame.tag, head)
            words = struct.unpack_from(f"<{count}I", body, 3)
            for k, word in enumerate(words):
                self.regfile.write_word(base + k, word)
            return encode_frame(FrameType.WRITE_ACK, frame.tag, head)
        if ftype == FrameType.STREAM:
            if length != 6:
                return error(ErrorCode.BAD_LENGTH)
            self.last_tag = frame.tag
            self.regfile.write_word(self.regs["STREAM_CTRL"].address, body[0] & 1)
            return encode_frame(FrameType.STREAM_ACK, frame.tag, bytes([body[0] & 1]))
        return error(ErrorCode.UNKNOWN_COMMAND)

    @staticmethod
    def record_frame(fields):
        """Wire bytes of the RECORD frame the board sends for a record (dict of leaf fields)."""
        return encode_frame(FrameType.RECORD, 0, encode_record(fields))

    @staticmethod
    def fault_frame(status):
        """Wire bytes of the FAULT frame for a FAULT_STATUS value."""
        return encode_frame(FrameType.FAULT, 0, struct.pack("<I", status & 0xFFFF_FFFF))
