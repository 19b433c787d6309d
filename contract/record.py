"""The revolution record: one per crossing of the bias-table mark.

This module is the single definition of the record: its fields as plain data (name, width,
signedness, unit, doc) and the codecs the host and the twin use. The gateware latches into
``hdl.record.RECORD_LAYOUT``, an Amaranth layout built from these fields. On the wire a record is
:data:`RECORD_BYTES` bytes, the layout's bits in little-endian order (bit 0 of the layout is bit
0 of byte 0); fields follow each other in the order below from bit 0, ``flags`` a struct of
:data:`FLAG_FIELDS` in their order.
"""

from dataclasses import dataclass

import numpy as np

from .params import TIMEBASE_WIDTH, COUNT_WIDTH, SEQ_WIDTH, LOST_COUNT_WIDTH

__all__ = ["FieldDoc", "Leaf", "RECORD_BYTES", "RECORD_FIELDS", "FLAG_FIELDS", "FLAGS_WIDTH",
           "RECORD_LEAVES", "RECORD_DTYPE", "encode_record", "decode_record", "decode_records",
           "record_to_int", "record_from_int"]


@dataclass(frozen=True)
class FieldDoc:
    """One field of the record (or of its flags): ``width`` bits, two's complement if
    ``signed``."""
    name: str
    width: int
    signed: bool
    unit: str
    doc: str


@dataclass(frozen=True)
class Leaf:
    """A field with flags flattened: its bit ``offset`` in the record."""
    name: str
    offset: int
    width: int
    signed: bool
    unit: str
    doc: str


def _u(name, width, unit, doc):
    return FieldDoc(name, width, False, unit, doc)


def _s(name, width, unit, doc):
    return FieldDoc(name, width, True, unit, doc)


FLAG_FIELDS = (
    _u("dir", 1, "", "direction of the mark crossing: 1 = bias count increasing"),
    _u("first", 1, "", "first mark since the index was seen: bias_delta is 0, not a measurement"),
    _u("lost", 1, "", "one or more records were lost (FIFO full) since the previous record"),
    _u("rlg_err", 1, "", "illegal RLG transition since the previous record"),
    _u("bias_err", 1, "", "illegal bias-encoder transition since the previous record"),
    _u("plat_err", 1, "", "illegal platform-encoder transition since the previous record"),
    _u("rlg_stale", 1, "", "no RLG reference edge since the previous mark (t_ref1 is old)"),
    _u("plat_moving", 1, "", "platform motion in progress at the mark"),
    _u("plat_homed", 1, "", "platform index seen: plat_pos is relative to it"),
    _u("ref_dir0", 1, "", "direction of the RLG reference edge at t_ref0: 1 = counting up"),
    _u("ref_dir1", 1, "", "direction of the RLG reference edge at t_ref1: 1 = counting up"),
    _u("seq_state", 3, "", "bias sequencer state at the mark"),
    _u("reserved", 10, "", "zero"),
    _u("lost_count", LOST_COUNT_WIDTH, "records", "records lost since the previous record, saturating"),
)
#: Width of the flags struct, bits.
FLAGS_WIDTH = sum(f.width for f in FLAG_FIELDS)

RECORD_FIELDS = (
    _u("seq", SEQ_WIDTH, "", "sequence number of the mark, wrapping; lost records leave gaps"),
    _u("flags", FLAGS_WIDTH, "", "see FLAG_FIELDS"),
    _u("t_mark", TIMEBASE_WIDTH, "ticks", "time the mark crossing reached the bias-encoder pins"),
    _u("t_ref0", TIMEBASE_WIDTH, "ticks", "time of the RLG reference edge before t_ref1"),
    _u("t_ref1", TIMEBASE_WIDTH, "ticks", "time of the last RLG reference edge before the mark"),
    _s("rlg_mark", COUNT_WIDTH, "counts", "RLG count at the mark"),
    _s("rlg_ref", COUNT_WIDTH, "counts", "RLG count at the reference edge at t_ref1"),
    _s("bias_delta", COUNT_WIDTH, "counts",
       "bias-encoder counts since the previous mark: +/-counts per revolution or 0"),
    _s("plat_pos", COUNT_WIDTH, "counts", "platform encoder position at the mark"),
)


def _leaves():
    """Every leaf field with its offset, flags flattened, in layout order."""
    out, offset = [], 0
    for f in RECORD_FIELDS:
        if f.name == "flags":
            inner = offset
            for g in FLAG_FIELDS:
                out.append(Leaf(g.name, inner, g.width, g.signed, g.unit, g.doc))
                inner += g.width
        else:
            out.append(Leaf(f.name, offset, f.width, f.signed, f.unit, f.doc))
        offset += f.width
    assert offset % 8 == 0
    return tuple(out), offset // 8


#: The leaf fields (flags flattened) with their bit offsets, in layout order; size in bytes.
RECORD_LEAVES, RECORD_BYTES = _leaves()
_LEAF_NAMES = tuple(leaf.name for leaf in RECORD_LEAVES)


def _np_type(width, is_signed):
    bits = 8 if width <= 8 else 16 if width <= 16 else 32 if width <= 32 else 64
    return np.dtype(f"{'i' if is_signed else 'u'}{bits // 8}")


#: numpy dtype of decoded records: one field per leaf (flags flattened), in layout order.
RECORD_DTYPE = np.dtype([(leaf.name, _np_type(leaf.width, leaf.signed)) for leaf in RECORD_LEAVES])


def record_to_int(fields):
    """Pack a mapping of leaf field names to integers into the layout's integer value."""
    unknown = set(fields) - set(_LEAF_NAMES)
    if unknown:
        raise KeyError(f"unknown record fields: {sorted(unknown)}")
    value = 0
    for leaf in RECORD_LEAVES:
        value |= (int(fields.get(leaf.name, 0)) & ((1 << leaf.width) - 1)) << leaf.offset
    return value


def record_from_int(value):
    """Unpack the layout's integer value into a dict of leaf field names to Python ints."""
    out = {}
    for leaf in RECORD_LEAVES:
        width = leaf.width
        v = (value >> leaf.offset) & ((1 << width) - 1)
        if leaf.signed and v >> (width - 1):
            v -= 1 << width
        out[leaf.name] = v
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
    for leaf in RECORD_LEAVES:
        name, offset, width, sgn = leaf.name, leaf.offset, leaf.width, leaf.signed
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
