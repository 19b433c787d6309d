"""The link recovers (issue 16): a command whose answer is lost is resent and done once; finds
through the emulated FTDI bridge (pyftdi's own code, :mod:`sim.doubles.usb_ftdi`) with byte errors
at 1e-4 and 1e-3 and with a 1-s stall (:mod:`sim.doubles.ftdi_faults`) complete, every record that
arrived is in the data file; a sequence gap is flagged and no sample spans it; and the link's
byte budget without hardware flow control (:mod:`contract.link_budget`)."""

import math
import struct

import numpy as np
import pytest

from contract.link_budget import (BRIDGE_RX_BUFFER, RECORD_WIRE_MAX, FAULT_WIRE_MAX, link_budget,
                                  frame_wire_bytes)
from contract.params import BAUD, CoreParams
from contract.protocol import Deframer, FrameType, MAX_BURST, FLAG, encode_frame
from contract.record import RECORD_BYTES
from contract.registers import REGISTERS, Command
from host import api
from host.board import open_board
from host.datafile import read_datafile
from host.dwell import _samples
from host.samples import Reason, samples_from_records
from host.session import Instrument, Session, open_session
from sim.doubles.fake_board import FakeBoard
from sim.doubles.ftdi_faults import FaultyLine
from sim.doubles.usb_ftdi import emulated_usb, ft231x
from sim.preset import LIMITS
from sim.twin import make_board

URL = "ftdi://ftdi:ft231x/1"
_COMMAND = REGISTERS["COMMAND"].address


class DropReply:
    """``device`` whose answers to the first ``times`` WRITEs of ``bits`` to COMMAND are lost on
    the way to the host; counts the tags of those WRITEs it was sent (``tags``)."""

    def __init__(self, device, bits, times=1):
        self.device, self.bits, self.times = device, int(bits), times
        self.tags = []                       # tag of every such WRITE, resends included
        self._drop = set()
        self._to_board, self._to_host = Deframer(), Deframer()

    def __getattr__(self, name):
        return getattr(self.__dict__["device"], name)

    def write(self, data):
        for f in self._to_board.feed(data):
            if f.type is FrameType.WRITE and _writes_bits(f.body, self.bits):
                self.tags.append(f.tag)
                if self.times:
                    self.times -= 1
                    self._drop.add(f.tag)
        return self.device.write(data)

    def read(self, size=65536):
        out = b""
        for f in self._to_host.feed(self.device.read(size)):
            if f.type is FrameType.WRITE_ACK and f.tag in self._drop:
                self._drop.discard(f.tag)
                continue
            out += encode_frame(f.type, f.tag, f.body, version=f.version)
        return out


def _writes_bits(body, bits):
    addr, count = struct.unpack_from("<HB", body)
    if not addr <= _COMMAND < addr + count:
        return False
    return bool(struct.unpack_from("<I", body, 3 + 4 * (_COMMAND - addr))[0] & bits)


def spy_commands(regfile):
    """The COMMAND values ``regfile`` executes from now on (a list that grows)."""
    seen = []
    execute = regfile.on_command
    regfile.on_command = lambda reg, bits: (seen.append(bits), execute(reg, bits))
    return seen


def plat_gos(strobes):
    return [b for b in strobes if b & Command.PLAT_GO]


# --- a lost answer to a command ----------------------------------------------------------------

def test_lost_ack_of_plat_go_moves_once():
    """PLAT_GO's WRITE_ACK is lost: the host resends it with its tag, the board acknowledges the
    resend without a second PLAT_GO; the move completes; the counters say so."""
    fake = FakeBoard(move_time=0.5)
    strobes = spy_commands(fake.regfile)
    dev = DropReply(fake, Command.PLAT_GO)
    board = open_board(device=dev)
    assert board.move_platform(1234, timeout=5.0) == 1234
    assert plat_gos(strobes) == [Command.PLAT_GO]
    assert len(dev.tags) == 2 and len(set(dev.tags)) == 1           # one command, sent twice
    c = board.link.counters
    assert (c["retries"], c["command_resends"], c["timeouts"]) == (1, 1, 1)
    assert fake.link.resends == 1 and board.read_reg("LINK_RESENDS") == 1
    assert board.status()["board_link"]["resends"] == 1


def test_lost_ack_of_plat_go_in_a_find():
    """A twin find whose first PLAT_GO answer is lost: the find completes; the board did exactly
    one PLAT_GO per command the host sent (distinct tags), the resend acknowledged only."""
    dev = make_board("paper", seed=21)
    strobes = spy_commands(dev.regfile)
    drop = DropReply(dev, Command.PLAT_GO)
    board = open_board(device=drop)
    twin = dev.model.twin
    session = Session(board, Instrument.from_preset(twin.preset),
                      latitude=twin.preset.site.latitude)
    with session:
        result = api.find(session)
    err = _wrapped(result.azimuth - twin.true_zero_azimuth())
    assert abs(err) < 4 * result.azimuth_sigma
    assert len(plat_gos(strobes)) == len(set(drop.tags)) >= 2
    assert len(drop.tags) == len(set(drop.tags)) + 1 and dev.link.resends == 1
    assert result.link["retries"] >= 1


