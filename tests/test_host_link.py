"""host.link against the fake board and scripted devices: tags, timeouts, retries, garbage,
corrupt and stale frames, records and faults, version and error handling, the trace hook."""

import struct

import numpy as np
import pytest

from contract.protocol import (PROTOCOL_VERSION, Deframer, FrameType, ErrorCode, encode_frame,
                               stuff, crc16)
from contract.record import encode_record, RECORD_FIELDS, FLAG_FIELDS
from contract.registers import REGISTERS, MAGIC, Command, FaultBit
from host.errors import LinkTimeout, ProtocolMismatch, CommandRejected
from host.link import Link
from host.transport import DeviceTransport
from sim.doubles.fake_board import FakeBoard


def link_to(device, **kw):
    return Link(DeviceTransport(device), **kw)


class Scripted:
    """A byte device answering each command frame with ``respond(frame) -> bytes`` (or
    holding the answer back); counts the frames it got."""

    def __init__(self, respond):
        self.respond = respond
        self.deframer = Deframer()
        self.got = []
        self.out = bytearray()

    def write(self, data):
        for frame in self.deframer.feed(data):
            self.got.append(frame)
            self.out += self.respond(frame)

    def read(self, size):
        data = bytes(self.out[:size])
        del self.out[:size]
        return data


def read_data(frame, words, *, version=PROTOCOL_VERSION, tag=None):
    addr, count = struct.unpack_from("<HB", frame.body)
    return encode_frame(FrameType.READ_DATA, frame.tag if tag is None else tag,
                        struct.pack(f"<HB{count}I", addr, count, *words[:count]), version=version)


def test_read_write_round_trip():
    board = FakeBoard()
    link = link_to(board)
    assert link.read(REGISTERS["MAGIC"].address) == [MAGIC]
    addr = REGISTERS["PLAT_TARGET"].address
    link.write(addr, [0xFFFF_FFFE])
    assert board.regfile["PLAT_TARGET"] == 0xFFFF_FFFE
    assert link.read(addr) == [0xFFFF_FFFE]
    assert link.stream(True) is True and board.regfile["STREAM_CTRL"] == 1
    assert link.counters["timeouts"] == 0


def test_tags_cycle_through_1_to_255():
    tags = []
    link = link_to(FakeBoard(), trace=lambda d, f: d == "tx" and tags.append(f.tag))
    for _ in range(300):
        link.read(0)
    assert tags[:255] == list(range(1, 256)) and tags[255:] == list(range(1, 46))


def test_garbage_and_corrupt_frames_are_skipped_and_counted():
    board = FakeBoard()
    link = link_to(board)
    rng = np.random.default_rng(7)
    # garbage without flags, a runt frame, a bad escape, then the answer
    board.inject_bytes(bytes(rng.integers(0, 0x7C, 300, dtype=np.uint8)))
    board.inject_bytes(bytes([0x7E, 1, 2, 0x7E]))
    board.inject_bytes(bytes([0x7E, 1, 0x7D, 0x41, 2, 3, 4, 5, 0x7E]))
    assert link.read(0) == [MAGIC]
    c = link.counters
    assert c["framing_errors"] == 3 and c["crc_errors"] == 0 and c["retries"] == 0


def test_corrupt_response_of_a_read_is_resent_at_once():
    """A response with a bad CRC: the request goes again with its tag, without a timeout."""
    board = FakeBoard()
    tags = []
    link = link_to(board, trace=lambda d, f: d == "tx" and tags.append(f.tag))
    board.corrupt_responses = 1
    assert link.read(0) == [MAGIC]
    c = link.counters
    assert c["crc_errors"] == 1 and c["retries"] == 1 and c["corrupt_replies"] == 1
    assert c["timeouts"] == 0 and tags == [1, 1]
    assert board.link.frames_ok == 2


def test_lost_answer_to_a_command_strobe_is_resent_and_done_once():
    """The WRITE_ACK of BIAS_START is lost: the host resends it with its tag, the board
    acknowledges the resend without starting the table a second time."""
    board = FakeBoard()
    starts = []
    command = board.regfile.on_command
    board.regfile.on_command = lambda reg, bits: (starts.append(bits), command(reg, bits))
    tags = []
    link = link_to(board, trace=lambda d, f: d == "tx" and tags.append(f.tag))
    board.drop_responses = 1
    link.write(REGISTERS["COMMAND"].address, [int(Command.BIAS_START)])
    assert starts == [int(Command.BIAS_START)]
    assert board.link.frames_ok == 2 and board.link.resends == 1 and tags == [1, 1]
    c = link.counters
    assert c["retries"] == 1 and c["command_resends"] == 1 and c["timeouts"] == 1
    # the next command (a new tag) is done again
    link.write(REGISTERS["COMMAND"].address, [int(Command.BIAS_STOP)])
    assert starts == [int(Command.BIAS_START), int(Command.BIAS_STOP)]
    assert board.link.resends == 1


def test_persistent_silence_gives_up_after_the_retries():
    dev = Scripted(lambda frame: b"")
    link = link_to(dev, retries=3)
    with pytest.raises(LinkTimeout, match="after 4 attempt"):
        link.read(0)
    assert len(dev.got) == 4 and {f.tag for f in dev.got} == {1}
    assert link.counters["timeouts"] == 4 and link.counters["retries"] == 3


