"""The host side of the framed protocol (:mod:`contract.protocol`, ``docs/protocol.md``).

One command at a time: each request gets a tag (1..255, 0 is for unsolicited frames), and the
response with that tag ends the wait; a late response to an earlier request is counted
(``stale``) and dropped. Every request, command strobes included, is resent with the same tag up
to ``retries`` times: after a timeout (``timeouts``), or at once when a spoilt frame (bad CRC or
badly framed: perhaps the response) arrived while waiting (``corrupt_replies``); the board
acknowledges a resent WRITE without doing it again (protocol version 2, ``docs/protocol.md``).
A response to any attempt ends the wait. Resends are counted in ``retries``, resends of a write
to COMMAND also in ``command_resends``. Two different requests never share a tag in a row (the
next request takes the next tag), so the board cannot take a new command for a resend.

RECORD frames are decoded in batches into :data:`contract.record.RECORD_DTYPE` arrays and FAULT
frames queued, apart from the responses. Garbage and corrupt frames are skipped (the deframer
resynchronises at the next flag) and counted. A RECORD whose sequence number is not after the
last one received, by less than :data:`REORDER_WINDOW`, is a duplicate or arrived out of order:
it is dropped and counted (``duplicate``, ``out_of_order``); the records it displaced show as a
sequence gap. A step back by more is passed on (a board that restarted its sequence;
:class:`host.board.Board` notices).

Timeouts: on a real transport ``timeout`` seconds of wall time; on a simulated one (the board
model runs inside ``read()``, so wall time says nothing) ``sim_reads`` reads in a row that bring
nothing, or ``16 * sim_reads`` reads without the response (a board streaming records).

The trace hook, ``trace(direction, frame)``, sees every good frame (direction ``"tx"`` or
``"rx"``) and every dropped one (``"bad"``, with a reason string instead of a frame): use
:func:`logging_trace` for ``-vv``.
"""

import collections
import struct
import time

import numpy as np

from contract.protocol import (PROTOCOL_VERSION, MAX_BURST, FrameType, ErrorCode, Deframer, Frame,
                               encode_frame)
from contract.record import RECORD_BYTES, RECORD_DTYPE, decode_records
from contract.registers import REGISTERS

from . import interrupt
from .errors import LinkTimeout, ProtocolMismatch, CommandRejected

__all__ = ["Link", "logging_trace", "READ_CHUNK", "REORDER_WINDOW"]

#: Bytes asked of the transport per read.
READ_CHUNK = 4096
#: A record this many sequence numbers (or fewer) behind the last one is stale, not a restart.
REORDER_WINDOW = 64
_SEQ_MOD = 1 << 32
_COMMAND = REGISTERS["COMMAND"].address

_RESPONSE = {FrameType.READ: FrameType.READ_DATA, FrameType.WRITE: FrameType.WRITE_ACK,
             FrameType.STREAM: FrameType.STREAM_ACK}


def logging_trace(logger):
    """A trace hook that logs each frame at DEBUG level on ``logger``."""
    def trace(direction, frame):
        if direction == "bad":
            logger.debug("link: dropped %s", frame)
        else:
            logger.debug("link %s %r", direction, frame)
    return trace


