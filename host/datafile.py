"""The host's raw-data file: records as they arrive, with their metadata, readable without our code.

Format (``docs/datafile.md``): one line of JSON (the header: format name and version, the record
layout generated from :mod:`contract.record`, configuration, versions, board identification, latitude,
start time, metadata), then chunks. A chunk is a 16-byte head -- 4-byte ASCII tag, payload length
(u32 LE), CRC-32 of the payload (u32 LE), CRC-32 of the head's first 12 bytes (u32 LE) -- followed
by the payload. Tag ``RECS``: a whole number of fixed-size little-endian records. Tag ``EVNT``: one
UTF-8 JSON object with a ``type`` (platform move, dwell boundary, fault, end of run, ...).

:class:`DataWriter` writes each batch as one chunk and flushes it, so a crash leaves a valid file of
every batch received; :func:`read_datafile` reads it back and raises only
:class:`host.errors.DataFileError` on a damaged file, with everything before the damage attached.
"""

import datetime
import json
import math
import os
import platform
import re
import struct
import sys
import time
import zlib
from typing import NamedTuple

import numpy as np

from contract.record import RECORD_LEAVES, RECORD_BYTES
from .errors import DataFileError

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "TAG_RECORDS", "TAG_EVENT", "HEAD_BYTES",
           "MAX_HEADER_BYTES", "DataFile", "DataWriter", "read_datafile", "parse_datafile",
           "record_layout", "layout_dtype", "decode_with_layout", "encode_with_layout"]

FORMAT_NAME = "north-finder-raw"
FORMAT_VERSION = 1
TAG_RECORDS = b"RECS"
TAG_EVENT = b"EVNT"
#: Bytes of a chunk head: tag, payload length, payload CRC-32, head CRC-32.
HEAD_BYTES = 16
#: Longest header line the reader accepts, bytes (newline included).
MAX_HEADER_BYTES = 1 << 20
_HEAD = struct.Struct("<4sIII")
_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


# --- record layout -------------------------------------------------------------------------

def record_layout():
    """The header's description of :mod:`contract.record`'s layout: ``{"bytes", "byteorder",
    "fields"}`` with one field per leaf (flags flattened) in layout order: name, bit offset, width,
    signed, unit, doc. Bit ``k`` of a record is bit ``k % 8`` of byte ``k // 8``."""
    fields = [{"name": f.name, "offset": f.offset, "width": f.width, "signed": f.signed,
               "unit": f.unit, "doc": f.doc} for f in RECORD_LEAVES]
    return {"bytes": RECORD_BYTES, "byteorder": "little", "fields": fields}


def _np_type(width, is_signed):
    nbytes = 1 if width <= 8 else 2 if width <= 16 else 4 if width <= 32 else 8
    return np.dtype(f"<{'i' if is_signed else 'u'}{nbytes}")


def layout_dtype(layout):
    """numpy structured dtype of records decoded with ``layout`` (one field per leaf)."""
    return np.dtype([(f["name"], _np_type(f["width"], f["signed"])) for f in layout["fields"]])


def decode_with_layout(buf, layout):
    """Decode concatenated records (bytes, a whole number of them) with a header's ``layout``."""
    nbytes = layout["bytes"]
    raw = np.frombuffer(bytes(buf), dtype=np.uint8)
    if raw.size % nbytes:
        raise ValueError(f"{raw.size} bytes is not a whole number of {nbytes}-byte records")
    raw = raw.reshape(-1, nbytes)
    out = np.zeros(raw.shape[0], dtype=layout_dtype(layout))
    for f in layout["fields"]:
        offset, width = f["offset"], f["width"]
        first, last, s = offset // 8, (offset + width - 1) // 8, offset % 8
        word = np.zeros(raw.shape[0], dtype=np.uint64)
        for i in range(last - first + 1):
            b = raw[:, first + i].astype(np.uint64)
            shift = 8 * i - s
            word |= (b << np.uint64(shift)) if shift >= 0 else (b >> np.uint64(-shift))
        if width < 64:
            word &= np.uint64((1 << width) - 1)
            if f["signed"]:
                sign = (word >> np.uint64(width - 1)).astype(np.int64)
                value = word.astype(np.int64) - (sign << np.int64(width))
            else:
                value = word
        else:
            value = word.view(np.int64) if f["signed"] else word
        out[f["name"]] = value.astype(out.dtype[f["name"]])
    return out


