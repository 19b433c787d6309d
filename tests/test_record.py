"""The record layout's codecs (contract.record) against Amaranth's own packing of the gateware's
layout (hdl.record) and against each other."""

import numpy as np
import pytest

from hdl.record import RECORD_LAYOUT
from contract.record import (RECORD_BYTES, RECORD_DTYPE, FLAG_FIELDS, RECORD_FIELDS, record_to_int,
                             record_from_int, encode_record, decode_record, decode_records)


def random_fields(rng):
    out = {}
    for name in RECORD_DTYPE.names:
        dt = RECORD_DTYPE[name]
        width = {f.name: f.width for f in FLAG_FIELDS + RECORD_FIELDS if f.name != "flags"}[name]
        raw = int(rng.integers(0, 1 << min(width, 63))) | (int(rng.integers(0, 2)) << (width - 1))
        if dt.kind == "i" and raw >> (width - 1):
            raw -= 1 << width
        out[name] = raw
    return out


def amaranth_pack(fields):
    """The same record packed by Amaranth's data.Const (the gateware's view of the layout)."""
    flags = {f.name: fields[f.name] for f in FLAG_FIELDS}
    top = {f.name: fields[f.name] for f in RECORD_FIELDS if f.name != "flags"}
    const = RECORD_LAYOUT.const({**top, "flags": flags})
    return const.as_value().value


def test_size():
    assert RECORD_LAYOUT.size == 384 and RECORD_BYTES == 48


def test_pack_matches_amaranth():
    rng = np.random.default_rng(1)
    for _ in range(200):
        fields = random_fields(rng)
        assert record_to_int(fields) == amaranth_pack(fields) & ((1 << 384) - 1)
        assert record_from_int(record_to_int(fields)) == fields


def test_numpy_decoder_matches_scalar_decoder():
    rng = np.random.default_rng(2)
    recs = [random_fields(rng) for _ in range(300)]
    buf = b"".join(encode_record(r) for r in recs)
    arr = decode_records(buf)
    assert arr.dtype == RECORD_DTYPE and len(arr) == 300
    for row, rec in zip(arr, recs):
        assert {k: int(row[k]) for k in RECORD_DTYPE.names} == rec
        assert decode_record(encode_record(rec)) == rec


def test_bad_lengths_are_errors():
    with pytest.raises(ValueError):
        decode_records(bytes(RECORD_BYTES + 1))
    with pytest.raises(ValueError):
        decode_record(bytes(RECORD_BYTES - 1))
    with pytest.raises(KeyError):
        record_to_int({"no_such_field": 1})
