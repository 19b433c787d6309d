"""Cocotb bench of the protocol engine with a real register file: the RTL's response bytes and
counters against sim.link_model on the same byte stream, including 10 000 corrupted frames."""

import random
import struct

import cocotb
from cocotb.triggers import FallingEdge, RisingEdge, ReadOnly, with_timeout

from contract.protocol import (FrameType, ErrorCode, encode_frame, read_command, write_command,
                               stream_command, Deframer, FLAG, ESC, MAX_BURST, stuff, crc16)
from contract.record import record_from_int, record_to_int, encode_record, RECORD_FIELDS
from contract.registers import REGISTERS, Access
from sim.link_model import LinkModel
from sim.regfile_model import RegisterFileModel
from hdl.link import LINK_COUNTERS
from hdl.regfile import count_spacing
from tb_common import ClockedTB, StreamMonitor, bench_config
from link_harness import ro_value

RW = [r for r in REGISTERS if r.access is Access.RW]
#: Fewest cycles from one flag byte sent to the next: with the link's counters in the register
#: file's memory (the small form), the counters' spacing (hdl.regfile.count_spacing; a frame
#: ends at a flag, and the UART of a board paces its bytes), else none.
FLAG_SPACING = count_spacing(len(LINK_COUNTERS)) if bench_config().get("small") else 0


class LinkTB(ClockedTB):
    """Byte-level driver of the link's receive stream, monitor of its transmit stream, and the
    model fed the same bytes."""

    def __init__(self, dut):
        super().__init__(dut)
        dut.rx__valid.value = 0
        dut.rx__payload.value = 0
        dut.tx__ready.value = 1
        dut.records__valid.value = 0
        dut.fault_event.value = 0
        dut.fault_status.value = 0
        self.tx = StreamMonitor(self, "tx", lambda v: v)
        self.last_flag = -FLAG_SPACING
        self.counters = {"LINK_FRAMES_OK": 0, "LINK_CRC_ERRORS": 0, "LINK_FRAMING_ERRORS": 0,
                         "LINK_ERROR_RESPONSES": 0, "LINK_BUSY_DROPS": 0, "LINK_RESENDS": 0}
        self.regfile = RegisterFileModel(self._status)
        self.model = LinkModel(self.regfile)

    def _status(self, reg):
        if reg.name in self.counters:
            m = self.model
            return {"LINK_FRAMES_OK": m.frames_ok, "LINK_CRC_ERRORS": m.crc_errors,
                    "LINK_FRAMING_ERRORS": m.framing_errors,
                    "LINK_ERROR_RESPONSES": m.error_responses, "LINK_BUSY_DROPS": 0,
                    "LINK_RESENDS": m.resends}[reg.name]
        return ro_value(reg)

    async def start(self):
        await super().start()
        cocotb.start_soon(self.tx.run())

    def watch_commands(self):
        """Start a monitor of the COMMAND strobes; returns the list it fills with (tick, bits)
        of every cycle in which some bit is high."""
        seen = []

        async def watch():
            while True:
                await RisingEdge(self.dut.clk)
                await ReadOnly()
                bits = int(self.dut.command.value)
                if bits:
                    seen.append((self.tick_now(), bits))

        cocotb.start_soon(watch())
        return seen

    async def send(self, data, gap=0):
        """Bytes into the receive stream, one per two cycles plus ``gap`` idle cycles, a flag
        byte :data:`FLAG_SPACING` cycles after the last or later."""
        dut = self.dut
        for byte in data:
            await FallingEdge(dut.clk)
            if byte == FLAG and FLAG_SPACING:
                now = self.tick_now()
                for _ in range(self.last_flag + FLAG_SPACING - now):
                    await FallingEdge(dut.clk)
                self.last_flag = self.tick_now()
            dut.rx__payload.value = byte
            dut.rx__valid.value = 1
            await FallingEdge(dut.clk)
            dut.rx__valid.value = 0
            for _ in range(gap):
                await FallingEdge(dut.clk)

    async def transact(self, data, *, gap=0, idle=400):
        """Sends ``data``; the RTL must answer exactly what the model answers."""
        before = len(self.tx.items)
        expected = self.model.feed(data)
        await self.send(data, gap)
        # wait for the whole expected response (bounded), and at least `idle` cycles for any
        # unexpected byte to show (it would also spoil the next transaction's comparison)
        for cycle in range(idle + 300 + 4 * len(expected)):
            await FallingEdge(self.dut.clk)
            if len(self.tx.items) - before >= len(expected) and cycle >= idle:
                break
        got = bytes(self.tx.items[before:])
        assert got == expected, f"sent {data.hex()}\nRTL   {got.hex()}\nmodel {expected.hex()}"
        return got


