"""Figures of ``--plot FILE.png`` (matplotlib, Agg backend; imported only when a plot is asked for).

Each function takes the procedure's SI results and writes one PNG: the live σ of a find against
time, a campaign's per-run azimuths with error bars, a sweep's linearity fit (paper Fig. 5), the
Allan deviation with reference slopes, a recording's input rate. Angles are shown in arc-seconds
or arc-minutes, rates in °/h, times in s.
"""

import math

import numpy as np

__all__ = ["plot_live_sigma", "plot_campaign", "plot_sweep", "plot_allan", "plot_record"]

_ARCSEC = math.pi / 180 / 3600
_ARCMIN = 60 * _ARCSEC
_DEG_H = math.pi / 180 / 3600          # 1 °/h in rad/s


def _pyplot():
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _pyplot().close(fig)
    return path


def plot_live_sigma(path, trace, *, target=None, result=None):
    """σ of the azimuth (″) against board time (s from the first point) over the fine dwells.
    ``trace``: ``[(t s, σ rad, position)]``; ``target``: the --target-sigma (rad)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    pts = np.array([(t, s) for t, s, _ in trace], dtype=float).reshape(-1, 2)
    pos = np.array([p for _, _, p in trace], dtype=int)
    t0 = pts[0, 0] if len(pts) else 0.0
    for p, style in ((1, "o-"), (2, "s-")):
        sel = pos == p
        if np.any(sel):
            ax.plot(pts[sel, 0] - t0, pts[sel, 1] / _ARCSEC, style, ms=3,
                    label=f"during position {p}")
    if target is not None:
        ax.axhline(target / _ARCSEC, color="k", ls="--", lw=1, label="target σ")
    if result is not None and result.get("azimuth_sigma") is not None:
        ax.axhline(result["azimuth_sigma"] / _ARCSEC, color="C3", ls=":", lw=1,
                   label=f"final σ {result['azimuth_sigma'] / _ARCSEC:.1f}″")
    ax.set_xlabel("time since the first fine dwell began, s")
    ax.set_ylabel("1σ of the azimuth, arc-seconds")
    ax.set_yscale("log")
    ax.set_title("live σ of the fine find" + (f" ({result['estimator']})" if result else ""))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return _save(fig, path)


def _wrap(x):
    return (np.asarray(x, dtype=float) + math.pi) % (2 * math.pi) - math.pi


def plot_campaign(path, result):
    """Per-run azimuth (″ from the campaign mean, or from the truth under --sim) with 1σ error
    bars; the campaign's scatter as a band."""
    plt = _pyplot()
    runs = result["runs"]
    ref = result.get("true_azimuth", result["azimuth"])
    y = _wrap([r["azimuth"] - ref for r in runs]) / _ARCSEC
    e = np.array([r.get("azimuth_sigma") or 0.0 for r in runs]) / _ARCSEC
    x = np.arange(1, len(runs) + 1)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.errorbar(x, y, yerr=e, fmt="o", capsize=3, label="find ± 1σ")
    mean = _wrap(result["azimuth"] - ref) / _ARCSEC
    ax.axhline(mean, color="C1", lw=1, label="campaign mean")
    if result.get("azimuth_sigma"):
        s = result["azimuth_sigma"] / _ARCSEC
        ax.axhspan(mean - s, mean + s, color="C1", alpha=0.15, label=f"scatter 1σ {s:.1f}″")
    ax.set_xlabel("run")
    ax.set_ylabel("azimuth − " + ("truth" if "true_azimuth" in result else "mean") + ", ″")
    ax.set_title("campaign: azimuth of each find")
    ax.grid(True, alpha=0.3)
    ax.legend()
    return _save(fig, path)


def plot_sweep(path, result):
    """Linearity (paper Fig. 5): heading offset from east at position 1 (′) against the step
    number, the fitted line and the commanded one."""
    plt = _pyplot()
    x = np.asarray(result["steps"], dtype=float)
    y = np.asarray(result["heading_offset_angle"], dtype=float) / _ARCMIN
    e = np.asarray([s or 0.0 for s in result.get("heading_sigma", [0.0] * len(x))]) / _ARCMIN
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.errorbar(x, y, yerr=e, fmt="o", ms=3, capsize=2, label="measured")
    slope, icpt = result["slope_angle"] / _ARCMIN, result["intercept_angle"] / _ARCMIN
    if np.isfinite(slope):
        ax.plot(x, slope * x + icpt, "C1-", label=f"fit Y = {slope:.4f} X {icpt:+.2f}")
    if result.get("step_angle") is not None:
        step = result["step_angle"] / _ARCMIN
        ax.plot(x, step * x + y[0] if len(y) else x, "k--", lw=1,
                label=f"commanded slope {step:.4f}′ per step")
    ax.set_xlabel("find number X")
    ax.set_ylabel("heading − 90°, arc-minutes (Y)")
    ax.set_title("sweep across east: linearity")
    ax.grid(True, alpha=0.3)
    ax.legend()
    return _save(fig, path)


def plot_allan(path, result):
    """Allan deviation (°/h) against τ (s), log-log, with lines of slope −1 (quantization),
    −1/2 (angle random walk) and +1/2 (rate random walk) through the first or last point."""
    plt = _pyplot()
    tau = np.asarray(result["tau"], dtype=float)
    adev = np.asarray(result["adev"], dtype=float) / _DEG_H
    err = np.asarray(result.get("adev_error", np.zeros_like(tau)), dtype=float) / _DEG_H
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.errorbar(tau, adev, yerr=err, fmt="o-", ms=4, capsize=2, label="Allan deviation")
    if len(tau) > 1:
        span = np.array([tau[0], tau[-1]])
        for slope, at, style, name in ((-1.0, 0, "C2--", "slope −1 (quantization)"),
                                       (-0.5, 0, "C3--", "slope −1/2 (angle random walk)"),
                                       (0.5, -1, "C4--", "slope +1/2 (rate random walk)")):
            ax.plot(span, adev[at] * (span / tau[at]) ** slope, style, lw=1, label=name)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("τ, s")
    ax.set_ylabel("Allan deviation of the input rate, °/h")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    return _save(fig, path)


def plot_record(path, series):
    """A recording's input rate per sample (°/h) against time (s); ``series`` = (t, rate)."""
    plt = _pyplot()
    t, rate = (np.asarray(v, dtype=float) for v in series)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(t, rate / _DEG_H, ".", ms=3)
    ax.set_xlabel("time, s")
    ax.set_ylabel("input rate per sample, °/h")
    ax.set_title("recording")
    ax.grid(True, alpha=0.3)
    return _save(fig, path)