def encode_with_layout(records, layout):
    """The bytes of a structured array of records (fields named as in ``layout``)."""
    names = set(records.dtype.names or ())
    missing = [f["name"] for f in layout["fields"] if f["name"] not in names]
    if missing:
        raise ValueError(f"records lack fields {missing}")
    nbytes = layout["bytes"]
    out = np.zeros((records.shape[0], nbytes), dtype=np.uint8)
    for f in layout["fields"]:
        offset, width = f["offset"], f["width"]
        col = records[f["name"]]
        word = (col.astype(np.int64).view(np.uint64) if col.dtype.kind == "i"
                else col.astype(np.uint64))
        if width < 64:
            word = word & np.uint64((1 << width) - 1)
        for byte in range(offset // 8, (offset + width - 1) // 8 + 1):
            shift = 8 * byte - offset
            part = (word >> np.uint64(shift)) if shift >= 0 else (word << np.uint64(-shift))
            out[:, byte] |= (part & np.uint64(0xFF)).astype(np.uint8)
    return out.tobytes()


# --- errors --------------------------------------------------------------------------------

def _data_error(message, *, hint=None, partial=None):
    """A :class:`host.errors.DataFileError` carrying what could be recovered."""
    err = DataFileError(message, hint=hint)
    err.partial = partial
    err.records_recovered = 0 if partial is None else len(partial.records)
    return err


def _jsonable(value):
    """``value`` with numpy scalars/arrays, tuples and non-finite floats made JSON-safe."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return _jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (bytes, bytearray)):
        return value.hex()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


def _software_versions():
    from importlib import metadata
    try:
        ours = metadata.version("north-finder")
    except metadata.PackageNotFoundError:
        ours = "unknown"
    from contract.protocol import PROTOCOL_VERSION
    return {"north_finder": ours, "protocol": PROTOCOL_VERSION, "python": platform.python_version(),
            "numpy": np.__version__, "platform": sys.platform}


# --- writing -------------------------------------------------------------------------------

def _chunk(tag, payload):
    head = struct.pack("<4sII", tag, len(payload), zlib.crc32(payload))
    return head + struct.pack("<I", zlib.crc32(head)) + payload


class DataWriter:
    """Writes a raw-data file as the records arrive (context manager).

    ``latitude`` in rad; ``board`` the board's identification (magic, versions, build hash, clock,
    flags); ``config`` the run's configuration; ``metadata`` anything else (JSON-able). The header
    is written, flushed and fsynced at once; every :meth:`write_records` / :meth:`event` is one
    chunk, flushed; :meth:`close` writes an ``end`` event and fsyncs. Leaving the ``with`` block on
    an exception writes ``end`` with reason ``interrupted`` (KeyboardInterrupt) or ``error``.
    Refuses to replace an existing file unless ``overwrite``.
    """

    def __init__(self, path, *, command=None, config=None, preset=None, board=None, latitude=None,
                 metadata=None, overwrite=False):
        self.path = os.fspath(path)
        self.records_written = 0
        self.events_written = 0
        self.closed = False
        self._layout = record_layout()
        now = time.time()
        header = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "framing": ("after this line: chunks of head = tag (4 ASCII bytes), payload length "
                        "(u32 LE), CRC-32 of payload (u32 LE), CRC-32 of the 12 head bytes before "
                        "it (u32 LE), then the payload; tag RECS: records, EVNT: one JSON object"),
            "record": self._layout,
            "created_utc": datetime.datetime.fromtimestamp(now, datetime.timezone.utc).isoformat(),
            "created_unix": now,
            "command": command,
            "preset": preset,
            "latitude": (None if latitude is None else
                         {"rad": float(latitude), "deg": math.degrees(float(latitude))}),
            "board": board,
            "config": config,
            "software": _software_versions(),
            "metadata": metadata,
        }
        line = json.dumps(_jsonable(header), ensure_ascii=True, allow_nan=False).encode() + b"\n"
        try:
            self._file = open(self.path, "wb" if overwrite else "xb")
        except FileExistsError:
            raise _data_error(f"{self.path} exists; a data file is never overwritten",
                              hint="choose another --out file or remove the old one") from None
        except OSError as exc:
            raise _data_error(f"cannot create {self.path}: {exc.strerror}",
                              hint="check the folder exists and is writable") from exc
        self._write(line)
        self._sync()

    def _write(self, data):
        if self.closed:
            raise ValueError("the data file is closed")
        try:
            self._file.write(data)
            self._file.flush()
        except OSError as exc:
            raise _data_error(f"writing {self.path} failed: {exc.strerror}; "
                              f"{self.records_written} records are in the file",
                              hint="check free space on the disk") from exc

    def _sync(self):
        try:
            os.fsync(self._file.fileno())
        except OSError as exc:
            raise _data_error(f"syncing {self.path} failed: {exc.strerror}") from exc

    def write_records(self, records):
        """Append one batch as one chunk and flush: bytes (a whole number of records), a sequence
        of single-record bytes, or a structured array with the record's fields. Returns the number
        of records written."""
        if isinstance(records, np.ndarray):
            payload = encode_with_layout(records, self._layout)
        elif isinstance(records, (bytes, bytearray, memoryview)):
            payload = bytes(records)
        else:
            parts = [bytes(r) for r in records]
            if any(len(p) != RECORD_BYTES for p in parts):
                raise ValueError(f"every record must be {RECORD_BYTES} bytes")
            payload = b"".join(parts)
        if len(payload) % RECORD_BYTES:
            raise ValueError(f"{len(payload)} bytes is not a whole number of {RECORD_BYTES}-byte records")
        if not payload:
            return 0
        self._write(_chunk(TAG_RECORDS, payload))
        n = len(payload) // RECORD_BYTES
        self.records_written += n
        return n

    def event(self, type, **fields):
        """Append an event (``type`` plus JSON-able fields) and flush. Adds ``time_unix`` (host
        clock, s) and ``records_before`` (records written before it)."""
        if not isinstance(type, str) or not type:
            raise ValueError("an event needs a non-empty type")
        body = {"type": type, "time_unix": time.time(), "records_before": self.records_written}
        body.update(_jsonable(fields))
        self._write(_chunk(TAG_EVENT, json.dumps(body, ensure_ascii=True, allow_nan=False).encode()))
        self.events_written += 1

    def flush(self):
        """Flush to the operating system and fsync."""
        self._file.flush()
        self._sync()

    def close(self, *, reason="completed", summary=None):
        """Write the ``end`` event (``reason``, records written, ``summary``), fsync and close.
        A second call does nothing."""
        if self.closed:
            return
        try:
            self.event("end", reason=reason, records=self.records_written, summary=summary)
            self.flush()
        finally:
            self.closed = True
            self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        elif issubclass(exc_type, KeyboardInterrupt):
            self.close(reason="interrupted")
        else:
            self.close(reason="error", summary={"error": f"{exc_type.__name__}: {exc}"})
        return False


# --- reading -------------------------------------------------------------------------------

class DataFile(NamedTuple):
    """A data file read back: the header (dict), the records (structured array of the header's
    layout, :data:`contract.record.RECORD_DTYPE` for this version) and the events (list of dicts)."""
    header: dict
    records: np.ndarray
    events: list

    @property
    def complete(self):
        """True when the writer closed the file (its last event is ``end``)."""
        return bool(self.events) and self.events[-1].get("type") == "end"


def _check_layout(layout):
    """Raises ValueError unless ``layout`` is a usable record layout description."""
    if not isinstance(layout, dict):
        raise ValueError("no record layout")
    nbytes = layout.get("bytes")
    if type(nbytes) is not int or not 1 <= nbytes <= 4096:
        raise ValueError(f"record size {nbytes!r}")
    if layout.get("byteorder") != "little":
        raise ValueError(f"byte order {layout.get('byteorder')!r}")
    fields = layout.get("fields")
    if not isinstance(fields, list) or not fields:
        raise ValueError("no record fields")
    seen = set()
    for f in fields:
        if not isinstance(f, dict):
            raise ValueError("a record field is not an object")
        name, offset, width = f.get("name"), f.get("offset"), f.get("width")
        if not isinstance(name, str) or not _NAME_RE.match(name) or name in seen:
            raise ValueError(f"record field name {name!r}")
        seen.add(name)
        if type(offset) is not int or type(width) is not int or not 1 <= width <= 64 \
                or offset < 0 or offset + width > 8 * nbytes:
            raise ValueError(f"record field {name}: offset {offset!r}, width {width!r}")
        if type(f.get("signed")) is not bool:
            raise ValueError(f"record field {name}: signed {f.get('signed')!r}")


def _parse_header(data, source):
    end = data.find(b"\n", 0, MAX_HEADER_BYTES)
    if not data:
        raise _data_error(f"{source} is empty (not even a header); 0 records recoverable")
    if not data.startswith(b"{"):
        raise _data_error(f"{source} is not a north-finder data file (no JSON header line)",
                          hint="nf-host reads files written by its --out option")
    if end < 0:
        if len(data) < MAX_HEADER_BYTES:
            raise _data_error(f"{source}: the header line is truncated after {len(data)} bytes; "
                              "0 records recoverable")
        raise _data_error(f"{source}: no end of the header line in the first {MAX_HEADER_BYTES} bytes")
    try:
        header = json.loads(data[:end].decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        raise _data_error(f"{source}: the header line is not valid JSON (corrupt); "
                          "0 records recoverable") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
        raise _data_error(f"{source} is not a north-finder data file (format is not {FORMAT_NAME!r})")
    version = header.get("version")
    if type(version) is not int or version < 1:
        raise _data_error(f"{source}: bad format version {version!r} in the header")
    if version > FORMAT_VERSION:
        raise _data_error(f"{source}: format version {version} is newer than this nf-host "
                          f"reads ({FORMAT_VERSION})", hint="update nf-host")
    try:
        _check_layout(header.get("record"))
    except ValueError as exc:
        raise _data_error(f"{source}: bad record layout in the header ({exc}); "
                          "0 records recoverable") from None
    return header, end + 1


def parse_datafile(data, *, source="data", recover=False):
    """:func:`read_datafile` on the file's bytes; ``source`` names it in messages."""
    try:
        return _parse(bytes(data), source)
    except DataFileError as exc:
        if recover and getattr(exc, "partial", None) is not None:
            return exc.partial
        raise


