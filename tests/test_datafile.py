"""The raw-data file: round trip, reading while it is written, truncation at every byte, single-byte
corruption everywhere, a fuzz of the reader, and the numpy-only reader of docs/datafile.md."""

import json
import os
import random
import re
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from contract.record import RECORD_BYTES, RECORD_DTYPE, decode_records, record_from_int
from host.datafile import (DataWriter, FORMAT_NAME, HEAD_BYTES, decode_with_layout, encode_with_layout,
                           layout_dtype, parse_datafile, read_datafile, record_layout)
from host.errors import DataFileError

ROOT = Path(__file__).resolve().parent.parent


def random_records(rng, n):
    return rng.integers(0, 256, n * RECORD_BYTES, dtype=np.uint8).tobytes()


def write_small_file(path, rng):
    """A small closed file; returns (bytes of all records, file size after the header and after
    each chunk, records in the file at each of those sizes)."""
    sizes, counts, data, n = [], [], b"", 0
    with DataWriter(path, command="test", preset="paper", latitude=0.4922,
                    board={"clock_hz": 100_000_000}, config={"N": 48}) as out:
        sizes.append(os.path.getsize(path)); counts.append(0)
        for k in (2, 1, 3):
            batch = random_records(rng, k)
            out.write_records(batch)
            data += batch; n += k
            sizes.append(os.path.getsize(path)); counts.append(n)
            out.event("note", text=f"after {n}")
            sizes.append(os.path.getsize(path)); counts.append(n)
    sizes.append(os.path.getsize(path)); counts.append(n)      # the end event
    return data, sizes, counts


# --- layout --------------------------------------------------------------------------------

def test_layout_is_hdl_record():
    layout = record_layout()
    assert layout["bytes"] == RECORD_BYTES and layout["byteorder"] == "little"
    assert layout_dtype(layout) == RECORD_DTYPE
    covered = np.zeros(8 * RECORD_BYTES, dtype=int)
    for f in layout["fields"]:
        covered[f["offset"]:f["offset"] + f["width"]] += 1
    assert (covered == 1).all()            # the leaves tile the record exactly once


def test_decode_matches_hdl_record():
    rng = np.random.default_rng(1)
    raw = random_records(rng, 300)
    ours = decode_with_layout(raw, record_layout())
    theirs = decode_records(raw)
    assert ours.dtype == theirs.dtype and (ours == theirs).all()
    for i in (0, 1, 299):
        ref = record_from_int(int.from_bytes(raw[i * RECORD_BYTES:(i + 1) * RECORD_BYTES], "little"))
        assert {k: int(ours[i][k]) for k in ours.dtype.names} == ref
    assert encode_with_layout(ours, record_layout()) == raw


def _bits_reference(record_bytes, offset, width, signed):
    value = (int.from_bytes(record_bytes, "little") >> offset) & ((1 << width) - 1)
    return value - (1 << width) if signed and value >> (width - 1) else value


