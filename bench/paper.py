"""The paper's experiments on the twin's "paper" preset (Figs. 3-5), the headline figures and
the targets of issue 6: what to run (:func:`plan`) and what the runs say (:func:`analyse`).

Experiments (every fine find has the sensitive axis at east from the twin's truth, as the paper
had it from a preliminary find; the four estimators on the same two dwells):

* ``"fig3"``: 200-s finds (48 samples per position); the first ten are the paper's ten runs,
  all of them give the 200-s sigmas of the headline and the targets;
* ``"fig4"``: finds of 1..9 bias cycles per position (8 turns each way: 72 s to 584 s), and with
  the table reversing every 4 turns (``table.turns = 4``: 40, 72 and 104 s), since with 8 turns
  no whole-cycle find lies between 72 s and 136 s;
* ``"fig5"``: the linearity sweep, ``count`` finds (a fresh twin every ``sweep_part``) with
  position 1 at ``-60' + i * 1.002'`` from east: the ideal is ``Y = 1.002 X - 60`` (X the find
  number, Y the heading of position 1 from east in arc-minutes).
"""

import math
from dataclasses import dataclass, asdict

import numpy as np

from host.units import ARCSEC, ARCMIN
from .runs import ESTIMATOR_NAMES, samples_for_cycles
from .stats import rms_interval, line_fit, fit_sigma_curve, time_for_sigma
from .theory import KINDS, eq8_sigma, eq8_find_time_for

__all__ = ["Config", "QUICK", "FULL", "plan", "analyse", "PAPER", "TARGETS"]

#: The paper's figures (arc-seconds, arc-minutes), as DESIGN.md section 1 quotes them.
PAPER = {
    "moving_200s": "every one of 10 runs better than 16\"",
    "moving_400s": "better than 10\"",
    "ordinary_200s": "much worse than the moving average, and erratic",
    "linearity": {"slope": 1.002, "intercept": -59.93},
    "ideal": {"slope": 1.002, "intercept": -60.0},
    "find_time_16": 200.0,
}

#: Issue 6's targets.
TARGETS = {"moving_band": (12.0, 16.0), "best_over_limit": 1.1, "time_for_16": 110.0,
           "slope_rel": 1e-3, "intercept_abs": 0.1, "sigma_target": 16.0}


@dataclass(frozen=True)
class Config:
    """Run counts and seeds of one bench."""
    runs_200: int = 160                 #: 200-s finds (the first ten are Fig. 3)
    runs_grid: int = 30                 #: finds per other point of Fig. 4
    grid_cycles: tuple = (1, 2, 4, 5, 6, 7, 8, 9)   #: cycles per position, 8 turns
    short_turns: int = 4                #: turns each way of the short-cycle series
    short_cycles: tuple = (1, 2, 3)     #: its cycles per position (40, 72, 104 s)
    runs_short_last: int = 60           #: finds at its last point (the 16" check)
    sweep_count: int = 120              #: finds of the linearity sweep
    sweep_part: int = 20                #: finds per twin of the sweep (memory, see runs)
    sweep_step_arcmin: float = 1.002    #: its step, arc-minutes
    sweep_start_arcmin: float = -60.0   #: its first heading from east, arc-minutes
    seed: int = 10_000                  #: first seed
    runs_diag: int = 30                 #: finds per diagnostic (lock-in, off east)
    diag_offset_arcmin: float = 30.0    #: the off-east diagnostic's offset, arc-minutes


FULL = Config()
QUICK = Config(runs_200=10, runs_grid=3, grid_cycles=(1, 6), short_cycles=(3,),
               runs_short_last=4, sweep_count=8, sweep_part=4, runs_diag=3)


