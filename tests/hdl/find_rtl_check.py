"""Run the gateware-in-the-loop find (tb_find_rtl.py) and check it: the board model's replay of
the logged inputs, the record comparison, and the azimuth's reference sigma. Shared by
test_find_rtl.py and, run as a script (``python tests/hdl/find_rtl_check.py --out FILE``: one
find's figures as JSON, :func:`bench_run`), by bench/rtl_find.py.

Reference sigma (eqs. 6-7, independent of the host's estimators): at each fine position the
rate error of an average over a dwell of ``t`` seconds is
``sigma_g^2 = Rw^2/t + Q^2/t^2``, Rw the angle random walk the physics puts in
(find_rtl_params.ARW) and ``Q = sqrt(2/12) * q``: the dwell's rate is the input angle between
its first and last mark over ``t``, each mark rounded to a whole count (uniform, 1/12 count^2;
the readout's quadrature skew of 0.1 count, counts alternately 1.1 and 0.9 wide, raises that by
3 %). The bias cancels. Eq. 6
then gives ``sigma = sqrt(sigma_g1^2 + sigma_g2^2) / (2*Omega_h)``. ``t`` is the position's
whole bias cycles times the cycle's duration measured on the RTL records (the median time
between marks one cycle apart). This is the ordinary average's sigma; the moving average
(the find's default) has a smaller quantization term and, with its trapezoidal weights over
12 samples (M = 4 or 5), a random-walk term at most 10 % larger (sum of squared weights 124/1296
or 160/1600 against 1/12), so 4 sigma bounds its error too.
"""

import json
import math
import time

import numpy as np

from contract.registers import REGISTERS
from sim.instrument_model import InstrumentModel
from sim.physics.earth import OMEGA_E
from sim.twin import RateSchedule, replay_setup
from runner import Bench, cocotb_tests
from twin_top import TwinTop, TWIN_PROBES
import find_rtl_params as P

__all__ = ["run_bench", "replay", "compare", "reference_sigma", "summary", "bench_run"]


def run_bench(*, coarse=True, estimator="moving", name="find_rtl"):
    """Build (once) and run the bench; returns its JSON log (with the build time, s)."""
    t0 = time.perf_counter()
    bench = Bench(name, TwinTop(params=P.PARAMS, emulator=P.EMU_PARAMS), probes=TWIN_PROBES)
    build_s = time.perf_counter() - t0
    path = bench.build_dir / "find_rtl_log.json"
    bench.config = {"log": str(path), "coarse": bool(coarse), "estimator": estimator}
    path.unlink(missing_ok=True)
    for case in cocotb_tests("tb_find_rtl"):
        bench.run("tb_find_rtl", testcase=case)
    if not path.exists():
        raise RuntimeError(f"the bench wrote no log ({path}): see the simulator's output")
    log = json.loads(path.read_text())
    log["build_s"] = build_s
    return log


def replay(log, end_tick, *, emulator=P.EMU_PARAMS, rates=None):
    """The board model's records latched before ``end_tick`` for the bench's logged inputs:
    register writes and command strobes at their cycles, in order, and the logged rates (or
    ``rates``, ``[(tick, r)]``), the instrument behind the pins ``emulator``."""
    setup = replay_setup(clock_hz=P.CLOCK_HZ, emulator=emulator, core=P.PARAMS.core,
                         step_width=P.PARAMS.step_width,
                         schedule=RateSchedule(log["rates"] if rates is None else rates))
    model = InstrumentModel(setup)
    for reg in REGISTERS:                      # the register file's reset values
        if reg.access.value == "rw" and reg.name != "STREAM_CTRL":
            model.configure(reg.name, reg.reset)
    events = [(t, 0, ("write", name, value)) for t, name, value in log["writes"]
              if REGISTERS[name].access.value == "rw" and name != "STREAM_CTRL"]
    events += [(t, 1, ("command", bits)) for t, bits in log["commands"]]
    records = []
    for tick, _, ev in sorted(events):
        if tick >= end_tick:
            break
        records += model.advance(tick)
        if ev[0] == "write":
            model.configure(ev[1], ev[2])
        else:
            model.command(ev[1])
    records += model.advance(end_tick)
    return records, model


def _latched_before(records, end_tick):
    lat = P.PARAMS.core.latency(P.PARAMS.core.bias_hold)
    return [r for r in records if r["t_mark"] - P.PARAMS.core.timebase_init + lat < end_tick]


def _diff(a, b):
    return {k: (a.get(k), b.get(k)) for k in set(a) | set(b) if a.get(k) != b.get(k)}