def test_decode_other_layouts():
    """Unaligned fields up to 64 bits (spanning 9 bytes) against Python big integers."""
    layout = {"bytes": 20, "byteorder": "little", "fields": [
        {"name": "a", "offset": 3, "width": 64, "signed": True},
        {"name": "b", "offset": 67, "width": 64, "signed": False},
        {"name": "c", "offset": 131, "width": 13, "signed": True},
        {"name": "d", "offset": 144, "width": 1, "signed": False},
        {"name": "e", "offset": 145, "width": 15, "signed": False}]}
    rng = np.random.default_rng(2)
    raw = rng.integers(0, 256, 20 * 200, dtype=np.uint8).tobytes()
    out = decode_with_layout(raw, layout)
    for i in range(200):
        rec = raw[20 * i:20 * (i + 1)]
        for f in layout["fields"]:
            assert int(out[i][f["name"]]) == _bits_reference(rec, f["offset"], f["width"], f["signed"])
    back = encode_with_layout(out, layout)
    mask = bytearray(20)                    # bits not covered by a field are not kept
    for f in layout["fields"]:
        for k in range(f["offset"], f["offset"] + f["width"]):
            mask[k // 8] |= 1 << (k % 8)
    expected = bytes(b & mask[j % 20] for j, b in enumerate(raw))
    assert back == expected


# --- writing and reading -------------------------------------------------------------------

def test_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    path = tmp_path / "run.nfr"
    a, b, c = random_records(rng, 5), random_records(rng, 1), random_records(rng, 7)
    with DataWriter(path, command="find --sim", preset="paper", latitude=0.5,
                    board={"build_hash": 0x1234}, config={"N": 48, "M": 15},
                    metadata={"operator": "test"}) as out:
        out.event("dwell_start", position=1, platform_angle=np.float64(1.5))
        assert out.write_records(a) == 5
        out.write_records([b])                       # a list of single-record bytes
        out.write_records(decode_records(c))         # a structured array
        out.event("dwell_end", position=1, bad=float("nan"))
        assert out.write_records(b"") == 0
    df = read_datafile(path)
    header, records, events = df
    assert header["format"] == FORMAT_NAME and header["version"] == 1
    assert header["latitude"]["rad"] == 0.5 and header["config"] == {"N": 48, "M": 15}
    assert header["board"] == {"build_hash": 0x1234} and header["metadata"] == {"operator": "test"}
    assert header["record"] == record_layout()
    assert records.dtype == RECORD_DTYPE and (records == decode_records(a + b + c)).all()
    assert [e["type"] for e in events] == ["dwell_start", "dwell_end", "end"]
    assert [e["records_before"] for e in events] == [0, 13, 13]
    assert events[0]["platform_angle"] == 1.5 and events[1]["bad"] is None
    assert events[2]["reason"] == "completed" and events[2]["records"] == 13
    assert df.complete


def test_header_is_one_json_line(tmp_path):
    path = tmp_path / "x.nfr"
    DataWriter(path, latitude=0.1).close()
    data = path.read_bytes()
    line = data[:data.index(b"\n")]
    assert line.startswith(b'{"format": "north-finder-raw"')
    assert json.loads(line)["latitude"]["deg"] == pytest.approx(np.degrees(0.1))


def test_read_while_writing(tmp_path):
    rng = np.random.default_rng(4)
    path = tmp_path / "live.nfr"
    out = DataWriter(path)
    seen = b""
    for k in (3, 1, 4):
        batch = random_records(rng, k)
        out.write_records(batch)
        seen += batch
        df = read_datafile(path)                     # another reader, file still open
        assert (df.records == decode_records(seen)).all() and not df.complete
    out.event("fault", status=4)
    assert read_datafile(path).events[-1]["type"] == "fault"
    out.close()
    out.close()                                      # a second close does nothing
    assert read_datafile(path).complete
    with pytest.raises(ValueError):
        out.write_records(random_records(rng, 1))


def test_interrupt_and_error_close_the_file(tmp_path):
    rng = np.random.default_rng(5)
    with pytest.raises(KeyboardInterrupt):
        with DataWriter(tmp_path / "a.nfr") as out:
            out.write_records(random_records(rng, 2))
            raise KeyboardInterrupt
    df = read_datafile(tmp_path / "a.nfr")
    assert len(df.records) == 2 and df.events[-1]["reason"] == "interrupted"
    with pytest.raises(RuntimeError):
        with DataWriter(tmp_path / "b.nfr"):
            raise RuntimeError("boom")
    end = read_datafile(tmp_path / "b.nfr").events[-1]
    assert end["reason"] == "error" and "boom" in end["summary"]["error"]


def test_killed_writer_leaves_a_valid_file(tmp_path):
    """A process killed without any clean-up: every flushed batch is in the file."""
    path = tmp_path / "killed.nfr"
    code = f"""
import os, signal, numpy as np
from host.datafile import DataWriter
out = DataWriter({str(path)!r})
rng = np.random.default_rng(6)
for k in (2, 5):
    out.write_records(rng.integers(0, 256, k * {RECORD_BYTES}, dtype=np.uint8).tobytes())
os.kill(os.getpid(), signal.SIGKILL)
"""
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True)
    assert proc.returncode != 0
    rng = np.random.default_rng(6)
    expected = b"".join(rng.integers(0, 256, k * RECORD_BYTES, dtype=np.uint8).tobytes() for k in (2, 5))
    df = read_datafile(path)
    assert (df.records == decode_records(expected)).all() and not df.complete


def test_never_overwrites(tmp_path):
    path = tmp_path / "x.nfr"
    path.write_bytes(b"precious")
    with pytest.raises(DataFileError, match="exists"):
        DataWriter(path)
    assert path.read_bytes() == b"precious"
    DataWriter(path, overwrite=True).close()
    assert read_datafile(path).complete
    with pytest.raises(DataFileError, match="cannot create"):
        DataWriter(tmp_path / "no" / "such" / "folder.nfr")


