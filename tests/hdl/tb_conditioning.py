"""Cocotb bench of the input conditioning (:mod:`hdl.conditioning`): the RTL against a per-cycle
model written here, tick for tick, and against the event model the core model uses
(:func:`sim.core_model.condition_line`); directed cases checked against the stimulus itself
(the same edges, ``SYNC_STAGES + hold`` cycles later, or nothing at all).

The design holds several lanes (:data:`block_params.COND_LANES`: LineConditioners at several
holds and a bare GlitchFilter), each driven with its own stimulus in the same run. Ticks are
those of :mod:`tb_common`: the pin level of tick ``n`` is applied in the middle of cycle ``n``;
``trace[c]`` is the output level seen in cycle ``c`` (``c = 0`` just after reset).
"""

import random

import cocotb
from cocotb.triggers import RisingEdge, ReadOnly

from contract.params import SYNC_STAGES
from sim.core_model import condition_line
from sim.stimulus import normalize
from tb_common import ClockedTB, PinDriver, bench_config, PERIOD_NS
from block_params import COND_SEED, COND_RANDOM_SEGMENTS


class Lane:
    """One conditioned line of the design: filter ``hold``, ``stages`` synchronizer flip-flops."""

    def __init__(self, name, hold, synchronized):
        self.name, self.hold = name, hold
        self.stages = SYNC_STAGES if synchronized else 0
        self.latency = self.stages + hold
        self.pin, self.out = f"pin_{name}", f"o_{name}"

    def __repr__(self):
        return f"lane {self.name} (hold {self.hold}, {self.stages} sync stages)"


LANES = [Lane(*lane) for lane in bench_config()["lanes"]]
FILTERING = [lane for lane in LANES if lane.hold >= 2]
assert FILTERING, "the bench needs a lane with hold >= 2"


class ConditionerTLM:
    """Cycle model of synchronizer + filter, stated differently from the RTL's run counter:
    a ``stages``-deep shift register, then an output that flips once the last ``hold``
    synchronized samples all differ from it."""

    def __init__(self, hold, stages):
        self.hold = hold
        self.shift = [0] * stages     # oldest (last flip-flop) first; all low after reset
        self.window = []              # the last `hold` synchronized samples, newest last
        self.o = 0

    def step(self, pin):
        """One clock edge that samples ``pin``; returns the output level of the next cycle."""
        if self.shift:
            synced = self.shift[0]
            self.shift = self.shift[1:] + [pin]
        else:
            synced = pin
        self.window = (self.window + [synced])[-self.hold:]
        if len(self.window) == self.hold and all(s != self.o for s in self.window):
            self.o ^= 1
        return self.o

    def trace(self, levels):
        """Output levels of cycles ``0..len(levels)`` for pin levels ``levels[tick]``."""
        return [self.o] + [self.step(lv) for lv in levels]


def levels_of(transitions, n_ticks):
    """Per-tick pin levels from ``[(tick, level)]`` changes (low before the first)."""
    out, level, i = [], 0, 0
    for tick in range(n_ticks):
        while i < len(transitions) and transitions[i][0] == tick:
            level = transitions[i][1]
            i += 1
        out.append(level)
    return out


def changes_of(trace):
    """``[(cycle, level)]`` where a per-cycle trace takes a new level (low before cycle 0)."""
    prev, out = 0, []
    for cycle, level in enumerate(trace):
        if level != prev:
            out.append((cycle, level))
            prev = level
    return out


def pulse_train(segments, start=10):
    """Alternating levels (high first, then low, ...) held for ``segments[i]`` ticks each."""
    trans, tick, level = [], start, 0
    for width in segments:
        level ^= 1
        trans.append((tick, level))
        tick += width
    return normalize(trans)


