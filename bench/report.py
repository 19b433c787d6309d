"""report.md from the bench's results (the same dict goes to report.json)."""

import json
import math

import numpy as np

from .runs import ESTIMATOR_NAMES

__all__ = ["markdown", "write", "write_runs"]


def _s(d):
    """'14.3" (13.6-15.1)' from an rms_interval dict."""
    return f"{d['sigma']:.1f}\" ({d['low']:.1f}–{d['high']:.1f})"


def _machine(r):
    m, g = r["machine"], r["git"]
    dirty = " (work tree differs from it in: " + ", ".join(g["dirty_files"]) + ")" \
        if g.get("dirty_files") else ""
    end = r.get("git_at_end") or g
    moved = (f"; the work tree moved to `{end['commit']}` during the run (the runs had imported "
             "the code at the start)") if end.get("commit") != g.get("commit") else ""
    return [f"- commit `{g['commit']}` at the start — {g['subject']}{dirty}{moved}",
            f"- machine: kind `{m['machine_kind']}`, {m['cpu']}, {m['cpus']} CPUs, "
            f"{m['memory_gib']} GiB; {m['system']}; Python {m['python']}; "
            + ", ".join(f"{k} {v}" for k, v in m["packages"].items()),
            f"- run at {m['date']}, load average at start {m['load_average_at_start']}, "
            f"{r['jobs']} processes, config `{r['config_name']}`, "
            f"bench wall time {r['wall_seconds']:.0f} s"]


def _fig3(a):
    f = a["fig3"]
    out = ["## 1. Paper reproduction (preset \"paper\")", "",
           "Every find below is the host's east-west fine find (`host.procedures.fine_find`) on a "
           "fresh twin per seed, with the sensitive axis first at east **taken from the twin's "
           "truth** (the paper had it from a preliminary find); the four estimators are computed "
           "on the same two dwells (`compare_estimators`). σ is the RMS of the azimuth error "
           "against the twin's truth over the runs, with its 68 % interval (χ²).",
           "", "### 1a. Ten 200-s finds (paper Fig. 3) — `fig3.png`", "",
           f"Find time {f['find_time']:.1f} s (two dwells of {f['dwell_time'] / 2:.1f} s, 3 bias "
           f"cycles = 48 revolutions + 6 reversal samples each, and the 8-s move); moving "
           f"average M = {f['moving_m'].get('m')}, N = {f['moving_m'].get('n')}.", "",
           "| run | seed | " + " | ".join(ESTIMATOR_NAMES) + " |",
           "|---|---|" + "---|" * len(ESTIMATOR_NAMES)]
    for i, r in enumerate(f["per_run"], 1):
        out.append(f"| {i} | {r['seed']} | "
                   + " | ".join(f"{r['error'][n]:+.1f}\"" for n in ESTIMATOR_NAMES) + " |")
    out.append("| **σ of the ten** | | " + " | ".join(f"**{_s(f['ten'][n])}**"
                                                      for n in ESTIMATOR_NAMES) + " |")
    out.append(f"| σ of all {f['all']['moving']['runs']} 200-s runs | | "
               + " | ".join(_s(f["all"][n]) for n in ESTIMATOR_NAMES) + " |")
    out.append("| mean error, all runs | | " + " | ".join(f"{f['all'][n]['mean']:+.1f}\""
                                                      for n in ESTIMATOR_NAMES) + " |")
    out.append("| runs with \\|error\\| > 16″, all runs | | "
               + " | ".join(f"{100 * f['all'][n]['over_16']:.0f} %" for n in ESTIMATOR_NAMES)
               + " |")
    out.append("| σ the estimator reports (its noise model, measured on the dwells) | | "
               + " | ".join(f"{f['sigma_model'][n]:.1f}\"" for n in ESTIMATOR_NAMES) + " |")
    e = f["eq8"]
    out += ["", f"Paper: moving average {a['paper']['moving_200s']}; ordinary average "
            f"{a['paper']['ordinary_200s']}. Eq. 8 at this find time: ordinary {e['ordinary']:.1f}\", "
            f"moving {e['moving']:.1f}\", quantization-free limit {e['limit']:.1f}\".",
            "The paper's per-run figure is a σ computed from that run's data, so \"every run "
            "better than 16″\" compares with the σ over runs here; single errors above 16″ "
            "are expected in about a quarter of the runs at a σ of 13″.",
            "Per-run σ from the dwell's own scatter (`noise=None`, the paper's way of quoting a "
            "σ per run) is in report.json (`fig3.per_run[].sigma_data`); for whole counts it "
            "errs high (host.estimators documents why), so the figure shows the errors.",
            ""]
    return out


