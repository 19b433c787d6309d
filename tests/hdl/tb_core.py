"""Cocotb bench of the acquisition core: the RTL against the reference model record for record,
and directed cases checked against an oracle read straight off the motion."""

import cocotb
import numpy as np
from cocotb.triggers import RisingEdge, ReadOnly, with_timeout

from contract.params import CoreParams
from contract.record import record_from_int
from hdl.record import RECORD_LAYOUT
from sim.core_model import CoreModel
from tb_common import ClockedTB, PinDriver, StreamMonitor, StrobeMonitor, bench_config
from bench_params import BIAS_CPR, MARK_POS, SEED, RANDOM_RLG_EDGES
import scenarios as sc

PARAMS = CoreParams(**bench_config()["params"])
L_RLG = PARAMS.latency(PARAMS.rlg_hold)
L_BIAS = PARAMS.latency(PARAMS.bias_hold)
TB_MASK = (1 << 64) - 1


def wrap32(v):
    v &= 0xFFFF_FFFF
    return v - (1 << 32) if v >> 31 else v


class CoreTB(ClockedTB):
    """Drives the core's pins from a scenario and collects its records."""

    def __init__(self, dut, *, cpr=BIAS_CPR, mark_pos=MARK_POS):
        super().__init__(dut)
        self.cpr, self.mark_pos = cpr, mark_pos
        dut.bias_cpr.value = cpr
        dut.mark_pos.value = mark_pos
        dut.records__ready.value = 1
        if PARAMS.record_lanes:             # every lane of the record FIFO reads the record
            dut.record_lanes.value = (1 << len(dut.record_lanes)) - 1
        for name in ("rlg_a", "rlg_b", "bias_a", "bias_b", "bias_z", "plat_a", "plat_b", "plat_z",
                     "plat_moving", "seq_state", "clear_errors"):
            getattr(dut, name).value = 0
        self.monitor = StreamMonitor(self, "records", record_from_int)
        self.marks = StrobeMonitor(self, "mark", "mark_record", record_from_int)
        self.samples = StrobeMonitor(self, "sample", "sample_record", record_from_int)

    async def run(self, scenario, *, stall=None):
        """Play ``scenario``; with ``stall=(start, stop)`` the reader takes nothing in between."""
        await self.start()
        cocotb.start_soon(self.monitor.run())
        cocotb.start_soon(self.marks.run())
        cocotb.start_soon(self.samples.run())
        changes = dict(scenario.edges)
        changes.update(scenario.controls)
        driver = PinDriver(self, changes)
        if stall is not None:
            cocotb.start_soon(self._stall(*stall))
        await driver.run()
        await self.until_tick(max(scenario.end_tick, driver.last_tick + 50,
                                  stall[1] + 50 if stall else 0))
        await self.cycles(PARAMS.fifo_depth + 10)
        return self.monitor.items

    async def _stall(self, start, stop):
        await self.until_tick(start)
        self.dut.records__ready.value = 0
        await self.until_tick(stop)
        self.dut.records__ready.value = 1

    def model(self, scenario, *, stall=None):
        return CoreModel(PARAMS, bias_cpr=self.cpr, mark_pos=self.mark_pos).run(
            scenario.edges, controls=scenario.controls, stall=stall)

    async def status(self):
        await RisingEdge(self.dut.clk)
        await ReadOnly()
        d = self.dut
        return {
            "counts": {"rlg": wrap32(int(d.rlg_count.value)), "bias": wrap32(int(d.bias_count.value)),
                       "plat": wrap32(int(d.plat_count.value))},
            "errors": {"rlg": int(d.rlg_errors.value), "bias": int(d.bias_errors.value),
                       "plat": int(d.plat_errors.value)},
            "lost_total": int(d.lost_total.value),
            "seq": int(d.seq.value),
            "index_seen": bool(int(d.index_seen.value)),
            "plat_homed": bool(int(d.plat_homed.value)),
            "phase": int(d.phase.value),
        }


