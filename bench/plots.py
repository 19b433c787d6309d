"""The report's figures (PNG, matplotlib's Agg backend): Fig. 3 (per-run errors at 200 s),
Fig. 4 (sigma against find time with eq. 8), Fig. 5 (linearity sweep)."""

import numpy as np

from .runs import ESTIMATOR_NAMES

__all__ = ["fig3", "fig4", "fig5", "write_all"]

_STYLE = {"ordinary": ("tab:red", "s"), "moving": ("tab:blue", "o"),
          "interpolated": ("tab:green", "^"), "optimal": ("tab:purple", "D")}


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def fig3(a, path):
    plt = _plt()
    f = a["fig3"]
    fig, ax = plt.subplots(figsize=(7, 5.6))
    runs = np.arange(1, len(f["per_run"]) + 1)
    for n in ESTIMATOR_NAMES:
        c, m = _STYLE[n]
        e = [abs(r["error"][n]) for r in f["per_run"]]
        ax.plot(runs, e, marker=m, color=c, ls="none", label=f"{n}: |error|")
        ax.axhline(f["ten"][n]["sigma"], color=c, ls="--", lw=1,
                   label=f"{n}: RMS of the ten = {f['ten'][n]['sigma']:.1f}\"")
    ax.axhline(16, color="k", lw=1.5, label="paper: moving average < 16\" in every run")
    ax.set_xlabel("run")
    ax.set_ylabel("azimuth error against truth, arcsec")
    ax.set_title("Ten 200-s finds on the twin (paper Fig. 3)")
    ax.set_xticks(runs)
    ax.legend(fontsize=6.5, ncol=2, loc="upper center", bbox_to_anchor=(0.5, -0.13))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig4(a, path):
    plt = _plt()
    pts = a["fig4"] + [{"find_time": a["fig3"]["find_time"], "turns": 8,
                        "sigma": a["fig3"]["all"], "eq8": a["fig3"]["eq8"]}]
    pts.sort(key=lambda p: p["find_time"])
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for n in ESTIMATOR_NAMES:
        c, m = _STYLE[n]
        for turns, fill in ((8, c), (4, "none")):
            sel = [p for p in pts if p["turns"] == turns]
            if not sel:
                continue
            t = [p["find_time"] for p in sel]
            s = np.array([p["sigma"][n]["sigma"] for p in sel])
            lo = s - np.array([p["sigma"][n]["low"] for p in sel])
            hi = np.array([p["sigma"][n]["high"] for p in sel]) - s
            ax.errorbar(t, s, yerr=[lo, hi], marker=m, color=c, mfc=fill, ls="none", capsize=2,
                        label=f"{n} ({turns} turns)")
    g = a["gyro"]
    from .theory import eq8_sigma
    from host.units import ARCSEC
    tt = np.linspace(g["move_time"] + 2 * g["sample_time"] + 20, 620, 300)
    for kind, ls, c in (("ordinary", ":", "tab:red"), ("moving", ":", "tab:blue"),
                        ("limit", "-", "k")):
        ax.plot(tt, [eq8_sigma(x, kind=kind, **g) / ARCSEC for x in tt], ls=ls, color=c, lw=1,
                label="eq. 8, quantization-free limit" if kind == "limit" else f"eq. 8, {kind}")
    ax.axhline(16, color="grey", lw=0.8)
    ax.axvline(200, color="grey", lw=0.8)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("find time, s (two dwells + 8-s move)")
    ax.set_ylabel("sigma of azimuth (RMS error over runs), arcsec")
    ax.set_title("Sigma against find time (paper Fig. 4); open marks: 4 turns each way")
    ax.legend(fontsize=6.5, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig5(a, path):
    plt = _plt()
    f = a["fig5"]
    best = a["headline"]["best_estimator"]
    x = np.array(f["x"])
    fig, (ax, ar) = plt.subplots(2, 1, figsize=(7, 6), sharex=True,
                                 gridspec_kw={"height_ratios": [2, 1]})
    for n in dict.fromkeys(("moving", best)):
        c, m = _STYLE[n]
        fit = f["fits"][n]
        ax.plot(x, fit["y"], marker=m, ms=3, color=c, ls="none",
                label=f"{n}: Y = {fit['slope']:.5f} X {'-' if fit['intercept'] < 0 else '+'} "
                      f"{abs(fit['intercept']):.3f}")
        ar.plot(x, np.array(fit["y"]) - (1.002 * x - 60), marker=m, ms=3, color=c, ls="none",
                label=n)
    ax.plot(x, 1.002 * x - 60, "k-", lw=1, label="ideal: Y = 1.002 X - 60")
    ax.plot(x, 1.002 * x - 59.93, "k--", lw=1, label="paper's fit: Y = 1.002 X - 59.93")
    ar.axhline(0, color="k", lw=1)
    ax.set_ylabel("Y: heading of position 1 from east, arcmin")
    ar.set_ylabel("Y - ideal, arcmin")
    ar.set_xlabel("X: find number")
    ax.set_title("Linearity near east, 200-s finds stepped by 1.002' (paper Fig. 5)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_all(analysis, out_dir):
    """Write fig3.png, fig4.png, fig5.png into ``out_dir``; returns their names."""
    names = []
    for name, fn in (("fig3.png", fig3), ("fig4.png", fig4), ("fig5.png", fig5)):
        fn(analysis, out_dir / name)
        names.append(name)
    return names
