"""The framed protocol between host and board, defined once for gateware, host and twin.

A frame on the wire is its content, byte-stuffed, between FLAG bytes (HDLC-like):

* ``FLAG`` (0x7E) ends a frame (and may start one); consecutive flags are idle fill;
* inside a frame ``FLAG`` and ``ESC`` (0x7D) are sent as ``ESC, byte ^ 0x20``.

The content is ``version, type, tag, body..., crc_hi, crc_lo``: the CRC is CRC-16/CCITT-FALSE
(poly 0x1021, init 0xFFFF) of everything before it, sent most significant byte first, so that the
CRC of a whole good content is 0. The host chooses ``tag``; a response carries the tag of its
command. Unsolicited frames (records, faults) carry tag 0. See ``docs/protocol.md``.

Resends (version 2): the board remembers the tag of the last command it executed (0 at reset,
which no command uses; one answered with an ERROR is not executed). A WRITE with that same tag
is a resend of a command whose response was lost: it is acknowledged as usual but its register
writes (command strobes included) are not done again (counted in ``LINK_RESENDS``); READ and
STREAM are executed again (harmless). This is safe because the host never sends two different
requests with the same tag in a row (it resends a request with its tag, and a new request takes
the next tag, 1..255), and the first request of each host session is a READ (identification), so
a new session cannot be taken for a resend of the previous session's last write.
"""

import enum
import struct

__all__ = ["PROTOCOL_VERSION", "FLAG", "ESC", "ESC_XOR", "MAX_BURST", "MAX_CONTENT", "MIN_CONTENT",
           "FrameType", "ErrorCode", "crc16", "stuff", "Deframer", "encode_frame", "decode_content",
           "Frame", "ProtocolError", "read_command", "write_command", "stream_command",
           "SIM_BUSY", "SIM_BUSY_LINE", "CRC_ALGORITHM"]

#: Version of this protocol; in every frame and in the PROTOCOL_VERSION register.
#: 2: a WRITE with the tag of the board's last command is acknowledged, not executed again.
PROTOCOL_VERSION = 2
FLAG = 0x7E
ESC = 0x7D
ESC_XOR = 0x20
#: Most 32-bit words one READ or WRITE may carry.
MAX_BURST = 32
#: Longest frame content (a WRITE of MAX_BURST words), bytes.
MAX_CONTENT = 3 + 3 + 4 * MAX_BURST + 2
#: Shortest frame content (header and CRC, no body), bytes.
MIN_CONTENT = 5
#: What ``nf-host sim-board`` sends a connection it will not serve (one client at a time) before
#: closing it: ASCII without FLAG (0x7E) or ESC (0x7D), so no frame and no part of one.
SIM_BUSY = b"NF-SIM-BOARD BUSY"
SIM_BUSY_LINE = SIM_BUSY + b": serving another client\r\n"


class FrameType(enum.IntEnum):
    """Frame types. Commands (host to board) are below 0x80; responses are command | 0x80;
    unsolicited frames are 0xC0 and up."""
    READ = 0x01            #: body: addr u16, count u8 (1..MAX_BURST)
    WRITE = 0x02           #: body: addr u16, count u8, count x u32
    STREAM = 0x03          #: body: u8, bit 0 = send records as they are latched
    READ_DATA = 0x81       #: body: addr u16, count u8, count x u32
    WRITE_ACK = 0x82       #: body: addr u16, count u8
    STREAM_ACK = 0x83      #: body: u8, the stream setting now in force
    RECORD = 0xC0          #: body: one record (contract.record, RECORD_BYTES bytes)
    FAULT = 0xC1           #: body: u32 fault summary (FAULT_STATUS register)
    ERROR = 0xFF           #: body: u8 ErrorCode, u8 type of the offending command


class ErrorCode(enum.IntEnum):
    UNKNOWN_COMMAND = 1    #: the type is not a command
    BAD_LENGTH = 2         #: the body length does not fit the command
    BAD_ADDRESS = 3        #: an address of the burst is not a register
    BAD_VERSION = 4        #: the frame's version is not PROTOCOL_VERSION
    BAD_COUNT = 5          #: count is 0 or more than MAX_BURST


class ProtocolError(Exception):
    """A byte sequence that is not a valid frame content."""


#: The frame CRC, CRC-16/CCITT-FALSE, in the keywords of ``amaranth.lib.crc.Algorithm`` (the
#: gateware builds its CRC from them; :func:`crc16` is the same algorithm in software).
CRC_ALGORITHM = {"crc_width": 16, "polynomial": 0x1021, "initial_crc": 0xFFFF,
                 "reflect_input": False, "reflect_output": False, "xor_output": 0x0000}