# --- damaged files -------------------------------------------------------------------------

def test_truncation_at_every_byte(tmp_path):
    path = tmp_path / "small.nfr"
    data, sizes, counts = write_small_file(path, np.random.default_rng(7))
    full = path.read_bytes()
    assert sizes[-1] == len(full)
    allrec = decode_records(data)
    header_end = sizes[0]
    for cut in range(len(full)):
        blob = full[:cut]
        if cut in sizes:                               # between chunks: a valid, unclosed file
            df = parse_datafile(blob)
            assert len(df.records) == counts[sizes.index(cut)] and not df.complete
            continue
        with pytest.raises(DataFileError) as info:
            parse_datafile(blob)
        err = info.value
        if cut < header_end:
            assert err.records_recovered == 0 and err.partial is None
            continue
        k = max(i for i, s in enumerate(sizes) if s < cut)          # the chunk that was cut
        expected = counts[k]
        if counts[k + 1] > counts[k] and cut - sizes[k] > HEAD_BYTES:   # inside a records payload
            expected += (cut - sizes[k] - HEAD_BYTES) // RECORD_BYTES
        assert err.records_recovered == expected, cut
        assert (err.partial.records == allrec[:expected]).all()
        assert f"{expected} records recoverable" in str(err)
        assert "truncated" in str(err)
        assert parse_datafile(blob, recover=True).records.shape == (expected,)


def test_every_corrupt_byte_is_detected(tmp_path):
    path = tmp_path / "small.nfr"
    data, sizes, counts = write_small_file(path, np.random.default_rng(8))
    full = path.read_bytes()
    allrec = decode_records(data)
    for pos in range(sizes[0], len(full)):
        blob = bytearray(full)
        blob[pos] ^= 0x5A
        with pytest.raises(DataFileError) as info:
            parse_datafile(bytes(blob))
        k = max(i for i, s in enumerate(sizes) if s <= pos)         # chunks before the damage
        assert info.value.records_recovered == counts[k], pos
        assert (info.value.partial.records == allrec[:counts[k]]).all()
    for pos in range(sizes[0]):                                     # the header: error or a file
        blob = bytearray(full)
        blob[pos] ^= 0x5A
        try:
            parse_datafile(bytes(blob))
        except DataFileError as err:
            assert err.records_recovered == 0


@pytest.mark.parametrize("blob, message", [
    (b"", "empty"),
    (b"\x00\x01garbage", "not a north-finder data file"),
    (b"{not json}\n", "not valid JSON"),
    (b'{"format": "something-else", "version": 1}\n', "not a north-finder data file"),
    (b'{"format": "north-finder-raw", "version": 99}\n', "newer"),
    (b'{"format": "north-finder-raw", "version": 1, "record": {"bytes": 4, "byteorder": "little", '
     b'"fields": [{"name": "x", "offset": 0, "width": 40, "signed": false}]}}\n', "bad record layout"),
    (b'{"format": "north-finder-raw", "version": 1', "truncated"),
])
def test_bad_headers(blob, message):
    with pytest.raises(DataFileError, match=message) as info:
        parse_datafile(blob)
    assert info.value.records_recovered == 0 and info.value.exit_code == 9


def test_missing_file(tmp_path):
    with pytest.raises(DataFileError, match="cannot read"):
        read_datafile(tmp_path / "nope.nfr")


# --- fuzz ----------------------------------------------------------------------------------

def _valid_file():
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "f.nfr")
        rng = np.random.default_rng(9)
        with DataWriter(path, latitude=0.3) as out:
            out.write_records(random_records(rng, 2))
            out.event("note", text="x")
            out.write_records(random_records(rng, 1))
        return Path(path).read_bytes()


VALID = _valid_file()
HEADER_END = VALID.index(b"\n") + 1


