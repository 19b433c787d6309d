"""Cocotb bench of the moving-average accumulator (:class:`hdl.accumulator.MovingAverageAccumulator`).

A driver plays dwells: a ``start`` strobe with the dwell's N, M, k_fixed and bias_cpr, then the
records as one-cycle ``sample_valid`` strobes with random gaps (at least LATENCY + 1 cycles, or
2 cycles after a long gap: the unit keeps one record waiting), moving simulation time with
``Timer`` jumps only (two awaits per record). The scoreboard reads every output (the sums through
the read port) once the sequencer has finished (``SETTLE`` cycles after the last strobe) and
compares it, bit for bit,
with :func:`sim.accumulator_model.accumulate`; the directed tests also check closed-form values
and hand-written flag vectors.

Cycle convention (:mod:`tb_common`): the bench writes inputs in the middle of a cycle; the edge
that ends the cycle samples them; outputs are read in the middle of a cycle.
"""

import random

import cocotb
from cocotb.triggers import Timer

from contract.accumulator import (LATENCY, ACC_FLAG_NAMES, RECORD_FLAG_NAMES, N_MAX, K_WIDTH,
                                  SUM_NAMES, SUM_WIDTH)
from hdl.accumulator import WIDTHS
from contract.record import record_to_int, RECORD_DTYPE
from sim.accumulator_model import accumulate
from tb_common import ClockedTB, PERIOD_NS, bench_config
from accumulator_params import (ACC_SEED, ACC_RANDOM_DWELLS, ACC_MID_CHECK_FRACTION,
                                ACC_BAD_PARAMS_FRACTION, ACC_GAP2_P)

#: Output ports and their shapes (signedness for reading them back).
OUTPUTS = {"sum_a": WIDTHS["c"], "sum_d": WIDTHS["d"], "start_a": WIDTHS["wa"],
           "end_a": WIDTHS["wa"], "start_d": WIDTHS["wd"], "end_d": WIDTHS["wd"]}
K_MIN, K_MAX = -(1 << (K_WIDTH - 1)), (1 << (K_WIDTH - 1)) - 1
#: Cycles after the last strobe by which every sample is in: one record may have been waiting.
SETTLE = 2 * LATENCY
#: The variant under test: ``registered_operand`` (ECP5: the host has its own read port).
REGISTERED = bench_config().get("registered_operand", True)
#: Leaf fields the accumulator ignores: randomised to show that.
OTHER_FIELDS = [name for name in RECORD_DTYPE.names
                if name not in ("t_mark", "rlg_mark", "bias_delta") + RECORD_FLAG_NAMES]


def _field_width(name):
    return RECORD_DTYPE[name].itemsize * 8


