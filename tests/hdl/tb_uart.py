"""Cocotb bench of the 8N1 UART (:mod:`hdl.uart`): transmitter and receiver of every lane of
:data:`uart_params.UART_LANES`, all in one design and exercised at once.

Everything here is written at bit level with simulation-time waits of whole edges, not per
cycle: a line *script* (:class:`LineScript`) turns events (frames with a good or bad stop bit,
idle time, short low pulses, breaks, changes of the receiver's ``ready``) into the edges of a
sender with a given bit-rate error and edge jitter, driven on the receiver's pin at their times
(:func:`drive_line`); a :class:`Recorder` keeps every change of a line with its time, and
:func:`decode_frames` is an independent line monitor that decodes frames from those changes by
mid-bit sampling. The references are the events themselves, through a transaction-level model
of the receiver's contract (:class:`ReceiverModel`: which bytes come out, how many framing
errors and overruns), and for the transmitter the exact waveform that the handshake times imply
(every bit ``divisor`` cycles, from the clock edge that took the byte).

Times are integer picoseconds of simulation time (the simulator's precision).
"""

import bisect
import random

import cocotb
from cocotb.clock import Clock
from cocotb.simtime import get_sim_time
from cocotb.triggers import RisingEdge, FallingEdge, ReadOnly, Timer

from contract.params import SYNC_STAGES
from tb_common import ClockedTB, StreamMonitor, bench_config, PERIOD_NS
from uart_params import (UART_SEED, LOOPBACK_BYTES, BAUD_BYTES, BAUD_ERRORS, LINE_JITTER,
                         DEFAULT_JITTER)

PERIOD_PS = PERIOD_NS * 1000
MASK16 = 0xFFFF
LANE_SPECS = [tuple(spec) for spec in bench_config()["lanes"]]


def now_ps():
    return round(get_sim_time("ps"))


async def until_ps(target):
    """Wait until simulation time ``target`` (ps, rounded to a whole ps)."""
    target = round(target)
    now = now_ps()
    if target < now:
        raise AssertionError(f"time {target} ps is in the past (now {now} ps)")
    if target > now:
        await Timer(target - now, unit="ps")


def jitter_of(divisor):
    return LINE_JITTER.get(divisor, DEFAULT_JITTER)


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

    def __init__(self, dut):
        super().__init__(dut)
        self.lanes = [Lane(dut, *spec) for spec in LANE_SPECS]
        for lane in self.lanes:
            lane.rx.value = 1
            lane.loop.value = 0
            lane.tx_valid.value = 0
            lane.tx_payload.value = 0
            lane.rx_ready.value = 1

    async def start(self, reset_cycles=4):
        dut = self.dut
        dut.rst.value = 1
        Clock(dut.clk, PERIOD_NS, unit="ns", impl="gpi").start()
        for _ in range(reset_cycles):
            await RisingEdge(dut.clk)
        await FallingEdge(dut.clk)    # middle of cycle 0
        dut.rst.value = 0
        self.t0_ns = get_sim_time("ns")


# --- line level: recorder, decoder, driver -----------------------------------------------------

class Recorder:
    """Every change of a one-bit signal, as ``[(time_ps, level)]``, from its start on."""

    def __init__(self, signal):
        self.signal = signal
        self.initial = int(signal.value)
        self.changes = []
        cocotb.start_soon(self._run())

    async def _run(self):
        while True:
            await self.signal.value_change
            self.changes.append((now_ps(), int(self.signal.value)))

    def rises(self):
        return [t for t, level in self.changes if level]

    def pulses(self):
        """``[(rise_ps, width_ps)]`` of the high pulses that have ended."""
        out, rise = [], None
        for t, level in self.changes:
            if level:
                rise = t
            elif rise is not None:
                out.append((rise, t - rise))
                rise = None
        return out


def level_at(changes, t, initial=1):
    """Level of a line with changes ``[(time, level)]`` at time ``t``."""
    i = bisect.bisect_right(changes, (t, 2))
    return changes[i - 1][1] if i else initial


