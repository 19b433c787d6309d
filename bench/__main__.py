"""``python -m bench``: regenerate bench/results/ (report.md, report.json, fig3-5.png, and
every run's raw result in runs.json).

Options: ``--quick`` (a few runs of each, to check the bench itself), ``--jobs N`` (processes,
default min(2, CPUs)), ``--out DIR``, ``--no-build`` (do not build missing bring-up
bitstreams), ``--build-instrument`` (build the instrument variant too, into
build/bench/), ``--make-test-log FILE`` (a saved log of ``make test`` for its wall time),
``--only-gateware`` (regenerate only the gateware section, keeping the rest of the last report).
"""

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

from sim.preset import load_preset
from . import gateware, heading, machine, paper, plots, report, speed
from .runs import run_tasks

ROOT = Path(__file__).resolve().parent.parent


def gyro_of_preset(preset):
    """eq8_sigma's keyword arguments for a preset (SI)."""
    return {"arw": preset.rlg.arw, "q": preset.rlg.pulse_equivalent,
            "latitude": preset.site.latitude, "move_time": preset.procedure.platform_move_time,
            "sample_time": 2 * math.pi / preset.table.rate, "bias": 0.0}


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results")
    ap.add_argument("--no-build", action="store_true")
    ap.add_argument("--build-instrument", action="store_true")
    ap.add_argument("--make-test-log", type=Path, default=None)
    ap.add_argument("--no-rtl", action="store_true",
                    help="skip the gateware-in-the-loop find (Verilator, about 3 min)")
    ap.add_argument("--only-gateware", action="store_true",
                    help="rebuild/re-read the bitstream reports and rewrite section 3 of the "
                         "last report only (the twin runs of a full report take about an hour)")
    args = ap.parse_args(argv)
    os.chdir(ROOT)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.only_gateware:
        return only_gateware(args)
    jobs = args.jobs or min(2, os.cpu_count() or 1)
    config = paper.QUICK if args.quick else paper.FULL
    t0 = time.monotonic()
    info = machine.machine_info()
    git_start = machine.git_info(ROOT)     # the code the runs import is the tree's at the start

    def say(msg):
        print(f"[bench {time.monotonic() - t0:6.0f} s] {msg}", flush=True)

    say("speed: one fine find alone")
    one = speed.one_find()
    say(f"  {one['speed']:.0f} x real time")
    labelled = paper.plan(config)
    say(f"{len(labelled)} runs on {jobs} processes")
    last = [0]

    def progress(done, total):
        if done == total or done - last[0] >= max(1, total // 10):
            last[0] = done
            say(f"  {done}/{total} runs")
    w0 = time.monotonic()
    results = run_tasks([t for _, t in labelled], jobs=jobs, progress=progress)
    wall = time.monotonic() - w0
    pairs = list(zip([lab for lab, _ in labelled], results))
    preset = load_preset("paper")
    analysis = paper.analyse(pairs, gyro_of_preset(preset))
    sweep = paper.merge_sweep([r for lab, r in pairs if lab == "fig5"])
    say("heading study: whole finds at random azimuths, fine finds off east, --target-sigma 16")
    htasks = heading.plan(runs=heading.RUNS_QUICK if args.quick else heading.RUNS_FULL)
    last[0] = 0
    hres = heading.run_all(htasks, jobs=jobs, progress=progress)
    hanalysis = heading.analyse(hres, gyro_of_preset(preset))
    rtl = None
    if not args.no_rtl:
        say("the gateware in the loop: the host's find against the RTL in Verilator")
        from . import rtl_find
        rtl = rtl_find.run()
        say(f"  {'ok' if rtl['ok'] else 'FAILED'}, {rtl['sim_s_per_wall_s']:.3f} sim s per wall s")
    say("gateware reports")
    gw = gateware.collect(ROOT, build_missing=not args.no_build,
                          build_instrument=args.build_instrument)
    out = {
        "machine": info, "git": git_start, "git_at_end": machine.git_info(ROOT), "jobs": jobs,
        "config_name": "quick" if args.quick else "full", "config": paper.config_dict(config),
        "analysis": analysis, "gateware": gw,
        "speed": {"one_find": one, "runs": speed.of_runs(results, sweep=sweep, wall=wall,
                                                          jobs=jobs)},
        "make_test": machine.make_test_time(args.make_test_log),
        "rtl_find": rtl,
        "heading": {"analysis": hanalysis, "targets": heading.targets(hanalysis)},
        "notes": [],
    }
    out["figures"] = plots.write_all(analysis, args.out) + [
        Path(heading.plot(hres, args.out / "heading.png")).name]
    out["wall_seconds"] = time.monotonic() - t0
    report.write(out, args.out)
    report.write_runs([{"label": lab, **r} for lab, r in pairs]
                      + [{"label": f"heading-{r['kind']}", **r} for r in hres], args.out)
    say(f"wrote {args.out / 'report.md'}")
    for t in analysis["targets"] + out["heading"]["targets"]:
        print(f"  {'MET ' if t['met'] else 'MISS'} {t['name']}: {t['value']}")
    return 0


def only_gateware(args, root=ROOT):
    """Section 3 of the report in ``args.out`` made again from the bitstream builds under
    ``root``, the other sections kept as the last full run wrote them."""
    path = args.out / "report.json"
    try:
        last = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        print(f"--only-gateware needs a full report first ({path}: {exc}); run make bench",
              file=sys.stderr)
        return 2
    gw = gateware.collect(root, build_missing=not args.no_build,
                          build_instrument=args.build_instrument)
    git = machine.git_info(root)
    stamp = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    gw["regenerated"] = (f"`python -m bench --only-gateware` at {stamp}, commit "
                         f"`{(git['commit'] or '?')[:12]}`{' (dirty)' if git['dirty'] else ''}")
    last["gateware"] = gw
    report.write(last, args.out)
    print(f"wrote section 3 of {args.out / 'report.md'}")
    for b in gw["builds"]:
        print(f"  {b['board']} {b['variant']}: {b['fmax_mhz']} MHz (seed {b['nextpnr_seed']}), "
              f"{b['luts_used']}/{b['luts_total']} LUTs")
    for m in gw["missing"]:
        print(f"  missing: {m}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