def _parse(data, source):
    header, pos = _parse_header(data, source)
    layout = header["record"]
    nbytes = layout["bytes"]
    chunks, events = [], []

    def fail(what, extra=b""):
        records = decode_with_layout(b"".join(chunks) + extra, layout)
        partial = DataFile(header, records, events)
        return _data_error(f"{source}: {what}; {len(records)} records recoverable", partial=partial,
                           hint="the records before the damage can still be used: add --recover "
                                "(nf-host replay --recover FILE, or nf-host allan --recover FILE "
                                "for a recording)")

    size = len(data)
    while pos < size:
        if size - pos < HEAD_BYTES:
            raise fail(f"truncated inside a chunk head at byte {pos} ({size - pos} of {HEAD_BYTES} bytes)")
        tag, length, crc_payload, crc_head = _HEAD.unpack_from(data, pos)
        if zlib.crc32(data[pos:pos + 12]) != crc_head:
            raise fail(f"corrupt chunk head at byte {pos} (CRC mismatch)")
        if tag not in (TAG_RECORDS, TAG_EVENT):
            raise fail(f"unknown chunk tag {tag!r} at byte {pos}")
        if tag == TAG_RECORDS and length % nbytes:
            raise fail(f"records chunk at byte {pos} of {length} bytes, not whole {nbytes}-byte records")
        body = data[pos + HEAD_BYTES:pos + HEAD_BYTES + length]
        if len(body) < length:
            if tag == TAG_RECORDS:
                whole = len(body) - len(body) % nbytes
                raise fail(f"truncated inside a records chunk at byte {pos}: {len(body)} of "
                           f"{length} bytes present ({whole // nbytes} whole records of it kept, unverified)",
                           body[:whole])
            raise fail(f"truncated inside an event chunk at byte {pos}")
        if zlib.crc32(body) != crc_payload:
            raise fail(f"corrupt {tag.decode()} chunk at byte {pos} (payload CRC mismatch)")
        if tag == TAG_RECORDS:
            chunks.append(body)
        else:
            try:
                event = json.loads(body.decode("utf-8"))
            except (UnicodeDecodeError, ValueError, RecursionError):
                raise fail(f"event chunk at byte {pos} is not valid JSON") from None
            if not isinstance(event, dict) or not isinstance(event.get("type"), str):
                raise fail(f"event chunk at byte {pos} is not an object with a type")
            events.append(event)
        pos += HEAD_BYTES + length
    return DataFile(header, decode_with_layout(b"".join(chunks), layout), events)


def read_datafile(path, *, recover=False):
    """Read a raw-data file: :class:`DataFile` (header, records, events).

    A file cut at a chunk boundary (a crash between batches) reads without error (``complete`` is
    False). A truncated or corrupt file raises :class:`host.errors.DataFileError` saying what is
    wrong, with ``records_recovered`` and ``partial`` (a :class:`DataFile` of everything before the
    damage, including the whole records of a truncated records chunk). With ``recover``, that
    partial result is returned instead when the header is readable (check ``complete``).
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as exc:
        raise _data_error(f"cannot read {path}: {exc.strerror}") from exc
    return parse_datafile(data, source=path, recover=recover)
