"""Faults the host meets on the link, in files and from the user (issue 7, ``docs/faults.md``):
duplicated and reordered RECORD frames, a lost RLG signal, a gateware/host version mismatch
through ``nf-host``, ``replay`` of an interrupted find and of damaged files, and the host's
frame decoder under hypothesis.

Link faults are injected with :class:`test_procedures.Wire` (frames re-encoded on their way from
the twin's board); the reference for "what arrived" is an independent deframing of the bytes
delivered."""

import math
import random

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from contract.protocol import Deframer, FLAG, ESC, FrameType, PROTOCOL_VERSION, encode_frame
from contract.record import RECORD_BYTES, RECORD_DTYPE, decode_record, encode_record
from contract.registers import GATEWARE_VERSION, MAGIC
from host import procedures
from host.cli import main
from host.datafile import read_datafile
from host.errors import (NfError, UsageError, FindFailed, LinkLost, GatewareMismatch, DataFileError)
from host.link import Link
from host.transport import Transport
from sim.doubles.fake_board import FakeBoard
from sim.preset import Preset
from sim.server import BoardServer
from test_procedures import Wire, records_in, wired  # noqa: F401  (wired is a fixture)

EAST = math.radians(42.75)          # platform angle of east for the paper preset


def within_4_sigma(res):
    err = (res["azimuth"] - res["true_azimuth"] + math.pi) % (2 * math.pi) - math.pi
    return abs(err) < 4 * res["azimuth_sigma"]


def every_nth_record(n, make):
    """Hook: ``make(wire_bytes, state)`` for every n-th RECORD frame (else unchanged); state
    counts the frames treated (``done``) and may hold a frame back (``held``)."""
    state = {"records": 0, "done": 0, "held": None}

    def hook(frame):
        wire = encode_frame(frame.type, frame.tag, frame.body)
        if frame.type is not FrameType.RECORD:
            return wire
        state["records"] += 1
        if state["held"] is not None:               # the held frame goes out after this one
            held, state["held"] = state["held"], None
            return wire + held
        if state["records"] % n == 0:
            state["done"] += 1
            return make(wire, state)
        return wire
    return hook, state


# --- duplicated and reordered frames -----------------------------------------------------

def test_duplicated_record_frames_are_dropped_and_counted(wired, tmp_path):
    hook, state = every_nth_record(7, lambda wire, s: wire + wire)
    wires = wired(hook=hook)
    out = tmp_path / "dup.nfr"
    res = procedures.find(sim=True, seed=3, east_angle=EAST, out=str(out))
    assert state["done"] >= 10
    link = wires[0].dev.model                       # the board model's own count of records
    data = read_datafile(out)
    assert len(data.records) == link.records_latched
    assert np.all(np.diff(data.records["seq"].astype(np.int64)) == 1)
    assert res["link"]["records_missing"] == 0
    assert res["left_out_reasons"] == ["none", "none"]
    assert within_4_sigma(res)


def test_duplicates_counted_on_the_link(wired):
    hook, state = every_nth_record(5, lambda wire, s: wire + wire + wire)
    wires = wired(hook=hook)
    session = procedures.open_session(sim=True, seed=1)
    try:
        b = session.board
        b.stream(True)
        b.bias_start()
        got = b.collect(40)
        assert np.all(np.diff(got["seq"].astype(np.int64)) == 1)
        assert b.link.counters["duplicate"] == 2 * state["done"] > 0
    finally:
        b.close()
    assert wires


def test_reordered_record_frames_cost_only_the_late_record(wired, tmp_path):
    def hold(wire, s):
        s["held"] = wire
        return b""
    hook, state = every_nth_record(11, hold)
    wired(hook=hook)
    out = tmp_path / "reorder.nfr"
    res = procedures.find(sim=True, seed=4, east_angle=EAST, out=str(out))
    seq = read_datafile(out).records["seq"].astype(np.int64)
    assert np.all(np.diff(seq) >= 1)                 # in order in the file
    late = int(np.sum(np.diff(seq) - 1))
    assert late == state["done"] >= 5 and res["link"]["records_missing"] == late
    assert "seq_gap" in "".join(res["left_out_reasons"])
    assert within_4_sigma(res)


