"""Cocotb bench of the x4 quadrature decoder (:class:`hdl.quadrature.QuadratureDecoder`).

Its inputs are synchronous, so the bench drives them directly, one set per cycle, and a
transaction-level model written here (a table of the legal channel moves, not the gateware's
gray arithmetic) checks every output in every cycle: count, the inc/dec/ref/index/illegal
strobes, the wrapping error counter and the sticky error flag. Directed tests also check what
they are about against an oracle read off the stimulus (positions, edges, pulses).

Cycle convention: the inputs of stimulus cycle ``n`` are applied in the middle of clock cycle
``n`` (tick ``n`` of :mod:`tb_common`) and sampled by the edge that ends it; ``obs[n + 1]`` is
what the outputs show in the next cycle, ``obs[0]`` the outputs straight after reset.
"""

import random

import cocotb
from cocotb.triggers import RisingEdge, FallingEdge, ReadOnly

from tb_common import ClockedTB, bench_config
from block_params import QUAD_SEED, QUAD_RANDOM_STEPS, QUAD_RANDOM_CYCLES

CFG = bench_config()
WIDTH, INIT = CFG["width"], CFG["init"]
EWIDTH, EINIT = CFG["error_width"], CFG["errors_init"]
CMAX, CMIN = (1 << (WIDTH - 1)) - 1, -(1 << (WIDTH - 1))

#: Counting up, A leads B: (A,B) = (0,0) -> (1,0) -> (1,1) -> (0,1) -> (0,0).
FORWARD = {(0, 0): (1, 0), (1, 0): (1, 1), (1, 1): (0, 1), (0, 1): (0, 0)}
BACKWARD = {new: old for old, new in FORWARD.items()}
OPPOSITE = {ab: (1 - ab[0], 1 - ab[1]) for ab in FORWARD}
#: The reference edge: between (0,0) and (1,0); its canonical count is the (1,0) side's.
REF_EDGE = ((0, 0), (1, 0))

INPUTS = ("a", "b", "z", "enable", "load", "load_value", "clear")
OUTPUTS = {"count": "events__count", "inc": "events__inc", "dec": "events__dec",
           "ref": "events__ref", "index": "events__index", "illegal": "events__illegal",
           "errors": "errors", "error": "error"}


def wrap(value, width=WIDTH):
    value &= (1 << width) - 1
    return value - (1 << width) if value >> (width - 1) else value


class DecoderTLM:
    """What the decoder shows after each cycle's inputs."""

    def __init__(self):
        self.prev, self.z_prev = (0, 0), 0
        self.out = dict(count=INIT, inc=0, dec=0, ref=0, index=0, illegal=0, errors=EINIT, error=0)

    def step(self, x):
        ab, en, old = (x["a"], x["b"]), x["enable"], self.out
        fwd = bool(en) and FORWARD[self.prev] == ab
        back = bool(en) and BACKWARD[self.prev] == ab
        bad = bool(en) and OPPOSITE[self.prev] == ab
        base = x["load_value"] if x["load"] else old["count"]
        out = dict(count=wrap(base + fwd - back), inc=int(fwd), dec=int(back),
                   ref=int((fwd and (self.prev, ab) == REF_EDGE) or
                           (back and (ab, self.prev) == REF_EDGE)),
                   index=int(bool(en) and x["z"] == 1 and self.z_prev == 0), illegal=int(bad),
                   errors=(old["errors"] + bad) % (1 << EWIDTH),
                   error=1 if bad else (0 if x["clear"] else old["error"]))
        self.prev, self.z_prev, self.out = ab, x["z"], out
        return out