def test_only_spoilt_frames_give_up_after_a_full_last_wait():
    """Every answer arrives spoilt: each ends its wait at once but the last, which waits its
    timeout (an answer to any attempt would still do)."""
    def respond(frame):
        bad = bytearray(read_data(frame, [MAGIC]))
        bad[4] ^= 0x01
        return bytes(bad)

    dev = Scripted(respond)
    link = link_to(dev, retries=2)
    with pytest.raises(LinkTimeout, match="3 attempt.*2 ended early by a spoilt frame"):
        link.read(0)
    c = link.counters
    assert len(dev.got) == 3 and c["corrupt_replies"] == 2 and c["timeouts"] == 1


def test_late_answer_is_stale_not_taken_for_the_next_one():
    """The device answers each READ only when the next request arrives: the late answer to a
    request carries its tag and must not be taken as the answer to the next one."""
    held = []

    def respond(frame):
        out = b"".join(held)
        held.clear()
        held.append(read_data(frame, [frame.tag * 1000]))
        return out

    dev = Scripted(respond)
    link = link_to(dev, retries=1)
    assert link.read(0) == [1000]  # tag 1: silent; its resend (tag 1) brings the late answer
    assert link.counters["stale"] == 0
    # tag 2 brings tag 1's second answer (stale), then its own resend brings its answer
    assert link.read(0) == [2000]
    assert link.counters["timeouts"] == 2 and link.counters["stale"] == 1


def test_records_and_faults_are_queued_apart_from_responses():
    board = FakeBoard()
    link = link_to(board)
    fields = [{"seq": 5 + i, "t_mark": 10**12 + i, "rlg_mark": -123456 - i, "bias_delta": -16384,
               "plat_pos": 77, "dir": 0, "plat_homed": 1, "lost_count": i} for i in range(3)]
    link.stream(True)
    for f in fields:
        board.inject_record(**f)
    board.inject_fault(FaultBit.BIAS_FAULT)
    assert link.read(0) == [MAGIC]
    recs = link.take_records()
    assert recs.size == 3 and link.take_records().size == 0
    for rec, f in zip(recs, fields):
        for name, value in f.items():
            assert rec[name] == value, name
    assert link.take_faults() == [int(FaultBit.BIAS_FAULT)]


def test_bad_record_length_is_dropped():
    board = FakeBoard()
    link = link_to(board)
    board.inject_bytes(encode_frame(FrameType.RECORD, 0, b"\x01" * 47))
    board.inject_bytes(encode_frame(FrameType.RECORD, 0, encode_record({"seq": 9})))
    link.poll()
    recs = link.take_records()
    assert list(recs["seq"]) == [9] and link.counters["bad_record"] == 1


def test_record_dtype_covers_every_field():
    names = {f.name for f in RECORD_FIELDS if f.name != "flags"} | {f.name for f in FLAG_FIELDS}
    board = FakeBoard()
    link = link_to(board)
    board.inject_bytes(encode_frame(FrameType.RECORD, 0, encode_record({"seq": 1})))
    link.poll()
    assert set(link.take_records().dtype.names) == names


def test_board_of_another_protocol_version():
    dev = Scripted(lambda frame: read_data(frame, [MAGIC], version=PROTOCOL_VERSION + 1))
    with pytest.raises(ProtocolMismatch):
        link_to(dev).read(0)
    # a board that refuses our version with BAD_VERSION
    dev = Scripted(lambda f: encode_frame(FrameType.ERROR, f.tag,
                                          bytes([ErrorCode.BAD_VERSION, int(f.type)])))
    with pytest.raises(ProtocolMismatch):
        link_to(dev).read(0)


def test_stray_frame_of_another_version_is_only_counted():
    board = FakeBoard()
    link = link_to(board)
    board.inject_bytes(encode_frame(FrameType.FAULT, 0, b"\0\0\0\0", version=3))
    assert link.read(0) == [MAGIC]
    assert link.counters["bad_version"] == 1 and link.take_faults() == []


def test_error_responses_raise_command_rejected():
    link = link_to(FakeBoard())
    with pytest.raises(CommandRejected, match="BAD_ADDRESS"):
        link.read(REGISTERS.size - 1, 2)
    with pytest.raises(ValueError):
        link.read(0, 33)


def test_trace_hook_sees_frames_and_drops():
    events = []
    board = FakeBoard()
    link = link_to(board, trace=lambda d, f: events.append((d, f)))
    content = bytes([PROTOCOL_VERSION, FrameType.FAULT, 0, 0, 0, 0, 0])
    crc = crc16(content) ^ 0xFFFF
    board.inject_bytes(stuff(content + bytes([crc >> 8, crc & 0xFF])))
    link.read(0)
    kinds = [d for d, _ in events]
    assert kinds == ["tx", "bad", "rx"]
    assert events[0][1].type is FrameType.READ and events[2][1].type is FrameType.READ_DATA


def test_lost_answer_while_records_stream_still_times_out():
    """A streaming simulated board never goes quiet: the lost answer must still be noticed."""
    board = FakeBoard(rev_time=0.001, idle_limit=0.01)
    link = link_to(board)
    link.stream(True)
    link.write(REGISTERS["COMMAND"].address, [int(Command.BIAS_START)])
    board.drop_responses = 1
    assert link.read(0) == [MAGIC]
    assert link.counters["retries"] == 1 and link.pending_records > 0