class AccTB(ClockedTB):
    """Drives the accumulator and reads it back."""

    def __init__(self, dut):
        super().__init__(dut)
        self.scramble = random.Random(ACC_SEED - 1)
        for name in ("start", "n", "m", "k_fixed", "bias_cpr", "sample_valid", "record", "r_en",
                     "r_sel"):
            getattr(dut, name).value = 0

    async def wait(self, cycles):
        if cycles > 0:
            await Timer(cycles * PERIOD_NS, unit="ns")

    async def start_dwell(self, n, m, k_fixed, bias_cpr, *, record=None):
        """One-cycle ``start`` with the dwell's parameters, which are then scrambled; with
        ``record``, a record strobed in the same cycle (which the accumulator must drop)."""
        d = self.dut
        d.n.value, d.m.value = n, m
        d.k_fixed.value = k_fixed & ((1 << K_WIDTH) - 1)
        d.bias_cpr.value = bias_cpr
        d.start.value = 1
        if record is not None:
            d.record.value = record_to_int(record)
            d.sample_valid.value = 1
        await self.wait(1)
        d.start.value = 0
        d.sample_valid.value = 0
        # the parameters are sampled at start: change them at once to show it
        r = self.scramble
        d.n.value, d.m.value = r.getrandbits(9), r.getrandbits(9)
        d.k_fixed.value, d.bias_cpr.value = r.getrandbits(K_WIDTH), r.getrandbits(24)

    async def feed(self, records, gaps):
        """Strobe ``records``; ``gaps[i]`` cycles from strobe ``i`` to the next (the last gap
        is the wait after the last strobe). Returns in the middle of a cycle."""
        d = self.dut
        for rec, gap in zip(records, gaps):
            d.record.value = record_to_int(rec)
            d.sample_valid.value = 1
            await self.wait(1)
            if gap > 1:
                d.sample_valid.value = 0
                await self.wait(gap - 1)
        d.sample_valid.value = 0

    def status(self):
        """busy, done, count and flags, read at once (no cycle passes)."""
        d = self.dut
        return {"busy": bool(int(d.busy.value)), "done": bool(int(d.done.value)),
                "count": int(d.count.value), "flags": int(d.flags.value)}

    async def read(self):
        """Every output: the status, then the six sums through the read port (one cycle each;
        returns in the middle of a cycle)."""
        d = self.dut
        out = self.status()
        for i, name in enumerate(SUM_NAMES):
            d.r_sel.value, d.r_en.value = i, 1
            await self.wait(1)
            d.r_en.value = 0
            v = int(d.r_data.value)
            if v >> (SUM_WIDTH - 1):
                v -= 1 << SUM_WIDTH
            out[name] = v
        return out

    async def play(self, dwell, *, settle=SETTLE):
        """Start ``dwell``, feed its records, wait ``settle`` cycles after the last strobe."""
        await self.start_dwell(dwell["n"], dwell["m"], dwell["k_fixed"], dwell["bias_cpr"])
        await self.wait(dwell["lead"] - 1)
        gaps = dwell["gaps"][:-1] + [1]
        await self.feed(dwell["records"], gaps)
        await self.wait(settle - 1)


def expected(dwell, records=None):
    return accumulate(dwell["records"] if records is None else records, n=dwell["n"], m=dwell["m"],
                      k_fixed=dwell["k_fixed"], bias_cpr=dwell["bias_cpr"])


def check(exp, act, what):
    diff = {k: (exp[k], act[k]) for k in exp if exp[k] != act[k]}
    assert not diff, f"{what}: (model, RTL) differ in {diff}"


# --- stimulus -------------------------------------------------------------------------------

def random_record(rng, t, rlg, bias_delta, flag_p):
    rec = {name: rng.getrandbits(_field_width(name)) for name in OTHER_FIELDS}
    rec.update({"t_mark": t % 2**64, "rlg_mark": (rlg + 2**31) % 2**32 - 2**31,
                "bias_delta": bias_delta})
    rec.update({name: int(rng.random() < flag_p) for name in RECORD_FLAG_NAMES})
    return rec


def random_gaps(rng, count):
    """Strobe gaps: mostly LATENCY + 1 or more cycles, sometimes the 2-cycle minimum after a gap
    of at least 2 * LATENCY (one record can wait while the previous one is worked on)."""
    gaps, prev = [], 0
    for _ in range(count):
        if prev >= 2 * LATENCY and rng.random() < ACC_GAP2_P:
            gap = 2
        else:
            gap = LATENCY + 1 + min(int(rng.expovariate(0.1)), 60)
        gaps.append(gap)
        prev = gap
    return gaps


def random_n(rng):
    u = rng.random()
    if u < 0.25:
        return rng.randint(1, 8)
    if u < 0.5:
        return rng.randint(9, 64)
    if u < 0.85:
        return rng.randint(65, 300)
    return rng.randint(301, N_MAX)