class Stim:
    """Per-cycle decoder inputs, built up cycle by cycle. The channels, ``z``, ``enable`` and
    the idle ``load_value`` persist; ``load`` and ``clear`` are one-cycle pulses."""

    def __init__(self):
        self.ab, self.z, self.enable, self.junk = (0, 0), 0, 1, 0
        self.cycles = []

    def cycle(self, move=0, *, load=None, clear=0, z=None, enable=None, junk=None):
        """One cycle: ``move`` +1/-1 a legal step, 2 both channels at once, 0 none; ``load`` a
        value to load. Returns the cycle's index ``n`` (its result is ``obs[n + 1]``)."""
        if move:
            self.ab = {1: FORWARD, -1: BACKWARD, 2: OPPOSITE}[move][self.ab]
        self.z = self.z if z is None else z
        self.enable = self.enable if enable is None else enable
        self.junk = self.junk if junk is None else junk
        self.cycles.append(dict(a=self.ab[0], b=self.ab[1], z=self.z, enable=self.enable,
                                load=int(load is not None),
                                load_value=self.junk if load is None else load, clear=clear))
        return len(self.cycles) - 1

    def idle(self, n=1, **kw):
        return [self.cycle(**kw) for _ in range(n)]

    def walk(self, steps, gap=0):
        """Legal steps (+1/-1 each) with ``gap`` idle cycles after each; returns their indices."""
        out = []
        for step in steps:
            out.append(self.cycle(step))
            self.idle(gap)
        return out


class DecoderTB(ClockedTB):
    def __init__(self, dut):
        super().__init__(dut)
        self.ins = {name: getattr(dut, name) for name in INPUTS}
        self.outs = {key: getattr(dut, name) for key, name in OUTPUTS.items()}
        self.applied = {}
        self.apply(dict(a=0, b=0, z=0, enable=0, load=0, load_value=0, clear=0))

    def apply(self, x):
        for name, value in x.items():
            if self.applied.get(name) != value:
                self.ins[name].value = value & ((1 << WIDTH) - 1) if name == "load_value" else value
                self.applied[name] = value

    def read(self):
        got = {key: int(sig.value) for key, sig in self.outs.items()}
        got["count"] = self.outs["count"].value.to_signed()
        return got

    async def play(self, cycles):
        """Applies ``cycles``; returns ``obs`` and the cycles in which it differs from the TLM."""
        tlm = DecoderTLM()
        mismatches = []
        clk = self.dut.clk
        await self.start()
        obs = []
        for n, x in enumerate(cycles):
            if n:
                await FallingEdge(clk)
            self.apply(x)
            if n == 0:
                await ReadOnly()
                obs.append(self.read())
                if obs[0] != tlm.out:
                    mismatches.append(f"after reset: TLM {tlm.out}, RTL {obs[0]}")
            prev = tlm.prev
            await RisingEdge(clk)
            await ReadOnly()
            got, exp = self.read(), tlm.step(x)
            if got != exp:
                diff = {k: (exp[k], got[k]) for k in exp if exp[k] != got[k]}
                mismatches.append(f"stimulus cycle {n}: inputs {x}, previous (A,B) {prev}: "
                                  f"(TLM, RTL) differ in {diff}")
            obs.append(got)
        return obs, mismatches


async def play(dut, stim, oracle):
    """Runs ``stim``; checks the outputs with ``oracle(obs)`` (the test's own expectations, read
    off the stimulus), then against the TLM cycle by cycle."""
    obs, mismatches = await DecoderTB(dut).play(stim.cycles)
    oracle(obs)
    assert not mismatches, (f"{len(mismatches)} cycles differ from the TLM, the first: "
                            + "; ".join(mismatches[:3]))
    return obs


def strobes(obs, key):
    return [n - 1 for n, o in enumerate(obs) if o[key]]


