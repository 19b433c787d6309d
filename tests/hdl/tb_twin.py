"""Cocotb bench of the twin: the real board wired to the instrument emulator (twin_top.TwinTop),
driven by a host over the UART pins with the real protocol, and an RLG input rate changed once
per physics step.

The bench configures the board, starts the bias sequencer, and after so many records starts a
platform move, an accumulator dwell, a stop and a restart of the bias; it collects the RECORD
frames from the TX pin and reads the accumulator's results at the end. It logs what the board
model needs to replay the run exactly (the cycle of every command strobe, probed at the register file's
``command`` output, and of every rate change) and writes it, with the records and the run time,
as JSON to the file named by the bench configuration (``log``). test_twin.py replays it on the
board model and compares the records.
"""

import json
import math
import struct
import time

import cocotb
from cocotb.triggers import Timer, RisingEdge, First, ReadOnly

from contract.protocol import FrameType, Deframer, read_command, write_command, stream_command
from contract.record import decode_record
from contract.registers import REGISTERS, Command
from tb_common import ClockedTB, PERIOD_NS, uart_send, uart_receive, bench_config
import twin_params as P

M64 = (1 << 64) - 1
BIT_NS = P.PARAMS.uart_divisor * PERIOD_NS


class TwinTB(ClockedTB):
    """Board plus emulator, a host on the UART pins, a log of every input's cycle."""
    clock_impl = "gpi"

    def __init__(self, dut):
        super().__init__(dut)
        for name in ("estop", "plat_fault", "bias_fault", "plat_stall", "rlg_rate"):
            getattr(dut, name).value = 0
        dut.uart_rx.value = 1
        self.deframer = Deframer()
        self.frames, self.records, self.faults = [], [], []
        self.tag = 0
        self.log = {"commands": [], "rates": [], "drive": [], "writes": []}

    def edge_tick(self):
        """The tick whose cycle starts at the present rising edge."""
        return math.ceil((cocotb.utils.get_sim_time("ns") - self.t0_ns) / PERIOD_NS)

    async def start(self, reset_cycles=4):
        """Clock and reset as :meth:`ClockedTB.start` (the clock in the simulator interface),
        then the bench's monitors."""
        await super().start(reset_cycles)
        cocotb.start_soon(self._uart_monitor())
        cocotb.start_soon(self._watch_commands())
        cocotb.start_soon(self._watch_drive())
        cocotb.start_soon(self._watch_steps())

    # --- monitors ----------------------------------------------------------------------------
    async def _watch_commands(self):
        """Every COMMAND strobe as (cycle in which the blocks see it, bits)."""
        sig = self.dut.inst.command
        while True:
            await sig.value_change
            bits = int(sig.value)
            if bits:
                self.log["commands"].append((self.edge_tick(), bits))

    async def _watch_drive(self):
        """The bias motor outputs as (cycle from which they show, en, dir)."""
        dut = self.dut
        last = (0, 0)
        while True:
            await First(dut.bias_en.value_change, dut.bias_dir.value_change)
            now = (int(dut.bias_en.value), int(dut.bias_dir.value))
            if now != last:
                self.log["drive"].append((self.edge_tick(), *now))
                last = now

    async def _watch_steps(self):
        """Every rising edge of the platform step output as (cycle it shows in, dir, en)."""
        dut = self.dut
        steps = self.log["steps"] = []
        while True:
            await RisingEdge(dut.plat_step)
            tick = self.edge_tick()
            await ReadOnly()                   # dir and en settled in the same time step
            steps.append((tick, int(dut.plat_dir.value), int(dut.plat_en.value)))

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

    # --- host ----------------------------------------------------------------------------------
    async def _send(self, data):
        await uart_send(self.dut.uart_rx, data, bit_ns=BIT_NS)

    async def request(self, data, *, timeout_ticks=20_000):
        """Sends a command frame, returns the response with the current tag."""
        before = len(self.frames)
        await self._send(data)
        for _ in range(timeout_ticks // 100):
            await Timer(100 * PERIOD_NS, unit="ns")
            for frame in self.frames[before:]:
                if frame.tag == self.tag:
                    return frame
        raise AssertionError(f"no response to {data.hex()}")

    async def write(self, name, value):
        reg = REGISTERS[name]
        self.tag = (self.tag + 1) & 0xFF
        value &= (1 << reg.width) - 1
        words = [(value >> (32 * i)) & 0xFFFF_FFFF for i in range(reg.words)]
        frame = await self.request(write_command(self.tag, reg.address, words))
        assert frame.type == FrameType.WRITE_ACK, frame
        self.log["writes"].append((self.tick_now(), name, value))

    async def read(self, name):
        """A register's raw value (unsigned, all its words)."""
        reg = REGISTERS[name]
        self.tag = (self.tag + 1) & 0xFF
        frame = await self.request(read_command(self.tag, reg.address, reg.words))
        assert frame.type == FrameType.READ_DATA, frame
        words = struct.unpack(f"<{reg.words}I", frame.body[3:])
        return sum(w << (32 * i) for i, w in enumerate(words)) & ((1 << reg.width) - 1)

    async def command(self, bits):
        await self.write("COMMAND", int(bits))

    async def stream(self, enable):
        self.tag = (self.tag + 1) & 0xFF
        frame = await self.request(stream_command(self.tag, enable))
        assert frame.type == FrameType.STREAM_ACK and frame.body == bytes([int(enable)])

    # --- physics -------------------------------------------------------------------------------
    async def drive_rate(self, schedule):
        """``rlg_rate`` = r from the middle of cycle ``tick`` on, for each ``(tick, r)``."""
        for tick, r in schedule:
            await self.until_tick(tick)
            self.dut.rlg_rate.value = r & M64
            self.log["rates"].append((self.tick_now(), r))


@cocotb.test()
async def twin_run(dut):
    """Configure over the UART, start the bias, move the platform, one accumulator dwell, stop
    and restart the bias: collect records and log every input's cycle for the model's replay."""
    wall0 = time.perf_counter()
    tb = TwinTB(dut)
    await tb.start()
    cocotb.start_soon(tb.drive_rate(P.rate_schedule()))
    await tb.write("BIAS_CPR", P.BIAS_CPR)
    await tb.write("MARK_POS", P.MARK_POS)
    await tb.write("BIAS_TURNS", P.BIAS_TURNS)
    await tb.write("BIAS_MARK_TIMEOUT", P.BIAS_MARK_TIMEOUT)
    for name, value in {**P.PLATFORM, **P.ACC}.items():
        await tb.write(name, value)
    await tb.stream(True)
    await tb.command(Command.BIAS_START)
    while len(tb.records) < P.PLAT_GO_AFTER:
        await Timer(1000 * PERIOD_NS, unit="ns")
    await tb.command(Command.PLAT_GO)
    while len(tb.records) < P.ACC_START_AFTER:
        await Timer(1000 * PERIOD_NS, unit="ns")
    await tb.command(Command.ACC_START)
    while len(tb.records) < P.STOP_AFTER:
        await Timer(1000 * PERIOD_NS, unit="ns")
    await Timer(P.STOP_DELAY * PERIOD_NS, unit="ns")
    await tb.command(Command.BIAS_STOP)
    await Timer(P.RESTART_TICKS * PERIOD_NS, unit="ns")
    await tb.command(Command.BIAS_START)
    await tb.until_tick(P.END_TICK + P.DRAIN_TICKS)
    acc = {name: await tb.read(name) for name in P.ACC_RESULTS}
    wall = time.perf_counter() - wall0
    ticks = tb.tick_now()

    assert not tb.faults, [hex(f) for f in tb.faults]
    cmds = [bits for _, bits in tb.log["commands"]]
    assert cmds == [Command.BIAS_START, Command.PLAT_GO, Command.ACC_START, Command.BIAS_STOP,
                    Command.BIAS_START], cmds
    assert REGISTERS["ACC_STATUS"].unpack(acc["ACC_STATUS"])["done"], \
        f"accumulator not done: {acc['ACC_STATUS']:#x}"
    # the sequencer's motor outputs follow its start strobe by one cycle
    assert tb.log["drive"][0] == (tb.log["commands"][0][0] + 1, 1, 1), tb.log["drive"][:2]
    assert [t for t, _ in tb.log["rates"]] == [t for t, _ in P.rate_schedule()][:len(tb.log["rates"])]
    sim_s = ticks / P.CLOCK_HZ
    dut._log.info("RTL bench: %d records, %.3f s simulated in %.1f s wall: %.4f simulated s "
                  "per wall s (%.0f cycles/s)", len(tb.records), sim_s, wall, sim_s / wall,
                  ticks / wall)
    out = {**tb.log, "records": tb.records, "acc": acc, "ticks": ticks, "wall_s": wall}
    with open(bench_config()["log"], "w") as f:
        json.dump(out, f)