def plan(config):
    """``[(label, (kind, kwargs))]`` of every run of the bench (the sweep first: the longest)."""
    c = config
    out = []
    for k, first in enumerate(range(0, c.sweep_count, c.sweep_part)):
        out.append(("fig5", ("sweep", dict(seed=c.seed + 900_000 + k, first=first,
                                           count=min(c.sweep_part, c.sweep_count - first),
                                           step=c.sweep_step_arcmin * ARCMIN,
                                           start=c.sweep_start_arcmin * ARCMIN))))
    base = c.seed + 1
    for i in range(c.runs_200):
        out.append(("fig3", ("fine_find", dict(seed=base + i, samples=48))))
    base += 100_000
    for cyc in c.grid_cycles:
        for i in range(c.runs_grid):
            out.append(("fig4", ("fine_find", dict(seed=base + 1000 * cyc + i,
                                                   samples=samples_for_cycles(cyc, turns=8)))))
    base += 100_000
    for cyc in c.short_cycles:
        runs = c.runs_short_last if cyc == max(c.short_cycles) else c.runs_grid
        for i in range(runs):
            out.append(("fig4", ("fine_find", dict(
                seed=base + 1000 * cyc + i, samples=samples_for_cycles(cyc, turns=c.short_turns),
                settings={"table.turns": c.short_turns}))))
    # Diagnostics of the twin's lock-in at the table reversals: 200-s finds at east without it,
    # and at diag_offset from east with and without it (the seeds of the first fig3 runs).
    off = c.diag_offset_arcmin * ARCMIN
    no_lock = {"rlg.lock_in": 0.0}
    for label, offset, settings in (("diag:east, no lock-in", 0.0, no_lock),
                                    ("diag:off east", off, None),
                                    ("diag:off east, no lock-in", off, no_lock)):
        for i in range(c.runs_diag):
            kw = dict(seed=c.seed + 1 + i, samples=48, offset=offset)
            if settings:
                kw["settings"] = settings
            out.append((label, ("fine_find", kw)))
    return out


def _sigmas(runs, name):
    e = np.array([r["estimators"][name]["error"] for r in runs]) / ARCSEC
    s, lo, hi = rms_interval(e)
    return {"sigma": s, "low": lo, "high": hi, "mean": float(e.mean()), "runs": int(e.size),
            "over_16": float(np.mean(np.abs(e) > TARGETS["sigma_target"]))}


def _eq8(find_time, gyro):
    return {k: eq8_sigma(find_time, kind=k, **gyro) / ARCSEC for k in KINDS}


def _fig3(runs, gyro):
    ten = runs[:10]
    per_run = [{"seed": r["seed"],
                "error": {n: r["estimators"][n]["error"] / ARCSEC for n in ESTIMATOR_NAMES},
                "sigma_data": {n: r["estimators"][n]["sigma_data"] / ARCSEC
                               for n in ESTIMATOR_NAMES}} for r in ten]
    tf = float(np.mean([r["find_time"] for r in runs]))
    return {"per_run": per_run,
            "ten": {n: _sigmas(ten, n) for n in ESTIMATOR_NAMES},
            "all": {n: _sigmas(runs, n) for n in ESTIMATOR_NAMES},
            "sigma_model": {n: ten[0]["estimators"][n]["sigma_model"] / ARCSEC
                            for n in ESTIMATOR_NAMES},
            "moving_m": ten[0]["estimators"]["moving"]["details"],
            "find_time": tf, "dwell_time": float(np.mean([sum(r["dwell_time"]) for r in runs])),
            "eq8": _eq8(tf, gyro)}


def _fig4(runs, gyro):
    groups = {}
    for r in runs:
        turns = int(r["settings"].get("table.turns", 8))
        groups.setdefault((turns, r["samples"]), []).append(r)
    points = []
    for (turns, samples), rs in sorted(groups.items(), key=lambda kv: (kv[0][1] / kv[0][0],
                                                                        kv[0][0])):
        tf = float(np.mean([r["find_time"] for r in rs]))
        points.append({"turns": turns, "samples": samples, "find_time": tf,
                       "sigma": {n: _sigmas(rs, n) for n in ESTIMATOR_NAMES},
                       "eq8": _eq8(tf, gyro)})
    return sorted(points, key=lambda p: (p["find_time"], p["turns"]))