@cocotb.test()
async def count_forward_backward(dut):
    """40 steps up then 25 down at varying rates: the count moves by exactly one per step, only
    in the step's cycle, with inc (dec) strobing then and nowhere else."""
    s = Stim()
    s.idle(3)
    ups = [n for i in range(40) for n in s.walk([1], gap=i % 4)]
    downs = [n for i in range(25) for n in s.walk([-1], gap=(i * 7) % 3)]
    s.idle(3)

    def oracle(obs):
        assert strobes(obs, "inc") == ups and strobes(obs, "dec") == downs
        for k, n in enumerate(ups, 1):
            assert obs[n + 1]["count"] == wrap(INIT + k), (k, obs[n + 1])
        for k, n in enumerate(downs, 1):
            assert obs[n + 1]["count"] == wrap(INIT + 40 - k), (k, obs[n + 1])
        moved = set(ups) | set(downs)
        for n in range(len(s.cycles)):
            if n not in moved:
                assert obs[n + 1]["count"] == obs[n]["count"], n
        assert obs[-1]["count"] == wrap(INIT + 15) and obs[-1]["errors"] == EINIT

    await play(dut, s, oracle)


@cocotb.test()
async def count_wraps_both_ways(dut):
    """Up through the signed maximum, back down through it, and from a loaded minimum down:
    the count wraps MAX -> MIN and MIN -> MAX without a hiccup."""
    s = Stim()
    s.idle(2)
    up = s.walk([1] * (CMAX - INIT + 3), gap=1)
    down = s.walk([-1] * 6)
    s.idle(2)
    low = s.cycle(load=CMIN + 2)
    low_down = s.walk([-1] * 5, gap=2)

    def oracle(obs):
        counts = [obs[n + 1]["count"] for n in up]
        assert counts == [wrap(INIT + k) for k in range(1, len(up) + 1)], counts
        assert counts[-4:] == [CMAX, CMIN, CMIN + 1, CMIN + 2], counts
        assert [obs[n + 1]["count"] for n in down] == [CMIN + 1, CMIN, CMAX, CMAX - 1, CMAX - 2,
                                                       CMAX - 3]
        assert obs[low + 1]["count"] == CMIN + 2
        assert [obs[n + 1]["count"] for n in low_down] == [CMIN + 1, CMIN, CMAX, CMAX - 1, CMAX - 2]

    await play(dut, s, oracle)


@cocotb.test()
async def illegal_transitions(dut):
    """Both channels changing at once, from each of the four states: the count stays, illegal
    strobes in that cycle only, errors counts it (wrapping), error stays set until clear, a clear
    in the same cycle as an illegal move loses to it, counting goes on from the new state."""
    s = Stim()
    s.idle(2)
    jumps, steps_after, states = [], [], []
    for _ in range(4):                      # a jump is +2 and a step +1 state: each state once
        states.append(s.ab)
        jumps.append(s.cycle(2))
        s.idle(1)
        steps_after.append(s.cycle(1))
        s.walk([-1, 1], gap=1)
        s.idle(2)
    assert sorted(states) == sorted(FORWARD)
    first_clear = s.cycle(clear=1)
    s.idle(3)
    jumps.append(s.cycle(2, clear=1))        # clear with an illegal move: the error wins
    s.idle(2)
    jumps += [s.cycle(2), s.cycle(2)]        # back to back, there and back again
    s.idle(2)
    last_clear = s.cycle(clear=1)
    s.idle(2)

    def oracle(obs):
        assert strobes(obs, "illegal") == jumps
        for k, n in enumerate(jumps, 1):
            o, before = obs[n + 1], obs[n]
            assert o["count"] == before["count"] and not (o["inc"] or o["dec"] or o["ref"]), o
            assert o["errors"] == (EINIT + k) % (1 << EWIDTH), (k, o)
        assert EINIT + len(jumps) > 1 << EWIDTH          # the counter did wrap
        for n in steps_after:
            assert obs[n + 1]["inc"] and obs[n + 1]["count"] == wrap(obs[n]["count"] + 1)
        errors = [o["error"] for o in obs]
        assert errors[:jumps[0] + 1] == [0] * (jumps[0] + 1)
        assert all(errors[jumps[0] + 1:first_clear + 1])
        assert errors[first_clear + 1:jumps[4] + 1] == [0] * (jumps[4] - first_clear)
        assert all(errors[jumps[4] + 1:last_clear + 1])
        assert errors[last_clear + 1:] == [0] * (len(obs) - last_clear - 1)

    await play(dut, s, oracle)