def _fig4(a):
    out = ["### 1b. σ against find time (paper Fig. 4) — `fig4.png`", "",
           "Whole bias cycles per position only (a dwell must start and end at the same phase "
           "of the forward/backward sequence): with 8 turns each way the finds are 72, 136, "
           "200 … 584 s; the 40-, 72- and 104-s points reverse the table every 4 turns "
           "(`table.turns = 4`), the only change to the preset. Eq. 8 uses the preset's ARW "
           "with B = 0 and T = find time − 8 s.", "",
           "| find time | turns | runs | " + " | ".join(ESTIMATOR_NAMES)
           + " | eq. 8 ordinary | eq. 8 moving | eq. 8 limit |",
           "|---|---|---|" + "---|" * (len(ESTIMATOR_NAMES) + 3)]
    pts = a["fig4"] + [{"find_time": a["fig3"]["find_time"], "turns": 8,
                        "sigma": a["fig3"]["all"], "eq8": a["fig3"]["eq8"]}]
    for p in sorted(pts, key=lambda p: (p["find_time"], p["turns"])):
        out.append(f"| {p['find_time']:.0f} s | {p['turns']} | {p['sigma']['moving']['runs']} | "
                   + " | ".join(_s(p["sigma"][n]) for n in ESTIMATOR_NAMES) + " | "
                   + " | ".join(f"{p['eq8'][k]:.1f}\"" for k in ("ordinary", "moving", "limit"))
                   + " |")
    out += ["", f"Paper: moving average {a['paper']['moving_400s']} at 400 s.", ""]
    return out


def _fig5(a):
    f = a["fig5"]
    out = ["### 1c. Linearity near east (paper Fig. 5) — `fig5.png`", "",
           f"{len(f['x'])} fine finds of 200 s on {f['parts']} twins (a fresh one every "
           f"{len(f['x']) // max(f['parts'], 1)} finds; seeds {f['seeds'][0]}…), position 1 at "
           f"{f['start_arcmin']:.0f}′ + X·{f['step_arcmin']:.3f}′ from east (east from the "
           "twin's truth), X = 0, 1, …; Y = the measured heading of position 1 from east, "
           "arc-minutes. The platform encoder (2^19 counts per turn, 2.47″) rounds each "
           "commanded position; the commanded and the encoder's positions fit as shown.", "",
           "| | slope, ′/find | intercept, ′ | σ slope | σ intercept | residual RMS |",
           "|---|---|---|---|---|---|",
           "| ideal | 1.002 | −60 | | | |", "| paper (moving average) | 1.002 | −59.93 | | | |"]
    rows = [(f"commanded positions", f["ideal_commanded"]),
            ("encoder positions (truth)", f["actual_platform"])]
    rows += [(n, f["fits"][n]) for n in ESTIMATOR_NAMES]
    for name, fit in rows:
        out.append(f"| {name} | {fit['slope']:.5f} | {fit['intercept']:.3f} | "
                   f"{fit['sigma_slope']:.5f} | {fit['sigma_intercept']:.3f} | "
                   f"{fit['residual_rms'] * 60:.1f}″ |")
    return out + [""]


def _headline(a):
    h = a["headline"]
    t = h["find_time_for_16"]
    best = h["best_estimator"]
    sm = t["shortest_measured"]
    out = ["## 2. Headline figures", "",
           f"- best estimator: **{best}**; σ(200 s) = {_s(h['best_sigma_200'])}, "
           f"quantization-free limit (eq. 8) {h['limit_200']:.1f}″: "
           f"**{h['best_over_limit']:.2f} × the limit**;",
           f"- find time for 16″ with {best}: **{t['find_time']:.0f} s** (fit of σ² = a/T + "
           f"b/T² to the 8-turn points; paper: 200 s with the moving average); eq. 8 says "
           f"{t['eq8_limit']:.0f} s at the limit and {t['eq8_moving']:.0f} s for the moving "
           "average;"]
    if sm:
        out.append(f"  shortest measured find at or under 16″ with 8 turns: "
                   f"{sm['find_time']:.0f} s, σ = {_s(sm['sigma'])};")
    lu = t.get("longest_measured_under_target_time")
    if lu:
        out.append(f"  longest measured find within 110 s: {lu['find_time']:.0f} s "
                   f"({lu['turns']} turns each way), σ = {_s(lu['sigma'])};")
    out.append(f"- the paper's method (moving average) on the same data: "
               f"σ(200 s) = {_s(h['paper_method_sigma_200'])}.")
    return out + [""]


