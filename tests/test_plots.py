"""``--plot``: every plot function writes a PNG (or raises a DataFileError) and returns its path;
the find's figure shows the result in words (azimuth ± 1σ, where the σ comes from), the live 1σ
with the 180° move shaded and labelled, and the rate at each position with its 1σ error bar."""

import math

import numpy as np
import pytest
from matplotlib.container import ErrorbarContainer
from matplotlib.patches import Rectangle
from matplotlib.text import Text

from host import plots, procedures
from host.cli import main
from host.errors import DataFileError

ARCSEC = math.pi / 180 / 3600
DEG_H = math.pi / 180 / 3600            # 1 °/h in rad/s
LAT = math.radians(28.2)


def texts(fig_or_ax):
    """Every string drawn: figure texts, titles, labels, legends, annotations, tick labels."""
    return [t.get_text() for t in fig_or_ax.findobj(Text) if t.get_text()]


def joined(fig_or_ax):
    return "\n".join(texts(fig_or_ax))


def png_ok(path, min_size=5000):
    """The file is a PNG of some size whose pixels are not all one colour."""
    from PIL import Image
    with open(path, "rb") as f:
        data = f.read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > min_size
    with Image.open(path) as im:
        px = np.asarray(im.convert("L"))
    assert px.shape[0] > 300 and px.shape[1] > 500 and px.std() > 10
    return px.shape


def find_result(*, rate_sigmas=True, coarse=True, noise="measured on the find's dwells"):
    """A find's result (SI): azimuth 47°15′, σ 12.3″; fine positions at 42.75° and 222.75°,
    dwells of 20 s ending at board time 40 s and 70 s (the move 40..50 s)."""
    res = {
        "azimuth": math.radians(47.25), "azimuth_sigma": 12.3 * ARCSEC, "estimator": "optimal",
        "headings": [{"position": 1, "platform_angle": math.radians(42.75)},
                     {"position": 2, "platform_angle": math.radians(222.75)}],
        "rates": [0.1234 * DEG_H, 0.7796 * DEG_H], "gyro_bias": 0.33 * DEG_H, "latitude": LAT,
        "position_duration": [20.0, 20.0], "error_angle": -1.2 * ARCSEC,
        "noise": {"source": noise, "random_walk_deg_per_sqrt_h": 1.5e-4},
    }
    if rate_sigmas:
        res["rate_sigmas"] = [0.0021 * DEG_H, 0.0025 * DEG_H]
    if coarse:
        res["coarse_positions"] = [
            {"position": 1, "platform_angle": 0.0, "rate": 9.3211 * DEG_H,
             "rate_sigma": 0.0049 * DEG_H, "duration": 4.1},
            {"position": 2, "platform_angle": math.pi / 2, "rate": -9.404 * DEG_H,
             "rate_sigma": 0.0049 * DEG_H, "duration": 4.1}]
    return res


# the live σ: dwell 1 from 20 s to 40 s (σ from 30 s on), dwell 2 from 50 s to 70 s (from 54 s)
TRACE = ([(t, (40 - 0.5 * (t - 30)) * ARCSEC, 1) for t in range(30, 41, 2)]
         + [(t, (30 - 0.8 * (t - 54)) * ARCSEC, 2) for t in range(54, 71, 2)])


# --- the find's figure -----------------------------------------------------------------------

def test_find_figure_shows_the_result_in_words():
    fig = plots.live_sigma_figure(TRACE, target=15 * ARCSEC, result=find_result())
    words = texts(fig)
    assert "azimuth 47°15′00.0″ ± 12.3″ (1σ)" in words
    (more,) = [w for w in words if w.startswith("optimal estimator")]
    assert "σ from the noise measured on the find's dwells" in more
    assert "error against the twin's truth −1.2″" in more
    calibrated = plots.live_sigma_figure(TRACE, result=find_result(noise="calibration (--arw)"))
    assert "σ from the calibration (--arw)" in joined(calibrated)