@cocotb.test()
async def ref_strobe_both_directions(dut):
    """Walks up and down over several cycles of the fringe pattern: ref strobes on every
    (0,0)<->(1,0) edge and no other, in both directions, and the canonical count (the count on
    the (1,0) side) of one edge is the same whichever way it was crossed."""
    rng = random.Random(QUAD_SEED + 1)
    s = Stim()
    s.idle(2)
    pos, moves = 0, []                      # pos: position after reset, (0,0) at 0
    for leg in (13, -13, 6, -3, -9, 11, -2, 1):
        for _ in range(abs(leg)):
            step = 1 if leg > 0 else -1
            old_ab = s.ab
            moves.append((s.cycle(step), step, pos, old_ab, s.ab))
            pos += step
            s.idle(rng.randint(0, 2))

    def oracle(obs):
        fwd_canon, back_canon, expected = set(), set(), []
        for n, step, old_pos, old_ab, new_ab in moves:
            a_edge, b_low = old_ab[0] != new_ab[0], old_ab[1] == 0 == new_ab[1]
            if a_edge and b_low:                # A rising (up) or falling (down) with B low
                expected.append(n)
                o = obs[n + 1]
                side = old_pos + 1 if step == 1 else old_pos      # position on the (1,0) side
                assert side % 4 == 1
                canon = o["count"] if step == 1 else wrap(o["count"] + 1)
                assert canon == wrap(INIT + side), (n, o, side)
                (fwd_canon if step == 1 else back_canon).add(canon)
        assert strobes(obs, "ref") == expected
        assert len(fwd_canon & back_canon) >= 3, (fwd_canon, back_canon)

    await play(dut, s, oracle)


@cocotb.test()
async def enable_low_blocks_counting(dut):
    """With enable low, steps, an illegal move and an index rise change nothing; the decoder
    still tracks the channels, so once enabled the next step counts one, not an illegal."""
    s = Stim()
    s.idle(2)
    s.walk([1, 1])
    s.idle(1)
    off = s.cycle(enable=0)
    s.walk([1, 1, 1])
    s.cycle(2)
    s.idle(1, z=1)
    s.idle(1, z=0)
    s.walk([-1, -1])
    s.cycle(1)
    last_off = s.cycle(1)
    on = s.cycle(1, enable=1)               # enable high in a step's own cycle: it counts
    s.idle(1)
    s.cycle(-1, enable=0)                   # enable low in a step's own cycle: it does not
    back_on = s.cycle(-1, enable=1)
    s.idle(2)

    def oracle(obs):
        for n in range(off, last_off + 1):
            o = obs[n + 1]
            assert o["count"] == wrap(INIT + 2) and o["errors"] == EINIT and not o["error"], (n, o)
            assert not any(o[k] for k in ("inc", "dec", "ref", "index", "illegal")), (n, o)
        assert obs[on + 1]["count"] == wrap(INIT + 3) and obs[on + 1]["inc"]
        assert obs[back_on + 1]["count"] == wrap(INIT + 2) and obs[back_on + 1]["dec"]
        assert strobes(obs, "inc") == [2, 3, on] and strobes(obs, "dec") == [back_on]
        assert not strobes(obs, "illegal") and obs[-1]["errors"] == EINIT

    await play(dut, s, oracle)