class Link:
    """Requests and unsolicited frames over a transport (:mod:`host.transport`)."""

    def __init__(self, transport, *, timeout=0.5, retries=2, sim_reads=4, trace=None):
        self.transport = transport
        self.timeout, self.retries, self.sim_reads = timeout, retries, sim_reads
        self.trace = trace
        self.deframer = Deframer()
        self._tag = 0
        self._record_bytes = bytearray()
        self._records = []                 # decoded arrays not yet taken
        self.faults = collections.deque()  # FAULT_STATUS values of FAULT frames, oldest first
        self.counts = collections.Counter()
        self._pending_tag = None
        self._last_seq = None

    # --- counters ----------------------------------------------------------------------------

    @property
    def counters(self):
        """Link statistics: good frames, dropped frames by reason, timeouts, retries, ..."""
        return {"frames_ok": self.deframer.frames_ok, "crc_errors": self.deframer.crc_errors,
                "framing_errors": self.deframer.framing_errors,
                **{k: self.counts[k] for k in ("bad_version", "bad_record", "stale", "unexpected",
                                               "timeouts", "corrupt_replies", "retries",
                                               "command_resends", "records", "faults",
                                               "duplicate", "out_of_order")}}

    # --- requests ----------------------------------------------------------------------------

    def read(self, addr, count=1):
        """``count`` 32-bit words from word address ``addr`` (one burst, up to MAX_BURST)."""
        if not 1 <= count <= MAX_BURST:
            raise ValueError(f"a burst is 1..{MAX_BURST} words, not {count}")
        frame = self.request(FrameType.READ, struct.pack("<HB", addr, count))
        if len(frame.body) != 3 + 4 * count:
            raise CommandRejected(f"READ_DATA of {len(frame.body)} bytes answers a READ of "
                                  f"{addr:#x}+{count}")
        base, got = struct.unpack_from("<HB", frame.body)
        if (base, got) != (addr, count):
            raise CommandRejected(f"READ_DATA for {base:#x}+{got} answers a READ of {addr:#x}+{count}")
        return list(struct.unpack_from(f"<{count}I", frame.body, 3))

    def write(self, addr, words):
        """Write 32-bit ``words`` from word address ``addr`` (resent with its tag if need be: the
        board does a resent write once)."""
        words = [w & 0xFFFF_FFFF for w in words]
        if not 1 <= len(words) <= MAX_BURST:
            raise ValueError(f"a burst is 1..{MAX_BURST} words, not {len(words)}")
        body = struct.pack(f"<HB{len(words)}I", addr, len(words), *words)
        frame = self.request(FrameType.WRITE, body)
        if frame.body[:3] != body[:3]:
            raise CommandRejected(f"WRITE_ACK {frame.body.hex()} answers a WRITE of {addr:#x}")

    def stream(self, enable):
        """Switch the record stream on or off; returns the setting the board acknowledged."""
        frame = self.request(FrameType.STREAM, bytes([1 if enable else 0]))
        if len(frame.body) != 1:
            raise CommandRejected(f"STREAM_ACK with a {len(frame.body)}-byte body")
        return bool(frame.body[0] & 1)

    def request(self, ftype, body, *, timeout=None):
        """Send a command and return its response :class:`Frame` (READ_DATA, WRITE_ACK or
        STREAM_ACK); ERROR responses raise. Resent with the same tag up to ``retries`` times
        after a timeout (``timeout`` s, default the link's) or a spoilt frame; LinkTimeout
        after the last attempt has timed out."""
        interrupt.check()
        ftype = FrameType(ftype)
        tag = self._next_tag()
        frame = Frame(PROTOCOL_VERSION, ftype, tag, body)
        command = ftype is FrameType.WRITE and _covers_command(body)
        attempts = 1 + self.retries
        spoilt = 0
        self._pending_tag = tag
        try:
            for attempt in range(attempts):
                if attempt:
                    self.counts["retries"] += 1
                    self.counts["command_resends"] += command
                self._send(frame)
                last = attempt == attempts - 1
                got = self._wait(tag, _RESPONSE[ftype], timeout, stop_on_spoilt=not last)
                if isinstance(got, Frame):
                    return got
                if got == "spoilt":
                    spoilt += 1
                    self.counts["corrupt_replies"] += 1
                else:
                    self.counts["timeouts"] += 1
        finally:
            self._pending_tag = None
        what = f" ({spoilt} ended early by a spoilt frame)" if spoilt else ""
        raise LinkTimeout(f"no answer to {ftype.name} (tag {tag}) from {self.transport.url} "
                          f"after {attempts} attempt(s){what}")

    def _next_tag(self):
        """1..255 in turn: never the tag of the request before."""
        self._tag = self._tag % 255 + 1
        return self._tag

    def _send(self, frame):
        if self.trace:
            self.trace("tx", frame)
        self.transport.write(encode_frame(frame.type, frame.tag, frame.body))

    def _wait(self, tag, rtype, timeout, *, stop_on_spoilt):
        """The response with ``tag``; None after the timeout; ``"spoilt"`` (if
        ``stop_on_spoilt``) when a bad-CRC or badly framed frame arrived and no response."""
        timeout = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + timeout
        empty = reads = 0
        while True:
            reads += 1
            spoilt = self.deframer.crc_errors + self.deframer.framing_errors
            for frame in self._receive():
                if frame.type is FrameType.ERROR or frame.type == rtype:
                    if frame.tag != tag:
                        self.counts["stale"] += 1
                        self._bad(f"stale {frame!r} (waiting for tag {tag})")
                        continue
                    if frame.type is FrameType.ERROR:
                        self._error(frame)
                    return frame
                self.counts["unexpected"] += 1
                self._bad(f"unexpected {frame!r}")
            if stop_on_spoilt and self.deframer.crc_errors + self.deframer.framing_errors > spoilt:
                return "spoilt"
            if self._got_bytes:
                empty = 0
            else:
                empty += 1
            if self.transport.simulated:
                # nothing for sim_reads reads, or a board that keeps streaming records
                if empty >= self.sim_reads or reads >= 16 * self.sim_reads:
                    return None
            elif time.monotonic() >= deadline:
                return None

    def _error(self, frame):
        code, what = (frame.body + b"\0\0")[:2]
        try:
            name = ErrorCode(code).name
        except ValueError:
            name = f"code {code}"
        try:
            cmd = FrameType(what).name
        except ValueError:
            cmd = f"type {what:#x}"
        if code == ErrorCode.BAD_VERSION:
            raise ProtocolMismatch(f"the board refuses protocol version {PROTOCOL_VERSION} "
                                   f"(ERROR {name} for {cmd})")
        raise CommandRejected(f"the board rejected {cmd}: {name}")

    # --- receiving ---------------------------------------------------------------------------

    def poll(self):
        """One read of the transport; dispatches records and faults. Returns the responses that
        arrived outside any request (counted as stale). On a simulated board this is where the
        simulation advances (by up to its idle limit)."""
        interrupt.check()
        stray = list(self._receive())
        for frame in stray:
            self.counts["stale"] += 1
            self._bad(f"stale {frame!r}")
        return bool(self._got_bytes)

    def _receive(self):
        """Frames (responses only) from one read; RECORD and FAULT frames are queued."""
        data = self.transport.read(READ_CHUNK)
        self._got_bytes = len(data)
        if not data:
            return []
        before = (self.deframer.crc_errors, self.deframer.framing_errors)
        frames = self.deframer.feed(data)
        if self.trace:
            after = (self.deframer.crc_errors, self.deframer.framing_errors)
            for _ in range(after[0] - before[0]):
                self.trace("bad", "frame with a bad CRC")
            for _ in range(after[1] - before[1]):
                self.trace("bad", "badly framed bytes (runt, oversize or bad escape)")
        out = []
        try:
            for frame in frames:
                if self.trace:
                    self.trace("rx", frame)
                if frame.version != PROTOCOL_VERSION:
                    self.counts["bad_version"] += 1
                    if self._pending_tag is not None and frame.tag == self._pending_tag:
                        raise ProtocolMismatch(f"the board answered in protocol version "
                                               f"{frame.version}, this host speaks "
                                               f"{PROTOCOL_VERSION}")
                    self._bad(f"frame of protocol version {frame.version}: {frame!r}")
                    continue
                if frame.type is FrameType.RECORD:
                    if len(frame.body) != RECORD_BYTES:
                        self.counts["bad_record"] += 1
                        self._bad(f"RECORD of {len(frame.body)} bytes")
                        continue
                    if self._stale_record(frame.body):
                        continue
                    self._record_bytes += frame.body
                    self.counts["records"] += 1
                elif frame.type is FrameType.FAULT:
                    if len(frame.body) != 4:
                        self._bad(f"FAULT of {len(frame.body)} bytes")
                        self.counts["unexpected"] += 1
                        continue
                    self.faults.append(struct.unpack("<I", frame.body)[0])
                    self.counts["faults"] += 1
                elif frame.tag == 0:
                    self.counts["unexpected"] += 1
                    self._bad(f"unexpected {frame!r}")
                else:
                    out.append(frame)
        finally:                # records before a fatal frame are kept even so
            if self._record_bytes:
                self._records.append(decode_records(self._record_bytes))
                self._record_bytes.clear()
        return out

    _got_bytes = 0

    def _stale_record(self, body):
        """True (counted) for a duplicate or an out-of-order record; else takes its ``seq``
        (the record's first 32 bits)."""
        seq = int.from_bytes(body[:4], "little")
        last = self._last_seq
        if last is not None:
            back = (last - seq) % _SEQ_MOD
            if back == 0 or back <= REORDER_WINDOW:
                kind = "duplicate" if back == 0 else "out_of_order"
                self.counts[kind] += 1
                self._bad(f"{kind} RECORD seq {seq} (last {last})")
                return True
        self._last_seq = seq
        return False

    def _bad(self, reason):
        if self.trace:
            self.trace("bad", reason)

    def take_records(self):
        """All records received so far and not yet taken, as one RECORD_DTYPE array."""
        if not self._records:
            return np.zeros(0, dtype=RECORD_DTYPE)
        out = self._records[0] if len(self._records) == 1 else np.concatenate(self._records)
        self._records = []
        return out

    @property
    def pending_records(self):
        """Number of records received and not yet taken."""
        return sum(len(a) for a in self._records)

    def take_faults(self):
        """The FAULT_STATUS values of FAULT frames received and not yet taken, oldest first."""
        out = list(self.faults)
        self.faults.clear()
        return out

    def close(self):
        self.transport.close()


def _covers_command(body):
    """True if the WRITE ``body`` (addr u16, count u8, words) writes the COMMAND register."""
    addr, count = struct.unpack_from("<HB", body)
    return addr <= _COMMAND < addr + count