# --- a lost RLG signal -------------------------------------------------------------------

def rlg_lost_after(n):
    """Hook: from the n-th RECORD on, records as the core latches them with no RLG fringes:
    counts and reference-edge times frozen at the last ones seen, ``rlg_stale`` set."""
    state = {"records": 0, "frozen": None}

    def hook(frame):
        body = frame.body
        if frame.type is FrameType.RECORD:
            state["records"] += 1
            fields = decode_record(body)
            if state["records"] == n:
                state["frozen"] = {k: fields[k] for k in ("rlg_mark", "rlg_ref", "t_ref0",
                                                          "t_ref1", "ref_dir0", "ref_dir1")}
            if state["frozen"] is not None:
                fields.update(state["frozen"], rlg_stale=1)
                body = encode_record(fields)
        return encode_frame(frame.type, frame.tag, body)
    return hook


def test_lost_rlg_signal_fails_the_find_clearly(wired, capsys):
    wired(hook=rlg_lost_after(1))
    with pytest.raises(FindFailed, match="too few good samples.*rlg_stale"):
        procedures.find(sim=True, seed=2, east_angle=EAST)
    wired(hook=rlg_lost_after(1))
    assert main(["find", "--sim", "--east", "42.75"]) == FindFailed.exit_code == 10
    assert "rlg_stale" in capsys.readouterr().err


def test_rlg_lost_late_in_the_second_dwell_is_left_out_and_said(wired):
    wired(hook=rlg_lost_after(105))                  # dwell 2 is records ~68..122
    # the paper's bias cycle (8 turns each way): the record counts here are its
    res = procedures.find(sim=True, seed=2, east_angle=EAST, turns=8)
    assert res["left_out_reasons"][0] == "none"
    assert "rlg_stale" in res["left_out_reasons"][1]
    assert res["samples_used"][1] + res["samples_left_out"][1] == res["samples_used"][0]
    assert 0 < res["samples_left_out"][1] < res["samples_used"][0]
    assert within_4_sigma(res)


# --- version mismatch --------------------------------------------------------------------

@pytest.mark.parametrize("kw", [{"gateware_version": GATEWARE_VERSION + (1 << 16)},
                                {"gateware_version": GATEWARE_VERSION - 1},
                                {"magic": MAGIC ^ 0xFFFF}])
def test_gateware_version_mismatch_exit_code(kw, capsys):
    if kw.get("gateware_version", 1) & 0xFFFF == 0xFFFF:
        pytest.skip("gateware minor version 0: no older minor")
    server = BoardServer(lambda: FakeBoard(**kw)).start()
    try:
        assert main(["find", "--device", server.url, "--latitude", "28.2"]) == \
            GatewareMismatch.exit_code == 6
    finally:
        server.close()
    err = capsys.readouterr().err
    assert ("gateware version" in err or "MAGIC" in err) and "hint:" in err


# --- replay: an interrupted find, damaged files --------------------------------------------