def random_dwell(rng, *, n=None, m=None, extra=None):
    """A dwell: parameters, N + 1 records (plus ``extra``, random 0..3, beyond N) and the strobe
    gaps."""
    n = random_n(rng) if n is None else n
    if m is None:
        m = rng.choice([1, n, rng.randint(1, n), rng.randint(1, n)])
    k = rng.choice([K_MIN, K_MAX, rng.randint(K_MIN, K_MAX),
                    rng.choice([1, -1]) * rng.randint(0, 2_200_000 << 16)])
    cpr = rng.choice([16384, 40, (1 << 24) - 1, rng.randint(1, (1 << 24) - 1)])
    flag_p = rng.choice([0.0, 0.0, 0.002, 0.05])
    bad_p = rng.choice([0.0, 0.0, 0.01])
    t = rng.choice([2**64 - rng.randint(0, 2**36), rng.getrandbits(64)])
    rlg = rng.choice([2**31 - rng.randint(0, 2**22), -2**31 + rng.randint(0, 2**22),
                      rng.getrandbits(32)])
    dt_mode = rng.choice(["steady", "random", "huge"])
    dt0 = rng.randint(1, 2**28)
    records = []
    extra = rng.choice([0, 0, 1, 3]) if extra is None else extra
    for i in range(n + 1 + extra):
        u = rng.random()
        bd = (rng.getrandbits(32) - 2**31 if u < bad_p else
              rng.choice([cpr, -cpr, 0]) + (rng.choice([1, -1]) if u < 2 * bad_p else 0))
        records.append(random_record(rng, t, rlg, bd, flag_p))
        t += {"steady": dt0 + rng.randint(-100, 100), "random": rng.randint(0, 2**34),
              "huge": rng.getrandbits(64)}[dt_mode]
        rlg += rng.choice([rng.randint(-2**31, 2**31 - 1),
                           rng.choice([1, -1]) * 2_160_000 + rng.randint(-500, 500)])
    return {"n": n, "m": m, "k_fixed": k, "bias_cpr": cpr, "records": records,
            "lead": rng.choice([1, 1, 2, 5]), "gaps": random_gaps(rng, len(records))}


def extreme_dwell(n, m, sign):
    """Every A_i = 2**48 - 2**16 (sign +1) or -2**48 (sign -1), every d_i = 2**64 - 1."""
    step = 2**31 - 1 if sign > 0 else -2**31
    blank = {name: 0 for name in RECORD_FLAG_NAMES}
    records = [{"t_mark": (-i) % 2**64, "rlg_mark": (i * step + 2**31) % 2**32 - 2**31,
                "bias_delta": sign * 40 if i else 0, **blank} for i in range(n + 1)]
    return {"n": n, "m": m, "k_fixed": K_MIN, "bias_cpr": 40, "records": records, "lead": 1,
            "gaps": [LATENCY + 1] * len(records)}


def clean_dwell(rng, n, m, *, cpr=16384):
    dwell = random_dwell(rng, n=n, m=m, extra=1)
    dwell["bias_cpr"] = cpr
    for i, rec in enumerate(dwell["records"]):
        rec.update({name: 0 for name in RECORD_FLAG_NAMES})
        rec["bias_delta"] = rng.choice([cpr, -cpr, 0])
    return dwell


# --- tests ----------------------------------------------------------------------------------

