"""Figures of ``--plot FILE.png`` (matplotlib's Agg canvas, imported only when a plot is asked for).

Each ``plot_*`` function takes the procedure's SI results, writes one PNG and returns its path
(str); a path that cannot be written is a :class:`host.errors.DataFileError`. The ``*_figure``
functions build the same figures without writing them (for tests). A find's figure: the live 1σ of
the azimuth against time with the 180° move shaded, the result in words, and the rate at each
platform position with its 1σ. Angles are shown in arc-seconds or arc-minutes, rates in °/h,
times in s.

Speed: pyplot is not used (a bare Figure on the Agg canvas: nothing global to close), nor
tight_layout (fixed margins instead), nor mathtext tick labels on log axes (plain numbers).
"""

import io
import math
import os

import numpy as np

from .errors import NfError, DataFileError
from .output import azimuth_text, sigma_text
from .solvers import horizontal_earth_rate
from .units import (ARCSEC, ARCMIN, DEG_PER_H, deg, deg_per_h, from_deg_per_h,
                    wrap_pi)

__all__ = ["plot_live_sigma", "plot_campaign", "plot_sweep", "plot_allan", "plot_record",
           "live_sigma_figure", "campaign_figure", "sweep_figure", "allan_figure", "record_figure",
           "PNG_MAGIC"]

#: The first 8 bytes of every PNG file.
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_DPI = 100
MOVE_LABEL = "180° move"


def _figure(width, height, rows=1):
    """A Figure (inches) on the Agg canvas and its ``rows`` axes, one above the other."""
    try:
        from matplotlib.figure import Figure
        from matplotlib.backends.backend_agg import FigureCanvasAgg
    except ImportError as exc:
        raise NfError(f"--plot needs matplotlib ({exc})", hint="pip install matplotlib") from None
    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, squeeze=False)[:, 0]
    return fig, list(axes)


def _save(fig, path):
    """Render ``fig`` to PNG in memory, then write it to ``path``; returns the path (str). Nothing
    is written when rendering fails; an unwritable path is a DataFileError."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path) or not os.path.isdir(folder):      # before the rendering's cost
        raise DataFileError(f"cannot write the plot {path}: "
                            + ("a folder" if os.path.isdir(path) else f"no folder {folder}"),
                            hint="give --plot a FILE.png in a folder you can write")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI)
    data = buf.getvalue()
    if not data.startswith(PNG_MAGIC):
        raise NfError(f"matplotlib rendered no PNG for {path}")
    try:
        with open(path, "wb") as f:
            f.write(data)
    except OSError as exc:
        raise DataFileError(f"cannot write the plot {path}: {exc.strerror or exc}",
                            hint="give --plot a FILE.png in a folder you can write") from None
    return path


def _log_y(ax):
    """Log y axis labelled with plain numbers (mathtext labels cost ~0.1 s to lay out)."""
    from matplotlib.ticker import LogFormatter
    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(LogFormatter())
    ax.yaxis.set_minor_formatter(LogFormatter(labelOnlyBase=False, minor_thresholds=(2, 0.5)))


def _title(ax, text):
    """An axes title at a fixed height (the automatic one measures every tick label)."""
    ax.set_title(text, fontsize="medium", y=1.0, pad=6)


def _positive(x):
    return x is not None and math.isfinite(x) and x > 0


def _no_data(ax, what):
    ax.text(0.5, 0.5, f"no {what}", transform=ax.transAxes, ha="center", va="center")


def _rate_text(rate, sigma):
    """``0.1234 ± 0.0021 °/h``: the rate to the 2nd significant digit of its 1σ (rad/s in)."""
    r = deg_per_h(rate)
    if sigma is None or not math.isfinite(sigma) or sigma <= 0:
        return f"{r:.4f} °/h"
    s = deg_per_h(sigma)
    digits = max(0, 1 - math.floor(math.log10(s)))
    return f"{r:.{digits}f} ± {s:.{digits}f} °/h"


# --- a find: live σ, the result, the rate at each position ---------------------------------

def _fine_rate_sigmas(result):
    """The 1σ (rad/s) of each fine position's rate and a note when it is not the result's own:
    the result's ``rate_sigmas`` (per position), else the noise model's random walk over each
    dwell's duration (ARW/√T), else None."""
    n = len(result.get("rates") or ())
    given = result.get("rate_sigmas", result.get("rate_sigma"))
    if given is not None and len(given) == n and all(s is not None for s in given):
        return list(given), None
    heads = result.get("headings") or ()
    if n and len(heads) == n and all(h.get("rate_sigma") is not None for h in heads):
        return [h["rate_sigma"] for h in heads], None
    arw = (result.get("noise") or {}).get("random_walk_deg_per_sqrt_h")      # °/√h
    dur = result.get("position_duration") or ()
    if arw and len(dur) == n and all(d and d > 0 for d in dur):
        return [from_deg_per_h(arw / math.sqrt(d / 3600.0)) for d in dur], "fine σ ≈ ARW/√T"
    return [None] * n, "fine σ not known"