def decode_frames(changes, bit_ps, t_end, initial=1):
    """The line monitor: 8N1 frames on a line from its changes, as ``[(start_ps, byte, stop)]``.

    Finds each falling edge while idle (a start edge), samples the ten bits at their middles
    ``start + (k + 1/2) * bit_ps`` and looks for the next start edge from the middle of the stop
    bit on. Frames that would end after ``t_end`` are left out."""
    frames, i, resume = [], 0, None
    while i < len(changes):
        t, level = changes[i]
        i += 1
        if level or (resume is not None and t < resume):
            continue
        if t + 10 * bit_ps > t_end:
            break
        bits = [level_at(changes, t + (k + 0.5) * bit_ps, initial) for k in range(10)]
        byte = sum(b << k for k, b in enumerate(bits[1:9]))
        frames.append((t, byte, bits[9]))
        resume = t + 9.5 * bit_ps
    return frames


class LineScript:
    """One sender's line, written as events and turned into edges.

    ``error`` is the sender's bit-period error (``+0.02``: every bit 2 % longer than
    ``divisor`` cycles), ``jitter`` the peak displacement of every frame edge as a fraction of
    a bit (uniform). ``edges`` are ``[(time_ps, level)]`` from the script's start; ``events``
    feed :class:`ReceiverModel`; ``ready_marks`` are ``[(time_ps, level)]`` changes of the
    receiver's ``data.ready``."""

    def __init__(self, divisor, *, error=0.0, jitter=0.0, rng=None, lead_bits=2.0):
        self.divisor = divisor
        self.bit = divisor * PERIOD_PS * (1 + error)
        self.jitter = jitter * self.bit
        self.rng = rng or random.Random(0)
        self.t = lead_bits * self.bit       # nominal time of the next event
        self.level = 1
        self.edges = []
        self.events = []
        self.ready_marks = []

    def _set(self, t, level, jitter=True):
        if level == self.level:
            return
        if jitter and self.jitter:
            t += self.rng.uniform(-self.jitter, self.jitter)
        t = round(t)
        assert not self.edges or t > self.edges[-1][0], (t, self.edges[-1])
        self.edges.append((t, level))
        self.level = level

    def frame(self, byte, stop=1):
        """One frame; ``stop=0`` sends a low stop bit (a framing error)."""
        bits = [0] + [(byte >> k) & 1 for k in range(8)] + [stop]
        for k, b in enumerate(bits):
            self._set(self.t + k * self.bit, b)
        self.t += 10 * self.bit
        self.events.append(("frame", byte, stop))

    def idle(self, bits):
        """The line high for ``bits`` bit periods."""
        self._set(self.t, 1)
        self.t += bits * self.bit
        self.events.append(("idle", bits))

    def pulse(self, cycles):
        """A low pulse of exactly ``cycles`` clock periods (no jitter), then high."""
        self._set(self.t, 0, jitter=False)
        self._set(self.t + cycles * PERIOD_PS, 1, jitter=False)
        self.t += cycles * PERIOD_PS
        self.events.append(("pulse", cycles))

    def brk(self, bits):
        """The line low for ``bits`` bit periods (a break)."""
        self._set(self.t, 0)
        self.t += bits * self.bit
        self.events.append(("break", bits))

    def ready(self, level, at_bits=4.5):
        """The receiver's ``ready`` becomes ``level`` ``at_bits`` into the next frame (away from
        any byte's completion, which is at the end of a frame)."""
        self.ready_marks.append((round(self.t + at_bits * self.bit), level))
        self.events.append(("ready", level))


async def drive_line(pin, edges, t0):
    """Apply a script's edges to ``pin`` at ``t0 + time``; an edge that would fall exactly on a
    rising clock edge is moved 1 ps later (no sampling race)."""
    for t, level in edges:
        target = t0 + t
        if target % PERIOD_PS == 0:
            target += 1
        await until_ps(target)
        pin.value = level