@cocotb.test()
async def random_dwells(dut):
    """1000 random dwells back to back (N 1..511, M 1..N, rlg near the 32-bit wrap, random and
    huge durations, k_fixed both signs and extremes, random flags and bad bias_delta, records
    beyond N, gaps of 2 and more cycles): every output equal to the model after each dwell,
    and for some dwells part-way too."""
    rng = random.Random(ACC_SEED)
    tb = AccTB(dut)
    await tb.start()
    forced = [(1, 1), (N_MAX, 1), (N_MAX, N_MAX), (2, 2), (256, 128)]
    seen = {"m1": 0, "mn": 0, "n1": 0, "flags": 0, "bias": 0, "records": 0, "gap2": 0}
    for i in range(ACC_RANDOM_DWELLS):
        nm = forced[i] if i < len(forced) else (None, None)
        dwell = random_dwell(rng, n=nm[0], m=nm[1])
        if i >= len(forced) and rng.random() < ACC_BAD_PARAMS_FRACTION:
            dwell["n"], dwell["m"] = rng.choice([(0, rng.randint(0, 3)), (dwell["n"], 0),
                                                 (dwell["n"], min(dwell["n"] + 1, N_MAX)), (0, 0)])
            if dwell["m"] <= dwell["n"] and dwell["m"]:
                dwell["n"] = 0
        recs = dwell["records"]
        if rng.random() < ACC_MID_CHECK_FRACTION and len(recs) > 1:
            j = rng.randint(1, len(recs) - 1)
            first = dict(dwell, records=recs[:j])
            await tb.play(first)
            act = (await tb.read())
            check(expected(dwell, recs[:j]), act, f"dwell {i} after {j} records")
            await tb.feed(recs[j:], dwell["gaps"][j:-1] + [1])
            await tb.wait(SETTLE - 1)
        else:
            await tb.play(dwell)
        exp = expected(dwell)
        check(exp, (await tb.read()), f"dwell {i} (N {dwell['n']}, M {dwell['m']})")
        seen["m1"] += dwell["m"] == 1
        seen["mn"] += dwell["m"] == dwell["n"]
        seen["n1"] += dwell["n"] == 1
        seen["flags"] += exp["flags"] != 0
        seen["bias"] += (exp["flags"] >> ACC_FLAG_NAMES.index("bias_delta")) & 1
        seen["records"] += len(recs)
        seen["gap2"] += dwell["gaps"].count(2)
    # the stimulus reached what it is meant to exercise
    assert min(seen["m1"], seen["mn"], seen["n1"], seen["bias"]) >= 10, seen
    assert ACC_RANDOM_DWELLS * 0.2 < seen["flags"] < ACC_RANDOM_DWELLS * 0.9, seen
    dut._log.info("%d dwells, all equal: %s", ACC_RANDOM_DWELLS, seen)


@cocotb.test()
async def extreme_values(dut):
    """Largest |A| (both signs) and d = 2**64 - 1 in every sample, N = 511 and small N: the sums
    equal the closed forms n*A, A*M(M-1)/2, A*sum(L..N), ... (and the model)."""
    tb = AccTB(dut)
    await tb.start()
    for n, m in [(N_MAX, N_MAX), (N_MAX, 1), (N_MAX, 256), (1, 1), (2, 1), (2, 2), (300, 299)]:
        for sign in (1, -1):
            dwell = extreme_dwell(n, m, sign)
            await tb.play(dwell)
            act = (await tb.read())
            a = 2**48 - 2**16 if sign > 0 else -2**48
            dmax = 2**64 - 1
            big_l = n - m + 1
            tri_end = (big_l + n) * m // 2
            tri_start = m * (m - 1) // 2
            assert act == {"busy": False, "done": True, "count": n, "flags": 0,
                           "sum_a": n * a, "sum_d": n * dmax, "start_a": tri_start * a,
                           "end_a": tri_end * a, "start_d": tri_start * dmax,
                           "end_d": tri_end * dmax}, (n, m, sign, act)
            check(expected(dwell), act, f"extreme N {n} M {m} sign {sign}")