def check_marks(tb, streamed):
    """``mark``/``mark_record`` carry every crossing's record, the FIFO's and the lost ones;
    ``sample``/``sample_record`` the same records, in the same cycle with the record stage, a
    cycle earlier without it."""
    lag = 0 if PARAMS.record_stage else 1
    marks, samples = tb.marks.items, tb.samples.items
    assert samples == [(tick - lag, rec) for tick, rec in marks], (samples[:3], marks[:3])
    by_seq = {rec["seq"]: rec for _, rec in marks}
    assert len(by_seq) == len(marks) >= len(streamed)
    for rec in streamed:
        assert by_seq.get(rec["seq"]) == rec, rec


def scoreboard(expected, actual):
    """Compares record lists; fails at the first difference, naming the fields."""
    for i, (exp, act) in enumerate(zip(expected, actual)):
        diff = {k: (exp[k], act[k]) for k in exp if exp[k] != act[k]}
        assert not diff, f"record {i} (seq {exp['seq']}): (model, RTL) differ in {diff}"
    assert len(expected) == len(actual), f"model gave {len(expected)} records, RTL {len(actual)}"


def check_status(model_result, status):
    for key in ("counts", "errors", "lost_total", "seq", "index_seen", "plat_homed", "phase"):
        assert getattr(model_result, key) == status[key], \
            f"{key}: model {getattr(model_result, key)} RTL {status[key]}"


def check_against_oracle(records, scenario, *, cpr, mark_pos):
    """Every record's mark fields equal what the motion itself says."""
    crossings = sc.expected_crossings(scenario.bias, cpr=cpr, index_pos=scenario.bias_index_pos,
                                      mark_pos=mark_pos)
    assert len(records) == len(crossings), f"{len(records)} records for {len(crossings)} crossings"
    prev = None
    for rec, (tick, direction, canon) in zip(records, crossings):
        assert rec["t_mark"] == (PARAMS.timebase_init + tick) & TB_MASK, (rec, tick)
        assert rec["dir"] == direction, (rec, direction)
        if prev is None:
            assert rec["first"] == 1 and rec["bias_delta"] == 0
        else:
            assert rec["first"] == 0
            assert rec["bias_delta"] == canon - prev, (rec, canon, prev)
            assert rec["bias_delta"] in (0, cpr, -cpr)
        prev = canon
        if scenario.rlg is not None:
            # RLG changes reach the latch L_RLG cycles after the pins, the mark L_BIAS cycles
            rlg_pos = scenario.rlg.position_at(tick + L_BIAS - L_RLG)
            assert rec["rlg_mark"] == wrap32(PARAMS.rlg_init + rlg_pos), (rec, rlg_pos)


@cocotb.test()
async def random_against_model(dut):
    """100 000 random RLG edges with reversals, chatter, glitches, illegal jumps, wrap-around:
    zero mismatching records."""
    tb = CoreTB(dut)
    scen = sc.random_scenario(SEED, n_rlg=RANDOM_RLG_EDGES, params=PARAMS, cpr=BIAS_CPR,
                              mark_pos=MARK_POS)
    assert len(scen.rlg.ticks) >= RANDOM_RLG_EDGES
    expected = tb.model(scen)
    actual = await tb.run(scen)
    scoreboard(expected.records, actual)
    check_status(expected, await tb.status())
    check_marks(tb, actual)
    # the stimulus reached what it is meant to exercise
    recs = expected.records
    deltas = {r["bias_delta"] for r in recs}
    assert {BIAS_CPR, -BIAS_CPR, 0} <= deltas, deltas
    assert len(recs) > 150
    assert any(r["seq"] < 10 for r in recs) and any(r["seq"] > (1 << 32) - 10 for r in recs)
    assert any(r["t_mark"] < 1 << 40 for r in recs) and any(r["t_mark"] > 1 << 63 for r in recs)
    assert any(r["rlg_mark"] < 0 for r in recs) and any(r["rlg_mark"] > 0 for r in recs)
    assert expected.errors["rlg"] < PARAMS.errors_init     # wrapped
    dut._log.info("%d records, %d RLG edges, all equal", len(recs), len(scen.rlg.ticks))


def bias_revolutions(n_revs, direction, *, gap=37, start=0, start_tick=sc.START_TICK):
    return sc.steady(start_tick, n_revs * BIAS_CPR, gap, direction, start)


