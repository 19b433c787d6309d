"""The revolution record: one per crossing of the bias-table mark.

This module is the single definition of the record. The gateware latches into
:data:`RECORD_LAYOUT`; the host and the twin encode and decode with the functions below, which are
derived from the same layout. On the wire a record is :data:`RECORD_BYTES` bytes, the layout's
bits in little-endian order (bit 0 of the layout is bit 0 of byte 0).
"""

from dataclasses import dataclass

import numpy as np
from amaranth import unsigned, signed
from amaranth.lib import data

from .params import TIMEBASE_WIDTH, COUNT_WIDTH, SEQ_WIDTH, LOST_COUNT_WIDTH

__all__ = ["FLAGS_LAYOUT", "RECORD_LAYOUT", "RECORD_BYTES", "RECORD_FIELDS", "FLAG_FIELDS",
           "RECORD_DTYPE", "encode_record", "decode_record", "decode_records", "record_to_int",
           "record_from_int"]


@dataclass(frozen=True)
class FieldDoc:
    name: str
    shape: object
    unit: str
    doc: str


FLAG_FIELDS = (
    FieldDoc("dir", unsigned(1), "", "direction of the mark crossing: 1 = bias count increasing"),
    FieldDoc("first", unsigned(1), "", "first mark since the index was seen: bias_delta is 0, not a measurement"),
    FieldDoc("lost", unsigned(1), "", "one or more records were lost (FIFO full) since the previous record"),
    FieldDoc("rlg_err", unsigned(1), "", "illegal RLG transition since the previous record"),
    FieldDoc("bias_err", unsigned(1), "", "illegal bias-encoder transition since the previous record"),
    FieldDoc("plat_err", unsigned(1), "", "illegal platform-encoder transition since the previous record"),
    FieldDoc("rlg_stale", unsigned(1), "", "no RLG reference edge since the previous mark (t_ref1 is old)"),
    FieldDoc("plat_moving", unsigned(1), "", "platform motion in progress at the mark"),
    FieldDoc("plat_homed", unsigned(1), "", "platform index seen: plat_pos is relative to it"),
    FieldDoc("ref_dir0", unsigned(1), "", "direction of the RLG reference edge at t_ref0: 1 = counting up"),
    FieldDoc("ref_dir1", unsigned(1), "", "direction of the RLG reference edge at t_ref1: 1 = counting up"),
    FieldDoc("seq_state", unsigned(3), "", "bias sequencer state at the mark"),
    FieldDoc("reserved", unsigned(10), "", "zero"),
    FieldDoc("lost_count", unsigned(LOST_COUNT_WIDTH), "records",
             "records lost since the previous record, saturating"),
)

RECORD_FIELDS = (
    FieldDoc("seq", unsigned(SEQ_WIDTH), "", "sequence number of the mark, wrapping; lost records leave gaps"),
    FieldDoc("flags", None, "", "see FLAG_FIELDS"),
    FieldDoc("t_mark", unsigned(TIMEBASE_WIDTH), "ticks", "time the mark crossing reached the bias-encoder pins"),
    FieldDoc("t_ref0", unsigned(TIMEBASE_WIDTH), "ticks", "time of the RLG reference edge before t_ref1"),
    FieldDoc("t_ref1", unsigned(TIMEBASE_WIDTH), "ticks", "time of the last RLG reference edge before the mark"),
    FieldDoc("rlg_mark", signed(COUNT_WIDTH), "counts", "RLG count at the mark"),
    FieldDoc("rlg_ref", signed(COUNT_WIDTH), "counts", "RLG count at the reference edge at t_ref1"),
    FieldDoc("bias_delta", signed(COUNT_WIDTH), "counts",
             "bias-encoder counts since the previous mark: +/-counts per revolution or 0"),
    FieldDoc("plat_pos", signed(COUNT_WIDTH), "counts", "platform encoder position at the mark"),
)

FLAGS_LAYOUT = data.StructLayout({f.name: f.shape for f in FLAG_FIELDS})
RECORD_LAYOUT = data.StructLayout({f.name: (FLAGS_LAYOUT if f.name == "flags" else f.shape)
                                   for f in RECORD_FIELDS})
assert RECORD_LAYOUT.size % 8 == 0
RECORD_BYTES = RECORD_LAYOUT.size // 8


def _leaves():
    """(name, offset, width, signed) of every leaf field, flags flattened."""
    out = []
    for name, field in RECORD_LAYOUT:
        if name == "flags":
            for fname, ffield in FLAGS_LAYOUT:
                shape = ffield.shape
                out.append((fname, field.offset + ffield.offset, shape.width, shape.signed))
        else:
            shape = field.shape
            out.append((name, field.offset, shape.width, shape.signed))
    return tuple(out)


_LEAVES = _leaves()
_LEAF_NAMES = tuple(name for name, *_ in _LEAVES)


def _np_type(width, is_signed):
    bits = 8 if width <= 8 else 16 if width <= 16 else 32 if width <= 32 else 64
    return np.dtype(f"{'i' if is_signed else 'u'}{bits // 8}")


#: numpy dtype of decoded records: one field per leaf (flags flattened), in layout order.
RECORD_DTYPE = np.dtype([(name, _np_type(width, sgn)) for name, _, width, sgn in _LEAVES])


def record_to_int(fields):
    """Pack a mapping of leaf field names to integers into the layout's integer value."""
    unknown = set(fields) - set(_LEAF_NAMES)
    if unknown:
        raise KeyError(f"unknown record fields: {sorted(unknown)}")
    value = 0
    for name, offset, width, _ in _LEAVES:
        value |= (int(fields.get(name, 0)) & ((1 << width) - 1)) << offset
    return value


def record_from_int(value):
    """Unpack the layout's integer value into a dict of leaf field names to Python ints."""
    out = {}
    for name, offset, width, sgn in _LEAVES:
        v = (value >> offset) & ((1 << width) - 1)
        if sgn and v >> (width - 1):
            v -= 1 << width
        out[name] = v
    return out


def encode_record(fields):
    """The wire bytes of one record given as a mapping of leaf field names to integers."""
    return record_to_int(fields).to_bytes(RECORD_BYTES, "little")


def decode_record(buf):
    """Decode one record's wire bytes into a dict of leaf field names to Python ints."""
    if len(buf) != RECORD_BYTES:
        raise ValueError(f"a record is {RECORD_BYTES} bytes, not {len(buf)}")
    return record_from_int(int.from_bytes(buf, "little"))


def decode_records(buf):
    """Decode a whole number of concatenated records into a numpy array of :data:`RECORD_DTYPE`."""
    raw = np.frombuffer(bytes(buf), dtype=np.uint8)
    if raw.size % RECORD_BYTES:
        raise ValueError(f"{raw.size} bytes is not a whole number of {RECORD_BYTES}-byte records")
    raw = raw.reshape(-1, RECORD_BYTES)
    out = np.zeros(raw.shape[0], dtype=RECORD_DTYPE)
    for name, offset, width, sgn in _LEAVES:
        first, last = offset // 8, (offset + width - 1) // 8
        word = np.zeros(raw.shape[0], dtype=np.uint64)
        for i, byte in enumerate(range(first, last + 1)):
            word |= raw[:, byte].astype(np.uint64) << np.uint64(8 * i)
        shift = np.uint64(offset - 8 * first)
        if width < 64:
            word = (word >> shift) & np.uint64((1 << width) - 1)
        if sgn:
            if width < 64:
                word = word.astype(np.int64) - ((word >> np.uint64(width - 1)).astype(np.int64) << width)
            else:
                word = word.view(np.int64)
        out[name] = word.astype(out.dtype[name])
    return out