@cocotb.test()
async def restart_mid_dwell(dut):
    """A start 0..LATENCY+1 cycles after a strobe (0: in the same cycle as one, which is
    dropped), or on two cycles in a row, throws the old dwell away, samples in flight included:
    the new dwell equals the model of its own records."""
    rng = random.Random(ACC_SEED + 1)
    tb = AccTB(dut)
    await tb.start()
    for offset in list(range(0, LATENCY + 2)) + ["double"]:
        old = random_dwell(rng, n=40, m=10)
        new = random_dwell(rng, n=rng.randint(3, 30), m=None)
        await tb.start_dwell(old["n"], old["m"], old["k_fixed"], old["bias_cpr"])
        if offset == 0:
            await tb.feed(old["records"][:12], [2] * 12)
            await tb.start_dwell(new["n"], new["m"], new["k_fixed"], new["bias_cpr"],
                                 record=old["records"][12])
        elif offset == "double":
            await tb.feed(old["records"][:12], [2] * 11 + [1])
            await tb.start_dwell(old["n"], 1, K_MAX, 3)
            await tb.start_dwell(new["n"], new["m"], new["k_fixed"], new["bias_cpr"])
        else:
            await tb.feed(old["records"][:12], [2] * 11 + [offset])
            await tb.start_dwell(new["n"], new["m"], new["k_fixed"], new["bias_cpr"])
        # right after the start: an empty, busy dwell
        assert (await tb.read()) == {"busy": True, "done": False, "count": 0, "flags": 0, **{
            name: 0 for name in OUTPUTS}}, (offset, (await tb.read()))
        await tb.wait(LATENCY + 1)
        assert (await tb.read())["count"] == 0, offset     # nothing from the old dwell arrives late
        await tb.feed(new["records"], new["gaps"][:-1] + [1])
        await tb.wait(SETTLE - 1)
        check(expected(new), (await tb.read()), f"restart at offset {offset}")


@cocotb.test()
async def beyond_n_ignored(dut):
    """After N samples, more records (wild values, every flag, bad bias_delta, one per cycle)
    change nothing: done stays high and busy low, sums and count are those of the N samples."""
    rng = random.Random(ACC_SEED + 2)
    tb = AccTB(dut)
    await tb.start()
    for n, m in [(7, 3), (1, 1), (N_MAX, 17)]:
        dwell = clean_dwell(rng, n, m)
        dwell["records"] = dwell["records"][:n + 1]
        await tb.play(dwell)
        exp = expected(dwell)
        assert exp["done"] and exp["count"] == n and exp["flags"] == 0
        check(exp, (await tb.read()), "after N samples")
        wild = [random_record(rng, rng.getrandbits(64), rng.getrandbits(32), rng.getrandbits(31),
                              1.0) for _ in range(40)]
        await tb.feed(wild, [rng.choice([1, 2]) for _ in wild[:-1]] + [1])
        for _ in range(3):
            await tb.wait(rng.randint(1, 500))
            check(exp, (await tb.read()), "records beyond N")