def merge_sweep(parts):
    """The sweep's parts (:func:`bench.runs.sweep_run`) as one, in the order of X."""
    parts = sorted(parts, key=lambda p: p["x"][0])
    return {"x": [x for p in parts for x in p["x"]],
            "ideal": [v for p in parts for v in p["ideal"]],
            "actual": [v for p in parts for v in p["actual"]],
            "y": {n: [v for p in parts for v in p["y"][n]] for n in ESTIMATOR_NAMES},
            "seeds": [p["seed"] for p in parts], "parts": len(parts),
            "samples": parts[0]["samples"], "step": parts[0]["step"], "start": parts[0]["start"],
            "board_seconds": sum(p["board_seconds"] for p in parts),
            "wall_seconds": sum(p["wall_seconds"] for p in parts)}


def _fig5(sweep):
    x = np.array(sweep["x"], dtype=np.float64)
    fits = {}
    for n in ESTIMATOR_NAMES:
        y = np.array(sweep["y"][n]) / ARCMIN
        fits[n] = line_fit(x, y)
        fits[n]["y"] = y.tolist()
    ideal = line_fit(x, np.array(sweep["ideal"]) / ARCMIN)
    actual = line_fit(x, np.array(sweep["actual"]) / ARCMIN)
    return {"x": x.tolist(), "fits": fits, "ideal_commanded": ideal, "actual_platform": actual,
            "step_arcmin": sweep["step"] / ARCMIN, "start_arcmin": sweep["start"] / ARCMIN,
            "seeds": sweep["seeds"], "parts": sweep["parts"], "samples": sweep["samples"]}


def _best(fig3):
    return min(ESTIMATOR_NAMES, key=lambda n: fig3["all"][n]["sigma"])


def _time_for_16(fig3, fig4, best, gyro, *, turns=8):
    """The find time for 16" of the best estimator: from a fit of eq. 7's form to its measured
    sigmas with the preset's ``turns`` (the 4-turn points are another instrument: twice the
    reversals), and the measured points around it."""
    pts = [(p["find_time"], p["sigma"][best]["sigma"]) for p in fig4 if p["turns"] == turns]
    pts.append((fig3["find_time"], fig3["all"][best]["sigma"]))
    move = gyro["move_time"]
    t_int = np.array([tf - move for tf, _ in pts])
    sig = np.array([s for _, s in pts])
    a, b = fit_sigma_curve(t_int, sig)
    t16 = time_for_sigma(TARGETS["sigma_target"], a, b) + move
    limit16 = eq8_find_time_for(TARGETS["sigma_target"] * ARCSEC, kind="limit", **gyro)
    moving16 = eq8_find_time_for(TARGETS["sigma_target"] * ARCSEC, kind="moving", **gyro)
    meeting = sorted((p for p in fig4 if p["sigma"][best]["sigma"] <= TARGETS["sigma_target"]
                      and p["turns"] == turns), key=lambda p: p["find_time"])
    under = [p for p in fig4 if p["find_time"] <= TARGETS["time_for_16"]]
    longest_under = max(under, key=lambda p: p["find_time"]) if under else None
    return {"fit": {"a": a, "b": b, "form": "sigma^2 = a/T + b/T^2, T = find time - move, s"},
            "find_time": t16, "eq8_limit": limit16, "eq8_moving": moving16,
            "shortest_measured": ({"find_time": meeting[0]["find_time"],
                                   "turns": meeting[0]["turns"],
                                   "sigma": meeting[0]["sigma"][best]}
                                  if meeting else None),
            "longest_measured_under_target_time": (
                {"find_time": longest_under["find_time"], "turns": longest_under["turns"],
                 "sigma": longest_under["sigma"][best]} if longest_under else None),
            "fit_turns": turns}