@st.composite
def mutated(draw):
    """The valid file (or its header alone) with a few bytes changed, cut out or inserted
    (the edits from a generator seeded by one draw, which keeps generation cheap)."""
    rnd = random.Random(draw(st.integers(0, 2 ** 64 - 1)))
    blob = bytearray(VALID if rnd.random() < 0.8 else VALID[:HEADER_END])
    for _ in range(rnd.randint(1, 4)):
        pos = rnd.randint(0, len(blob))
        op = rnd.random()
        if op < 0.5 and pos < len(blob):
            blob[pos] = rnd.randrange(256)
        elif op < 0.8:
            del blob[pos:pos + rnd.randint(1, 64)]
        else:
            blob[pos:pos] = rnd.randbytes(rnd.randint(1, 24))
    return bytes(blob)


def frame(tag, payload):
    """A chunk framed as docs/datafile.md says (independent of host.datafile's writer)."""
    head = tag + struct.pack("<II", len(payload), zlib.crc32(payload))
    return head + struct.pack("<I", zlib.crc32(head)) + payload


@st.composite
def odd_layouts(draw):
    """Headers with odd record layouts (mostly valid ones), followed by well-framed chunks of
    random payloads, possibly cut short."""
    rnd = random.Random(draw(st.integers(0, 2 ** 64 - 1)))
    nbytes = rnd.randint(1, 12) if rnd.random() < 0.9 else rnd.choice([0, -1, 5000, "8"])
    fields = []
    for i in range(rnd.randint(0 if rnd.random() < 0.05 else 1, 5)):
        bits = 8 * nbytes if isinstance(nbytes, int) and 0 < nbytes <= 12 else 8
        width = rnd.randint(1, min(64, bits)) if rnd.random() < 0.95 else rnd.choice([0, 65, -3])
        offset = rnd.randint(0, max(0, bits - width)) if rnd.random() < 0.95 else rnd.randint(-2, 200)
        name = f"f{i}" if rnd.random() < 0.95 else rnd.choice(["", "1x", "f0", 3])
        signed = rnd.random() < 0.5 if rnd.random() < 0.95 else rnd.choice([0, None, "yes"])
        fields.append({"name": name, "offset": offset, "width": width, "signed": signed})
    header = {"format": FORMAT_NAME, "version": 1 if rnd.random() < 0.9 else rnd.choice([0, 2, "1"]),
              "record": {"bytes": nbytes, "byteorder": "little" if rnd.random() < 0.95 else "big",
                         "fields": fields}}
    chunks = []
    for _ in range(rnd.randint(0, 3)):
        if rnd.random() < 0.6:
            n = rnd.randint(0, 5) * (nbytes if isinstance(nbytes, int) and nbytes > 0 else 1)
            chunks.append(frame(b"RECS", rnd.randbytes(n + (rnd.random() < 0.1))))
        else:
            body = rnd.choice([b"{}", b'{"type": "x"}', b'{"type": 1}', b"[1]", rnd.randbytes(8)])
            chunks.append(frame(rnd.choice([b"EVNT", b"EVNT", b"XXXX"]), body))
    tail = b"".join(chunks)
    return json.dumps(header).encode() + b"\n" + tail[:len(tail) - rnd.choice([0, 0, 0, 1, 7, 20])]


@settings(max_examples=10000, deadline=None, database=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(st.one_of(st.binary(max_size=300), mutated(), odd_layouts()))
@pytest.mark.slow
def test_fuzz_reader_raises_only_data_file_errors(blob):
    try:
        df = parse_datafile(blob)
    except DataFileError as err:
        assert err.records_recovered >= 0
        assert err.partial is None or len(err.partial.records) == err.records_recovered
    else:
        assert isinstance(df.records, np.ndarray) and isinstance(df.events, list)
        assert all(isinstance(e, dict) and isinstance(e["type"], str) for e in df.events)


# --- the documented numpy-only reader ------------------------------------------------------

def test_numpy_reader_in_docs(tmp_path):
    text = (ROOT / "docs" / "datafile.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    code = next(b for b in blocks if "def read_nfr" in b)
    assert len(code.strip().splitlines()) <= 20
    namespace = {}
    exec(compile(code, "docs/datafile.md", "exec"), namespace)
    path = tmp_path / "doc.nfr"
    data, _, _ = write_small_file(path, np.random.default_rng(10))
    header, fields, events = namespace["read_nfr"](str(path))
    ref = decode_records(data)
    assert header["format"] == FORMAT_NAME
    assert [e["type"] for e in events] == ["note", "note", "note", "end"]
    for name in RECORD_DTYPE.names:
        assert (fields[name].astype(np.int64) == ref[name].astype(np.int64)).all(), name
