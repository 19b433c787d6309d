"""The heading study: whole finds where a user stands, not only at exact east.

Three experiments on fresh twins of the "paper" preset, each find through the host's public
API (:func:`host.api.open_twin` and :func:`host.api.find`, the find of ``nf-host find``), then
:func:`host.procedures.replay` of its data file for every other estimator on the same dwells:

* ``"whole"``: ``nf-host find --sim`` (coarse find included, default time budget) with the
  platform's zero at a random true azimuth over the circle;
* ``"offset"``: the fine find alone (``--east``) with position 1 at a random offset within ±1° of
  the true east, i.e. a user who knows east to a degree;
* ``"target"``: whole finds with ``--target-sigma 16`` at random azimuths (time to 16″);
* ``"long"``: whole finds of about 400 s (``--dwell`` :data:`LONG_DWELL` s per fine position) at
  random azimuths: σ(400 s).

Per experiment and estimator: rms and mean error, mean reported 1σ and its ratio to the rms,
the total find time (first command to the azimuth, board time), and the ARW limit for the
find's sampling time.
"""

import math
import os
import tempfile
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from host.api import ESTIMATOR_NAMES, find, open_twin
from host.coarse import FINE_TURNS
from host.procedures import replay
from host.units import ARCSEC, DEG
from .stats import rms

__all__ = ["KINDS", "plan", "run_one", "run_all", "analyse", "TARGET_SIGMA_ARCSEC"]

KINDS = ("whole", "offset", "target", "long")
TARGET_SIGMA_ARCSEC = 16.0
#: Finds of each kind: the full bench and ``--quick``.
RUNS_FULL = 200
RUNS_QUICK = 4
#: Fine dwell of the "long" finds, s per position (coarse find and moves on top: about 400 s),
#: and their share of the runs of the other kinds.
LONG_DWELL = 184.0
LONG_SHARE = 0.5
#: Issue 14's targets: rms over the ARW limit, total time of a whole find (s), median total
#: time (s) and rms (arc-seconds) of the 16" finds, the band of sigma/rms.
TARGETS = {"over_limit": 1.1, "whole_time": 210.0, "target_time": 120.0, "target_rms": 17.0,
           "ratio": (0.85, 1.15), "long_rms": 7.5}


def plan(*, runs, seed=50_000):
    """``[(kind, kwargs)]``: ``runs`` finds of each kind, random azimuths and offsets drawn
    from ``seed``."""
    rng = np.random.default_rng(seed)
    tasks = []
    for k, kind in enumerate(KINDS):
        for i in range(max(1, round(runs * LONG_SHARE)) if kind == "long" else runs):
            tasks.append((kind, {"seed": seed + 1000 * k + i,
                                 "azimuth_deg": float(rng.uniform(0.0, 360.0)),
                                 "offset_deg": float(rng.uniform(-1.0, 1.0))}))
    return tasks


def _wrap_pi(x):
    return (x + math.pi) % (2 * math.pi) - math.pi


def run_one(kind, *, seed, azimuth_deg, offset_deg):
    """One find of the study: ``{"kind", "seed", "true_azimuth", "offset", "find_time",
    "sampling_time", "estimators": {name: {"error", "sigma"}}}`` (SI)."""
    settings = {"site.zero_azimuth": str(azimuth_deg)}
    kw = {}
    if kind == "offset":
        true_east = (90.0 - azimuth_deg) % 360.0        # platform angle of the true east
        kw["east_angle"] = math.radians(true_east + offset_deg)
    if kind == "target":
        kw["target_sigma"] = TARGET_SIGMA_ARCSEC * ARCSEC
    if kind == "long":
        kw["dwell"] = LONG_DWELL
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "find.nfr")
        with open_twin(seed=seed, settings=settings, out=path) as session:
            res = find(session, **kw)
        out = {"kind": kind, "seed": seed, "true_azimuth": res["true_azimuth"],
               "offset": math.radians(offset_deg) if kind == "offset" else None,
               "find_time": res["find_duration"],
               "sampling_time": float(sum(res["position_duration"])),
               "cycles": res["cycles_per_position"], "estimators": {}}
        for name in ESTIMATOR_NAMES:
            r = res if name == res["estimator"] else replay(file=path, estimator=name)
            out["estimators"][name] = {"error": _wrap_pi(r["azimuth"] - res["true_azimuth"]),
                                       "sigma": r["azimuth_sigma"]}
    return out