def test_a_new_session_is_not_taken_for_a_resend():
    """Two host sessions in turn on one board make the same requests with the same tags (a
    link's tags start at 1): the second session's command is done, since its first request (the
    identification READ) moved the board's last tag on."""
    fake = FakeBoard()
    strobes = spy_commands(fake.regfile)
    tags = []
    for _ in range(2):
        board = open_board(device=fake, trace=lambda d, f: d == "tx" and tags.append(f.tag))
        board.command(Command.CLEAR_FAULTS)
    half = len(tags) // 2
    assert tags[:half] == tags[half:]
    assert strobes == [Command.CLEAR_FAULTS] * 2 and fake.link.resends == 0


# --- finds through the faulty FTDI path ----------------------------------------------------------

#: (byte error rate, a 1-s stall, seed of the twin and of the faults)
FAULT_CASES = {"ber_1e-4": (1e-4, False, 2), "ber_1e-3": (1e-3, False, 1),
               "stall_1s": (0.0, True, 3)}


class StallInMove(FaultyLine):
    """A :class:`FaultyLine` whose stall begins 0.5 s of board time after the host's first
    PLAT_GO, while the host polls the moving platform (so requests are lost in it)."""

    def write(self, data):
        if self.stall_at is None:
            for f in Deframer().feed(data):
                if f.type is FrameType.WRITE and _writes_bits(f.body, Command.PLAT_GO):
                    self.stall_at = self.clock() + 0.5
        return super().write(data)


@pytest.mark.parametrize("case", list(FAULT_CASES))
def test_find_through_a_faulty_bridge(case, tmp_path):
    """The find completes with its azimuth within 4σ of the truth; every failed attempt was
    retried and counted; the data file holds every record the link received; the gaps left by
    records lost on the way are flagged and no sample used spans one."""
    rate, stall, seed = FAULT_CASES[case]
    dev = make_board("paper", seed=seed)
    line = (StallInMove if stall else FaultyLine)(dev, byte_error_rate=rate, seed=seed,
                                                   stall_time=1.0,
                                                   rx_buffer=BRIDGE_RX_BUFFER["ft231x"])
    twin = dev.model.twin
    path = tmp_path / f"{case}.nfr"
    with emulated_usb(ft231x(line)):
        session = open_session(device=URL, latitude=twin.preset.site.latitude, out=path)
        link = session.board.link
        arrived = []
        take = link.take_records
        link.take_records = lambda: _kept(arrived, take())
        with session:
            result = api.find(session)
    c = link.counters
    err = _wrapped(result.azimuth - twin.true_zero_azimuth())
    print(f"{case}: error {err / result.azimuth_sigma:+.2f} sigma; host {dict(c)}; line "
          f"to board {line.corrupted_to_board}, to host {line.corrupted_to_host}, rx dropped "
          f"{line.rx_dropped}, tx dropped {line.tx_dropped}; board resends {dev.link.resends}, "
          f"crc errors {dev.link.crc_errors}")
    assert abs(err) < 4 * result.azimuth_sigma
    # every attempt that failed was retried (none ran out: the find completed)
    assert c["retries"] == c["timeouts"] + c["corrupt_replies"]
    assert dev.link.resends <= c["command_resends"] + c["retries"]
    # every request the board dropped (its CRC, its framing) cost a retry
    assert c["retries"] >= dev.link.crc_errors + dev.link.framing_errors
    if rate:
        assert line.corrupted_to_host > 0 and c["crc_errors"] + c["framing_errors"] > 0
    if rate >= 1e-3:
        assert result.link["records_missing"] > 0
    if stall:
        assert line.stalls == 1 and line.tx_dropped > 0 and c["timeouts"] > 0
    # the data file holds every record that arrived, in order
    got = np.concatenate(arrived)["seq"]
    saved = read_datafile(path).records
    assert saved.size == c["records"] == got.size and np.array_equal(saved["seq"], got)
    _assert_no_sample_spans_a_gap(saved, session.inst)


def _kept(arrays, recs):
    arrays.append(recs.copy())
    return recs


def _wrapped(angle):
    return (angle + math.pi) % (2 * math.pi) - math.pi


# --- gaps ----------------------------------------------------------------------------------------

def _assert_no_sample_spans_a_gap(records, inst):
    """Every sample the dwells may use (both ends real records, reasons 0) joins two records with
    consecutive sequence numbers; every sample across a gap is flagged ``seq_gap``."""
    real = set(records["seq"].tolist())
    for smp in (samples_from_records(records, bias_cpr=inst.bias_cpr), _samples(records, inst)):
        seq = smp.records["seq"].astype(np.int64)
        step = (seq[1:] - seq[:-1]) % (1 << 32)
        ends_real = np.array([a in real and b in real for a, b in zip(seq[:-1], seq[1:])])
        spans = (step != 1) | ~ends_real
        assert not np.any(smp.valid & spans)
        assert np.all(smp.reasons[spans & (step != 1)] & np.uint16(Reason.SEQ_GAP))


