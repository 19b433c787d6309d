"""The UART bench's lanes and testbench (tb_uart.py): the ports of each lane, clock and reset,
the transmitter's stream driver (:class:`TxSource`), the receiver's observer and scoreboard
(:class:`RxObserver`) and a whole receiver run against :class:`uart_line.ReceiverModel`
(:func:`run_rx`). Times are integer picoseconds of simulation time, as in :mod:`uart_line`.
"""

import random

import cocotb
from cocotb.triggers import RisingEdge, FallingEdge, ReadOnly, Timer

from tb_common import ClockedTB, StreamMonitor, bench_config
from uart_line import (PERIOD_PS, now_ps, until_ps, Recorder, drive_line, drive_ready,
                       ReceiverModel)
from uart_params import UART_SEED

MASK16 = 0xFFFF
LANE_SPECS = [tuple(spec) for spec in bench_config()["lanes"]]


class Lane:
    """The ports of one lane of the design (see ``test_uart.UARTLanes``)."""

    def __init__(self, dut, name, divisor, counters_init):
        self.name, self.divisor, self.counters_init = name, divisor, counters_init
        self.bit_ps = divisor * PERIOD_PS          # nominal bit period
        self.prefix_rx = f"{name}_rxdata"
        port = lambda suffix: getattr(dut, f"{name}_{suffix}")
        self.tx, self.busy, self.rx, self.loop = port("tx"), port("busy"), port("rx"), port("loop")
        self.tx_valid = port("txdata__valid")
        self.tx_ready = port("txdata__ready")
        self.tx_payload = port("txdata__payload")
        self.rx_valid = port("rxdata__valid")
        self.rx_ready = port("rxdata__ready")
        self.frame_error, self.overrun = port("frame_error"), port("overrun")
        self.frame_errors, self.overruns = port("frame_errors"), port("overruns")

    def __repr__(self):
        return f"lane {self.name} (divisor {self.divisor})"


class UartTB(ClockedTB):
    """Clock (simulator-side), reset, and the idle levels of every lane's inputs."""
    clock_impl = "gpi"

    def __init__(self, dut):
        super().__init__(dut)
        self.lanes = [Lane(dut, *spec) for spec in LANE_SPECS]
        for lane in self.lanes:
            lane.rx.value = 1
            lane.loop.value = 0
            lane.tx_valid.value = 0
            lane.tx_payload.value = 0
            lane.rx_ready.value = 1



# --- receiver runs -----------------------------------------------------------------------------

class RxObserver:
    """Everything one receiver puts out: bytes taken from ``data``, ``valid`` and strobe
    changes."""

    def __init__(self, tb, lane):
        self.lane = lane
        self.stream = StreamMonitor(tb, lane.prefix_rx, decode=int)
        cocotb.start_soon(self.stream.run())
        self.valid = Recorder(lane.rx_valid)
        self.frame_error = Recorder(lane.frame_error)
        self.overrun = Recorder(lane.overrun)

    def check(self, expected_bytes, frame_errors, overruns):
        lane = self.lane
        got = self.stream.items
        if got != expected_bytes:
            i = next((i for i, (a, b) in enumerate(zip(got, expected_bytes)) if a != b),
                     min(len(got), len(expected_bytes)))
            raise AssertionError(
                f"{lane}: {len(got)} bytes received, {len(expected_bytes)} expected; first "
                f"difference at byte {i}: got {[hex(b) for b in got[i:i + 4]]}, expected "
                f"{[hex(b) for b in expected_bytes[i:i + 4]]}")
        for name, rec, n in (("frame_error", self.frame_error, frame_errors),
                             ("overrun", self.overrun, overruns)):
            pulses = rec.pulses()
            assert len(rec.rises()) == len(pulses) == n, \
                f"{lane}: {len(rec.rises())} {name} strobes, {n} expected"
            assert all(w == PERIOD_PS for _, w in pulses), f"{lane}: {name} widths {pulses}"
        fe, ov = int(lane.frame_errors.value), int(lane.overruns.value)
        exp_fe = (lane.counters_init + frame_errors) & MASK16
        exp_ov = (lane.counters_init + overruns) & MASK16
        assert (fe, ov) == (exp_fe, exp_ov), \
            f"{lane}: counters (frame_errors, overruns) = {(fe, ov)}, expected {(exp_fe, exp_ov)}"
        assert not int(lane.rx_valid.value), f"{lane}: a byte is left waiting"


async def run_rx(dut, make_script, *, tail_bits=25):
    """Drive every lane's receiver with ``make_script(lane, rng)`` and check it against the
    model; returns ``{lane: (script, expected bytes, errors, overruns)}``."""
    tb = UartTB(dut)
    scripts = {lane: make_script(lane, random.Random(f"{UART_SEED}:{make_script.__name__}:"
                                                     f"{lane.name}"))
               for lane in tb.lanes}
    expected = {lane: ReceiverModel(lane.divisor).run(s.events) for lane, s in scripts.items()}
    await tb.start()
    observers = {lane: RxObserver(tb, lane) for lane in tb.lanes}
    t0 = now_ps()
    tasks = []
    for lane, s in scripts.items():
        tasks.append(cocotb.start_soon(drive_line(lane.rx, s.edges, t0)))
        if s.ready_marks:
            tasks.append(cocotb.start_soon(drive_ready(dut.clk, lane.rx_ready, s.ready_marks, t0)))
    for task in tasks:
        await task
    await until_ps(t0 + max(s.t + tail_bits * s.bit for s in scripts.values()))
    await ReadOnly()
    for lane, obs in observers.items():
        obs.check(*expected[lane])
    return {lane: (scripts[lane],) + tuple(expected[lane]) for lane in tb.lanes}


# --- transmitter runs --------------------------------------------------------------------------

class TxSource:
    """Feeds ``(byte, gap_cycles)`` items into a transmitter's ``data`` stream: ``valid`` drops
    for ``gap_cycles`` cycles before the byte (0: offered at once, back to back). Records the
    time each byte was offered (middle of a cycle) and taken (the clock edge of the handshake).
    Wakes only on handshake events, never per cycle."""

    def __init__(self, tb, lane):
        self.tb, self.lane = tb, lane
        self.offered, self.taken = [], []

    async def run(self, items):
        lane, clk = self.lane, self.tb.dut.clk
        for byte, gap in items:
            if gap:
                lane.tx_valid.value = 0
                await Timer(gap * PERIOD_PS, unit="ps")      # middle of a cycle again
            lane.tx_valid.value = 1
            lane.tx_payload.value = byte
            self.offered.append(now_ps())
            if not int(lane.tx_ready.value):
                await RisingEdge(lane.tx_ready)              # just after a clock edge
            await RisingEdge(clk)                            # the handshake edge
            self.taken.append((now_ps(), byte))
            await FallingEdge(clk)
        lane.tx_valid.value = 0