@cocotb.test()
async def flags_reported(dut):
    """Each record flag on sample 1, a middle sample or sample N sets exactly its own bit; on
    mark 0 or after mark N nothing, except plat_moving on mark 0 (it opens sample 1). A
    bias_delta other than 0 or +/-bias_cpr sets ``bias_delta``; N or M out of range sets
    ``params`` alone, done at once, with nothing summed."""
    rng = random.Random(ACC_SEED + 3)
    tb = AccTB(dut)
    await tb.start()
    n, m = 6, 2
    bit = {name: 1 << i for i, name in enumerate(ACC_FLAG_NAMES)}
    for name in RECORD_FLAG_NAMES:
        for pos in (0, 1, 3, n, n + 1):
            dwell = clean_dwell(rng, n, m)
            dwell["records"][pos][name] = 1
            await tb.play(dwell)
            act = (await tb.read())
            want = bit[name] if 1 <= pos <= n or (pos == 0 and name == "plat_moving") else 0
            assert act["flags"] == want, (name, pos, act["flags"])
            check(expected(dwell), act, f"flag {name} at mark {pos}")
    cpr = 12345
    for bd, bad in [(cpr, 0), (-cpr, 0), (0, 0), (cpr + 1, 1), (cpr - 1, 1), (-cpr - 1, 1),
                    (-cpr + 1, 1), (1, 1), (-1, 1), (2 * cpr, 1), (-2**31, 1), (2**31 - 1, 1),
                    (cpr + 2**24, 1), (cpr - 2**31, 1), (-cpr - 2**24, 1)]:
        dwell = clean_dwell(rng, n, m, cpr=cpr)
        dwell["records"][rng.randint(1, n)]["bias_delta"] = (bd + 2**31) % 2**32 - 2**31
        dwell["records"][0]["bias_delta"] = 7          # mark 0's bias_delta is no sample's
        await tb.play(dwell)
        act = (await tb.read())
        assert act["flags"] == bad * bit["bias_delta"], (bd, act["flags"])
        check(expected(dwell), act, f"bias_delta {bd}")
    # the extremes of bias_cpr (0 and 2**24 - 1) and bias_delta at -2**24
    for cpr, bd, bad in [(0, 0, 0), (0, -2**24, 1), (0, 2**24, 1), (0, -1, 1),
                         (2**24 - 1, -(2**24 - 1), 0), (2**24 - 1, 2**24 - 1, 0),
                         (2**24 - 1, -2**24, 1), (1, -1, 0), (1, -2**24 - 1, 1)]:
        dwell = clean_dwell(rng, n, m, cpr=cpr)
        dwell["records"][rng.randint(1, n)]["bias_delta"] = bd
        await tb.play(dwell)
        act = (await tb.read())
        assert act["flags"] == bad * bit["bias_delta"], (cpr, bd, act["flags"])
        check(expected(dwell), act, f"bias_cpr {cpr}, bias_delta {bd}")
    for bn, bm in [(0, 0), (0, 1), (5, 0), (5, 6), (1, 2), (N_MAX - 1, N_MAX), (0, N_MAX)]:
        dwell = random_dwell(rng, n=3, m=1)
        await tb.start_dwell(bn, bm, 12345, 40)
        assert (await tb.read()) == {"busy": False, "done": True, "count": 0, "flags": bit["params"],
                             **{k: 0 for k in OUTPUTS}}, (bn, bm)
        await tb.feed(dwell["records"], dwell["gaps"][:-1] + [1])
        await tb.wait(SETTLE)
        dwell.update(n=bn, m=bm, k_fixed=12345, bias_cpr=40)
        assert (await tb.read()) == expected(dwell) and (await tb.read())["count"] == 0, (bn, bm)


#: The sequencer's steps and the sum each writes (None: the previous mark, not readable).
STEP_WORDS = [("prev", None), ("d", "sum_d"), ("start_d", "start_d"), ("end_d", "end_d"),
              ("c_rlg", "sum_a"), ("c_k", "sum_a"), ("start_a", "start_a"), ("end_a", "end_a")]


def steps_needed(k, n, m, bias_delta):
    """Which steps (:data:`STEP_WORDS` order) sample ``k`` (1..N) needs, by the rule of
    hdl.accumulator: the previous mark, D, C's RLG term; C's k term if bias_delta is not 0;
    start_d and start_a if k < M; end_d and end_a if k >= N - M + 1."""
    return [True, True, k < m, k >= n - m + 1, True, bias_delta != 0, k < m, k >= n - m + 1]


def steps_cycles(k, n, m, bias_delta):
    """Cycles the sequencer takes for sample ``k`` (1..N): three (read, add, write) per step the
    sample needs, one per step it skips."""
    return sum(3 if need else 1 for need in steps_needed(k, n, m, bias_delta))