def _dwell_times(t, pos, result):
    """``(start of dwell 1 or None, (start, end) of the 180° move or None)``, board s: from the
    result's ``dwell_board_time`` (``[[start, end]]`` of each fine dwell) if there, else from the
    trace: dwell 1 ends at its last point and starts its duration earlier; dwell 2 starts its
    duration before its last point (if that falls in the gap, else at its first point)."""
    spans = result.get("dwell_board_time") or ()
    if len(spans) >= 2 and all(len(x) == 2 for x in spans[:2]):
        (s1, e1), (s2, _) = spans[:2]
        return s1, ((e1, s2) if s2 > e1 else None)
    dur = result.get("position_duration") or ()
    one, two = t[pos == 1], t[pos == 2]
    if not len(one):
        return None, None                   # no live σ yet during dwell 1: neither is known
    start1 = one.max() - dur[0] if len(dur) and dur[0] else None
    if not len(two):
        return start1, None
    a, b = one.max(), two.min()
    if len(dur) >= 2 and dur[1] and a <= two.max() - dur[1] <= b:
        b = two.max() - dur[1]
    return start1, ((a, b) if b > a else None)


def _sigma_panel(ax, trace, target, result):
    pts = np.array([(t, s, p) for t, s, p in trace], dtype=float).reshape(-1, 3)
    t, sig, pos = pts[:, 0], pts[:, 1], pts[:, 2].astype(int)
    start1, move = _dwell_times(t, pos, result)
    # time 0: the start of dwell 1 if known, else the first point
    t0 = start1 if start1 is not None else (t.min() if len(t) else 0.0)
    for p, style in ((1, "o-"), (2, "s-")):
        sel = pos == p
        if np.any(sel):
            ax.plot(t[sel] - t0, sig[sel] / ARCSEC, style, ms=3, label=f"during position {p}")
    if move is not None:
        a, b = move[0] - t0, move[1] - t0
        ax.axvspan(a, b, color="0.85", zorder=0)
        ax.text((a + b) / 2, 0.5, MOVE_LABEL, transform=ax.get_xaxis_transform(), rotation=90,
                ha="center", va="center")
    final = result.get("azimuth_sigma")
    if _positive(target):
        ax.axhline(target / ARCSEC, color="k", ls="--", lw=1, label=f"target {sigma_text(target)}")
    if _positive(final):
        ax.axhline(final / ARCSEC, color="C3", ls=":", lw=1, label=f"final σ {sigma_text(final)}")
    if not len(t):
        _no_data(ax, "live σ (too few samples to measure the noise)")
    ax.set_xlabel("time since the first fine dwell began, s" if start1 is not None
                  else "time since the first live σ, s")
    ax.set_ylabel("1σ of the azimuth, ″")
    if np.any(np.isfinite(sig) & (sig > 0)) or _positive(target) or _positive(final):
        _log_y(ax)
    ax.set_xlim(left=0.0)
    _title(ax, "live 1σ of the azimuth during the fine dwells")
    ax.grid(True, which="both", alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize="small", loc="best")