def test_find_figure_has_two_panels_and_the_move_shaded():
    fig = plots.live_sigma_figure(TRACE, target=15 * ARCSEC, result=find_result())
    assert len(fig.axes) == 2
    top, bottom = fig.axes
    assert top.get_position().y0 > bottom.get_position().y1       # one above the other
    assert "180° move" in texts(top)
    (span,) = [p for p in top.patches if isinstance(p, Rectangle)]
    # time 0 is the start of dwell 1 (20 s): the move is 20..30 s on the axis
    assert span.get_x() == pytest.approx(20.0) and span.get_width() == pytest.approx(10.0)
    (label,) = [t for t in top.texts if t.get_text() == "180° move"]
    assert 20 < label.get_position()[0] < 30
    # the live σ of both positions, in arc-seconds, and the target and the final σ
    lines = {ln.get_label(): ln for ln in top.get_lines()}
    assert lines["during position 1"].get_ydata()[0] == pytest.approx(40.0)
    assert lines["during position 2"].get_xdata()[-1] == pytest.approx(50.0)
    assert {"target 15.0″", "final σ 12.3″"} <= set(lines)
    assert top.get_yscale() == "log"


def test_find_figure_rates_with_error_bars():
    fig = plots.live_sigma_figure(TRACE, result=find_result())
    bottom = fig.axes[1]
    bars = {c.get_label(): c for c in bottom.containers if isinstance(c, ErrorbarContainer)}
    assert set(bars) == {"fine position ± 1σ", "coarse position ± 1σ"}
    fine, _, (segments,) = bars["fine position ± 1σ"]
    assert fine.get_xdata() == pytest.approx([42.75, 222.75])
    assert fine.get_ydata() == pytest.approx([0.1234, 0.7796])
    half = [np.ptp(seg[:, 1]) / 2 for seg in segments.get_segments()]
    assert half == pytest.approx([0.0021, 0.0025])
    words = joined(bottom)
    assert "fine 1 at 42°45′00″\n0.1234 ± 0.0021 °/h" in words
    assert "fine 2 at 222°45′00″\n0.7796 ± 0.0025 °/h" in words
    assert "coarse 2 at 90°00′00″\n-9.4040 ± 0.0049 °/h" in words
    assert "ARW" not in words                           # the result's own σ
    assert "rate, °/h" in words and "platform angle p, °" in words


def test_find_figure_without_rate_sigmas_or_coarse():
    """Without the fine rates' σ in the result: ARW/√T, said on the figure (1.5e-4 °/√h over
    20 s: 0.0020 °/h); without coarse positions only the fine ones."""
    fig = plots.live_sigma_figure(TRACE, result=find_result(rate_sigmas=False, coarse=False))
    bottom = fig.axes[1]
    words = joined(bottom)
    assert "fine σ ≈ ARW/√T" in words and "coarse" not in words
    assert "0.1234 ± 0.0020 °/h" in words


def test_find_figure_move_from_dwell_times():
    """The result's dwell_board_time (board s) places the move exactly; without it and without a
    live σ during dwell 1 the move is not shown, nor time 0 claimed to be dwell 1's start."""
    res = find_result() | {"dwell_board_time": [[18.0, 40.5], [49.0, 70.0]]}
    top = plots.live_sigma_figure(TRACE, result=res).axes[0]
    (span,) = [p for p in top.patches if isinstance(p, Rectangle)]
    assert span.get_x() == pytest.approx(22.5) and span.get_width() == pytest.approx(8.5)
    only2 = [p for p in TRACE if p[2] == 2]
    top = plots.live_sigma_figure(only2, result=find_result()).axes[0]
    assert not top.patches and "180° move" not in texts(top)
    assert "time since the first live σ, s" in texts(top)


def test_find_figure_with_no_trace_says_so():
    fig = plots.live_sigma_figure([], result=find_result())
    assert any(w.startswith("no live σ") for w in texts(fig.axes[0]))
    assert "180° move" not in texts(fig)


# --- writing the PNG -------------------------------------------------------------------------

def test_plot_live_sigma_writes_png_and_returns_path(tmp_path):
    path = tmp_path / "find.png"
    out = plots.plot_live_sigma(path, TRACE, result=find_result())
    assert out == str(path) and isinstance(out, str)
    height, width = png_ok(path)
    assert height > width                       # two panels, one above the other