async def drive_ready(clk, ready, marks, t0):
    """Apply ``ready`` changes at the first middle of a cycle after ``t0 + time``."""
    for t, level in marks:
        await until_ps(t0 + t)
        await FallingEdge(clk)
        ready.value = level


# --- transaction level: model of the receiver --------------------------------------------------

class ReceiverModel:
    """What :class:`hdl.uart.UARTReceiver` must make of a script's events, from its contract:
    good frames give their byte; a low stop bit or a break gives one framing error and no
    byte; a low pulse of at most ``divisor // 2`` cycles gives nothing, one of more than
    ``divisor // 2 + 1`` (and at most ``divisor // 2 + divisor``) cycles on an idle line is a
    frame of all ones, 0xFF; with ``ready`` low the first completed byte waits and every
    further one is an overrun (dropped), and the waiting byte is delivered when ``ready``
    returns. Refuses scripts whose outcome the contract leaves open."""

    def __init__(self, divisor):
        self.divisor, self.half = divisor, divisor // 2

    def run(self, events):
        out, held, ready = [], None, 1
        frame_errors = overruns = 0

        def complete(byte):
            nonlocal held, overruns
            if ready:
                out.append(byte)
            elif held is None:
                held = byte
            else:
                overruns += 1

        def follows(i, kind, min_bits=0.0):
            nxt = events[i + 1] if i + 1 < len(events) else ("idle", float("inf"))
            return nxt[0] == kind and (kind != "idle" or nxt[1] >= min_bits)

        for i, ev in enumerate(events):
            kind = ev[0]
            if kind == "frame":
                _, byte, stop = ev
                if stop:
                    complete(byte)
                else:
                    if not follows(i, "idle", 1):
                        raise ValueError(f"event {i}: a bad stop bit must be followed by idle")
                    frame_errors += 1
            elif kind == "break":
                if ev[1] < 10 or not follows(i, "idle", 1):
                    raise ValueError(f"event {i}: a break is >= 10 bits and followed by idle")
                frame_errors += 1
            elif kind == "pulse":
                cycles = ev[1]
                if i == 0 or events[i - 1][0] != "idle" or not follows(i, "idle", 1):
                    raise ValueError(f"event {i}: a pulse needs idle before and after")
                if cycles <= self.half:
                    pass                                      # a glitch
                elif self.half + 1 < cycles <= self.half + self.divisor:
                    if not follows(i, "idle", 11):
                        raise ValueError(f"event {i}: a start pulse needs a frame of idle")
                    complete(0xFF)
                else:
                    raise ValueError(f"event {i}: pulse of {cycles} cycles is ambiguous")
            elif kind == "ready":
                if not follows(i, "frame"):
                    raise ValueError(f"event {i}: a ready change goes just before a frame")
                ready = ev[1]
                if ready and held is not None:
                    out.append(held)
                    held = None
            elif kind != "idle":
                raise ValueError(f"event {i}: unknown {ev!r}")
        if not ready:
            raise ValueError("the script must end with ready high")
        return out, frame_errors, overruns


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


def random_byte(rng):
    return rng.choice([0x00, 0xFF, 0x55, 0xAA, 0x80, 0x01, rng.randrange(256), rng.randrange(256)])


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


def expected_tx(lane, offered, items):
    """From the offer times: the handshake edges (a byte is taken on the first clock edge after
    it is offered, but not before the previous frame's ten bits have ended) and the line
    waveform (each bit exactly ``divisor`` cycles from that edge, stop bit high, idle high) and
    ``busy`` (high from a handshake edge to the end of the last frame of a burst)."""
    frame_ps = 10 * lane.divisor * PERIOD_PS
    taken, line, busy = [], [], []
    level, end = 1, None
    for t_offer, (byte, _) in zip(offered, items):
        t = t_offer + PERIOD_PS // 2
        if end is not None:
            t = max(t, end)
        if end is None or t > end:
            if end is not None:
                busy.append((end, 0))
            busy.append((t, 1))
        taken.append((t, byte))
        bits = [0] + [(byte >> k) & 1 for k in range(8)] + [1]
        for k, b in enumerate(bits):
            if b != level:
                line.append((t + k * lane.divisor * PERIOD_PS, b))
                level = b
        end = t + frame_ps
    if end is not None:
        busy.append((end, 0))
    return taken, line, busy


