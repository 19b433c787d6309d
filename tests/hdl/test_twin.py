"""The twin's board model against the real gateware: tb_twin.py runs the board wired to the
instrument emulator in Verilator and logs its inputs' cycles; the board model
(:class:`sim.instrument_model.InstrumentModel`) replays the same inputs at the same cycles and
must give the same records, field for field, and the same accumulator results."""

import json
import time

import pytest

from contract.registers import REGISTERS
from sim.instrument_model import InstrumentModel
from sim.twin import RateSchedule, replay_setup
from runner import Bench, cocotb_tests
from twin_top import TwinTop, TWIN_PROBES
import twin_params as P

pytestmark = pytest.mark.cocotb


@pytest.fixture(scope="module")
def twin_log():
    bench = Bench("twin", TwinTop(params=P.PARAMS, emulator=P.EMU_PARAMS), probes=TWIN_PROBES)
    path = bench.build_dir / "twin_log.json"
    bench.config = {"log": str(path)}
    path.unlink(missing_ok=True)
    for case in cocotb_tests("tb_twin"):
        bench.run("tb_twin", testcase=case)
    return json.loads(path.read_text())


def replay(log, end_tick):
    """The board model's records latched before ``end_tick`` for the bench's logged inputs."""
    setup = replay_setup(clock_hz=P.CLOCK_HZ, emulator=P.EMU_PARAMS, core=P.PARAMS.core,
                         step_width=P.PARAMS.step_width, schedule=RateSchedule(log["rates"]))
    model = InstrumentModel(setup)
    for reg in REGISTERS:                      # the register file's reset values, then the writes
        if reg.access.value == "rw" and reg.name != "STREAM_CTRL":
            model.configure(reg.name, reg.reset)
    for _, name, value in log["writes"]:
        if REGISTERS[name].access.value == "rw" and name != "STREAM_CTRL":
            model.configure(name, value)
    records = []
    for tick, bits in log["commands"]:
        records += model.advance(tick)
        model.command(bits)
    records += model.advance(end_tick)
    return records, model


def test_twin_records_match_rtl(twin_log):
    log = twin_log
    lat = P.PARAMS.core.latency(P.PARAMS.core.bias_hold)
    rtl = [r for r in log["records"] if r["t_mark"] - P.PARAMS.core.timebase_init + lat
           < P.END_TICK]
    wall0 = time.perf_counter()
    model, state = replay(log, P.END_TICK)
    wall = time.perf_counter() - wall0
    sim_s = P.END_TICK / P.CLOCK_HZ
    rtl_sim_s = log["ticks"] / P.CLOCK_HZ
    print(f"\nRTL bench: {rtl_sim_s:.3f} s simulated in {log['wall_s']:.1f} s wall = "
          f"{rtl_sim_s / log['wall_s']:.4f} simulated s per wall s")
    print(f"board model: {sim_s:.3f} s simulated in {wall:.3f} s wall = "
          f"{sim_s / wall:.1f} simulated s per wall s")
    # the scenario does what it is meant to: enough records, reversals, a platform move
    assert len(rtl) >= 20, len(rtl)
    assert sum(r["bias_delta"] == 0 and not r["first"] for r in rtl) >= 4
    assert any(r["plat_moving"] for r in rtl) and any(r["plat_homed"] for r in rtl)
    assert len({r["seq_state"] for r in rtl}) >= 2
    for i, (a, b) in enumerate(zip(rtl, model)):
        diff = {k: (a[k], b.get(k)) for k in a if a[k] != b.get(k)}
        assert not diff, f"record {i} (seq {a['seq']}): RTL vs model {diff}"
        assert set(a) == set(b)
    assert len(rtl) == len(model), (len(rtl), len(model))
    # the bias motor outputs: the sequencer model's drive changes at the RTL's cycles
    drive = [tuple(c) for c in log["drive"] if c[0] < P.END_TICK]
    assert state.table.changes == drive, (state.table.changes, drive)
    # the platform controller's step edges (closed on the core's count) at the RTL's cycles
    steps = [(t, d) for t, d, en in log["steps"] if en and t < P.END_TICK]
    step_ticks, step_pis = state.plat.step_list()
    pis = [P.EMU_PARAMS.pi0] + step_pis
    ups = [int(b > a) for a, b in zip(pis, pis[1:])]
    assert list(zip(step_ticks, ups)) == steps
    assert len(steps) > 100 and len({d for _, d in steps}) == 2
    # the accumulator's dwell (strobe timing, first sequence number, sums)
    for name, value in log["acc"].items():
        assert state.status(name) == value, (name, value, state.status(name))