def _gateware(r):
    g = r["gateware"]
    out = ["## 3. Gateware (bitstream builds' report.json)", ""]
    if g.get("regenerated"):
        out += [f"Regenerated alone ({g['regenerated']}); the other sections are from the run "
                "the heading of this report names.", ""]
    out += ["| board | variant | device | clock | Fmax | margin | seed | timing | LUTs | FFs | "
            "BRAM | LUT RAM | source | built |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for b in g["builds"]:
        def frac(u, t):
            return "–" if u is None else (f"{u} / {t} ({100 * u / t:.1f} %)" if t else str(u))
        margin = b.get("fmax_margin")
        source = b.get("git_commit")
        out.append(f"| {b['board']} | {b['variant']} | {b['device']} | {b['clock_mhz']:g} MHz | "
                   f"{b['fmax_mhz']} MHz | "
                   f"{'' if margin is None else f'{margin * 100:+.0f} %'} | "
                   f"{b.get('nextpnr_seed') or '–'} | "
                   f"{'met' if b['timing_met'] else '**not met**'} | "
                   f"{frac(b['luts_used'], b['luts_total'])} | {frac(b['ffs_used'], b['ffs_total'])} | "
                   f"{frac(b['brams_used'], b['brams_total'])} | "
                   f"{frac(b['lutram_used'], b['lutram_total'])} | "
                   f"{'–' if not source else f'`{source[:12]}`' + source[40:]} | {b['built_at']} |")
    for m in g["missing"]:
        out.append(f"\n- missing: {m}")
    for lg in g["log"]:
        out.append(f"\n- built `{lg['command']}`: exit {lg['returncode']} in {lg['seconds']} s")
    out += ["", "Reports are read as found under build/ unless the bench built them (`make "
            "bench` builds the instrument and self-test variants itself); each names the commit "
            "it was built from (source) and when. On the iCE40 the LUTs are logic cells.", ""]
    return out


def _speed(r):
    s = r["speed"]
    o, sw, al = s["one_find"], s["runs"]["sweep"], s["runs"]["all_runs"]
    mt = r.get("make_test")
    out = ["## 4. Speed of the tools", "",
           f"- board model, one 200-s fine find alone: {o['board_seconds']:.0f} simulated s in "
           f"{o['wall_seconds']:.2f} s wall: **{o['speed']:.0f} × real time**;",
           f"- the sweep ({sw['finds']} finds, sharing the CPUs with the other "
           f"runs): {sw['board_seconds']:.0f} s in {sw['wall_seconds']:.0f} s: "
           f"**{sw['speed']:.0f} ×**;",
           f"- all runs of the bench: {al['board_seconds']:.0f} simulated s in "
           f"{al['wall_seconds']:.0f} s wall on {al['jobs']} processes: {al['speed']:.0f} × "
           f"(median per process {al['per_process_median']:.0f} ×);"]
    if mt:
        out.append(f"- `make test`: {mt.get('summary', '')} — pytest {mt['pytest_seconds']} s"
                   + (f", {mt['real_seconds']:.0f} s wall with the install"
                      if mt.get("real_seconds") else "") + f" (from `{mt['log']}`).")
    else:
        out.append("- `make test`: not measured (pass `--make-test-log FILE` with a saved log).")
    rf = r.get("rtl_find")
    if rf:
        out.append(f"- RTL (cocotb + Verilator, the gateware-in-the-loop find of section 2b): "
                   f"{rf['sim_s']:.2f} simulated s in {rf['wall_s']:.0f} s wall: "
                   f"**{rf['sim_s_per_wall_s']:.3f} simulated s per wall s** "
                   f"({rf['cycles_per_wall_s'] / 1e3:.0f} k cycles/s at the scaled 1 MHz "
                   f"clock); the board model above runs about "
                   f"{o['speed'] / rf['sim_s_per_wall_s']:.0f}× faster in simulated time.")
    else:
        out.append("- RTL bench: not run (`--no-rtl`).")
    return out + [""]


def _rtl_find(r):
    rf = r.get("rtl_find")
    if not rf:
        return []
    arcsec = 180 / math.pi * 3600
    out = ["## 2b. The real gateware in the loop", "",
           "The host's own find (`host.procedures._run_find`: coarse find, then the east-west "
           "fine find) drives the acquisition board plus the instrument emulator in Verilator "
           "through the UART pins, on the scaled scenario of `tests/hdl/find_rtl_params.py` "
           "(1 MHz clock, 3000-count RLG, Earth rate scaled up so that a dwell of seconds "
           "resolves it). The board model then replays the same logged inputs.", ""]
    if rf["failure"]:
        out += ["**The host's find failed:**", "", "```", rf["failure"], "```", ""]
        return out
    out += [f"- azimuth {math.degrees(rf['azimuth']):.5f}°, truth "
            f"{math.degrees(rf['truth']):.5f}°: error **{rf['error'] * arcsec:+.1f}″** "
            f"against σ = {rf['sigma'] * arcsec:.1f}″ (eqs. 6–7; the host's own σ "
            f"{rf['sigma_host'] * arcsec:.1f}″);",
            f"- coarse find {math.degrees(rf['coarse_azimuth']):.3f}°;"
            if rf.get("coarse_azimuth") is not None else "- no coarse find;",
            f"- records: {rf['records_compared']} compared with the board model's, "
            f"**{rf['mismatches']} differ**; the host received {rf['records_host']};",
            f"- {rf['sim_s']:.2f} simulated s in {rf['wall_s']:.0f} s wall "
            f"(build {rf['build_s'] or 0:.0f} s).", ""]
    return out


def _targets(a):
    out = ["## 5. Targets (issue 6)", "", "| target | value | met | missed by | why / note |",
           "|---|---|---|---|---|"]
    for t in a["targets"]:
        v = t["value"]
        vs = ", ".join(f"{x:.4g}" for x in v) if isinstance(v, list) else f"{v:.4g}"
        by = t["by"]
        bys = ", ".join(f"{x:.3g}" for x in by) if isinstance(by, list) else f"{by:.3g}"
        out.append(f"| {t['name']} | {vs} {t['unit']} | {'yes' if t['met'] else '**no**'} | "
                   f"{'' if t['met'] else bys} | {t.get('why') or ''} |")
    return out + [""]


def _diag(a):
    d = a.get("diagnostics") or {}
    if not d:
        return []
    out = ["### 1d. Diagnostics: the lock-in at the table reversals", "",
           "200-s finds on the same seeds as the first of 1a, at east and off east, with the "
           "preset's lock-in and with `rlg.lock_in = 0`. σ (RMS error) and mean error:", "",
           "| case | offset from east | runs | " + " | ".join(ESTIMATOR_NAMES) + " |",
           "|---|---|---|" + "---|" * len(ESTIMATOR_NAMES)]
    for name, v in sorted(d.items(), key=lambda kv: (kv[1]["offset_arcmin"], kv[0])):
        out.append(f"| {name} | {v['offset_arcmin']:.0f}′ | {v['sigma']['moving']['runs']} | "
                   + " | ".join(f"{_s(v['sigma'][n])}, mean {v['sigma'][n]['mean']:+.1f}\""
                                for n in ESTIMATOR_NAMES) + " |")
    return out + [""]


def markdown(r):
    a = r["analysis"]
    lines = ["# North finder — benchmark report", "", "Regenerate with `make bench` "
             "(docs/bench.md). Numbers in report.json; figures fig3–5.png and heading.png beside this file.", ""]
    lines += _machine(r) + [""]
    lines += _fig3(a) + _fig4(a) + _fig5(a) + _diag(a) + _headline(a) + _rtl_find(r) + _gateware(r) + _speed(r)
    lines += _targets(a)
    if r.get("heading"):
        from .heading import markdown as heading_markdown
        lines += heading_markdown(r["heading"]["analysis"])
    if r.get("notes"):
        lines += ["## Notes", ""] + [f"- {n}" for n in r["notes"]] + [""]
    return "\n".join(lines)


def _clean(x):
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def write(r, out_dir):
    """report.json and report.md into ``out_dir``."""
    (out_dir / "report.json").write_text(json.dumps(_clean(r), indent=1) + "\n")
    (out_dir / "report.md").write_text(markdown(r) + "\n")


def write_runs(runs, out_dir):
    """runs.json: every run's result as :mod:`bench.runs` returned it (SI)."""
    (out_dir / "runs.json").write_text(json.dumps(_clean(runs)) + "\n")