def test_unwritable_path_is_a_data_file_error(tmp_path):
    for bad in (tmp_path / "no such folder" / "p.png", tmp_path):     # a folder, not a file
        with pytest.raises(DataFileError, match="cannot write the plot"):
            plots.plot_live_sigma(bad, TRACE, result=find_result())
    assert list(tmp_path.iterdir()) == []


def test_other_plots_write_png(tmp_path):
    az = math.radians(47.25)
    runs = [{"azimuth": az + d * ARCSEC, "azimuth_sigma": 10 * ARCSEC} for d in (-8, 3, 5)]
    cases = [
        (plots.plot_campaign, plots.campaign_figure,
         {"runs": runs, "azimuth": az, "azimuth_sigma": 3.8 * ARCSEC, "spread_sigma": 6.6 * ARCSEC},
         ["campaign: azimuth of each find", "spread of one find, 1σ 6.6″",
          "mean 47°15′00.0″ ± 3.8″"]),
        (plots.plot_sweep, plots.sweep_figure,
         {"steps": [0, 1, 2], "heading_offset_angle": [0.0, 1e-4, 2e-4],
          "heading_sigma": [1e-5] * 3, "step_angle": 1e-4, "slope_angle": 1e-4,
          "intercept_angle": 0.0},
         ["sweep across east: linearity", "fit Y = 0.3438 X +0.00"]),
        (plots.plot_allan, plots.allan_figure,
         {"tau": [2.0, 4.0, 8.0, 16.0], "adev": [4e-7, 2.9e-7, 2e-7, 1.5e-7]},
         ["slope −1/2 (angle random walk)"]),
        (plots.plot_record, plots.record_figure,
         (np.arange(20) * 2.0, np.full(20, 5 * DEG_H)), ["input rate per sample, °/h"]),
    ]
    for plot, figure, data, expected in cases:
        words = texts(figure(data))
        for w in expected:
            assert w in words, (plot.__name__, w, words)
        path = tmp_path / f"{plot.__name__}.png"
        assert plot(path, data) == str(path)
        png_ok(path)


# --- a real find on the twin ---------------------------------------------------------------

def test_sim_find_plot(tmp_path, monkeypatch):
    """find(sim=True, dwell=20, plot=...): the PNG, and the figure of the find's own trace and
    result: its azimuth, the move between the two dwells, a rate bar at every position."""
    seen = {}
    original = plots.plot_live_sigma

    def spy(path, trace, **kw):
        seen.update(trace=trace, **kw)
        seen["returned"] = original(path, trace, **kw)
        return seen["returned"]
    monkeypatch.setattr(plots, "plot_live_sigma", spy)
    path = tmp_path / "find.png"
    res = procedures.find(sim=True, dwell=20, plot=str(path))   # 10 s: no live σ in dwell 1
    assert seen["returned"] == str(path)
    png_ok(path)
    fig = plots.live_sigma_figure(seen["trace"], target=seen["target"], result=res)
    from host.output import azimuth_text, sigma_text
    assert (f"azimuth {azimuth_text(res['azimuth'])} ± {sigma_text(res['azimuth_sigma'])} (1σ)"
            in texts(fig))
    top, bottom = fig.axes
    lines = {ln.get_label(): ln.get_xdata() for ln in top.get_lines()}
    end1, first2 = lines["during position 1"].max(), lines["during position 2"].min()
    (span,) = [p for p in top.patches if isinstance(p, Rectangle)]
    # the move: after dwell 1's last live σ, before dwell 2's first; a platform turn of seconds
    assert end1 - 0.01 <= span.get_x() and span.get_x() + span.get_width() <= first2 + 0.01
    assert span.get_width() > 2.0
    assert "time since the first fine dwell began, s" in texts(top)
    bars = [c for c in bottom.containers if isinstance(c, ErrorbarContainer)]
    n = sum(len(c[0].get_xdata()) for c in bars)
    assert n == 2 + len(res.get("coarse_positions") or ())


def test_cli_find_plot_writes_the_file(tmp_path, capsys):
    path = tmp_path / "cli.png"
    assert main(["find", "--sim", "--dwell", "10", "--plot", str(path)]) == 0
    png_ok(path)
    assert "azimuth of the platform zero" in capsys.readouterr().out
