"""Cocotb bench of the acquisition core: the RTL against the reference model record for record,
and directed cases checked against an oracle read straight off the motion."""

import cocotb
import numpy as np
from cocotb.triggers import RisingEdge, ReadOnly, with_timeout

from hdl.params import CoreParams
from hdl.record import record_from_int, RECORD_LAYOUT
from sim.core_model import CoreModel
from tb_common import ClockedTB, PinDriver, StreamMonitor, bench_config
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
        for name in ("rlg_a", "rlg_b", "bias_a", "bias_b", "bias_z", "plat_a", "plat_b", "plat_z",
                     "plat_moving", "seq_state", "clear_errors"):
            getattr(dut, name).value = 0
        self.monitor = StreamMonitor(self, "records", record_from_int)

    async def run(self, scenario, *, stall=None):
        """Play ``scenario``; with ``stall=(start, stop)`` the reader takes nothing in between."""
        await self.start()
        cocotb.start_soon(self.monitor.run())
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