@cocotb.test()
async def load_semantics(dut):
    """load takes load_value as this cycle's count; a step in the same cycle lands on top of it
    (also across the wrap), an illegal one does not; load works with enable low; load_value
    does nothing without load."""
    s = Stim()
    s.idle(2)
    cases = []                              # (cycle, expected count after it)
    s.idle(3, junk=wrap(0x5A))              # load_value alone changes nothing
    cases.append((s.cycle(load=40), 40))
    cases.append((s.cycle(1, load=-7), -6))
    cases.append((s.cycle(-1, load=-7), -8))
    cases.append((s.cycle(1), -7))
    cases.append((s.cycle(2, load=100), 100))
    cases.append((s.cycle(load=CMAX), CMAX))
    cases.append((s.cycle(1, load=CMAX), CMIN))
    cases.append((s.cycle(-1, load=CMIN), CMAX))
    cases.append((s.cycle(1, load=3, enable=0), 3))
    cases.append((s.cycle(load=-20), -20))
    cases.append((s.cycle(1, load=-30, enable=1), -29))
    cases.append((s.cycle(1, load=-30), -29))
    cases.append((s.cycle(1), -28))
    s.idle(2, junk=wrap(-1))

    def oracle(obs):
        assert all(o["count"] == INIT for o in obs[:6])
        for n, count in cases:
            assert obs[n + 1]["count"] == count, (n, obs[n + 1], count)
        assert obs[-1]["count"] == -28 and obs[-1]["errors"] == (EINIT + 1) % (1 << EWIDTH)

    await play(dut, s, oracle)


@cocotb.test()
async def index_strobe(dut):
    """index strobes for one cycle on each rise of z, never while z stays high or falls, not
    while disabled (and not afterwards for a rise it missed), and in the cycle enable returns
    if z rises then."""
    s = Stim()
    s.idle(2)
    rises = [s.cycle(z=1)]
    s.idle(5)
    s.idle(2, z=0)
    rises.append(s.cycle(1, z=1))
    s.idle(1, z=0)
    rises.append(s.cycle(z=1))
    s.idle(1, z=0, enable=0)
    s.idle(3, z=1)                          # rises while disabled: missed
    s.idle(2, enable=1)
    s.idle(1, z=0, enable=0)
    rises.append(s.cycle(z=1, enable=1))
    s.idle(3, z=0)

    def oracle(obs):
        assert strobes(obs, "index") == rises
        assert obs[-1]["count"] == wrap(INIT + 1)

    await play(dut, s, oracle)


@cocotb.test()
async def fastest_rate(dut):
    """A transition in every cycle: 300 steps up, 300 down, direction reversing every cycle,
    and illegal moves in every cycle: every one is counted."""
    s = Stim()
    s.idle(2)
    ups = s.walk([1] * 300)
    downs = s.walk([-1] * 300)
    zigzag = s.walk([1, -1] * 50)
    jumps = [s.cycle(2) for _ in range(20)]
    s.idle(2)

    def oracle(obs):
        assert strobes(obs, "inc") == ups + zigzag[0::2]
        assert strobes(obs, "dec") == downs + zigzag[1::2]
        assert [obs[n + 1]["count"] for n in ups] == [wrap(INIT + k) for k in range(1, 301)]
        assert [obs[n + 1]["count"] for n in downs] == [wrap(INIT + 300 - k) for k in range(1, 301)]
        assert {obs[n + 1]["count"] for n in zigzag} == {wrap(INIT), wrap(INIT + 1)}
        assert len(strobes(obs, "ref")) == 75 + 75 + 100
        assert strobes(obs, "illegal") == jumps
        assert obs[-1]["errors"] == (EINIT + 20) % (1 << EWIDTH)

    await play(dut, s, oracle)


def levels_of(transitions, n_ticks):
    out, level, i = [], 0, 0
    for tick in range(n_ticks):
        while i < len(transitions) and transitions[i][0] == tick:
            level = transitions[i][1]
            i += 1
        out.append(level)
    return out