class ConditionerTB(ClockedTB):
    """Drives every lane's input from its ``[(tick, level)]`` changes and samples every lane's
    output in every cycle."""

    def __init__(self, dut):
        super().__init__(dut)
        for lane in LANES:
            getattr(dut, lane.pin).value = 0

    async def run(self, stimulus):
        """``stimulus``: ``{lane: transitions}``; returns ``{lane: trace}``."""
        end = max((t[-1][0] for t in stimulus.values() if t), default=0)
        end += max(lane.latency for lane in stimulus) + 8
        await self.start()
        cocotb.start_soon(PinDriver(self, {lane.pin: t for lane, t in stimulus.items()}).run())
        outs = [(lane, getattr(self.dut, lane.out)) for lane in stimulus]
        traces = {lane: [] for lane in stimulus}
        await ReadOnly()
        for cycle in range(end + 1):
            if cycle:
                await RisingEdge(self.dut.clk)
                await ReadOnly()
            for lane, sig in outs:
                traces[lane].append(int(sig.value))
        # the last sample was taken just after the edge that starts cycle `end`
        now = cocotb.utils.get_sim_time("ns") - self.t0_ns
        assert now == end * PERIOD_NS - PERIOD_NS // 2, (now, end)
        return traces


def check_lane(lane, transitions, trace):
    """One lane's RTL trace against the per-cycle TLM and against ``condition_line`` (both
    verdicts reported together); returns the RTL's output changes."""
    expected = ConditionerTLM(lane.hold, lane.stages).trace(levels_of(transitions, len(trace) - 1))
    assert len(expected) == len(trace)
    problems = []
    bad = [c for c, (exp, got) in enumerate(zip(expected, trace)) if exp != got]
    if bad:
        c = bad[0]
        near = [t for t in transitions if c - lane.latency - lane.hold - 2 <= t[0] <= c]
        problems.append(f"TLM differs in {len(bad)} cycles, first cycle {c}: TLM {expected[c]}, "
                        f"RTL {trace[c]}; pin changes just before: {near}")
    rtl = changes_of(trace)
    shift = lane.stages - SYNC_STAGES        # condition_line always includes the synchronizer
    model = [(c + shift, lv) for c, lv in condition_line(transitions, lane.hold)]
    if model != rtl:
        i = next((i for i, (m, r) in enumerate(zip(model, rtl)) if m != r), min(len(model), len(rtl)))
        problems.append(f"condition_line gives {len(model)} changes, RTL {len(rtl)}; first "
                        f"difference at change {i}: model {model[i:i + 3]}, RTL {rtl[i:i + 3]}")
    assert not problems, f"{lane}: " + "; ".join(problems)
    return rtl


async def run_and_check(dut, stimulus, oracle=None):
    """Runs every lane's stimulus; checks each lane against ``oracle[lane]`` (expected output
    changes read off the stimulus) if given, then against the TLM and condition_line."""
    traces = await ConditionerTB(dut).run(stimulus)
    for lane, expected in (oracle or {}).items():
        rtl = changes_of(traces[lane])
        assert rtl == expected, f"{lane}: expected output changes {expected}, RTL {rtl}"
    return {lane: check_lane(lane, stimulus[lane], traces[lane]) for lane in stimulus}


@cocotb.test()
async def random_pulse_trains(dut):
    """Random level segments of hold-1, hold, hold+1 and long widths (and 1-tick glitches), on
    every lane: the RTL equals the per-cycle TLM in every cycle and condition_line change for
    change."""
    stimulus, widths = {}, {}
    for i, lane in enumerate(LANES):
        rng = random.Random(COND_SEED + 100 * i)
        h = lane.hold
        widths[lane] = [rng.choice([max(1, h - 1), h, h + 1, 1, rng.randint(h + 2, 4 * h + 10)])
                        for _ in range(COND_RANDOM_SEGMENTS)]
        stimulus[lane] = pulse_train(widths[lane])
    result = await run_and_check(dut, stimulus)
    for lane, rtl in result.items():
        # the stimulus did what it is for: many segments passed, and (filtering) some did not
        assert len(rtl) > COND_RANDOM_SEGMENTS // 3, (lane, len(rtl))
        # every output change needs its own segment of at least `hold` ticks
        assert sum(w >= lane.hold for w in widths[lane]) >= len(rtl), lane
        if lane.hold > 1:
            assert len(rtl) < len(stimulus[lane]) - 100, (lane, len(rtl))
        else:
            assert len(rtl) == len(stimulus[lane]), lane
        dut._log.info("%s: %d input changes, %d output changes, all equal", lane,
                      len(stimulus[lane]), len(rtl))


