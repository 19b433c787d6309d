"""Cocotb bench of the acquisition core under lost input signals (issue 7, docs/faults.md): the
RLG fringes stop, a bias-encoder channel dies, the index never comes. The RTL must equal the
reference model record for record (:func:`tb_core.run_directed`), and the records say what an
oracle read off the motion says: stale RLG flagged, no mark crossings without the channel or
the index."""

import cocotb

import scenarios as sc
from bench_params import BIAS_CPR, MARK_POS
from tb_core import run_directed, bias_revolutions, wrap32, PARAMS


@cocotb.test()
async def rlg_fringes_stop(dut):
    """The RLG turns with the table for two revolutions, then its fringes stop: every later
    record is flagged rlg_stale, keeps the last reference edge and count, and is not an error."""
    bias = bias_revolutions(5, +1, start=2)
    per_rev = BIAS_CPR * 37 // 5
    rlg = sc.steady(sc.START_TICK, 2 * per_rev, 5, +1)
    scen = sc.directed_scenario(bias, cpr=BIAS_CPR, index_pos=5, rlg=rlg)
    crossings = sc.expected_crossings(bias, cpr=BIAS_CPR, index_pos=5, mark_pos=MARK_POS)
    _, recs = await run_directed(dut, scen)
    assert len(recs) == len(crossings) == 5
    stop = rlg.end
    for rec, (tick, _, _) in zip(recs, crossings):
        after = tick > stop + 4 * 5                       # no reference edge since the last mark
        prev_after = [c for c in crossings if c[0] < tick and c[0] > stop]
        stale = bool(prev_after) and after
        assert rec["rlg_stale"] == int(stale), (rec, tick, stop)
        assert rec["rlg_err"] == 0
        if after:
            assert rec["rlg_mark"] == wrap32(PARAMS.rlg_init + rlg.position_at(stop))
    assert sum(r["rlg_stale"] for r in recs) >= 2
    assert recs[-1]["t_ref1"] == recs[-2]["t_ref1"] and recs[-1]["rlg_ref"] == recs[-2]["rlg_ref"]


@cocotb.test()
async def bias_channel_lost(dut):
    """Channel B of the bias encoder goes dead after two revolutions: A alone makes the count
    dither by one, so no revolution mark is crossed again (marks stop: the sequencer's mark
    timeout is the fault), and no illegal transition is counted."""
    bias = bias_revolutions(5, +1, start=2)
    scen = sc.directed_scenario(bias, cpr=BIAS_CPR, index_pos=5)
    crossings = sc.expected_crossings(bias, cpr=BIAS_CPR, index_pos=5, mark_pos=MARK_POS)
    t_loss = (crossings[1][0] + crossings[2][0]) // 2
    scen.edges["bias_b"] = [e for e in scen.edges["bias_b"] if e[0] < t_loss]
    tb, recs = await run_directed(dut, scen)
    good = [c for c in crossings if c[0] < t_loss]
    assert len(good) == 2
    assert [r["t_mark"] for r in recs[:2]] == [(PARAMS.timebase_init + c[0]) & ((1 << 64) - 1)
                                               for c in good]
    assert all(r["bias_delta"] == 0 for r in recs[2:])   # chatter at most, never a revolution
    status = await tb.status()
    assert status["errors"]["bias"] == PARAMS.errors_init & 0xFFFF
    assert all(r["bias_err"] == 0 for r in recs)


@cocotb.test()
async def bias_index_never_seen(dut):
    """No index pulse at all: no mark is ever recognised, so no record is latched (the marks the
    sequencer waits for never come), and the core says the index was not seen."""
    bias = bias_revolutions(4, +1, start=2)
    scen = sc.directed_scenario(bias, cpr=BIAS_CPR, index_pos=5)
    scen.edges["bias_z"] = []
    tb, recs = await run_directed(dut, scen)
    assert recs == []
    status = await tb.status()
    assert not status["index_seen"]