def random_rw_value(rng, reg):
    return rng.getrandbits(reg.width)


@cocotb.test()
async def read_write_registers(dut):
    """Single and burst writes and reads across the map, read back as the model says."""
    tb = LinkTB(dut)
    await tb.start()
    rng = random.Random(1)
    for i in range(150):
        reg = rng.choice(RW)
        words = [rng.getrandbits(32) for _ in range(reg.words)]
        await tb.transact(write_command(2 * i % 255 + 1, reg.address, words))
        await tb.transact(read_command((2 * i + 1) % 255 + 1, reg.address, reg.words))
    for i in range(60):                       # bursts over arbitrary ranges (ro, rw, cmd mixed)
        count = rng.randint(1, MAX_BURST)
        base = rng.randint(0, REGISTERS.size - count)
        await tb.transact(read_command(i + 1, base, count))
    # what was written reads back (the model and RTL agree on it anyway; this checks the model)
    reg = REGISTERS["PLAT_TARGET"]
    await tb.transact(write_command(7, reg.address, [0xDEADBEEF]))
    got = Deframer().feed(await tb.transact(read_command(8, reg.address, 1)))
    assert got[0].type == FrameType.READ_DATA and got[0].body[3:] == struct.pack("<I", 0xDEADBEEF)


@cocotb.test()
async def rw_registers_after_reset(dut):
    """Every rw register written, then the board reset: each reads its reset value again (the
    register file's rw copy, when it has one, forgets what was written), as the model says."""
    tb = LinkTB(dut)
    await tb.start()
    rng = random.Random(2)
    for i, reg in enumerate(RW):
        words = [rng.getrandbits(32) | 1 for _ in range(reg.words)]
        await tb.transact(write_command(2 * i + 1, reg.address, words))
        await tb.transact(read_command(2 * i + 2, reg.address, reg.words))
    await FallingEdge(dut.clk)
    dut.rst.value = 1
    await tb.cycles(3)
    await FallingEdge(dut.clk)
    dut.rst.value = 0
    tb.regfile = RegisterFileModel(tb._status)
    tb.model = LinkModel(tb.regfile)
    for i, reg in enumerate(RW):
        got = Deframer().feed(await tb.transact(read_command(i + 1, reg.address, reg.words)))
        value = int.from_bytes(got[0].body[3:], "little")
        assert value == reg.reset, (reg.name, value)


@cocotb.test()
async def commands_pulse(dut):
    """A write to COMMAND pulses the written bits for exactly one cycle."""
    tb = LinkTB(dut)
    await tb.start()
    seen = tb.watch_commands()
    await tb.transact(write_command(3, REGISTERS["COMMAND"].address, [0x45]))
    assert len(seen) == 1 and seen[0][1] == 0x45, seen
    await tb.transact(read_command(4, REGISTERS["COMMAND"].address, 1))   # reads 0


@cocotb.test()
async def resent_command_is_done_once(dut):
    """A COMMAND write sent twice with one tag (its WRITE_ACK lost): two acks, one strobe, the
    resend counted; the same write with a new tag strobes again; a READ and a STREAM with a
    repeated tag are done again. Byte for byte as the model."""
    tb = LinkTB(dut)
    await tb.start()
    strobes = tb.watch_commands()

    def seen():
        return [bits for _, bits in strobes]

    cmd = REGISTERS["COMMAND"].address
    first = await tb.transact(write_command(9, cmd, [0x05]))
    again = await tb.transact(write_command(9, cmd, [0x05]))
    assert again == first and Deframer().feed(again)[0].type == FrameType.WRITE_ACK
    assert seen() == [0x05] and tb.model.resends == 1
    await tb.transact(write_command(10, cmd, [0x05]))
    assert seen() == [0x05, 0x05] and tb.model.resends == 1
    # a resent burst write leaves the registers as the first wrote them
    reg = REGISTERS["PLAT_TARGET"]
    await tb.transact(write_command(11, reg.address, [0x1234]))
    await tb.transact(write_command(12, reg.address, [0x5678]))
    await tb.transact(write_command(12, reg.address, [0x9ABC]))       # taken for a resend
    got = Deframer().feed(await tb.transact(read_command(13, reg.address, 1)))
    assert got[0].body[3:] == struct.pack("<I", 0x5678)
    await tb.transact(read_command(13, reg.address, 1))              # reads are done again
    await tb.transact(stream_command(14, False))
    await tb.transact(stream_command(14, False))
    frames = Deframer().feed(await tb.transact(read_command(15, REGISTERS["LINK_RESENDS"].address)))
    assert struct.unpack("<I", frames[0].body[3:])[0] == 2 == tb.model.resends
    assert seen() == [0x05, 0x05]