def tx_items(rng, lane, n):
    """``n`` random bytes back to back, then a few with gaps: 1 cycle (still back to back),
    just under a frame, just over a frame (the line idles) and random."""
    frame = 10 * lane.divisor
    items = [(random_byte(rng), 0) for _ in range(n)]
    for gap in (1, frame - 2, frame - 1, frame, frame + 1, frame + 3, 2 * frame + 7):
        items.append((random_byte(rng), gap))
        items += [(random_byte(rng), 0) for _ in range(rng.randint(0, 3))]
    items += [(random_byte(rng), rng.randint(1, 3 * frame)) for _ in range(8)]
    return items


# --- tests -------------------------------------------------------------------------------------

@cocotb.test()
async def tx_exact_bit_timing(dut):
    """Transmitter, every lane: random bytes back to back, then with gaps. The line waveform
    equals, edge for edge and to the picosecond, the one the handshake times imply (start bit
    from the handshake edge, every bit exactly divisor cycles, LSB first, stop bit high); bytes
    offered in time follow each other exactly 10 * divisor cycles apart (no idle gap); busy
    covers exactly each burst; the independent line monitor decodes the bytes sent; ready is
    high while idle with valid low."""
    tb = UartTB(dut)
    await tb.start()
    rng = random.Random(UART_SEED)
    plans, sources, line_rec, busy_rec = {}, {}, {}, {}
    for lane in tb.lanes:
        assert int(lane.tx_ready.value) == 1 and int(lane.tx.value) == 1
        assert int(lane.busy.value) == 0
        plans[lane] = tx_items(rng, lane, LOOPBACK_BYTES)
        sources[lane] = TxSource(tb, lane)
        line_rec[lane], busy_rec[lane] = Recorder(lane.tx), Recorder(lane.busy)
    tasks = [cocotb.start_soon(sources[lane].run(plans[lane])) for lane in tb.lanes]
    for task in tasks:
        await task
    longest = max(10 * lane.divisor for lane in tb.lanes)
    await Timer((longest + 5) * PERIOD_PS, unit="ps")
    t_end = now_ps()
    for lane in tb.lanes:
        items, src = plans[lane], sources[lane]
        taken, line, busy = expected_tx(lane, src.offered, items)
        assert src.taken == taken, f"{lane}: handshake times differ from the expected ones"
        rec = line_rec[lane].changes
        if rec != line:
            i = next((i for i, (a, b) in enumerate(zip(rec, line)) if a != b), min(len(rec), len(line)))
            raise AssertionError(f"{lane}: tx change {i} differs: got {rec[i:i + 3]}, "
                                 f"expected {line[i:i + 3]} ({len(rec)} vs {len(line)} changes)")
        assert busy_rec[lane].changes == busy, f"{lane}: busy changes differ"
        # the back-to-back burst: frames exactly 10 * divisor cycles apart
        frame_ps = 10 * lane.divisor * PERIOD_PS
        burst = [t for t, _ in src.taken[:LOOPBACK_BYTES]]
        assert all(b - a == frame_ps for a, b in zip(burst, burst[1:])), f"{lane}: gap in burst"
        # independent line monitor
        frames = decode_frames(rec, lane.divisor * PERIOD_PS, t_end)
        assert [b for _, b, _ in frames] == [b for b, _ in items], f"{lane}: decoded bytes"
        assert all(stop == 1 for _, _, stop in frames)
        assert [t for t, _, _ in frames] == [t for t, _ in src.taken]
        assert int(lane.tx.value) == 1 and int(lane.busy.value) == 0
        assert int(lane.tx_ready.value) == 1 and int(lane.tx_valid.value) == 0