def compare(log, *, emulator=P.EMU_PARAMS, rates=None):
    """RTL records against the model's (:func:`replay`'s ``emulator`` and ``rates``) and
    against those the host received. Returns
    ``{"rtl": [...], "model": [...], "host": [...], "mismatch": [(source, i, diff)...],
    "model_s": wall s, "drive_ok", "steps_ok", "steps"}``."""
    end = log["end_tick"]
    rtl = _latched_before(log["records"], end)
    t0 = time.perf_counter()
    model, state = replay(log, end, emulator=emulator, rates=rates)
    model_s = time.perf_counter() - t0
    host = log["host"]["records"]
    mismatch = []
    for i, (a, b) in enumerate(zip(rtl, model)):
        d = _diff(a, b)
        if d:
            mismatch.append(("model", i, d))
    if len(rtl) != len(model):
        mismatch.append(("model", "count", (len(rtl), len(model))))
    for i, (a, b) in enumerate(zip(log["records"], host)):
        d = _diff(a, b)
        if d:
            mismatch.append(("host", i, d))
    if len(host) > len(log["records"]):
        mismatch.append(("host", "count", (len(log["records"]), len(host))))
    drive = [tuple(c) for c in log["drive"] if c[0] < end]
    steps = [(t, d) for t, d, en in log["steps"] if en and t < end]
    step_ticks, step_pis = state.plat.step_list()
    pis = [emulator.pi0] + step_pis
    ups = [int(b > a) for a, b in zip(pis, pis[1:])]
    return {"rtl": rtl, "model": model, "host": host, "mismatch": mismatch, "model_s": model_s,
            "drive_ok": state.table.changes == drive,
            "steps_ok": list(zip(step_ticks, ups)) == steps, "steps": len(steps)}


def cycle_ticks(records):
    """Median duration of one bias cycle on the records (marks one cycle apart), ticks."""
    period = 2 * (P.INSTRUMENT.turns + 1)
    t = np.array([r["t_mark"] for r in records], dtype=np.int64)
    return float(np.median(t[period:] - t[:-period]))


def reference_sigma(log):
    """The azimuth's 1-sigma from eqs. 6-7 (see the module doc), rad."""
    res = log["host"]["result"]
    t_cycle = cycle_ticks(log["records"]) / P.CLOCK_HZ
    q = P.Q_HOST * math.sqrt(2.0 / 12.0)
    var = [P.ARW ** 2 / t + q ** 2 / t ** 2
           for t in (c * t_cycle for c in res["cycles_per_position"])]
    omega_h = OMEGA_E * math.cos(P.LATITUDE)
    return math.sqrt(sum(var)) / (2 * omega_h)


def summary(log, cmp=None):
    """The figures of one run (SI; azimuths rad, times s)."""
    cmp = compare(log) if cmp is None else cmp
    res = log["host"]["result"] or {}
    sim_s = log["ticks"] / P.CLOCK_HZ
    err = None
    if res.get("azimuth") is not None:
        err = (res["azimuth"] - P.TRUE_AZIMUTH + math.pi) % (2 * math.pi) - math.pi
    return {
        "azimuth": res.get("azimuth"), "truth": P.TRUE_AZIMUTH, "error": err,
        "sigma": reference_sigma(log) if res else None, "sigma_host": res.get("azimuth_sigma"),
        "coarse": log["coarse"], "coarse_azimuth": res.get("coarse_azimuth"),
        "records_compared": min(len(cmp["rtl"]), len(cmp["model"])),
        "records_host": len(cmp["host"]), "mismatches": len(cmp["mismatch"]),
        "sim_s": sim_s, "wall_s": log["wall_s"], "sim_s_per_wall_s": sim_s / log["wall_s"],
        "cycles_per_wall_s": log["ticks"] / log["wall_s"], "build_s": log.get("build_s"),
        "model_s": cmp["model_s"], "find_duration": res.get("find_duration"),
    }


def bench_run(*, coarse=True, estimator="moving", name="find_rtl_bench"):
    """One gateware-in-the-loop find for the bench (:func:`bench.rtl_find.run` documents the
    keys): ``ok`` when the host's find finished, the error is within 4 sigma and every record
    matched the model's; ``failure`` is the host's traceback when its find failed (the figures
    are then None)."""
    log = run_bench(coarse=coarse, estimator=estimator, name=name)
    if log["host"]["error"] is not None:
        keys = ("azimuth", "error", "sigma", "sigma_host", "coarse_azimuth",
                "records_compared", "records_host", "mismatches", "model_s", "find_duration")
        sim_s = log["ticks"] / P.CLOCK_HZ
        return {"ok": False, "failure": log["host"]["error"], **{k: None for k in keys},
                "truth": P.TRUE_AZIMUTH,
                "coarse": coarse, "estimator": estimator, "sim_s": sim_s,
                "wall_s": log["wall_s"], "sim_s_per_wall_s": sim_s / log["wall_s"],
                "cycles_per_wall_s": log["ticks"] / log["wall_s"], "build_s": log.get("build_s")}
    s = summary(log, compare(log))
    ok = abs(s["error"]) < 4 * s["sigma"] and s["mismatches"] == 0
    return {"ok": bool(ok), "failure": None, "estimator": estimator, **s}


if __name__ == "__main__":
    import argparse
    parser = argparse.ArgumentParser(description="one gateware-in-the-loop find, as JSON")
    parser.add_argument("--out", required=True, help="the JSON file to write")
    parser.add_argument("--no-coarse", action="store_true", help="skip the coarse find")
    parser.add_argument("--estimator", default="moving")
    args = parser.parse_args()
    result = bench_run(coarse=not args.no_coarse, estimator=args.estimator)
    with open(args.out, "w") as f:
        json.dump(result, f)