def _rate_panel(ax, result):
    """Rate (°/h) against platform angle (°) at every position, 1σ error bars, each point
    labelled with its angle and value; the solved model B + Ω_h·cos(azimuth + p) as a line."""
    sig, note = _fine_rate_sigmas(result)
    heads = result.get("headings") or ()
    fine = [(f"fine {h.get('position', i + 1)}", h["platform_angle"], r, s)
            for i, (h, r, s) in enumerate(zip(heads, result.get("rates") or (), sig))]
    coarse = [(f"coarse {c.get('position', i + 1)}", c["platform_angle"], c["rate"],
               c.get("rate_sigma")) for i, c in enumerate(result.get("coarse_positions") or ())]
    for pts, fmt, name in ((fine, "o", "fine position"), (coarse, "s", "coarse position")):
        if not pts:
            continue
        x = [deg(p) % 360 for _, p, _, _ in pts]
        y = [deg_per_h(r) for _, _, r, _ in pts]
        e = [deg_per_h(s) if s is not None else 0.0 for _, _, _, s in pts]
        ax.errorbar(x, y, yerr=e, fmt=fmt, ms=5, capsize=4, label=f"{name} ± 1σ")
        for (label, p, r, s), xi, yi in zip(pts, x, y):
            ax.annotate(f"{label} at {azimuth_text(p, decimals=0)}\n{_rate_text(r, s)}",
                        (xi, yi), xytext=(6, 4), textcoords="offset points", fontsize=7)
    model = [result.get(k) for k in ("latitude", "gyro_bias", "azimuth")]
    if all(isinstance(v, (int, float)) and math.isfinite(v) for v in model):
        latitude, bias, azimuth = model           # the result's model through the points
        p = np.linspace(0.0, 2 * math.pi, 181)
        w = bias + horizontal_earth_rate(latitude) * np.cos(azimuth + p)
        ax.plot(np.degrees(p), w / DEG_PER_H, "k-", lw=0.8, alpha=0.5,
                label="B + Ωₕ·cos(azimuth + p) of the result")
    if not fine and not coarse:
        _no_data(ax, "rates")
    if note:
        ax.text(0.01, 0.02, note, transform=ax.transAxes, fontsize=7, va="bottom")
    ax.set_xlim(0, 360)
    ax.set_xticks(range(0, 361, 45))
    ax.set_xlabel("platform angle p, °")
    ax.set_ylabel("rate, °/h")
    _title(ax, "rate at each platform position")
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize="small", loc="best")


def _result_lines(result):
    """The result in words: azimuth ± 1σ, the estimator and where the σ comes from, the error
    against the twin's truth."""
    head = (f"azimuth {azimuth_text(result.get('azimuth'))} ± "
            f"{sigma_text(result.get('azimuth_sigma'))} (1σ)")
    more = []
    if result.get("estimator"):
        more.append(f"{result['estimator']} estimator")
    source = (result.get("noise") or {}).get("source")
    if source:
        more.append(f"σ from the noise {source}" if source.startswith("measured")
                    else f"σ from the {source}")
    err = result.get("error_angle")
    if err is not None:
        more.append(f"error against the twin's truth {'+' if err >= 0 else '−'}"
                    f"{sigma_text(abs(err))}")
    return head, "; ".join(more)


def live_sigma_figure(trace, *, target=None, result=None):
    """The find's figure (not written): the result in words; the live 1σ of the azimuth (″)
    against board time (s from the start of the first fine dwell) with the 180° move shaded;
    the rate (°/h) at each position with its 1σ. ``trace``: ``[(t s, σ rad, position)]``;
    ``target``: the --target-sigma (rad); ``result``: the find's result dict (SI)."""
    result = result or {}
    fig, (top, bottom) = _figure(8, 8.5, rows=2)
    fig.subplots_adjust(left=0.1, right=0.97, top=0.87, bottom=0.07, hspace=0.38)
    head, more = _result_lines(result)
    fig.text(0.5, 0.975, head, ha="center", va="top", fontsize="large", fontweight="bold")
    if more:
        fig.text(0.5, 0.935, more, ha="center", va="top", fontsize="small")
    _sigma_panel(top, trace, target, result)
    _rate_panel(bottom, result)
    return fig


def plot_live_sigma(path, trace, *, target=None, result=None):
    """Write :func:`live_sigma_figure` to ``path`` (PNG); returns the path (str)."""
    return _save(live_sigma_figure(trace, target=target, result=result), path)


# --- campaign, sweep, Allan deviation, recording --------------------------------------------

def campaign_figure(result):
    """Per-run azimuth (″ from the campaign mean, or from the truth under --sim) with 1σ error
    bars; the campaign's scatter as a band."""
    fig, (ax,) = _figure(7, 4)
    fig.subplots_adjust(left=0.12, right=0.97, top=0.9, bottom=0.13)
    runs = result.get("runs") or []
    ref = result.get("true_azimuth", result.get("azimuth", 0.0))
    y = np.array([wrap_pi(r["azimuth"] - ref) for r in runs], dtype=float) / ARCSEC
    e = np.array([r.get("azimuth_sigma") or 0.0 for r in runs], dtype=float) / ARCSEC
    ax.errorbar(np.arange(1, len(runs) + 1), y, yerr=e, fmt="o", capsize=3, label="find ± 1σ")
    if runs:
        mean = wrap_pi(result["azimuth"] - ref) / ARCSEC
        # with spread_sigma, azimuth_sigma is the 1σ of the mean; without, it is the spread
        spread = result.get("spread_sigma", result.get("azimuth_sigma"))
        of_mean = (f" ± {sigma_text(result.get('azimuth_sigma'))}"
                   if "spread_sigma" in result else "")
        ax.axhline(mean, color="C1", lw=1,
                   label=f"mean {azimuth_text(result['azimuth'])}{of_mean}")
        if spread:
            ax.axhspan(mean - spread / ARCSEC, mean + spread / ARCSEC, color="C1", alpha=0.15,
                       label=f"spread of one find, 1σ {sigma_text(spread)}")
        ax.legend(fontsize="small")
    else:
        _no_data(ax, "runs")
    ax.set_xlabel("run")
    ax.set_ylabel("azimuth − " + ("truth" if "true_azimuth" in result else "mean") + ", ″")
    _title(ax, "campaign: azimuth of each find")
    ax.grid(True, alpha=0.3)
    return fig