def short_pulses(hold):
    """Pulses of ``hold - 1`` ticks on a low line, a real rise, then low pulses on the high
    line; returns (changes, tick of the rise)."""
    w = hold - 1
    trans, tick = [], 10
    for gap in (1, 2, hold, hold + 1, 3 * hold, 1, 1):
        trans += [(tick, 1), (tick + w, 0)]
        tick += w + gap
    rise = tick + 5
    trans.append((rise, 1))
    tick = rise + 3 * hold + 5
    for gap in (1, 2, hold, hold + 1, 3 * hold, 1, 1):
        trans += [(tick, 0), (tick + w, 1)]
        tick += w + gap
    return normalize(trans), rise


@cocotb.test()
async def short_pulse_never_passes(dut):
    """Pulses of hold-1 cycles, high on a low line and low on a high line, at several spacings
    (lanes with hold >= 2): the output only follows the real level change, latency cycles late."""
    stimulus, rises = {}, {}
    for lane in FILTERING:
        stimulus[lane], rises[lane] = short_pulses(lane.hold)
    await run_and_check(dut, stimulus, {lane: [(rises[lane] + lane.latency, 1)]
                                        for lane in stimulus})


def hold_pulses(hold):
    """Pulses of exactly ``hold`` ticks (and ``hold + 1``, ``3 * hold``), high and low, also
    back to back."""
    trans, tick = [], 10
    for width, gap in ((hold, 3 * hold + 3), (hold, hold), (hold, hold), (hold + 1, hold),
                       (3 * hold, 2 * hold + 1), (hold, hold + 1)):
        trans += [(tick, 1), (tick + width, 0)]
        tick += width + gap
    trans.append((tick, 1))        # high for a while, then low pulses
    tick += 4 * hold + 5
    for width, gap in ((hold, hold), (hold, 2 * hold + 2), (hold + 1, hold), (hold, hold)):
        trans += [(tick, 0), (tick + width, 1)]
        tick += width + gap
    return normalize(trans)


@cocotb.test()
async def hold_pulse_passes_with_latency(dut):
    """Pulses of exactly hold cycles (and longer), both polarities, also back to back, on every
    lane: each input change reappears exactly stages+hold cycles later, none is lost."""
    stimulus = {lane: hold_pulses(lane.hold) for lane in LANES}
    oracle = {lane: [(t + lane.latency, lv) for t, lv in trans] for lane, trans in stimulus.items()}
    result = await run_and_check(dut, stimulus, oracle)
    for lane, rtl in result.items():
        widths = [b[0] - a[0] for a, b in zip(rtl, rtl[1:])]
        assert min(widths) == lane.hold, (lane, widths)


def glitch_bursts(hold, rng):
    """Bursts of glitches of 1..hold-1 ticks with random gaps on a low line, a real rise, then
    bursts of low glitches on the high line; returns (changes, tick of the rise)."""
    trans, tick = [], 10

    def burst(base):
        nonlocal tick
        for _ in range(rng.randint(5, 40)):
            w = rng.randint(1, hold - 1)
            trans.extend([(tick, 1 - base), (tick + w, base)])
            tick += w + rng.randint(1, hold + 2)
        tick += rng.randint(1, 3 * hold)

    for _ in range(8):
        burst(0)
    rise = tick
    trans.append((rise, 1))
    tick += hold + 1
    for _ in range(8):
        burst(1)
    return normalize(trans), rise


@cocotb.test()
async def glitch_bursts_leave_level(dut):
    """Bursts of random glitches of 1..hold-1 cycles with random gaps on a steady low line, then
    on a steady high line (lanes with hold >= 2): the output moves only for the real change."""
    stimulus, rises = {}, {}
    for i, lane in enumerate(FILTERING):
        stimulus[lane], rises[lane] = glitch_bursts(lane.hold, random.Random(COND_SEED * 7 + i))
        assert len(stimulus[lane]) > 200
    await run_and_check(dut, stimulus, {lane: [(rises[lane] + lane.latency, 1)]
                                        for lane in stimulus})
