"""Cocotb bench of the 8N1 UART (:mod:`hdl.uart`): transmitter and receiver of every lane of
:data:`uart_params.UART_LANES`, all in one design and exercised at once.

Everything is written at bit level with simulation-time waits of whole edges, not per cycle.
The receiver tests write each lane's line as a script of events (:class:`uart_line.LineScript`)
and check the bytes, framing errors and overruns that come out against a transaction-level
model of the receiver's contract (:class:`uart_line.ReceiverModel`, through
:func:`uart_tb.run_rx`); the transmitter tests check the line, edge for edge, against the
waveform the handshake times imply (:func:`uart_line.expected_tx`) and against an independent
line monitor (:func:`uart_line.decode_frames`). This module holds the stimulus and the tests;
the drivers, monitors and references are in :mod:`uart_line` (line level) and :mod:`uart_tb`
(lanes, testbench, stream driver and observer).

Times are integer picoseconds of simulation time (the simulator's precision).
"""

import random

import cocotb
from cocotb.triggers import ReadOnly, Timer

from contract.params import SYNC_STAGES
from uart_line import (PERIOD_PS, now_ps, until_ps, Recorder, decode_frames, LineScript,
                       expected_tx)
from uart_tb import UartTB, RxObserver, TxSource, run_rx
from uart_params import (UART_SEED, LOOPBACK_BYTES, BAUD_BYTES, BAUD_ERRORS, LINE_JITTER,
                         DEFAULT_JITTER)


def jitter_of(divisor):
    return LINE_JITTER.get(divisor, DEFAULT_JITTER)


def random_byte(rng):
    return rng.choice([0x00, 0xFF, 0x55, 0xAA, 0x80, 0x01, rng.randrange(256), rng.randrange(256)])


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