def _call(task):
    kind, kw = task
    return run_one(kind, **kw)


def run_all(tasks, *, jobs=None, progress=None):
    """The tasks on ``jobs`` processes, results in order."""
    jobs = jobs or min(2, os.cpu_count() or 1)
    out = []
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        for i, r in enumerate(pool.map(_call, tasks, chunksize=2)):
            out.append(r)
            if progress:
                progress(i + 1, len(tasks))
    return out


def _limit(sampling_time, gyro):
    """The ARW limit of a two-position find whose dwells sum to ``sampling_time`` s (eq. 8
    without quantization), rad: ``sqrt(2)*Rw/sqrt(t) / (2*Omega_h)`` per pair of equal dwells."""
    from host.solvers import horizontal_earth_rate
    t = sampling_time / 2
    return math.sqrt(2) * gyro["arw"] / math.sqrt(t) / (2 * horizontal_earth_rate(gyro["latitude"]))


def analyse(results, gyro):
    """Per kind and estimator: rms, mean and its standard error, mean 1σ, σ/rms, the median and
    mean total find time, the median sampling time and the limit at it (arc-seconds, s)."""
    out = {}
    for kind in KINDS:
        rs = [r for r in results if r["kind"] == kind]
        if not rs:
            continue
        times = np.array([r["find_time"] for r in rs])
        samp = np.array([r["sampling_time"] for r in rs])
        limit = float(np.sqrt(np.mean([_limit(t, gyro) ** 2 for t in samp]))) / ARCSEC
        per = {}
        for name in ESTIMATOR_NAMES:
            e = np.array([r["estimators"][name]["error"] for r in rs]) / ARCSEC
            s = np.array([r["estimators"][name]["sigma"] for r in rs]) / ARCSEC
            r_ = rms(e)
            per[name] = {"rms": r_, "mean": float(e.mean()),
                         "mean_se": float(e.std(ddof=1) / math.sqrt(len(e))) if len(e) > 1 else None,
                         "sigma": float(np.sqrt(np.mean(s ** 2))), "ratio": float(np.sqrt(np.mean(s ** 2))) / r_,
                         "over_limit": r_ / limit}
        out[kind] = {"runs": len(rs), "find_time_median": float(np.median(times)),
                     "find_time_mean": float(times.mean()), "find_time_max": float(times.max()),
                     "sampling_time_median": float(np.median(samp)), "limit": limit,
                     "estimators": per}
    return out


def targets(a, *, name="optimal"):
    """Issue 14's targets for estimator ``name``: ``[{"name", "value", "unit", "met"}]``."""
    out = []
    lo, hi = TARGETS["ratio"]
    w, o, g = a.get("whole"), a.get("offset"), a.get("target")
    if w:
        out.append({"name": "whole find: rms / ARW limit", "value": w["estimators"][name]["over_limit"],
                    "unit": "", "met": w["estimators"][name]["over_limit"] <= TARGETS["over_limit"]})
        out.append({"name": "whole find: longest total time", "value": w["find_time_max"],
                    "unit": "s", "met": w["find_time_max"] <= TARGETS["whole_time"]})
    if o:
        out.append({"name": "fine find within ±1° of east: rms / ARW limit",
                    "value": o["estimators"][name]["over_limit"], "unit": "",
                    "met": o["estimators"][name]["over_limit"] <= TARGETS["over_limit"]})
    if g:
        out.append({"name": "--target-sigma 16: median total time", "value": g["find_time_median"],
                    "unit": "s", "met": g["find_time_median"] <= TARGETS["target_time"]})
        out.append({"name": "--target-sigma 16: rms", "value": g["estimators"][name]["rms"],
                    "unit": "″", "met": g["estimators"][name]["rms"] <= TARGETS["target_rms"]})
    lg = a.get("long")
    if lg:
        out.append({"name": f"σ({lg['find_time_median']:.0f} s): rms of the ~400-s finds",
                    "value": lg["estimators"][name]["rms"], "unit": "″",
                    "met": lg["estimators"][name]["rms"] <= TARGETS["long_rms"]})
    for kind, v in a.items():
        e = v["estimators"][name]
        out.append({"name": f"{kind}: σ / rms", "value": e["ratio"], "unit": "",
                    "met": lo <= e["ratio"] <= hi})
        out.append({"name": f"{kind}: |mean| / standard error", "value": abs(e["mean"]) / e["mean_se"],
                    "unit": "", "met": abs(e["mean"]) <= 2 * e["mean_se"]})
    return out