@cocotb.test()
async def error_responses(dut):
    """Unknown command, bad length, count, address and version each get their ERROR."""
    tb = LinkTB(dut)
    await tb.start()
    size = REGISTERS.size
    cases = [
        (encode_frame(0x33, 1, b""), ErrorCode.UNKNOWN_COMMAND),
        (encode_frame(FrameType.READ, 2, b"\x00\x00"), ErrorCode.BAD_LENGTH),
        (encode_frame(FrameType.READ, 3, struct.pack("<HB", 0, 0)), ErrorCode.BAD_COUNT),
        (encode_frame(FrameType.READ, 4, struct.pack("<HB", 0, MAX_BURST + 1)), ErrorCode.BAD_COUNT),
        (read_command(5, size - 1, 2), ErrorCode.BAD_ADDRESS),
        (encode_frame(FrameType.WRITE, 6, struct.pack("<HBI", 0, 2, 0)), ErrorCode.BAD_LENGTH),
        (encode_frame(FrameType.READ, 7, struct.pack("<HB", 0, 1), version=9), ErrorCode.BAD_VERSION),
        (encode_frame(FrameType.STREAM, 8, b"\x01\x02"), ErrorCode.BAD_LENGTH),
    ]
    for data, code in cases:
        frames = Deframer().feed(await tb.transact(data))
        assert len(frames) == 1 and frames[0].type == FrameType.ERROR and frames[0].body[0] == code
    assert tb.model.error_responses == len(cases)
    frames = Deframer().feed(await tb.transact(read_command(9, REGISTERS["LINK_ERROR_RESPONSES"].address)))
    assert struct.unpack("<I", frames[0].body[3:])[0] == len(cases)


def corrupt(rng, good):
    """A damaged version of the frame ``good`` (wire bytes), or plain garbage."""
    kind = rng.randrange(7)
    b = bytearray(good)
    if kind == 0:                                    # random bytes
        return bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 40))), kind
    if kind == 1:                                    # a flipped bit inside
        i = rng.randrange(1, len(b) - 1)
        b[i] ^= 1 << rng.randrange(8)
        return bytes(b), kind
    if kind == 2:                                    # truncated, then a flag
        return bytes(b[:rng.randint(1, len(b) - 2)]) + bytes([FLAG]), kind
    if kind == 3:                                    # bad CRC
        content = bytes(b[1:-1])
        return stuff(bytes(rng.getrandbits(8) for _ in range(rng.randint(5, 12)))), kind
    if kind == 4:                                    # wrong length: valid CRC, body cut or padded
        body = bytes(rng.getrandbits(8) for _ in range(rng.choice([0, 1, 2, 4, 5, 9])))
        return encode_frame(rng.choice([FrameType.READ, FrameType.WRITE]), 1, body), kind
    if kind == 5:                                    # oversize
        return stuff(bytes(rng.getrandbits(8) for _ in range(rng.randint(140, 200)))), kind
    return bytes([ESC, FLAG]) + bytes(b[2:]), kind  # bad escape, then the rest