@cocotb.test()
async def loopback_back_to_back(dut):
    """Transmitter -> receiver on every lane (loopback inside the design): random bytes back to
    back and with gaps come out of the receiver in order, none lost or added, no framing
    errors or overruns; each byte's valid rises exactly SYNC_STAGES + 1 + 9 * divisor +
    divisor // 2 cycles after its start edge (mid-stop-bit sampling, through the synchronizer)."""
    tb = UartTB(dut)
    for lane in tb.lanes:
        lane.loop.value = 1
        lane.rx.value = 0            # the pin is not used in loopback
    await tb.start()
    rng = random.Random(UART_SEED + 1)
    plans = {lane: tx_items(rng, lane, LOOPBACK_BYTES) for lane in tb.lanes}
    sources = {lane: TxSource(tb, lane) for lane in tb.lanes}
    observers = {lane: RxObserver(tb, lane) for lane in tb.lanes}
    tasks = [cocotb.start_soon(sources[lane].run(plans[lane])) for lane in tb.lanes]
    for task in tasks:
        await task
    longest = max(10 * lane.divisor for lane in tb.lanes)
    await Timer((longest + 20) * PERIOD_PS, unit="ps")
    await ReadOnly()
    for lane, obs in observers.items():
        obs.check([b for b, _ in plans[lane]], 0, 0)
        latency = (SYNC_STAGES + 1 + 9 * lane.divisor + lane.divisor // 2) * PERIOD_PS
        starts = [t for t, _ in sources[lane].taken]
        rises = obs.valid.rises()
        assert rises == [t + latency for t in starts], \
            f"{lane}: valid rises {[r - t for r, t in zip(rises, starts)][:5]} ps after the " \
            f"start edges, expected {latency}"


def baud_script(error):
    def script(lane, rng):
        s = LineScript(lane.divisor, error=error, jitter=jitter_of(lane.divisor), rng=rng)
        for _ in range(BAUD_BYTES):
            s.frame(random_byte(rng))
            if rng.random() < 0.4:
                s.idle(rng.uniform(0.05, 3.0))
        s.idle(1)
        return s
    script.__name__ = f"baud_{error:+.3f}"
    return script


async def baud_case(dut, error):
    result = await run_rx(dut, baud_script(error))
    for lane, (script, out, fe, ov) in result.items():
        assert len(out) == BAUD_BYTES and fe == ov == 0
        gaps = sum(1 for ev in script.events if ev[0] == "idle")
        assert 0.2 * BAUD_BYTES < gaps < 0.6 * BAUD_BYTES


@cocotb.test()
async def rx_slow_sender(dut):
    """Receiver, every lane: a sender 2 % slow (bits 2 % longer) with edge jitter, frames back
    to back and with random idle gaps of any phase: every byte received, no errors (timing is
    re-synchronised on every start edge, the drift never accumulates past one frame)."""
    await baud_case(dut, BAUD_ERRORS[0])


@cocotb.test()
async def rx_fast_sender(dut):
    """As rx_slow_sender, with the sender 2 % fast (bits 2 % shorter)."""
    await baud_case(dut, BAUD_ERRORS[1])


def framing_script(lane, rng):
    s = LineScript(lane.divisor, jitter=jitter_of(lane.divisor), rng=rng)
    for k in range(60):
        bad = k % 4 == 1 or rng.random() < 0.15
        s.frame(random_byte(rng), stop=0 if bad else 1)
        if bad:
            s.idle(rng.uniform(1.0, 2.5))
        elif rng.random() < 0.3:
            s.idle(rng.uniform(0.1, 2.0))
    s.idle(1)
    return s


@cocotb.test()
async def rx_framing_errors(dut):
    """Receiver, every lane: frames with a low stop bit among good ones (the next good frame
    one to two and a half bits later): each bad frame is one frame_error strobe and one count
    (the counters wrap on the lanes that start near 0xFFFF), its byte is dropped, and the next
    good byte is received."""
    result = await run_rx(dut, framing_script)
    for lane, (script, out, fe, ov) in result.items():
        assert fe >= 15 and ov == 0 and len(out) == 60 - fe


def glitch_script(lane, rng):
    half, d = lane.divisor // 2, lane.divisor
    s = LineScript(lane.divisor, jitter=jitter_of(d), rng=rng)
    s.idle(1)
    for k in range(40):
        choice = k % 4
        if choice in (0, 1):              # a glitch, sometimes exactly half a bit (rounded down)
            s.pulse(half if rng.random() < 0.3 else rng.uniform(0.3, half))
            s.idle(rng.uniform(1.0, 2.0))
        elif choice == 2:                 # glitch, then at once a real frame
            s.pulse(rng.uniform(0.3, half))
            s.idle(rng.uniform(1.0, 1.5))
            s.frame(random_byte(rng))
            s.idle(rng.uniform(1.0, 2.0))
        else:                             # control: a low pulse clearly over half a bit
            s.pulse(rng.uniform(half + 1.2, half + d - 0.2))
            s.idle(rng.uniform(11.0, 12.0))
    return s


@cocotb.test()
async def rx_start_glitch(dut):
    """Receiver, every lane: low pulses of at most half a bit (divisor // 2 cycles, at random
    phases against the clock) on the idle line are ignored, also just before a real frame,
    which is received; control pulses of more than half a bit + 1 cycle are start bits (a
    frame of all ones, 0xFF): the start bit is validated at mid-bit, neither earlier nor
    later."""
    result = await run_rx(dut, glitch_script)
    for lane, (script, out, fe, ov) in result.items():
        assert fe == ov == 0 and len(out) == 20 and out.count(0xFF) >= 10, (lane, out)


def overrun_script(lane, rng):
    s = LineScript(lane.divisor, jitter=jitter_of(lane.divisor), rng=rng)
    for k in range(12):
        for _ in range(rng.randint(1, 3)):
            s.frame(random_byte(rng))
        s.ready(0)
        for _ in range(k % 4 + 1):           # 1..4 bytes complete while nobody takes them
            s.frame(random_byte(rng))
            if rng.random() < 0.3:
                s.idle(rng.uniform(0.1, 2.0))
        s.ready(1)
        s.frame(random_byte(rng))
    s.idle(1)
    return s


@cocotb.test()
async def rx_overrun(dut):
    """Receiver, every lane: data.ready held low while 1 to 4 bytes complete: the first byte
    waits on the stream (valid high, payload held), each further byte is dropped with one
    overrun strobe and count (wrapping near 0xFFFF on some lanes); once ready returns the
    waiting byte is delivered and the bytes after it are received normally."""
    result = await run_rx(dut, overrun_script)
    for lane, (script, out, fe, ov) in result.items():
        assert fe == 0 and ov == 3 * (0 + 1 + 2 + 3) and len(out) == sum(
            1 for ev in script.events if ev[0] == "frame") - ov


def break_script(lane, rng):
    s = LineScript(lane.divisor, jitter=jitter_of(lane.divisor), rng=rng)
    for k in range(4):
        for _ in range(rng.randint(2, 4)):
            s.frame(random_byte(rng))
        if k % 2:
            s.idle(rng.uniform(0.2, 3.0))
        s.brk(rng.uniform(25.0, 80.0))       # held low for several bytes
        s.idle(rng.uniform(1.0, 3.0))
        for _ in range(rng.randint(2, 4)):
            s.frame(random_byte(rng))
    s.idle(1)
    return s


@cocotb.test()
async def rx_line_break(dut):
    """Receiver, every lane: the line held low for 2.5 to 8 byte times, right after a frame or
    after idle: one framing error per break (no byte, not one error per byte time), and the
    bytes after the line returns high are received."""
    result = await run_rx(dut, break_script)
    for lane, (script, out, fe, ov) in result.items():
        assert fe == 4 and ov == 0 and len(out) == sum(
            1 for ev in script.events if ev[0] == "frame")


def mixed_script(lane, rng):
    half, d = lane.divisor // 2, lane.divisor
    limit = 0.02
    s = LineScript(d, error=rng.uniform(-limit, limit), jitter=jitter_of(d), rng=rng)
    ready = 1
    for _ in range(250):
        r = rng.random()
        if r < 0.55:
            s.frame(random_byte(rng))
            if rng.random() < 0.3:
                s.idle(rng.uniform(0.05, 2.0))
        elif r < 0.65:
            s.frame(random_byte(rng), stop=0)
            s.idle(rng.uniform(1.0, 2.0))
        elif r < 0.75:
            s.idle(rng.uniform(1.0, 2.0))
            s.pulse(rng.uniform(0.3, half))
            s.idle(rng.uniform(1.0, 2.0))
        elif r < 0.78:
            s.brk(rng.uniform(10.0, 40.0))
            s.idle(rng.uniform(1.0, 2.0))
        elif r < 0.90:
            ready ^= 1
            s.ready(ready)
            s.frame(random_byte(rng))
        else:
            s.idle(rng.uniform(0.1, 4.0))
    if not ready:
        s.ready(1)
        s.frame(random_byte(rng))
    s.idle(1)
    return s


@cocotb.test()
async def rx_random_mix(dut):
    """Receiver, every lane: a random mix of good frames, bad stop bits, glitches, breaks,
    idle and ready low/high, from a sender with a random bit-rate error within +-2 % and
    jitter: bytes, framing errors and overruns equal the model's."""
    result = await run_rx(dut, mixed_script)
    for lane, (script, out, fe, ov) in result.items():
        dut._log.info("%s: %d events, %d bytes, %d framing errors, %d overruns", lane,
                      len(script.events), len(out), fe, ov)
        assert len(out) > 80 and fe > 10 and ov > 3, (lane, len(out), fe, ov)


async def boundary_lane(tb, lane, rng):
    """One lane of :func:`rx_overrun_boundary`."""
    src = TxSource(tb, lane)
    latency = (SYNC_STAGES + 1 + 9 * lane.divisor + lane.divisor // 2) * PERIOD_PS
    expected, overruns = [], 0
    for case in ("early", "same", "late") * 2:
        lane.rx_ready.value = 0                 # middle of a cycle
        b1, b2 = random_byte(rng), random_byte(rng)
        await src.run([(b1, 0), (b2, 0)])
        complete = src.taken[-1][0] + latency   # the edge at which b2 completes
        offset = {"early": -1.5, "same": -0.5, "late": +0.5}[case]
        await until_ps(complete + offset * PERIOD_PS)
        lane.rx_ready.value = 1
        if case == "late":
            expected.append(b1)
            overruns += 1
        else:
            expected += [b1, b2]
        await Timer(15 * lane.divisor * PERIOD_PS, unit="ps")
    return expected, overruns


@cocotb.test()
async def rx_overrun_boundary(dut):
    """Receiver through loopback, every lane, at the exact edge a byte completes while the
    previous one waits: taken one cycle before or in that very cycle, both bytes come out and
    nothing overruns; taken one cycle later, the new byte is an overrun (dropped, counted)."""
    tb = UartTB(dut)
    for lane in tb.lanes:
        lane.loop.value = 1
    await tb.start()
    observers = {lane: RxObserver(tb, lane) for lane in tb.lanes}
    tasks = {lane: cocotb.start_soon(boundary_lane(
        tb, lane, random.Random(f"{UART_SEED}:boundary:{lane.name}"))) for lane in tb.lanes}
    results = {lane: await task for lane, task in tasks.items()}
    await Timer(PERIOD_PS, unit="ps")
    await ReadOnly()
    for lane, (expected, overruns) in results.items():
        assert overruns == 2
        observers[lane].check(expected, 0, overruns)
