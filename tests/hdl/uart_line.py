"""Line-level helpers of the UART bench (tb_uart.py): drivers, monitors and the references.

Everything here is written at bit level with simulation-time waits of whole edges, not per
cycle: a line *script* (:class:`LineScript`) turns events (frames with a good or bad stop bit,
idle time, short low pulses, breaks, changes of the receiver's ``ready``) into the edges of a
sender with a given bit-rate error and edge jitter, driven on the receiver's pin at their times
(:func:`drive_line`); a :class:`Recorder` keeps every change of a line with its time, and
:func:`decode_frames` is an independent line monitor that decodes frames from those changes by
mid-bit sampling. The references are the events themselves, through a transaction-level model
of the receiver's contract (:class:`ReceiverModel`: which bytes come out, how many framing
errors and overruns), and for the transmitter the exact waveform that the handshake times imply
(:func:`expected_tx`: every bit ``divisor`` cycles, from the clock edge that took the byte).

Times are integer picoseconds of simulation time (the simulator's precision).
"""

import bisect
import random

import cocotb
from cocotb.simtime import get_sim_time
from cocotb.triggers import FallingEdge, Timer

from tb_common import PERIOD_NS

PERIOD_PS = PERIOD_NS * 1000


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
                # at most half a bit: a glitch, which gives nothing
                if self.half + 1 < cycles <= self.half + self.divisor:
                    if not follows(i, "idle", 11):
                        raise ValueError(f"event {i}: a start pulse needs a frame of idle")
                    complete(0xFF)
                elif cycles > self.half:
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


# --- transaction level: waveform of the transmitter --------------------------------------------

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