@cocotb.test()
async def random_walk(dut):
    """Phase 1: a random walk from sim.stimulus (quadrature_edges with a gated index, add_jump
    illegal moves); net count, steps, refs (A edges with B low), index rises and illegal moves
    are checked against the motion, and every cycle's strobes against the core model's decoder
    (sim.core_model._decode). Phase 2: fully random inputs (steps, illegal moves, enable
    stretches, loads, clears, index). The TLM checks every output in every cycle of both."""
    import numpy as np
    from sim.stimulus import quadrature_edges, add_jump
    from sim.core_model import _decode

    rng = random.Random(QUAD_SEED)
    gaps = [rng.choice([1, 1, 2, 3, 5, 9]) for _ in range(QUAD_RANDOM_STEPS)]
    ticks = 10 + np.cumsum(gaps)
    steps, d = [], 1
    for _ in gaps:
        d = -d if rng.random() < 0.05 else d
        steps.append(d)
    pins = quadrature_edges(ticks, np.array(steps), index_pos=3, cpr=14)
    jump_ticks = sorted(rng.sample([int(t) + 1 for t, g in zip(ticks, gaps[1:]) if g > 2], 12))
    for tick in jump_ticks:
        pins = add_jump(pins, "a", "b", tick)
    n1 = int(ticks[-1]) + 5
    lv = {k: levels_of(pins[k], n1) for k in "abz"}
    s = Stim()
    for n in range(n1):
        s.cycles.append(dict(a=lv["a"][n], b=lv["b"][n], z=lv["z"][n], enable=1, load=0,
                             load_value=0, clear=0))
    s.ab, s.z = (lv["a"][-1], lv["b"][-1]), lv["z"][-1]
    for _ in range(QUAD_RANDOM_CYCLES):     # phase 2
        r = rng.random()
        move = 0 if r < 0.4 else d if r < 0.8 else -d if r < 0.97 else 2
        d = -d if rng.random() < 0.02 else d
        s.cycle(move, load=rng.randrange(CMIN, CMAX + 1) if rng.random() < 0.01 else None,
                clear=int(rng.random() < 0.02),
                z=1 - s.z if rng.random() < 0.05 else None,
                enable=1 - s.enable if rng.random() < 0.01 else None,
                junk=rng.randrange(CMIN, CMAX + 1) if rng.random() < 0.1 else None)

    def oracle(obs):
        # phase 1 against the motion
        p1 = obs[:n1 + 1]
        assert p1[-1]["count"] == wrap(INIT + sum(steps))
        assert len(strobes(p1, "inc")) == steps.count(1) and len(strobes(p1, "dec")) == steps.count(-1)
        assert strobes(p1, "illegal") == jump_ticks
        a, b, z = lv["a"], lv["b"], lv["z"]
        refs = [n for n in range(1, n1) if a[n] != a[n - 1] and b[n] == b[n - 1] == 0]
        assert strobes(p1, "ref") == refs and len(refs) > 100
        assert strobes(p1, "index") == [n for n in range(1, n1) if z[n] and not z[n - 1]]
        # phase 1 against the core model's decoder (events in the cycle the outputs show them)
        events = dict(_decode({k: pins[k] for k in "abz"}, enable_from=0))
        for m in range(1, n1 + 1):
            o, ev = obs[m], events.get(m)
            got = (o["inc"] - o["dec"], o["ref"], o["index"], o["illegal"])
            want = (ev.step, int(ev.ref), int(ev.index), int(ev.illegal)) if ev else (0, 0, 0, 0)
            assert got == want, f"cycle {m}: core model's _decode {want}, RTL {got}"
        # the run covered what it is for
        counts = [o["count"] for o in obs]
        wraps_up = sum(1 for x, y in zip(counts, counts[1:]) if (x, y) == (CMAX, CMIN))
        wraps_down = sum(1 for x, y in zip(counts, counts[1:]) if (x, y) == (CMIN, CMAX))
        errs = [o["errors"] for o in obs]
        assert wraps_up and wraps_down and any(x > y for x, y in zip(errs, errs[1:]))
        for key in ("inc", "dec", "ref", "index", "illegal"):
            assert len(strobes(obs[n1 + 1:], key)) > 20, key
        dut._log.info("%d cycles, %d count wraps, all equal", len(s.cycles), wraps_up + wraps_down)

    await play(dut, s, oracle)