def test_replay_of_an_interrupted_find(wired, monkeypatch, tmp_path, capsys):
    live = {}
    real = procedures._estimate

    def spy(records, inst, **kw):
        e = real(records, inst, **kw)
        live[kw.get("label")] = e[0]
        return e
    monkeypatch.setattr("host.find._estimate", spy)     # fine_find looks it up there
    wires = wired(fail_after_records=90)             # lost during the second fine dwell
    out = tmp_path / "cut.nfr"
    assert main(["find", "--sim", "--seed", "6", "--east", "42.75", "--turns", "8",
                 "--out", str(out)]) == 7
    assert "fine position 1" in live and "fine position 2" not in live
    data = read_datafile(out)
    assert np.array_equal(data.records, records_in(wires[0].delivered))
    # the completed part: dwell 1 re-estimated from the file equals the live estimate
    preset = Preset.from_dict(data.header["preset"])
    inst = procedures.Instrument.from_preset(preset)
    dwells = procedures._dwells_from_events(data.records, data.events, turns=inst.turns)
    assert [d[0] for d in dwells] == ["fine1"]
    again, _ = real(dwells[0][1], inst, estimator="optimal", m=None,
                    clock_hz=procedures._clock_of(data.header, preset), label="fine position 1")
    assert again.rate == live["fine position 1"].rate
    assert again.sigma == live["fine position 1"].sigma
    # replay says what is missing instead of returning a number
    capsys.readouterr()
    assert main(["replay", str(out)]) == FindFailed.exit_code
    err = capsys.readouterr().err
    assert "1 complete fine dwells" in err and "before its second fine dwell was complete" in err


@pytest.fixture(scope="module")
def good_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("replay") / "good.nfr"
    res = procedures.find(sim=True, seed=1, east_angle=EAST, out=str(path))
    return path, res


def test_replay_of_a_good_file_equals_the_live_find(good_file):
    path, res = good_file
    again = procedures.replay(file=str(path))
    assert again["azimuth"] == pytest.approx(res["azimuth"], abs=1e-12)


@pytest.mark.parametrize("damage", ["missing", "directory", "empty", "garbage", "header_cut",
                                    "chunk_cut", "bit_flip"])