@pytest.fixture(scope="module")
def twin_records():
    """Sixty consecutive records of the twin's running bias table, and its instrument."""
    dev = make_board("paper", seed=5)
    board = open_board(device=dev)
    inst = Instrument.from_preset(dev.model.twin.preset)
    board.configure(bias_turns=inst.turns, bias_cpr=inst.bias_cpr, mark_pos=0)
    board.stream(True)
    board.bias_start()
    recs = board.collect(60, max_idle=30.0)[:60]
    board.close()
    return recs, inst


@pytest.mark.parametrize("lost", [[20], [30, 31, 32], [9, 40, 41]])
def test_no_sample_spans_a_gap(twin_records, lost):
    """Records lost on the way (one, a burst): the samples across the gap are flagged and left
    out, in the raw samples and in the dwell's (gaps filled with placeholders)."""
    recs, inst = twin_records
    assert np.all(np.diff(recs["seq"].astype(np.int64)) == 1)
    kept = np.delete(recs, lost)
    _assert_no_sample_spans_a_gap(kept, inst)
    smp = _samples(kept, inst)
    runs = 1 + int(np.count_nonzero(np.diff(lost) > 1))    # a run of k lost: k + 1 samples
    assert np.count_nonzero(smp.reasons & np.uint16(Reason.SEQ_GAP)) == len(lost) + runs
    assert np.count_nonzero(smp.valid) > 0


def test_stall_keeps_what_the_bridge_holds_and_flags_the_gap():
    """A 20-s stall with records every 0.5 s: the FT231X keeps its 512 bytes, drops the rest;
    the host sees a sequence gap, counted, and the records after it."""
    fake = FakeBoard(rev_time=0.5, idle_limit=1.0)
    line = FaultyLine(fake, stall_at=5.0, stall_time=20.0, rx_buffer=BRIDGE_RX_BUFFER["ft231x"])
    with emulated_usb(ft231x(line)):
        board = open_board(URL)
        board.stream(True)
        board.bias_start()
        recs = board.collect(70, max_idle=30.0)
        board.close()
    assert line.stalls == 1 and line.rx_dropped > 0
    steps = np.diff(recs["seq"].astype(np.int64))
    assert np.all(steps >= 1) and np.count_nonzero(steps > 1) == 1 == board.seq_gaps
    # lost: the 40 records latched in the stall but those whose frames fit the 512 bytes (a
    # frame is more than the 48-byte record)
    missing = int(steps.max()) - 1
    assert 40 - BRIDGE_RX_BUFFER["ft231x"] // RECORD_BYTES <= missing < 40


# --- the byte budget (no hardware flow control) -----------------------------------------------

def _deg(x):
    return math.radians(x)


def test_record_frames_fit_the_budget():
    """The worst-case frame sizes bound the real encoder's frames (every byte a flag)."""
    assert len(encode_frame(FrameType.RECORD, 0, bytes([FLAG]) * RECORD_BYTES)) <= RECORD_WIRE_MAX
    assert len(encode_frame(FrameType.FAULT, 0, bytes([FLAG]) * 4)) <= FAULT_WIRE_MAX
    assert RECORD_WIRE_MAX == 108


def test_worst_case_record_rate_against_the_link():
    """At the fastest table (3600°/s), one turn each way and the hardest reversal (1e6°/s²) the
    stream is 18.7 records/s, 2015 B/s every byte escaped: the 3-Mbaud UART carries 149 times
    that; while streaming the FIFO holds at most two records (a record waits at most for the
    longest response and the frame before it); the FT2232H's 4 KiB hold 2 s of it (a 1-s host
    stall loses nothing), the FT231X's 512 B only 0.25 s (8.5 s at the paper's settings)."""
    rate = LIMITS["table.rate"][1]
    worst = link_budget(table_rate=_deg(rate), turns=LIMITS["table.turns"][0],
                        accel=_deg(LIMITS["table.accel"][1]), baud=BAUD)
    assert worst.records_per_s == pytest.approx(18.66, abs=0.01)
    assert worst.bytes_per_s == pytest.approx(2015, abs=1)
    assert worst.uart_margin > 140
    # FIFO while streaming: the longest response and one record frame go out before the next
    # record, far sooner than the closest two crossings (a reversal at the mark)
    longest = frame_wire_bytes(3 + 4 * MAX_BURST) + RECORD_WIRE_MAX
    closest = 2 * _deg(rate) / _deg(LIMITS["table.accel"][1])
    assert longest / worst.uart_bytes_per_s < closest / 5 and CoreParams().fifo_depth >= 2
    assert worst.bridge_holds("ft2232h", 1.0) and worst.bridge_hold_s["ft2232h"] > 2.0
    assert not worst.bridge_holds("ft231x", 1.0)
    assert worst.bridge_hold_s["ft231x"] == pytest.approx(0.254, abs=0.001)
    paper = link_budget(table_rate=_deg(180), turns=8, accel=_deg(5000), baud=BAUD)
    assert paper.bridge_hold_s["ft231x"] > 8.0 and paper.records_per_s < 0.6