def _targets(fig3, fig5, best, t16):
    lo, hi = TARGETS["moving_band"]
    mv = fig3["all"]["moving"]["sigma"]
    ratio = fig3["all"][best]["sigma"] / fig3["eq8"]["limit"]
    fit = fig5["fits"][best]
    slope_rel = fit["slope"] / 1.002 - 1
    icpt = fit["intercept"] + 60.0
    out = [
        {"name": "paper's method (moving average) in 12-16\" at 200 s", "value": mv,
         "unit": "arcsec", "met": lo <= mv <= hi,
         "by": 0.0 if lo <= mv <= hi else (mv - hi if mv > hi else mv - lo)},
        {"name": f"best ({best}) sigma(200 s) <= 1.1 x quantization-free limit", "value": ratio,
         "unit": "x limit", "met": ratio <= TARGETS["best_over_limit"],
         "by": max(0.0, ratio - TARGETS["best_over_limit"])},
        {"name": f"best ({best}) reaches 16\" in <= 110 s of find time", "value": t16,
         "unit": "s", "met": t16 <= TARGETS["time_for_16"],
         "by": max(0.0, t16 - TARGETS["time_for_16"])},
        {"name": f"linearity slope ({best}) within 0.1 % of 1.002", "value": slope_rel * 100,
         "unit": "%", "met": abs(slope_rel) <= TARGETS["slope_rel"],
         "by": max(0.0, abs(slope_rel) - TARGETS["slope_rel"]) * 100},
        {"name": f"linearity intercept ({best}) within 0.1' of -60'", "value": icpt,
         "unit": "arcmin from -60", "met": abs(icpt) <= TARGETS["intercept_abs"],
         "by": max(0.0, abs(icpt) - TARGETS["intercept_abs"])},
    ]
    fm = fig5["fits"]["moving"]
    out.append({"name": "linearity of the paper's method (moving): slope, intercept",
                "value": [fm["slope"], fm["intercept"]], "unit": "arcmin/find, arcmin",
                "met": (abs(fm["slope"] / 1.002 - 1) <= TARGETS["slope_rel"]
                        and abs(fm["intercept"] + 60) <= TARGETS["intercept_abs"]),
                "by": [max(0.0, abs(fm["slope"] / 1.002 - 1) - TARGETS["slope_rel"]) * 100,
                       max(0.0, abs(fm["intercept"] + 60) - TARGETS["intercept_abs"])]})
    return out


def analyse(labelled, gyro):
    """Everything the report shows, from ``[(label, result)]`` in the order of :func:`plan`;
    ``gyro``: the keyword arguments of :func:`bench.theory.eq8_sigma` but ``kind``."""
    by = {}
    for label, res in labelled:
        by.setdefault(label, []).append(res)
    fig3 = _fig3(by["fig3"], gyro)
    fig4 = _fig4(by.get("fig4", []), gyro)
    fig5 = _fig5(merge_sweep(by["fig5"]))
    best = _best(fig3)
    t16 = _time_for_16(fig3, fig4, best, gyro)
    diag = {label[5:]: {"offset_arcmin": rs[0]["offset"] / ARCMIN,
                        "settings": rs[0]["settings"],
                        "sigma": {n: _sigmas(rs, n) for n in ESTIMATOR_NAMES}}
            for label, rs in by.items() if label.startswith("diag:")}
    diag["east (the 200-s runs)"] = {"offset_arcmin": 0.0, "settings": {},
                                     "sigma": {n: _sigmas(by["fig3"][:len(by["fig3"])], n)
                                               for n in ESTIMATOR_NAMES}}
    headline = {
        "best_estimator": best,
        "best_sigma_200": fig3["all"][best],
        "limit_200": fig3["eq8"]["limit"],
        "best_over_limit": fig3["all"][best]["sigma"] / fig3["eq8"]["limit"],
        "find_time_for_16": t16,
        "paper_method_sigma_200": fig3["all"]["moving"],
    }
    targets = _targets(fig3, fig5, best, t16["find_time"])
    _why(targets, fig3=fig3, fig4=fig4, fig5=fig5, best=best, t16=t16, diag=diag)
    return {"fig3": fig3, "fig4": fig4, "fig5": fig5, "headline": headline, "diagnostics": diag,
            "targets": targets, "paper": PAPER,
            "gyro": {k: v for k, v in gyro.items()}}


def config_dict(config):
    return asdict(config)