def crc16(data, crc=CRC_ALGORITHM["initial_crc"]):
    """CRC-16/CCITT-FALSE of ``data`` (:data:`CRC_ALGORITHM`: poly 0x1021, no reflection, no
    final XOR), continuing from ``crc``."""
    poly = CRC_ALGORITHM["polynomial"]
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ poly) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def stuff(content):
    """Wire bytes of one frame content: stuffed, between flags."""
    out = bytearray([FLAG])
    for byte in content:
        if byte in (FLAG, ESC):
            out += bytes([ESC, byte ^ ESC_XOR])
        else:
            out.append(byte)
    out.append(FLAG)
    return bytes(out)


def encode_frame(ftype, tag, body=b"", *, version=PROTOCOL_VERSION):
    """Wire bytes of a frame of ``ftype`` with ``tag`` and ``body``."""
    content = bytes([version & 0xFF, int(ftype) & 0xFF, tag & 0xFF]) + bytes(body)
    crc = crc16(content)
    return stuff(content + bytes([crc >> 8, crc & 0xFF]))


class Frame:
    """A decoded frame: ``version``, ``type`` (FrameType or int), ``tag``, ``body`` bytes."""
    __slots__ = ("version", "type", "tag", "body")

    def __init__(self, version, ftype, tag, body):
        self.version, self.tag, self.body = version, tag, bytes(body)
        try:
            self.type = FrameType(ftype)
        except ValueError:
            self.type = ftype

    def __repr__(self):
        name = self.type.name if isinstance(self.type, FrameType) else f"0x{self.type:02x}"
        return f"Frame({name}, tag={self.tag}, body={self.body.hex()})"

    def __eq__(self, other):
        return (isinstance(other, Frame) and (self.version, self.type, self.tag, self.body)
                == (other.version, other.type, other.tag, other.body))


def decode_content(content):
    """The :class:`Frame` of one unstuffed content; :class:`ProtocolError` if it is not one."""
    if len(content) < MIN_CONTENT:
        raise ProtocolError(f"frame of {len(content)} bytes is shorter than {MIN_CONTENT}")
    if len(content) > MAX_CONTENT:
        raise ProtocolError(f"frame of {len(content)} bytes is longer than {MAX_CONTENT}")
    if crc16(content) != 0:
        raise ProtocolError("bad CRC")
    return Frame(content[0], content[1], content[2], content[3:-2])


class Deframer:
    """Incremental decoder of the byte stream: ``feed(data)`` returns the good frames found and
    counts what it dropped (``crc_errors``, ``framing_errors`` for runts, oversize frames and
    bad escapes). Garbage between frames is skipped; the next flag resynchronises."""

    def __init__(self, max_content=MAX_CONTENT):
        self.max_content = max_content
        self.buf = bytearray()
        self.escaped = False
        self.overflow = False
        self.bad_escape = False
        self.crc_errors = 0
        self.framing_errors = 0
        self.frames_ok = 0

    def feed(self, data):
        frames = []
        for byte in data:
            if byte == FLAG:
                frame = self._end()
                if frame is not None:
                    frames.append(frame)
                continue
            if self.escaped:
                self.escaped = False
                if byte ^ ESC_XOR not in (FLAG, ESC):
                    self.bad_escape = True
                byte ^= ESC_XOR
            elif byte == ESC:
                self.escaped = True
                continue
            if len(self.buf) >= self.max_content:
                self.overflow = True
            else:
                self.buf.append(byte)
        return frames

    def _end(self):
        buf, overflow, bad_escape = bytes(self.buf), self.overflow, self.bad_escape or self.escaped
        self.buf.clear()
        self.escaped = self.overflow = self.bad_escape = False
        if not buf and not overflow and not bad_escape:
            return None              # idle flags (an escape then a flag is an aborted frame)
        if overflow or bad_escape or len(buf) < MIN_CONTENT:
            self.framing_errors += 1
            return None
        if crc16(buf) != 0:
            self.crc_errors += 1
            return None
        self.frames_ok += 1
        return Frame(buf[0], buf[1], buf[2], buf[3:-2])


def read_command(tag, addr, count=1):
    """Wire bytes of a READ of ``count`` registers from word address ``addr``."""
    return encode_frame(FrameType.READ, tag, struct.pack("<HB", addr, count))


def write_command(tag, addr, words):
    """Wire bytes of a WRITE of the 32-bit ``words`` from word address ``addr``."""
    words = list(words)
    return encode_frame(FrameType.WRITE, tag, struct.pack(f"<HB{len(words)}I", addr, len(words),
                                                          *[w & 0xFFFF_FFFF for w in words]))


def stream_command(tag, enable):
    """Wire bytes of a STREAM command switching the record stream on or off."""
    return encode_frame(FrameType.STREAM, tag, bytes([1 if enable else 0]))
