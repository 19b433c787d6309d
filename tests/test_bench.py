"""The bench's pure functions (bench/): line fit, RMS interval, sigma-curve fit and inversion,
eq. 8 curves, the run plan and the report's make-test parsing, against independent references
(numpy's polyfit, tabulated chi-square quantiles, eq. 8 written out by hand)."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench import stats, theory, paper, machine                            # noqa: E402
from bench.runs import find_time_of_samples, samples_for_cycles            # noqa: E402

ARCSEC = math.pi / 180 / 3600
DEG_SQRT_H = math.pi / 180 / 60          # 1 deg/sqrt(h) in rad/sqrt(s)
OMEGA_E = 7.2921150e-5


def test_line_fit_exact_line():
    x = np.arange(120, dtype=float)
    fit = stats.line_fit(x, 1.002 * x - 60)
    assert fit["slope"] == pytest.approx(1.002, abs=1e-12)
    assert fit["intercept"] == pytest.approx(-60, abs=1e-10)
    assert fit["residual_rms"] < 1e-10


def test_line_fit_against_polyfit():
    rng = np.random.default_rng(3)
    x = np.arange(50, dtype=float)
    y = 0.7 * x + 2 + rng.normal(0, 0.5, x.size)
    fit = stats.line_fit(x, y)
    (slope, icpt), cov = np.polyfit(x, y, 1, cov="unscaled")
    resid = y - (slope * x + icpt)
    s2 = resid @ resid / (x.size - 2)
    assert fit["slope"] == pytest.approx(slope, rel=1e-10)
    assert fit["intercept"] == pytest.approx(icpt, rel=1e-10)
    assert fit["sigma_slope"] == pytest.approx(math.sqrt(s2 * cov[0, 0]), rel=1e-8)
    assert fit["sigma_intercept"] == pytest.approx(math.sqrt(s2 * cov[1, 1]), rel=1e-8)


@pytest.mark.parametrize("p, dof, table", [(0.95, 10, 18.307), (0.05, 10, 3.940),
                                           (0.975, 30, 46.979), (0.025, 30, 16.791),
                                           (0.99, 5, 15.086)])
def test_chi2_quantile_against_table(p, dof, table):
    assert stats.chi2_quantile(p, dof) == pytest.approx(table, rel=0.012)


def test_rms_interval_brackets_and_shrinks():
    x = np.array([3.0, -4.0] * 8)
    r, lo, hi = stats.rms_interval(x)
    assert r == pytest.approx(math.sqrt(12.5))
    assert lo < r < hi
    r2, lo2, hi2 = stats.rms_interval(np.tile(x, 10))
    assert (hi2 - lo2) < (hi - lo) / 2


def test_sigma_curve_fit_and_time_for_sigma():
    t = np.array([64.0, 128.0, 192.0, 384.0])
    a, b = 2.0e4, 3.0e5
    s = np.sqrt(a / t + b / t ** 2)
    fa, fb = stats.fit_sigma_curve(t, s)
    assert (fa, fb) == (pytest.approx(a, rel=1e-8), pytest.approx(b, rel=1e-6))
    t16 = stats.time_for_sigma(16.0, a, b)
    assert math.sqrt(a / t16 + b / t16 ** 2) == pytest.approx(16.0, rel=1e-10)
    # random walk only: t = a / sigma^2
    assert stats.time_for_sigma(10.0, 1.0e4, 0.0) == pytest.approx(100.0)
    # a negative unconstrained b is refused: the fit falls back to one term
    fa, fb = stats.fit_sigma_curve(t, np.sqrt(a / t) * (1 + 0.05 * t / 384))
    assert fa > 0 and fb == 0


def test_eq8_limit_by_hand():
    """DESIGN §5: the quantization-free limit at 200 s is about 10" (ARW 1.5e-4 deg/sqrt(h),
    28.2 deg); eq. 8 with Q = B = 0 is Rw / (sqrt(T) * Omega_h)."""
    rw, lat = 1.5e-4 * DEG_SQRT_H, math.radians(28.2)
    q = 0.6 * ARCSEC
    got = theory.eq8_sigma(200.0, kind="limit", arw=rw, q=q, latitude=lat)
    by_hand = rw / math.sqrt(192.0) / (OMEGA_E * math.cos(lat))
    assert got == pytest.approx(by_hand, rel=1e-12)
    assert 9.5 < got / ARCSEC < 10.5


def test_eq8_averages_by_hand():
    """Ordinary: Q = sqrt(2) q/sqrt(12); moving (N = 48, M = 16): Q = sqrt(32)*48/(16*33) q/sqrt(12);
    both about 30" and 15" at 200 s (DESIGN §5)."""
    rw, lat, q = 1.5e-4 * DEG_SQRT_H, math.radians(28.2), 0.6 * ARCSEC
    om = OMEGA_E * math.cos(lat)
    for kind, qterm, approx in (("ordinary", math.sqrt(2), 30), ("moving",
                                                                   math.sqrt(32) * 48 / 528, 15)):
        quant = qterm * q / math.sqrt(12)
        by_hand = math.sqrt(2) / 2 * math.sqrt(2 * rw ** 2 / 192 + 4 * quant ** 2 / 192 ** 2) / om
        got = theory.eq8_sigma(200.0, kind=kind, arw=rw, q=q, latitude=lat)
        assert got == pytest.approx(by_hand, rel=1e-12)
        assert got / ARCSEC == pytest.approx(approx, rel=0.1)


def test_eq8_find_time_inverts_the_limit():
    rw, lat, q = 1.5e-4 * DEG_SQRT_H, math.radians(28.2), 0.6 * ARCSEC
    target = 16 * ARCSEC
    t = theory.eq8_find_time_for(target, kind="limit", arw=rw, q=q, latitude=lat)
    by_hand = (rw / (target * OMEGA_E * math.cos(lat))) ** 2 + 8.0
    assert t == pytest.approx(by_hand, rel=1e-6)


def test_find_time_of_paper_dwell():
    assert samples_for_cycles(3, turns=8) == 48
    assert find_time_of_samples(48) == 200.0


def test_plan_counts_and_distinct_seeds():
    c = paper.QUICK
    tasks = paper.plan(c)
    assert tasks[0][0] == "fig5" and tasks[0][1][0] == "sweep"
    finds = [kw for label, (kind, kw) in tasks if kind == "fine_find"
             and not label.startswith("diag:")]
    expected = c.runs_200 + c.runs_grid * len(c.grid_cycles) + c.runs_short_last \
        + c.runs_grid * (len(c.short_cycles) - 1)
    assert len(finds) == expected
    assert len({kw["seed"] for kw in finds}) == len(finds)
    # the diagnostics repeat the first 200-s runs' seeds, in three cases
    fig3 = [kw["seed"] for label, (_, kw) in tasks if label == "fig3"]
    diag = [kw["seed"] for label, (_, kw) in tasks if label.startswith("diag:")]
    assert len(diag) == 3 * c.runs_diag and set(diag) <= set(fig3)
    assert all(kw["samples"] % (2 * kw.get("settings", {}).get("table.turns", 8)) == 0
               for kw in finds)


def test_make_test_log(tmp_path):
    log = tmp_path / "make-test.log"
    log.write_text("stuff\n===== 484 passed in 644.05s (0:10:44) =====\n\nreal\t11m47.612s\n"
                   "user\t10m59.773s\n")
    got = machine.make_test_time(log)
    assert got["passed"] == 484
    assert got["pytest_seconds"] == pytest.approx(644.05)
    assert got["real_seconds"] == pytest.approx(707.612)
    assert machine.make_test_time(None) is None