def markdown(a, *, figure="heading.png"):
    """The report's section on the heading study."""
    lines = ["## 6. Heading study (issue 14) — `" + figure + "`", "",
             "Finds where a user stands, through `host.procedures.find` on fresh twins (module doc "
             "of `bench/heading.py`): **whole** finds (coarse included, default budget) at random "
             "true azimuths, **offset** fine finds (`--east`) with position 1 within ±1° of the "
             "true east, **target** whole finds with `--target-sigma 16`, **long** whole finds of about 400 s (`--dwell 184`). The default estimator "
             "(`optimal`) runs the find; the others are its data file replayed "
             "(`host.procedures.replay`) on the same dwells, at the find's bias cycles (1 turn "
             f"each way for the coarse dwells, {FINE_TURNS} for the fine ones; the paper's method at its own "
             "8-turn cycle is section 1). Times are board time from "
             "the first command to the azimuth. The limit is the ARW alone at the fine dwells' "
             "sampling time (eq. 8 without quantization).", ""]
    for kind, v in a.items():
        lines += [f"### {kind}: {v['runs']} finds; total time median {v['find_time_median']:.1f} s "
                  f"(max {v['find_time_max']:.1f} s); fine sampling median "
                  f"{v['sampling_time_median']:.1f} s; ARW limit {v['limit']:.2f}″", "",
                  "| estimator | rms | mean (± s.e.) | reported 1σ | σ / rms | rms / limit |",
                  "|---|---|---|---|---|---|"]
        for name, e in v["estimators"].items():
            lines.append(f"| {name} | {e['rms']:.2f}″ | {e['mean']:+.2f}″ ± {e['mean_se']:.2f}″ | "
                         f"{e['sigma']:.2f}″ | {e['ratio']:.2f} | {e['over_limit']:.2f} |")
        lines.append("")
    lines += ["### Targets", "", "| target | value | met |", "|---|---|---|"]
    for t in targets(a):
        lines.append(f"| {t['name']} | {t['value']:.3g} {t['unit']} | "
                     f"{'yes' if t['met'] else '**no**'} |")
    return lines + [""]


def plot(results, path):
    """Error against true azimuth (whole finds) and offset from east (fine finds), and 1σ
    against total find time, for the default estimator; returns the path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.5))
    name = "optimal"
    for kind, a, xkey, xlabel in (("whole", ax[0], "true_azimuth", "true azimuth of the platform zero (°)"),
                                  ("offset", ax[1], "offset", "position 1 from true east (°)")):
        rs = [r for r in results if r["kind"] == kind]
        x = np.array([r[xkey] for r in rs]) / DEG
        for est, mk in (("optimal", "o"), ("moving", "x")):
            e = np.array([r["estimators"][est]["error"] for r in rs]) / ARCSEC
            a.plot(x, e, mk, ms=3, label=f"{est} (rms {rms(e):.1f}″)")
        a.axhline(0, color="k", lw=0.5)
        a.set_xlabel(xlabel)
        a.set_ylabel("azimuth error (″)")
        a.set_title(f"{kind} finds")
        a.legend()
    for kind, mk in (("whole", "o"), ("offset", "s"), ("target", "^"), ("long", "d")):
        rs = [r for r in results if r["kind"] == kind]
        if not rs:
            continue
        ax[2].plot([r["find_time"] for r in rs],
                   [r["estimators"][name]["sigma"] / ARCSEC for r in rs], mk, ms=3, label=kind)
    ax[2].set_xlabel("total find time (s)")
    ax[2].set_ylabel(f"reported 1σ, {name} (″)")
    ax[2].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)