async def run_directed(dut, scenario, *, stall=None):
    """Runs a directed scenario; the RTL must equal the model, and the records the oracle."""
    tb = CoreTB(dut)
    expected = tb.model(scenario, stall=stall)
    actual = await tb.run(scenario, stall=stall)
    scoreboard(expected.records, actual)
    check_status(expected, await tb.status())
    check_marks(tb, actual)
    return tb, actual


@cocotb.test()
async def forward_turning(dut):
    """Turning up through several revolutions: one record per revolution, +cpr each."""
    bias = bias_revolutions(5, +1, start=2)
    rlg = sc.steady(sc.START_TICK, 5 * BIAS_CPR * 37 // 5, 5, +1)
    scen = sc.directed_scenario(bias, cpr=BIAS_CPR, index_pos=5, rlg=rlg)
    _, recs = await run_directed(dut, scen)
    check_against_oracle(recs, scen, cpr=BIAS_CPR, mark_pos=MARK_POS)
    assert len(recs) == 5 and all(r["dir"] == 1 for r in recs)
    assert [r["bias_delta"] for r in recs[1:]] == [BIAS_CPR] * 4


@cocotb.test()
async def backward_turning(dut):
    """Turning down: the same mark edge, recognised downwards, -cpr each."""
    bias = bias_revolutions(5, -1, start=7)
    rlg = sc.steady(sc.START_TICK, 5 * BIAS_CPR * 37 // 5, 5, -1)
    scen = sc.directed_scenario(bias, cpr=BIAS_CPR, index_pos=5, rlg=rlg)
    _, recs = await run_directed(dut, scen)
    check_against_oracle(recs, scen, cpr=BIAS_CPR, mark_pos=MARK_POS)
    assert len(recs) == 5 and all(r["dir"] == 0 for r in recs)
    assert [r["bias_delta"] for r in recs[1:]] == [-BIAS_CPR] * 4


@cocotb.test()
async def reversal_before_mark_and_back(dut):
    """Up through the mark, reverse before the next one, come back down across it, reverse
    again: deltas 0 across each reversal, never a missed or doubled crossing."""
    up1 = sc.steady(sc.START_TICK, 60, 29, +1, start=0)           # 0 -> 60: index 5, mark 22, 62 not
    down = sc.steady(int(up1.ticks[-1]), 50, 31, -1)              # 60 -> 10: crosses 22 downwards
    up2 = sc.steady(int(down.ticks[-1]), 95, 23, +1)              # 10 -> 105: crosses 22 and 62
    bias = sc.concat(up1, down, up2)
    scen = sc.directed_scenario(bias, cpr=BIAS_CPR, index_pos=5)
    _, recs = await run_directed(dut, scen)
    check_against_oracle(recs, scen, cpr=BIAS_CPR, mark_pos=MARK_POS)
    assert [(r["dir"], r["bias_delta"]) for r in recs] == [(1, 0), (0, 0), (1, 0), (1, BIAS_CPR), (1, BIAS_CPR)]


@cocotb.test()
async def chatter_across_mark(dut):
    """The table dithering one count either side of the mark: every crossing latched, deltas 0,
    directions alternating."""
    up = sc.steady(sc.START_TICK, 21, 40, +1, start=0)            # 0 -> 21: just below the mark edge
    ticks = int(up.ticks[-1]) + PARAMS.bias_hold + 1 + np.arange(12) * (PARAMS.bias_hold + 1)
    chatter = sc.Motion(ticks.astype(np.int64), np.array([1, -1] * 6, np.int64))
    after = sc.steady(int(ticks[-1]), 45, 40, +1)
    bias = sc.concat(up, chatter, after)
    scen = sc.directed_scenario(bias, cpr=BIAS_CPR, index_pos=5)
    _, recs = await run_directed(dut, scen)
    check_against_oracle(recs, scen, cpr=BIAS_CPR, mark_pos=MARK_POS)
    assert [r["dir"] for r in recs[:12]] == [1, 0] * 6
    assert all(r["bias_delta"] == 0 for r in recs[:13])
    assert recs[-1]["bias_delta"] == BIAS_CPR


@cocotb.test()
async def illegal_transitions(dut):
    """Two-channel jumps on the RLG are counted, flagged on the next record only, leave the
    count alone, and the sticky flag clears on request."""
    bias = bias_revolutions(4, +1, start=2)
    rlg = sc.steady(sc.START_TICK, 4 * BIAS_CPR * 37 // 11, 11, +1)
    scen = sc.directed_scenario(bias, cpr=BIAS_CPR, index_pos=5, rlg=rlg)
    crossings = sc.expected_crossings(bias, cpr=BIAS_CPR, index_pos=5, mark_pos=MARK_POS)
    jump_tick = (crossings[1][0] + crossings[2][0]) // 2
    jump_tick += 5 - (jump_tick - sc.START_TICK) % 11                  # between two RLG steps
    scen.edges = sc.add_jump(scen.edges, "rlg_a", "rlg_b", jump_tick)
    tb, recs = await run_directed(dut, scen)
    assert [r["rlg_err"] for r in recs] == [0, 0, 1, 0]
    status = await tb.status()
    assert status["errors"]["rlg"] == (PARAMS.errors_init + 1) & 0xFFFF
    assert int(dut.error_flags.value) & 1
    await RisingEdge(dut.clk)
    dut.clear_errors.value = 1
    await RisingEdge(dut.clk)
    dut.clear_errors.value = 0
    await ReadOnly()
    assert not int(dut.error_flags.value) & 1


@cocotb.test()
async def glitches_shorter_and_longer_than_filter(dut):
    """Pulses one cycle shorter than the hold are removed; pulses of the hold pass as two
    real edges (and are then seen by the decoder)."""
    bias = bias_revolutions(3, +1, start=2)
    rlg = sc.steady(sc.START_TICK, 3 * BIAS_CPR * 37 // 40, 40, +1)
    scen = sc.directed_scenario(bias, cpr=BIAS_CPR, index_pos=5, rlg=rlg)
    short = PARAMS.rlg_hold - 1
    for i in range(20):          # short glitches on both RLG lines and the bias lines, between edges
        tick = sc.START_TICK + 40 * (3 + 2 * i) + 15
        scen.edges["rlg_b"] = sc.add_pulse(scen.edges["rlg_b"], tick, short)
        btick = sc.START_TICK + 37 * (5 + 3 * i) + 15
        scen.edges["bias_a"] = sc.add_pulse(scen.edges["bias_a"], btick, PARAMS.bias_hold - 1)
    scen.edges["plat_z"] = sc.add_pulse([], sc.START_TICK + 500, PARAMS.plat_hold - 1)
    tb, recs = await run_directed(dut, scen)
    check_against_oracle(recs, scen, cpr=BIAS_CPR, mark_pos=MARK_POS)   # as if no glitch
    status = await tb.status()
    assert status["counts"]["rlg"] == wrap32(PARAMS.rlg_init + rlg.position_at(scen.end_tick))
    assert status["errors"]["rlg"] == PARAMS.errors_init
    assert not status["plat_homed"]


@cocotb.test()
async def glitch_as_long_as_filter_passes(dut):
    """A pulse exactly as long as the hold is a real level: on the platform index it homes the
    platform (count zeroed) and shows in every later record."""
    bias = bias_revolutions(3, +1, start=2)
    plat = sc.steady(sc.START_TICK, 30, 50, +1, start=0)
    scen = sc.directed_scenario(bias, cpr=BIAS_CPR, index_pos=5, plat=plat)
    z_tick = sc.START_TICK + 50 * 20 + 20                  # after 20 steps up
    scen.edges["plat_z"] = sc.add_pulse([], z_tick, PARAMS.plat_hold)
    tb, recs = await run_directed(dut, scen)
    status = await tb.status()
    assert status["plat_homed"]
    assert status["counts"]["plat"] == 10                   # zeroed at step 20, then 10 more
    assert all(r["plat_homed"] == (r["t_mark"] - PARAMS.timebase_init & TB_MASK > z_tick)
               for r in recs)


@cocotb.test()
async def fifo_overflow_while_nobody_reads(dut):
    """With the reader stalled, the FIFO keeps its depth of records; the rest are lost,
    counted, flagged on the next record, and leave a gap in the sequence numbers."""
    n_revs = PARAMS.fifo_depth + 5
    bias = bias_revolutions(n_revs + 3, +1, start=2, gap=9)
    scen = sc.directed_scenario(bias, cpr=BIAS_CPR, index_pos=5)
    crossings = sc.expected_crossings(bias, cpr=BIAS_CPR, index_pos=5, mark_pos=MARK_POS)
    stall = (0, (crossings[n_revs - 1][0] + crossings[n_revs][0]) // 2)
    tb, recs = await run_directed(dut, scen, stall=stall)
    kept = PARAMS.fifo_depth
    lost = n_revs - kept
    assert [r["lost"] for r in recs[:kept + 1]] == [0] * kept + [1]
    assert recs[kept]["lost_count"] == lost
    assert (recs[kept]["seq"] - recs[kept - 1]["seq"]) & 0xFFFF_FFFF == lost + 1
    assert (await tb.status())["lost_total"] == (PARAMS.lost_init + lost) & 0xFFFF_FFFF
    assert recs[kept + 1]["lost"] == 0
    assert len(tb.marks.items) == len(recs) + lost      # the lost ones too


@cocotb.test()
async def counters_near_wrap_around(dut):
    """Time base, RLG, bias and platform counts and the sequence number all wrap during the
    run; records stay exact."""
    bias = bias_revolutions(50, +1, start=2, gap=80)
    rlg = sc.steady(sc.START_TICK, 50 * BIAS_CPR * 80 // 7, 7, +1)
    plat = sc.steady(sc.START_TICK, 40, 5000, -1)
    scen = sc.directed_scenario(bias, cpr=BIAS_CPR, index_pos=5, rlg=rlg, plat=plat)
    _, recs = await run_directed(dut, scen)
    check_against_oracle(recs, scen, cpr=BIAS_CPR, mark_pos=MARK_POS)
    assert any(r["seq"] == 0xFFFF_FFFF for r in recs) and any(r["seq"] == 0 for r in recs)
    t = [r["t_mark"] for r in recs]
    assert any(b < a for a, b in zip(t, t[1:])), "time base did not wrap"
    assert all(((b - a) & TB_MASK) == BIAS_CPR * 80 for a, b in zip(t[1:], t[2:]))
    assert PARAMS.rlg_init > 0 > recs[-1]["rlg_mark"]
    assert recs[0]["plat_pos"] < 0 < recs[-1]["plat_pos"]
    assert recs[-1]["bias_delta"] == BIAS_CPR


@cocotb.test()
async def rlg_at_fastest_rate(dut):
    """RLG steps every 2 cycles (the claimed maximum: half the clock): nothing lost, the
    reference edges 8 ticks apart, their count and timestamps exact."""
    gap = 2
    bias = bias_revolutions(4, +1, start=2, gap=43)
    rlg = sc.steady(sc.START_TICK, 4 * BIAS_CPR * 43 // gap, gap, +1)
    scen = sc.directed_scenario(bias, cpr=BIAS_CPR, index_pos=5, rlg=rlg)
    _, recs = await run_directed(dut, scen)
    check_against_oracle(recs, scen, cpr=BIAS_CPR, mark_pos=MARK_POS)
    refs = sc.expected_ref_edges(rlg)
    for r in recs:
        t_mark = (r["t_mark"] - PARAMS.timebase_init) & TB_MASK
        before = [e for e in refs if e[0] + L_RLG < t_mark + L_BIAS]
        (t0, _, _), (t1, d1, c1) = before[-2], before[-1]
        assert r["t_ref1"] == (PARAMS.timebase_init + t1) & TB_MASK
        assert r["t_ref0"] == (PARAMS.timebase_init + t0) & TB_MASK
        assert (r["t_ref1"] - r["t_ref0"]) & TB_MASK == 4 * gap
        assert r["rlg_ref"] == wrap32(PARAMS.rlg_init + c1) and r["ref_dir1"] == d1 == 1