@cocotb.test()
async def busy_done_timing(dut):
    """After reset neither busy nor done; busy from the cycle after start; the last sample (and
    done) exactly 1 + its steps' cycles after the last strobe, never later than LATENCY, then
    sticky until the next start."""
    rng = random.Random(ACC_SEED + 4)
    tb = AccTB(dut)
    await tb.start()
    assert (await tb.read()) == {"busy": False, "done": False, "count": 0, "flags": 0,
                                 **{k: 0 for k in OUTPUTS}}
    for n, m, bd in [(1, 1, 1), (5, 5, -1), (40, 17, 0), (40, 40, 1), (6, 1, 0)]:
        dwell = clean_dwell(rng, n, m)
        dwell["records"] = dwell["records"][:n + 1]
        dwell["records"][-1]["bias_delta"] = bd * dwell["bias_cpr"]
        await tb.start_dwell(dwell["n"], dwell["m"], dwell["k_fixed"], dwell["bias_cpr"])
        state = tb.status()
        assert state["busy"] and not state["done"]
        await tb.feed(dwell["records"][:-1], [LATENCY + 1] * (n - 1) + [LATENCY + 1])
        await tb.feed(dwell["records"][-1:], [1])      # last strobe in cycle t; now t + 1
        cycles = 1 + steps_cycles(n, n, m, bd)
        assert cycles <= LATENCY
        for after in range(1, cycles):
            state = tb.status()
            assert state["busy"] and not state["done"] and state["count"] == n - 1, \
                (n, after, state)
            await tb.wait(1)
        state = tb.status()
        assert state["done"] and not state["busy"] and state["count"] == n, (n, cycles, state)
        check(expected(dwell), (await tb.read()), f"done at t + {cycles}, N {n}")
        await tb.wait(rng.randint(100, 2000))
        check(expected(dwell), (await tb.read()), "done is sticky")


@cocotb.test()
async def waiting_record_and_overrun(dut):
    """Two records 2 cycles apart are both taken (one waits); a third 2 cycles later is dropped
    (mark 0 takes one cycle only, so it does not count) and sets ``overrun`` alone; reads of the sums in every cycle while samples are worked on
    delay the sums but change none."""
    rng = random.Random(ACC_SEED + 5)
    tb = AccTB(dut)
    await tb.start()
    bit = {name: 1 << i for i, name in enumerate(ACC_FLAG_NAMES)}
    # pairs: every other gap the 2-cycle minimum
    dwell = clean_dwell(rng, 30, 7)
    dwell["records"] = dwell["records"][:31]
    gaps = [2 if i % 2 == 0 else 2 * LATENCY for i in range(31)]
    await tb.start_dwell(dwell["n"], dwell["m"], dwell["k_fixed"], dwell["bias_cpr"])
    await tb.feed(dwell["records"], gaps[:-1] + [2 * LATENCY])
    check(expected(dwell), (await tb.read()), "pairs 2 cycles apart")
    # triples: the third is dropped
    dwell = clean_dwell(rng, 10, 3)
    await tb.start_dwell(dwell["n"], dwell["m"], dwell["k_fixed"], dwell["bias_cpr"])
    await tb.feed(dwell["records"][:4], [2 * LATENCY, 2, 2, 3 * LATENCY])
    state = tb.status()
    assert state["flags"] == bit["overrun"] and state["count"] == 2, state
    dropped = dwell["records"][:3]
    check(dict(expected(dwell, dropped), flags=bit["overrun"]), (await tb.read()),
          "third record dropped")
    # host reads every cycle while a dwell is fed: same result as the model
    dwell = clean_dwell(rng, 12, 5)
    dwell["records"] = dwell["records"][:13]
    await tb.start_dwell(dwell["n"], dwell["m"], dwell["k_fixed"], dwell["bias_cpr"])
    d = dut
    for rec in dwell["records"]:
        d.record.value = record_to_int(rec)
        d.sample_valid.value = 1
        d.r_en.value, d.r_sel.value = 1, rng.randrange(len(SUM_NAMES))
        await tb.wait(1)
        d.sample_valid.value = 0
        for _ in range(6 * LATENCY):
            d.r_en.value, d.r_sel.value = rng.random() < 0.5, rng.randrange(len(SUM_NAMES))
            await tb.wait(1)
    d.r_en.value = 0
    check(expected(dwell), (await tb.read()), "reads while working")