def sweep_figure(result):
    """Linearity (paper Fig. 5): heading offset from east at position 1 (′) against the step
    number, the fitted line and the commanded one."""
    fig, (ax,) = _figure(7, 4)
    fig.subplots_adjust(left=0.12, right=0.97, top=0.9, bottom=0.13)
    x = np.asarray(result["steps"], dtype=float)
    y = np.asarray(result["heading_offset_angle"], dtype=float) / ARCMIN
    e = np.asarray([s or 0.0 for s in result.get("heading_sigma") or [0.0] * len(x)]) / ARCMIN
    ax.errorbar(x, y, yerr=e, fmt="o", ms=3, capsize=2, label="measured")
    slope, icpt = result["slope_angle"] / ARCMIN, result["intercept_angle"] / ARCMIN
    if np.isfinite(slope):
        ax.plot(x, slope * x + icpt, "C1-", label=f"fit Y = {slope:.4f} X {icpt:+.2f}")
    if result.get("step_angle") is not None and len(y):
        step = result["step_angle"] / ARCMIN
        ax.plot(x, step * x + y[0], "k--", lw=1, label=f"commanded slope {step:.4f}′ per step")
    if not len(x):
        _no_data(ax, "finds")
    ax.set_xlabel("find number X")
    ax.set_ylabel("heading − 90°, arc-minutes (Y)")
    _title(ax, "sweep across east: linearity")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    return fig


def allan_figure(result):
    """Allan deviation (°/h) against τ (s), log-log, with lines of slope −1 (quantization),
    −1/2 (angle random walk) and +1/2 (rate random walk) through the first or last point."""
    fig, (ax,) = _figure(7, 4.5)
    fig.subplots_adjust(left=0.12, right=0.97, top=0.95, bottom=0.12)
    tau = np.asarray(result["tau"], dtype=float)
    adev = np.asarray(result["adev"], dtype=float) / DEG_PER_H
    err = np.asarray(result.get("adev_error", np.zeros_like(tau)), dtype=float) / DEG_PER_H
    ax.errorbar(tau, adev, yerr=err, fmt="o-", ms=4, capsize=2, label="Allan deviation")
    if len(tau) > 1:
        span = np.array([tau[0], tau[-1]])
        for slope, at, style, name in ((-1.0, 0, "C2--", "slope −1 (quantization)"),
                                       (-0.5, 0, "C3--", "slope −1/2 (angle random walk)"),
                                       (0.5, -1, "C4--", "slope +1/2 (rate random walk)")):
            ax.plot(span, adev[at] * (span / tau[at]) ** slope, style, lw=1, label=name)
    if len(tau):
        ax.set_xscale("log")
        _log_y(ax)
    else:
        _no_data(ax, "Allan deviation")
    ax.set_xlabel("τ, s")
    ax.set_ylabel("Allan deviation of the input rate, °/h")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    return fig


def record_figure(series):
    """A recording's input rate per sample (°/h) against time (s); ``series`` = (t, rate)."""
    t, rate = (np.asarray(v, dtype=float) for v in series)
    fig, (ax,) = _figure(7, 4)
    fig.subplots_adjust(left=0.12, right=0.97, top=0.9, bottom=0.13)
    ax.plot(t, rate / DEG_PER_H, ".", ms=3)
    if not len(t):
        _no_data(ax, "samples")
    ax.set_xlabel("time, s")
    ax.set_ylabel("input rate per sample, °/h")
    _title(ax, "recording")
    ax.grid(True, alpha=0.3)
    return fig


def plot_campaign(path, result):
    """Write :func:`campaign_figure` to ``path`` (PNG); returns the path (str)."""
    return _save(campaign_figure(result), path)


def plot_sweep(path, result):
    """Write :func:`sweep_figure` to ``path`` (PNG); returns the path (str)."""
    return _save(sweep_figure(result), path)


def plot_allan(path, result):
    """Write :func:`allan_figure` to ``path`` (PNG); returns the path (str)."""
    return _save(allan_figure(result), path)


def plot_record(path, series):
    """Write :func:`record_figure` to ``path`` (PNG); returns the path (str)."""
    return _save(record_figure(series), path)
