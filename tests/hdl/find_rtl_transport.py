"""The host's byte device on the RTL bench's UART pins: blocking host code, in a thread started
with :func:`cocotb.task.bridge`, talks to the board in Verilator through coroutines it calls
with :func:`cocotb.task.resume`.

:class:`UartHost` is the bench side: a driver that sends queued host bytes on the board's RX pin
(8N1, one ``Timer`` per run of equal bits), a monitor that samples the board's TX pin in the
middle of each bit and keeps the bytes for the host, and a log of what the board model needs:
every register write (tick of its WRITE_ACK, register name, value) and every RECORD / FAULT
frame the board sent. :class:`RtlDevice` is the host side: a byte device as ``docs/twin.md`` §3
defines it (``write(data)``, ``read(size)``; a read with nothing pending runs the simulation
until bytes arrive or ``idle_ticks`` pass), so the host opens it with
``host.board.open_board(device=...)`` and the link counts empty reads, not wall seconds.
"""

import struct

import cocotb
from cocotb.task import resume
from cocotb.triggers import Event, First, Timer

from contract.protocol import Deframer, FrameType
from contract.record import decode_record
from contract.registers import REGISTERS
from tb_common import PERIOD_NS, uart_receive

__all__ = ["UartHost", "RtlDevice"]

_BY_ADDRESS = {reg.address: reg for reg in REGISTERS}


class UartHost:
    """UART host on ``dut.uart_rx`` / ``dut.uart_tx`` of a :class:`tb_common.ClockedTB`
    ``tb``; ``bit_ns``: one bit time, ns."""

    def __init__(self, tb, *, bit_ns):
        self.tb = tb
        self.bit_ns = bit_ns
        self.tx = bytearray()           # host -> board, not yet sent
        self.rx = bytearray()           # board -> host, not yet read
        self.tx_event, self.rx_event = Event(), Event()
        self.out_deframer, self.in_deframer = Deframer(), Deframer()
        self.pending_writes = {}        # tag -> (address, words)
        self.writes = []                # (tick, name, value) at the WRITE_ACK
        self.records, self.faults = [], []
        self.bytes_out = self.bytes_in = 0

    def start(self):
        self.tb.dut.uart_rx.value = 1
        cocotb.start_soon(self._driver())
        cocotb.start_soon(self._monitor())

    # --- the host's side (called through resume) ---------------------------------------------
    async def host_write(self, data):
        """Queue ``data`` for the board's RX pin (returns at once, as a serial port does)."""
        for frame in self.out_deframer.feed(data):
            if frame.type == FrameType.WRITE:
                addr, count = struct.unpack_from("<HB", frame.body)
                words = struct.unpack_from(f"<{count}I", frame.body, 3)
                self.pending_writes[frame.tag] = (addr, words)
        self.tx += data
        self.tx_event.set()

    async def host_read(self, size, idle_ticks):
        """Up to ``size`` bytes from the board: waits up to ``idle_ticks`` for the first, then
        takes what keeps arriving (a gap of two byte times ends it)."""
        if not self.rx:
            self.rx_event.clear()
            await First(self.rx_event.wait(), Timer(idle_ticks * PERIOD_NS, unit="ns"))
        while self.rx and len(self.rx) < size:
            n = len(self.rx)
            await Timer(20 * self.bit_ns, unit="ns")
            if len(self.rx) == n:
                break
        out = bytes(self.rx[:size])
        del self.rx[:size]
        return out

    # --- pins ----------------------------------------------------------------------------------
    async def _driver(self):
        pin = self.tb.dut.uart_rx
        while True:
            if not self.tx:
                self.tx_event.clear()
                await self.tx_event.wait()
            data = bytes(self.tx)
            self.tx.clear()
            bits = []
            for byte in data:
                bits += [0] + [(byte >> i) & 1 for i in range(8)] + [1]
            i = 0
            while i < len(bits):
                j = i
                while j < len(bits) and bits[j] == bits[i]:
                    j += 1
                pin.value = bits[i]
                await Timer((j - i) * self.bit_ns, unit="ns")
                i = j
            self.bytes_out += len(data)

    async def _monitor(self):
        while True:
            byte = await uart_receive(self.tb.dut.uart_tx, bit_ns=self.bit_ns)
            self.rx.append(byte)
            self.bytes_in += 1
            self.rx_event.set()
            for frame in self.in_deframer.feed(bytes([byte])):
                self._log(frame)

    def _log(self, frame):
        if frame.type == FrameType.RECORD:
            self.records.append(decode_record(frame.body))
        elif frame.type == FrameType.FAULT:
            self.faults.append(struct.unpack("<I", frame.body)[0])
        elif frame.type == FrameType.WRITE_ACK and frame.tag in self.pending_writes:
            addr, words = self.pending_writes.pop(frame.tag)
            reg = _BY_ADDRESS[addr]
            assert len(words) == reg.words, (reg.name, words)
            value = sum(w << (32 * i) for i, w in enumerate(words)) & ((1 << reg.width) - 1)
            self.writes.append((self.tb.tick_now(), reg.name, value))


class RtlDevice:
    """The host's byte device (``docs/twin.md`` §3) on a :class:`UartHost`; call it only from a
    thread started with :func:`cocotb.task.bridge`."""

    def __init__(self, uart, *, idle_ticks):
        self.idle_ticks = int(idle_ticks)
        self._write = resume(uart.host_write)
        self._read = resume(uart.host_read)

    def write(self, data):
        self._write(bytes(data))

    def read(self, size):
        return self._read(int(size), self.idle_ticks)