def write_schedule(dwell, records, strobes):
    """When each sum changes, by the timing rule of :func:`steps_needed` with the sequencer idle
    at every strobe: ``(writes, counted)``, ``writes`` a list of ``(cycle, sum name, value)``
    (the write cycle: the new value is in the memory from the next cycle on) and ``counted`` the
    cycles from which ``count`` is 1, 2, ... Values from :func:`expected` of the records so far;
    between its two writes ``sum_a`` holds the RLG term alone, ``C_{k-1} + diff * 2**16``."""
    writes, counted = [], []
    n, m = dwell["n"], dwell["m"]
    for k in range(1, len(records)):
        old, new = expected(dwell, records[:k]), expected(dwell, records[:k + 1])
        rec, prev = records[k], records[k - 1]
        diff = (rec["rlg_mark"] - prev["rlg_mark"] + 2**31) % 2**32 - 2**31
        cycle = strobes[k] + 1
        for (step, word), need in zip(STEP_WORDS, steps_needed(k, n, m, rec["bias_delta"])):
            if need:
                if word is not None:
                    value = old[word] + (diff << 16) if step == "c_rlg" else new[word]
                    writes.append((cycle + 2, word, value))
                cycle += 3
            else:
                cycle += 1
        assert new["sum_a"] == old["sum_a"] + (diff << 16) or rec["bias_delta"] != 0
        counted.append(cycle)
    return writes, counted


@cocotb.test(skip=not REGISTERED)
async def host_port_never_stalls(dut):
    """registered_operand only (the host has its own read port): with a host read in most cycles
    (random sums; the others without r_en, where r_data must hold), ``count`` steps exactly 1 +
    its steps' cycles after each strobe (no read delays it), and every read returns the sum as
    it was in the cycle of the read: the old value, whole, up to and including the cycle it is
    written, the new one after, and 0 for a sum not written since start (though the memory still
    holds the previous dwell's)."""
    rng = random.Random(ACC_SEED + 6)
    tb = AccTB(dut)
    await tb.start()
    d = dut
    gap = LATENCY + 3
    checked = 0
    for n, m in [(6, 3), (5, 5), (7, 1), (4, 2), (9, 4)]:
        dwell = clean_dwell(rng, n, m)
        records = dwell["records"][:n + 1]
        for rec in records[1:]:
            rec["bias_delta"] = rng.choice([dwell["bias_cpr"], -dwell["bias_cpr"], 0])
        await tb.start_dwell(dwell["n"], dwell["m"], dwell["k_fixed"], dwell["bias_cpr"])
        # local cycle 0 is now (the cycle after start); strobes from cycle 2, gap cycles apart
        strobes = [2 + i * gap for i in range(len(records))]
        writes, counted = write_schedule(dwell, records, strobes)
        values = {name: 0 for name in SUM_NAMES}     # the memory as the host sees it
        shown = None                                  # what r_data must show now
        for cycle in range(strobes[-1] + gap):
            for when, word, value in writes:
                if when == cycle - 1:
                    values[word] = value
            got = int(d.r_data.value)
            assert shown is None or got == shown % 2**SUM_WIDTH, (n, m, cycle, got, shown)
            count = sum(cycle >= c for c in counted)
            assert int(d.count.value) == count, (n, m, cycle, int(d.count.value), count)
            assert bool(int(d.done.value)) == (count == n), (n, m, cycle)
            if cycle in strobes:
                d.record.value = record_to_int(records[strobes.index(cycle)])
            d.sample_valid.value = int(cycle in strobes)
            if rng.random() < 0.8:
                request = rng.randrange(len(SUM_NAMES))
                d.r_en.value, d.r_sel.value = 1, request
                shown = values[SUM_NAMES[request]]
                checked += 1
            else:
                d.r_en.value, d.r_sel.value = 0, rng.randrange(len(SUM_NAMES))
            await tb.wait(1)
        d.r_en.value = d.sample_valid.value = 0
        check(expected(dwell, records), (await tb.read()), f"host reads every cycle, N {n}")
    dut._log.info("%d reads, each equal to the sum as of its cycle", checked)
