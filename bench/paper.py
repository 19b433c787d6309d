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


FULL = Config()
QUICK = Config(runs_200=10, runs_grid=3, grid_cycles=(1, 6), short_cycles=(3,),
               runs_short_last=4, sweep_count=8, sweep_part=4)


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
    return out


def _sigmas(runs, name):
    e = np.array([r["estimators"][name]["error"] for r in runs]) / ARCSEC
    s, lo, hi = rms_interval(e)
    return {"sigma": s, "low": lo, "high": hi, "mean": float(e.mean()), "runs": int(e.size)}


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


def _time_for_16(fig3, fig4, best, gyro):
    """The find time for 16" of the best estimator: from a fit of eq. 7's form to its measured
    sigmas (all points), and the measured points around it."""
    pts = [(p["find_time"], p["sigma"][best]["sigma"]) for p in fig4]
    pts.append((fig3["find_time"], fig3["all"][best]["sigma"]))
    move = gyro["move_time"]
    t_int = np.array([2 * (tf - move) / 2 for tf, _ in pts])
    sig = np.array([s for _, s in pts])
    a, b = fit_sigma_curve(t_int, sig)
    t16 = time_for_sigma(TARGETS["sigma_target"], a, b) + move
    limit16 = eq8_find_time_for(TARGETS["sigma_target"] * ARCSEC, kind="limit", **gyro)
    moving16 = eq8_find_time_for(TARGETS["sigma_target"] * ARCSEC, kind="moving", **gyro)
    meeting = sorted((p for p in fig4 if p["sigma"][best]["sigma"] <= TARGETS["sigma_target"]),
                     key=lambda p: p["find_time"])
    return {"fit": {"a": a, "b": b, "form": "sigma^2 = a/T + b/T^2, T = find time - move, s"},
            "find_time": t16, "eq8_limit": limit16, "eq8_moving": moving16,
            "shortest_measured": ({"find_time": meeting[0]["find_time"],
                                   "turns": meeting[0]["turns"],
                                   "sigma": meeting[0]["sigma"][best]}
                                  if meeting else None)}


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
    headline = {
        "best_estimator": best,
        "best_sigma_200": fig3["all"][best],
        "limit_200": fig3["eq8"]["limit"],
        "best_over_limit": fig3["all"][best]["sigma"] / fig3["eq8"]["limit"],
        "find_time_for_16": t16,
        "paper_method_sigma_200": fig3["all"]["moving"],
    }
    return {"fig3": fig3, "fig4": fig4, "fig5": fig5, "headline": headline,
            "targets": _targets(fig3, fig5, best, t16["find_time"]), "paper": PAPER,
            "gyro": {k: v for k, v in gyro.items()}}


def config_dict(config):
    return asdict(config)