def test_replay_of_a_damaged_file_is_a_data_file_error(damage, good_file, tmp_path, capsys):
    path, _ = good_file
    blob = path.read_bytes()
    bad = tmp_path / "bad.nfr"
    header_end = blob.index(b"\n") + 1
    if damage == "directory":
        bad.mkdir()
    elif damage == "empty":
        bad.write_bytes(b"")
    elif damage == "garbage":
        bad.write_bytes(bytes(range(256)) * 8)
    elif damage == "header_cut":
        bad.write_bytes(blob[:header_end // 2])
    elif damage == "chunk_cut":
        bad.write_bytes(blob[:header_end + (len(blob) - header_end) // 2 + 3])
    elif damage == "bit_flip":
        b = bytearray(blob)
        b[header_end + (len(blob) - header_end) // 3] ^= 0x10
        bad.write_bytes(bytes(b))
    with pytest.raises(DataFileError):
        procedures.replay(file=str(bad))
    # the CLI refuses a path that is not a file as a usage error before reading
    code = UsageError.exit_code if damage in ("missing", "directory") else DataFileError.exit_code
    assert main(["replay", str(bad)]) == code
    assert "error:" in capsys.readouterr().err


def test_replay_recover_of_a_cut_file_uses_what_is_there(good_file, tmp_path):
    path, res = good_file
    blob = path.read_bytes()
    bad = tmp_path / "cut.nfr"
    bad.write_bytes(blob[:-5])                       # the end event cut: both dwells still there
    with pytest.raises(DataFileError):
        procedures.replay(file=str(bad))
    again = procedures.replay(file=str(bad), recover=True)
    assert again["azimuth"] == pytest.approx(res["azimuth"], abs=1e-12)


# --- the frame decoder under hypothesis ------------------------------------------------------

class BlobTransport(Transport):
    """Reads give ``blob`` in pieces of ``cuts``, then nothing; writes are swallowed."""
    simulated = True
    url = "test:"

    def __init__(self, blob, cuts):
        self.blob, self.cuts = bytearray(blob), list(cuts)

    def write(self, data):
        pass

    def read(self, size):
        n = min(size, self.cuts.pop(0) if self.cuts else len(self.blob))
        out = bytes(self.blob[:n])
        del self.blob[:n]
        return out


BODY = {FrameType.RECORD: RECORD_BYTES, FrameType.FAULT: 4}


def wire_bytes(seed, extra):
    """Valid frames of every type (right or wrong body lengths, any version and tag), garbage,
    flags and escapes, then a few bytes flipped, dropped or cut, and ``extra`` spliced in; the
    pieces chosen by ``random.Random(seed)`` (hypothesis draws the seed: cheap examples)."""
    rng = random.Random(seed)
    parts = []
    for _ in range(rng.randrange(7)):
        kind = rng.choice(["frame", "frame", "frame", "garbage", "flag"])
        if kind == "frame":
            ftype = rng.choice(list(FrameType))
            size = BODY.get(ftype)
            if size is None or rng.random() < 0.3:
                size = rng.choice([0, 1, 2, 3, 7, 11, rng.randrange(81)])
            body = rng.randbytes(size) if rng.random() < 0.7 else bytes(size)
            version = rng.choice([PROTOCOL_VERSION] * 4 + [0, PROTOCOL_VERSION + 1])
            tag = rng.choice([0, 1, 1, 2, rng.randrange(256)])    # 1: the first request's
            parts.append(encode_frame(ftype, tag, body, version=version))
        elif kind == "garbage":
            parts.append(rng.randbytes(rng.randrange(41)))
        else:
            parts.append(bytes([rng.choice([FLAG, ESC])]))
    blob = bytearray(b"".join(parts))
    for _ in range(rng.randrange(4)):
        if not blob:
            break
        i = rng.randrange(len(blob))
        op = rng.choice(["flip", "drop", "cut"])
        if op == "flip":
            blob[i] ^= 1 << rng.randrange(8)
        elif op == "drop":
            del blob[i]
        else:
            del blob[i:]
    i = rng.randrange(len(blob) + 1)
    return bytes(blob[:i] + extra + blob[i:])


@settings(max_examples=10000, deadline=None, database=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(seed=st.integers(0, 2**32 - 1), extra=st.binary(max_size=24),
       cuts=st.lists(st.integers(1, 64), max_size=3), request=st.booleans())
@pytest.mark.slow
def test_fuzz_frame_decoder_raises_only_documented_errors(seed, extra, cuts, request):
    """10,000 byte streams through the host's link: only the documented errors, every whole
    record frame taken or counted, no stale record kept."""
    blob = wire_bytes(seed, extra)
    link = Link(BlobTransport(blob, cuts), sim_reads=1, retries=0)
    raised = None
    try:
        if request:
            link.read(0x10, 2)               # a response may be anywhere in the blob
        while link.poll():
            pass
    except NfError as exc:                   # ProtocolMismatch, CommandRejected, LinkTimeout
        raised = exc
    recs = link.take_records()
    assert recs.dtype == RECORD_DTYPE
    c = link.counters
    assert c["records"] == len(recs)
    assert c["faults"] == len(link.take_faults())
    if raised is None:                       # every whole record frame taken or counted
        whole = [f for f in Deframer().feed(blob) if f.type is FrameType.RECORD
                 and f.version == PROTOCOL_VERSION and len(f.body) == RECORD_BYTES]
        assert len(whole) == len(recs) + c["duplicate"] + c["out_of_order"]
    back = (-np.diff(recs["seq"].astype(np.int64))) % (1 << 32)
    assert np.all((back == 0) | (back > 64)) and not np.any(back == 0)   # no stale record kept
    assert len(recs) * (RECORD_BYTES + 6) <= len(blob)


def test_a_data_file_that_cannot_be_made_closes_the_board(monkeypatch, tmp_path):
    """The board is opened before the data file; a data file that cannot be created (its folder
    is a file) fails the session clearly and closes the board again."""
    import host.session as session_module
    opened = []
    real_open_board = session_module.open_board

    def open_board(*args, **kw):
        opened.append(real_open_board(*args, **kw))
        return opened[-1]

    monkeypatch.setattr(session_module, "open_board", open_board)
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("")
    with pytest.raises(NfError):
        procedures.open_session(sim=True, seed=1, out=blocker / "run.nfr")
    assert len(opened) == 1
    with pytest.raises(LinkLost, match="closed"):      # closed: nothing reaches the board
        opened[0].read_reg("MAGIC")