def _why(targets, *, fig3, fig4, fig5, best, t16, diag):
    """A note on each target from the numbers of this run (why it is met or missed)."""
    b = fig3["all"][best]
    lim = fig3["eq8"]["limit"]
    unbiased = math.sqrt(max(b["sigma"] ** 2 - b["mean"] ** 2, 0.0))
    d_east = diag.get("east, no lock-in", {}).get("sigma", {}).get(best)
    d_off = diag.get("off east", {}).get("sigma", {}).get(best)
    d_off0 = diag.get("off east, no lock-in", {}).get("sigma", {}).get(best)
    off = diag.get("off east", {}).get("offset_arcmin")
    notes = [
        f"eq. 8 moving average at this find time: {fig3['eq8']['moving']:.1f}\"",
        (f"68 % interval {b['low'] / lim:.2f}-{b['high'] / lim:.2f} x limit; the mean error "
         f"{b['mean']:+.1f}\" (common to all estimators) is a bias, without it "
         f"{unbiased / lim:.2f} x"
         + (f"; with the lock-in of the table reversals off (rlg.lock_in = 0): "
            f"{d_east['sigma']:.1f}\", mean {d_east['mean']:+.1f}\" "
            f"({d_east['sigma'] / lim:.2f} x)" if d_east else "")),
        None,
        None,
        None,
        None,
    ]
    eight = sorted((p for p in fig4 if p["turns"] == 8), key=lambda p: p["find_time"])
    lo = [p for p in eight if p["find_time"] < t16["find_time"]]
    hi = [p for p in eight if p["find_time"] >= t16["find_time"]]
    four = t16.get("longest_measured_under_target_time")
    parts = [f"fitted on the 8-turn points, {t16['fit']['form']}"]
    if lo and hi:
        parts.append(f"whole 8-turn cycles give no find between {lo[-1]['find_time']:.0f} s "
                     f"({lo[-1]['sigma'][best]['sigma']:.1f}\") and {hi[0]['find_time']:.0f} s "
                     f"({hi[0]['sigma'][best]['sigma']:.1f}\")")
    if four and four["turns"] != 8:
        parts.append(f"reversing every {four['turns']} turns gives a {four['find_time']:.0f}-s "
                     f"find, but at {four['sigma']['sigma']:.1f}\" (twice the reversals, each "
                     "with its lock-in error)")
    notes[2] = "; ".join(parts)
    f = fig5["fits"][best]
    spread = (f"residual RMS of the sweep {f['residual_rms'] * 60:.1f}\" against "
              f"{b['sigma']:.1f}\" at east"
              + (f"; {off:.0f}' off east the 200-s sigma is {d_off['sigma']:.1f}\" with the "
                 f"lock-in and {d_off0['sigma']:.1f}\" without it"
                 + (": a dwell's reversal lock-in errors add or cancel with the fringe phase "
                    "advance per bias cycle, which the Earth rate sets (period 19.4' of "
                    "heading on this preset, docs/twin.md section 4); exact east is a "
                    "favourable heading" if d_off["sigma"] > 1.3 * d_off0["sigma"] else "")
                 if d_off and d_off0 else ""))
    notes[3] = (f"deviation {f['slope'] - 1.002:+.5f}'/find = "
                f"{(f['slope'] - 1.002) / f['sigma_slope']:+.1f} sigma of the fit "
                f"({f['sigma_slope'] / 1.002 * 100:.3f} %); " + spread)
    notes[4] = (f"deviation {f['intercept'] + 60:+.3f}' = "
                f"{(f['intercept'] + 60) / f['sigma_intercept']:+.1f} sigma of the fit")
    fm = fig5["fits"]["moving"]
    notes[5] = (f"slope {fm['slope'] / 1.002 * 100 - 100:+.3f} % "
                f"({(fm['slope'] - 1.002) / fm['sigma_slope']:+.1f} sigma), intercept "
                f"{fm['intercept'] + 60:+.3f}' ({(fm['intercept'] + 60) / fm['sigma_intercept']:+.1f}"
                " sigma); paper: 1.002, -59.93")
    for t, n in zip(targets, notes):
        t["why"] = n