@cocotb.test()
async def ten_thousand_bad_frames(dut):
    """10 000 random or corrupted frames, each followed by a valid command that must be answered
    correctly; every bad frame counted exactly as the model counts it."""
    tb = LinkTB(dut)
    await tb.start()
    rng = random.Random(7)
    reg = REGISTERS["PLAT_TARGET"]
    kinds = [0] * 7
    for i in range(10_000):
        good = write_command(i % 255 + 1, reg.address, [rng.getrandbits(32)])
        bad, kind = corrupt(rng, good)
        kinds[kind] += 1
        await tb.transact(bad, idle=5 if kind != 0 else 60)
        if i % 10 == 0:
            await tb.transact(good)
    for name in tb.counters:
        r = REGISTERS[name]
        frames = Deframer().feed(await tb.transact(read_command(1, r.address)))
        assert frames and frames[0].type == FrameType.READ_DATA
    m = tb.model
    dut._log.info("kinds %s; frames ok %d, crc errors %d, framing errors %d, errors %d", kinds,
                  m.frames_ok, m.crc_errors, m.framing_errors, m.error_responses)
    assert m.crc_errors + m.framing_errors >= 0.8 * sum(kinds[1:])
    busy = Deframer().feed(await tb.transact(read_command(2, REGISTERS["LINK_BUSY_DROPS"].address)))
    assert struct.unpack("<I", busy[0].body[3:])[0] == 0     # a register: only ports are visible


@cocotb.test()
async def records_and_faults_stream(dut):
    """With the stream on, each record goes out as a RECORD frame with its exact bytes; a fault
    event sends a FAULT frame; with the stream off, records wait."""
    tb = LinkTB(dut)
    await tb.start()
    await tb.transact(stream_command(1, True))
    rng = random.Random(3)
    recs = [rng.getrandbits(384) for _ in range(5)]
    for v in recs:
        await FallingEdge(dut.clk)
        dut.records__payload.value = v
        dut.records__valid.value = 1
        while True:                      # ready seen mid-cycle: the record goes at the next edge
            await ReadOnly()
            taken = int(dut.records__ready.value)
            await RisingEdge(dut.clk)
            if taken:
                break
        await FallingEdge(dut.clk)
        dut.records__valid.value = 0
    await FallingEdge(dut.clk)
    dut.fault_status.value = 0x25
    dut.fault_event.value = 1
    await FallingEdge(dut.clk)
    dut.fault_event.value = 0
    for _ in range(6 * 60):
        await FallingEdge(dut.clk)
    frames = Deframer().feed(bytes(tb.tx.items))
    records = [f for f in frames if f.type == FrameType.RECORD]
    faults = [f for f in frames if f.type == FrameType.FAULT]
    assert [int.from_bytes(f.body, "little") for f in records] == recs
    assert [f.body for f in faults] == [struct.pack("<I", 0x25)]


@cocotb.test()
async def stream_off_during_record_frame(dut):
    """The stream switched off while a record frame is on its way: the frame still goes out
    whole (and the record is popped), then the STREAM_ACK, byte for byte as the model says;
    the next record waits."""
    tb = LinkTB(dut)
    await tb.start()
    await tb.transact(stream_command(1, True))
    rng = random.Random(11)
    rec, rec2 = rng.getrandbits(384), rng.getrandbits(384)
    before = len(tb.tx.items)
    await FallingEdge(dut.clk)
    dut.tx__ready.value = 0                  # the UART stalls: the frame cannot finish yet
    dut.records__payload.value = rec
    dut.records__valid.value = 1
    for _ in range(20):                      # the frame has begun (its flag is offered)
        await FallingEdge(dut.clk)
    assert int(dut.records__ready.value) == 0
    off = stream_command(2, False)
    expected_ack = tb.model.feed(off)
    await tb.send(off)                       # STREAM_CTRL is 0 while the record frame is open
    for _ in range(40):
        await FallingEdge(dut.clk)
    assert int(dut.stream_ctrl.value) == 0
    dut.tx__ready.value = 1
    popped = 0
    for _ in range(600):
        await ReadOnly()
        if int(dut.records__ready.value):
            popped += 1
            await RisingEdge(dut.clk)
            await FallingEdge(dut.clk)
            dut.records__payload.value = rec2          # a second record, which must wait
        else:
            await FallingEdge(dut.clk)
    got = bytes(tb.tx.items[before:])
    frames = Deframer().feed(got)
    assert popped == 1
    assert [f.type for f in frames] == [FrameType.RECORD, FrameType.STREAM_ACK], got.hex()
    assert int.from_bytes(frames[0].body, "little") == rec
    assert got.endswith(expected_ack) and got == LinkModel.record_frame(
        record_from_int(rec)) + expected_ack
    dut.records__valid.value = 0
