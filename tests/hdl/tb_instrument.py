"""Cocotb bench of the whole board through its pins: a host speaking the protocol over the UART
line, and bench-side models of the bias table with its encoder and RLG, and of the platform's
stepper and encoder."""

import random
import struct

import cocotb
from cocotb.triggers import Timer, RisingEdge

from contract.protocol import (FrameType, Deframer, read_command, write_command, stream_command,
                               PROTOCOL_VERSION)
from contract.record import decode_record
from contract.registers import REGISTERS, MAGIC, GATEWARE_VERSION, Command, FaultBit
from contract.states import SeqState, MotionState, MOT_CAUSE_ESTOP
import sim.accumulator_model as acc_model
from contract.quadrature import channel_levels
from tb_common import ClockedTB, PERIOD_NS, uart_send, uart_receive, bench_config
from instrument_params import (FORMS, BIAS_CPR, BIAS_GAP, RLG_GAP, RLG_PER_REV, OVERRUN,
                               BAD_FRAMES)
import tb_link

#: The board's parameters, of the form the bench built (instrument_params.FORMS).
PARAMS = FORMS[bench_config()["form"]]
BIT_NS = PARAMS.uart_divisor * PERIOD_NS


class BoardTB(ClockedTB):
    """The board, a host on its UART pins, and the physical models on its other pins."""

    def __init__(self, dut):
        super().__init__(dut)
        for name in ("rlg_a", "rlg_b", "bias_a", "bias_b", "bias_z", "plat_a", "plat_b", "plat_z",
                     "estop", "plat_fault", "bias_fault"):
            getattr(dut, name).value = 0
        dut.uart_rx.value = 1
        self.deframer = Deframer()
        self.frames = []
        self.records = []
        self.faults = []
        self.tag = 0
        self.bias_pos = 1                      # the index state is 0: not there at reset
        self.rlg_pos = 0
        self.plat_pos = 5
        self.table_dir = 0                     # the direction the table actually turns
        self.plat_steps = 0

    async def start(self):
        await super().start()
        self._set_quad("bias", self.bias_pos, index=True)
        self._set_quad("plat", self.plat_pos)
        cocotb.start_soon(self._uart_monitor())
        await self.cycles(20)

    # ---------------- host side ----------------
    async def _send(self, data):
        await uart_send(self.dut.uart_rx, data, bit_ns=BIT_NS)

    async def _uart_monitor(self):
        while True:
            byte = await uart_receive(self.dut.uart_tx, bit_ns=BIT_NS)
            for frame in self.deframer.feed(bytes([byte])):
                if frame.type == FrameType.RECORD:
                    self.records.append(decode_record(frame.body))
                elif frame.type == FrameType.FAULT:
                    self.faults.append(struct.unpack("<I", frame.body)[0])
                else:
                    self.frames.append(frame)

    async def request(self, data, *, timeout_us=400):
        """Sends a command frame and returns the response carrying the current tag; responses
        with another tag (to earlier frames) are passed over, as a host does."""
        before = len(self.frames)
        await self._send(data)
        for _ in range(timeout_us):
            await Timer(1, unit="us")
            for frame in self.frames[before:]:
                if frame.tag == self.tag:
                    return frame
        raise AssertionError(f"no response to {data.hex()}")

    async def read(self, name):
        reg = REGISTERS[name]
        self.tag = (self.tag + 1) & 0xFF
        frame = await self.request(read_command(self.tag, reg.address, reg.words))
        assert frame.type == FrameType.READ_DATA, frame
        words = struct.unpack(f"<{reg.words}I", frame.body[3:])
        value = sum(w << (32 * i) for i, w in enumerate(words)) & ((1 << reg.width) - 1)
        if reg.signed and value >> (reg.width - 1):
            value -= 1 << reg.width
        return value

    async def write(self, name, value):
        reg = REGISTERS[name]
        self.tag = (self.tag + 1) & 0xFF
        words = [(value >> (32 * i)) & 0xFFFF_FFFF for i in range(reg.words)]
        frame = await self.request(write_command(self.tag, reg.address, words))
        assert frame.type == FrameType.WRITE_ACK, frame

    async def command(self, bits):
        await self.write("COMMAND", int(bits))

    # ---------------- physical models ----------------
    def _set_quad(self, group, pos, index=False):
        a, b = channel_levels(pos)
        getattr(self.dut, f"{group}_a").value = a
        getattr(self.dut, f"{group}_b").value = b
        if index:
            self.dut.bias_z.value = int(pos % BIAS_CPR == 0)

    async def bias_table(self):
        """Turns while the motor is enabled, in the commanded direction; on a reversal it coasts
        OVERRUN counts on before turning back (so it crosses the mark back)."""
        dut = self.dut
        coast = 0
        while True:
            await Timer(BIAS_GAP * PERIOD_NS, unit="ns")
            if not int(dut.bias_en.value):
                self.table_dir = 0
                continue
            commanded = 1 if int(dut.bias_dir.value) else -1
            if self.table_dir == 0:
                self.table_dir = commanded
            elif commanded != self.table_dir:
                coast += 1
                if coast > OVERRUN:
                    self.table_dir, coast = commanded, 0
                    continue
            self.bias_pos += self.table_dir
            self._set_quad("bias", self.bias_pos, index=True)

    async def rlg(self):
        """Counts at the table's rate in its direction, plus one extra count in the middle of
        every 97th slot (the 'Earth rate')."""
        n = 0
        while True:
            if n % 97 == 96 and self.table_dir:
                await Timer(RLG_GAP // 2 * PERIOD_NS, unit="ns")
                self.rlg_pos += 1
                self._set_quad("rlg", self.rlg_pos)
                await Timer((RLG_GAP - RLG_GAP // 2) * PERIOD_NS, unit="ns")
            else:
                await Timer(RLG_GAP * PERIOD_NS, unit="ns")
            if self.table_dir:
                n += 1
                self.rlg_pos += self.table_dir
                self._set_quad("rlg", self.rlg_pos)

    async def stepper(self, *, ratio=1, stall_after=None):
        """One encoder count per ``ratio`` steps, in the direction of plat_dir; stops counting
        after ``stall_after`` steps (a stall)."""
        dut = self.dut
        acc = 0
        while True:
            await RisingEdge(dut.plat_step)
            self.plat_steps += 1
            if stall_after is not None and self.plat_steps > stall_after:
                continue
            acc += 1
            if acc >= ratio:
                acc = 0
                await Timer(2 * PERIOD_NS, unit="ns")
                self.plat_pos += 1 if int(dut.plat_dir.value) else -1
                self._set_quad("plat", self.plat_pos)


@cocotb.test()
async def identify(dut):
    """The identification registers read what the gateware was built with."""
    tb = BoardTB(dut)
    await tb.start()
    assert await tb.read("MAGIC") == MAGIC
    assert await tb.read("PROTOCOL_VERSION") == PROTOCOL_VERSION
    assert await tb.read("GATEWARE_VERSION") == GATEWARE_VERSION
    assert await tb.read("BUILD_HASH") == PARAMS.build_hash
    assert await tb.read("CLOCK_HZ") == PARAMS.clock_hz
    assert await tb.read("BOARD_FLAGS") == PARAMS.board_flags
    t0 = await tb.read("TIMEBASE")
    t1 = await tb.read("TIMEBASE")
    assert 0 < t1 - t0 < 20_000


async def run_bias(tb, *, turns, revs):
    dut = tb.dut
    cocotb.start_soon(tb.bias_table())
    cocotb.start_soon(tb.rlg())
    await tb.write("BIAS_CPR", BIAS_CPR)
    await tb.write("MARK_POS", 7)
    await tb.write("BIAS_TURNS", turns)
    await tb.write("BIAS_MARK_TIMEOUT", 3 * BIAS_CPR * BIAS_GAP)
    frame = await tb.request(stream_command(tb.tag, True))
    assert frame.type == FrameType.STREAM_ACK and frame.body == b"\x01"
    await tb.command(Command.BIAS_START)
    await Timer(revs * BIAS_CPR * BIAS_GAP * PERIOD_NS, unit="ns")


@cocotb.test()
async def bias_runs_and_records_stream(dut):
    """Configure, start the bias: records arrive with consecutive sequence numbers, the table
    turns `turns` whole revolutions each way, reversing at the mark."""
    tb = BoardTB(dut)
    await tb.start()
    turns = 2
    await run_bias(tb, turns=turns, revs=14)
    recs = tb.records
    assert len(recs) >= 10, len(recs)
    assert [r["seq"] for r in recs] == list(range(recs[0]["seq"], recs[0]["seq"] + len(recs)))
    assert not any(r["lost"] for r in recs)
    deltas = [r["bias_delta"] for r in recs[1:]]
    assert set(deltas) <= {BIAS_CPR, -BIAS_CPR, 0} and 0 in deltas and -BIAS_CPR in deltas
    # between two turnaround crossings (delta 0) there are exactly `turns` whole revolutions
    zeros = [i for i, d in enumerate(deltas) if d == 0]
    for a, b in zip(zeros, zeros[1:]):
        assert b - a == turns + 1, deltas
    # the RLG's input part per revolution is the 'Earth rate' of the model, in both directions
    for r0, r1 in zip(recs, recs[1:]):
        if r1["bias_delta"] and not r1["first"]:
            increment = r1["rlg_mark"] - r0["rlg_mark"] - RLG_PER_REV * (r1["bias_delta"] // BIAS_CPR)
            assert abs(increment - RLG_PER_REV / 97) <= 1.2, increment
    bias = REGISTERS["BIAS_STATUS"].unpack(await tb.read("BIAS_STATUS"))
    assert bias["state"] in (SeqState.FORWARD, SeqState.BACKWARD), bias
    # the contract's bitfields: the motor runs, in the state's direction, no fault
    assert bias["motor_en"] == 1 and bias["motor_dir"] == (bias["state"] == SeqState.FORWARD)
    assert bias["fault"] == bias["fault_cause"] == 0 and bias["turn"] <= turns + 1, bias
    assert await tb.read("BIAS_REVERSALS") >= 3
    await tb.command(Command.BIAS_STOP)
    bias = REGISTERS["BIAS_STATUS"].unpack(await tb.read("BIAS_STATUS"))
    assert bias["state"] == SeqState.IDLE and bias["motor_en"] == 0, bias


@cocotb.test()
async def accumulator_matches_model(dut):
    """A dwell of N samples through the hardware accumulator equals the Python reference on the
    same records, bit for bit."""
    tb = BoardTB(dut)
    await tb.start()
    n, m = 7, 3
    await tb.write("ACC_N", n)
    await tb.write("ACC_M", m)
    k_fixed = RLG_PER_REV << 16
    await tb.write("ACC_K", k_fixed)
    await run_bias(tb, turns=3, revs=3)
    await tb.command(Command.ACC_START)
    await Timer((n + 3) * BIAS_CPR * BIAS_GAP * PERIOD_NS, unit="ns")
    status = REGISTERS["ACC_STATUS"].unpack(await tb.read("ACC_STATUS"))
    assert status["done"] and not status["busy"] and status["count"] == n, status
    first = await tb.read("ACC_FIRST_SEQ")
    by_seq = {r["seq"]: r for r in tb.records}
    dwell = [by_seq[first + i] for i in range(n + 1)]
    expected = acc_model.accumulate(dwell, n=n, m=m, k_fixed=k_fixed, bias_cpr=BIAS_CPR)
    for field, reg in (("sum_a", "ACC_SUM_A"), ("sum_d", "ACC_SUM_D"), ("start_a", "ACC_START_A"),
                       ("end_a", "ACC_END_A"), ("start_d", "ACC_START_D"), ("end_d", "ACC_END_D")):
        assert await tb.read(reg) == expected[field], (reg, expected[field])


async def setup_motion(tb, *, target, steps):
    await tb.write("PLAT_TARGET", target)
    await tb.write("PLAT_MOVE_STEPS", steps)
    await tb.write("PLAT_V_MAX", (1 << 32) // 40)          # a step every 40 ticks at cruise
    await tb.write("PLAT_V_APPROACH", (1 << 32) // 200)
    await tb.write("PLAT_ACCEL", (1 << 48) // 40 // 2000)  # 2000 ticks to cruise
    await tb.write("PLAT_TOLERANCE", 1)
    await tb.write("PLAT_SETTLE", 2000)
    await tb.write("PLAT_TIMEOUT", 400_000)
    await tb.write("PLAT_FOLLOW_STEPS", 50)


@cocotb.test()
async def platform_move_settles(dut):
    """A move with a gear-ratio error reaches its target through the approach and settles."""
    tb = BoardTB(dut)
    await tb.start()
    cocotb.start_soon(tb.stepper())
    start = tb.plat_pos                                      # the board counts from 0 here
    target = 300
    await setup_motion(tb, target=target, steps=290)         # the host's ratio is 3 % short
    await tb.command(Command.PLAT_GO)
    plat = REGISTERS["PLAT_STATUS"]
    for _ in range(100):
        await Timer(20, unit="us")
        status = plat.unpack(await tb.read("PLAT_STATUS"))
        if status["state"] == MotionState.DONE or status["fault"]:
            break
    assert status["state"] == MotionState.DONE and status["settled"], status
    # holding torque in DONE; the move went up (dir 1: the encoder counts up, no dir_invert)
    assert status["enable"] and not status["moving"] and status["dir"] == 1, status
    assert abs(tb.plat_pos - start - target) <= 1
    assert abs(await tb.read("PLAT_ERROR")) <= 1
    assert await tb.read("PLAT_COUNT") == tb.plat_pos - start


@cocotb.test()
async def estop_stops_platform(dut):
    """E-stop in the middle of a move: no step after it, FAULT until cleared."""
    tb = BoardTB(dut)
    await tb.start()
    cocotb.start_soon(tb.stepper())
    await setup_motion(tb, target=2000, steps=2000)
    await tb.command(Command.PLAT_GO)
    await Timer(30, unit="us")
    assert tb.plat_steps > 10
    dut.estop.value = 1
    await Timer(60, unit="ns")                     # synchronizer + a couple of cycles
    steps = tb.plat_steps
    await Timer(20, unit="us")
    assert tb.plat_steps == steps, "steps after the e-stop"
    plat = REGISTERS["PLAT_STATUS"]
    status = plat.unpack(await tb.read("PLAT_STATUS"))
    assert status["fault"] and status["state"] == MotionState.FAULT, status
    assert status["fault_cause"] & MOT_CAUSE_ESTOP and not status["enable"], status
    assert int(dut.plat_en.value) == 0
    assert (await tb.read("FAULT_STATUS")) & FaultBit.ESTOP
    assert tb.faults[0] & FaultBit.ESTOP and any(f & FaultBit.PLAT_FAULT for f in tb.faults)
    dut.estop.value = 0
    await Timer(1, unit="us")
    await tb.command(Command.CLEAR_FAULTS)
    assert not plat.unpack(await tb.read("PLAT_STATUS"))["fault"]


@cocotb.test()
async def bad_frames_through_the_pins(dut):
    """Corrupted frames on the UART line are dropped and counted; the next valid command is
    answered correctly every time."""
    tb = BoardTB(dut)
    await tb.start()
    rng = random.Random(11)
    reg = REGISTERS["PLAT_TARGET"]
    bad_crc = bad_framing = 0
    for i in range(BAD_FRAMES):
        value = rng.getrandbits(32)
        good = write_command(0, reg.address, [value])
        bad, kind = tb_link.corrupt(rng, good)
        await tb._send(bad)
        await Timer(2, unit="us")
        if i % 5 == 0:
            await tb.write("PLAT_TARGET", value)
            assert (await tb.read("PLAT_TARGET")) & 0xFFFF_FFFF == value
    crc = await tb.read("LINK_CRC_ERRORS")
    framing = await tb.read("LINK_FRAMING_ERRORS")
    assert crc + framing >= 0.8 * BAD_FRAMES * 6 / 7, (crc, framing)
    assert await tb.read("LINK_UART_ERRORS") == 0


@cocotb.test()
async def uart_frame_errors_are_counted(dut):
    """Bytes with a low stop bit on the UART line are dropped and counted, each once, in
    LINK_UART_ERRORS.frame_errors (in the small form in the register file's block RAM); no
    overrun; the next command is answered."""
    tb = BoardTB(dut)
    await tb.start()
    reg = REGISTERS["LINK_UART_ERRORS"]
    assert reg.unpack(await tb.read("LINK_UART_ERRORS")) == {"frame_errors": 0, "overruns": 0}
    bad = 7
    for i in range(bad):
        byte = 0x55 ^ i
        for bit in [0] + [(byte >> k) & 1 for k in range(8)] + [0]:     # the stop bit low
            dut.uart_rx.value = bit
            await Timer(BIT_NS, unit="ns")
        dut.uart_rx.value = 1
        await Timer(2 * BIT_NS, unit="ns")
    assert reg.unpack(await tb.read("LINK_UART_ERRORS")) == {"frame_errors": bad, "overruns": 0}
    await tb.write("PLAT_TARGET", 0x1234_5678)
    assert await tb.read("PLAT_TARGET") == 0x1234_5678
