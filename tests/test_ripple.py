"""The bias table's servo ripple in the twin, against independent references: the sector means
against quadrature, the table angle against scipy's ODE solution of dθ/dt = ω0 + A sin(hθ + φ),
the revolution period against the analytic 2π / sqrt(ω0² − A²), and the twin's records and find
(whole-revolution samples are ripple-immune to first order)."""

import contextlib
import io
import json
import math

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp
from scipy.optimize import brentq

from contract.emulator import EmulatorParams, ONE
from host.board import open_board
from host.cli import main
from sim.physics.table import TableParams, ripple_sector_rates
from sim.trajectory import TableTrajectory
from sim.twin import make_board, ripple_offsets

DEG = math.pi / 180
ARCSEC = DEG / 3600
CLOCK = 100_000_000
#: (amplitude deg/s, harmonic, phase deg, sectors, accel deg/s^2): the paper's acceleration, and
#: a stiff table (sector steps within a few ticks) with fine sectors.
CASES = [(5.0, 1, 0.0, 64, 5000.0), (5.0, 3, 30.0, 64, 5000.0), (5.0, 2, -50.0, 256, 5e5)]


def _table(amplitude, harmonic, phase, sectors, accel):
    tp = TableParams(ripple_amplitude=amplitude * DEG, ripple_harmonic=harmonic,
                     ripple_phase=phase * DEG, ripple_sectors=sectors, accel=accel * DEG)
    rev_per_tick = 1 / (2 * math.pi) / CLOCK
    em = EmulatorParams(omega_max=round(tp.rate * rev_per_tick * ONE),
                        alpha=round(tp.accel * rev_per_tick / CLOCK * ONE),
                        ripple=ripple_offsets(tp, clock_hz=CLOCK), theta0=0)
    table = TableTrajectory(em)
    table.set_drive(0, 1, 1)
    return tp, table


def _crossing(table, theta, t0=1):
    """First tick at which the table angle reaches ``theta`` (2^-64 rev), upwards."""
    c = table.first_crossing(t0, 1 << 40, theta, 1 << 100)
    assert c is not None and c.up
    return c.tick


def _means(tp):
    """Sector means of the ripple by quadrature (independent of ripple_sector_rates)."""
    n, a = tp.ripple_sectors, 2 * math.pi / tp.ripple_sectors
    f = lambda x: tp.ripple_amplitude * math.sin(tp.ripple_harmonic * x + tp.ripple_phase)
    return np.array([quad(f, s * a, (s + 1) * a, epsabs=1e-15)[0] / a for s in range(n)])


def _bounds(tp, means):
    """Model-vs-smooth-ripple time error bounds, s: within a sector (first order in A:
    ``A h Δθ² / (8 ω0²)``), from the sector means' second order over a revolution
    (``(A h)² π Δθ² / (12 ω0³)``), and from each sector step taking ``|Δm| / accel``
    (``Σ Δm² / (4 accel ω0)``)."""
    w0, a, h = tp.rate, tp.ripple_amplitude, tp.ripple_harmonic
    dth = 2 * math.pi / tp.ripple_sectors
    steps = np.diff(np.append(means, means[0]))
    return (a * h * dth**2 / (8 * w0**2), (a * h)**2 * math.pi * dth**2 / (12 * w0**3),
            float(np.sum(steps**2)) / (4 * tp.accel * w0))


@pytest.mark.parametrize("harmonic,phase", [(1, 0.0), (2, 30.0), (5, -100.0)])
def test_sector_means_against_quadrature(harmonic, phase):
    tp = TableParams(ripple_amplitude=0.3 * DEG, ripple_harmonic=harmonic,
                     ripple_phase=phase * DEG, ripple_sectors=32)
    assert ripple_sector_rates(tp) == pytest.approx(_means(tp), rel=1e-9, abs=1e-15)
    assert ripple_offsets(TableParams(), clock_hz=CLOCK) == ()


@pytest.mark.parametrize("case", CASES)
def test_angle_against_ode(case):
    """Over one revolution from the encoder's zero, the model's time at every sector boundary
    and its angle at 3000 instants against the ODE solution, within the representation's error
    bounds, which are far below the ripple's own effect on the timing."""
    tp, table = _table(*case)
    w0, a, h, phi = tp.rate, tp.ripple_amplitude, tp.ripple_harmonic, tp.ripple_phase
    c0 = _crossing(table, ONE)               # after the spin-up, back at the encoder's zero
    theta_rad = lambda t: 2 * math.pi * (table.theta(t) - ONE) / ONE
    sol = solve_ivp(lambda t, y: [w0 + a * math.sin(h * y[0] + phi)], (0.0, 2.1),
                    [theta_rad(c0)], method="DOP853", rtol=1e-13, atol=1e-13, dense_output=True)
    within, second, ramp = _bounds(tp, _means(tp))
    tol_edges = (second + ramp) * 1.25 * CLOCK + 2
    tol_any = (within + second + ramp) * 1.25 * CLOCK + 2
    n = tp.ripple_sectors
    edges = []
    for j in range(1, n + 1):
        t_ode = brentq(lambda t: sol.sol(t)[0] - 2 * math.pi * j / n, 0.0, 2.1, xtol=1e-12)
        edges.append(_crossing(table, ONE + j * (ONE // n), c0 + 1) - c0 - t_ode * CLOCK)
    ticks = np.linspace(1e-3, 2.0, 3000) * CLOCK
    model = np.array([theta_rad(c0 + int(k)) for k in ticks])
    err = (model - sol.sol(ticks / CLOCK)[0]) / w0 * CLOCK               # in ticks
    ripple = (sol.sol(ticks / CLOCK)[0] - sol.sol(0.0)[0]) / w0 * CLOCK - ticks
    assert np.max(np.abs(edges)) <= tol_edges, (np.min(edges), np.max(edges), tol_edges)
    assert np.max(np.abs(err)) <= tol_any, (err.min(), err.max(), tol_any)
    assert np.ptp(ripple) > 50 * tol_any              # the ripple itself is far larger


@pytest.mark.parametrize("case", CASES)
def test_revolution_period(case):
    """Cruise period against the analytic ∫dθ/(ω0 + A sin(hθ + φ)) = 2π/sqrt(ω0² − A²) (for any
    whole harmonic h) and against the sector model's own Σ Δθ/(ω0 + m_s)."""
    tp, table = _table(*case)
    w0, a = tp.rate, tp.ripple_amplitude
    marks = [_crossing(table, k * ONE) for k in range(1, 5)]
    periods = np.diff(marks)
    means = _means(tp)
    piecewise = float(np.sum(2 * math.pi / tp.ripple_sectors / (w0 + means))) * CLOCK
    analytic = 2 * math.pi / math.sqrt(w0**2 - a**2) * CLOCK
    _, second, ramp = _bounds(tp, means)
    assert np.all(np.abs(periods - piecewise) <= 1e-7 * piecewise)            # <= 20 ticks
    assert np.all(np.abs(periods - analytic) <= 1.25 * second * CLOCK + 20)
    assert analytic - 2 * math.pi / w0 * CLOCK > 50 * (1.25 * second * CLOCK + 20)


def _board_records(n, **overrides):
    dev = make_board("paper", seed=4, overrides={"platform.encoder_cpr_log2": "19",
                                                  "platform.gear_ratio": "180", **overrides})
    board = open_board(device=dev)
    board.configure(bias_turns=8, bias_cpr=16384, mark_pos=0)
    board.stream(True)
    board.bias_start()
    return dev, board.collect(n)[:n]


def test_twin_records_under_ripple():
    """The board model's samples under a 5 °/s, 3rd-harmonic ripple: whole revolutions last
    2π/sqrt(ω0² − A²) (and not 2 s); their RLG counts, minus the table's 2.16 M, are those of
    the same twin without ripple within the count quantization."""
    rip = {"table.ripple_amplitude": 5.0, "table.ripple_harmonic": 3, "table.ripple_phase": 30.0}
    dev, recs = _board_records(40, **rip)
    _, plain = _board_records(40, **{"table.ripple_amplitude": 0.0})
    tp = dev.model.twin.preset.table
    for r in (recs, plain):
        assert set(np.unique(r["bias_delta"][1:])) == {0, 16384, -16384}
    delta = recs["bias_delta"][1:]
    full = np.nonzero(delta != 0)[0]
    d = np.diff(recs["t_mark"].astype(np.int64))
    analytic = 2 * math.pi / math.sqrt(tp.rate**2 - tp.ripple_amplitude**2) * CLOCK
    _, second, _ = _bounds(tp, _means(tp))
    # Right after a reversal the table may still be reaching the speed of the sector beyond
    # the mark (the sectors' speeds either side of it differ by up to 2A): that revolution
    # lasts longer by at most (2A)^2 / (2 accel w0).
    after = np.nonzero((delta != 0) & (np.roll(delta, 1) == 0))[0]
    steady = np.setdiff1d(full, after)
    assert len(after) >= 3 and len(steady) > 25
    assert np.all(np.abs(d[steady] - analytic) <= 1.25 * second * CLOCK + 20), d - analytic
    transient = (2 * tp.ripple_amplitude)**2 / (2 * tp.accel * tp.rate) * CLOCK
    assert np.all(np.abs(d[after] - analytic) <= 1.25 * second * CLOCK + 20 + transient)
    assert np.all(plain["bias_delta"] == recs["bias_delta"])
    share = np.sign(recs["bias_delta"][1:][full]) * 2_160_000
    inputs = [np.diff(r["rlg_mark"].astype(np.int64))[full] - share for r in (recs, plain)]
    assert np.all(np.abs(inputs[0] - inputs[1]) <= 2)


def _find(*settings):
    buf = io.StringIO()
    # the calibrated ARW (--arw): the 1σ is then the model's, the same for both twins
    # and fixed positions and dwells (--east, -N): the coarse find neglects the bias, which the
    # ripple changes, so it would steer the two twins to positions a few arc-minutes apart
    # and at the paper's 8-turn bias cycle: at the find's default 1-turn cycle this ripple
    # moves the azimuth by about 0.4σ (it enters through the reversals, 8 times as many)
    argv = ["find", "--sim", "--seed", "11", "--json", "--arw", "1.5e-4", "-N", "36",
            "--east", "42.75", "--turns", "8"]
    for s in settings:
        argv += ["--set", s]
    with contextlib.redirect_stdout(buf):
        assert main(argv) == 0
    doc = json.loads(buf.getvalue())
    err = (doc["azimuth_rad"] - doc["true_azimuth_rad"] + math.pi) % (2 * math.pi) - math.pi
    return err, doc["azimuth_sigma_rad"]


def test_find_is_ripple_immune():
    """A whole find under a 2 °/s ripple (1.1 % of the rate, 40 times the paper preset's) against
    the same twin without it: the azimuth moves by a small part of its 1σ, and stays within 4σ of
    the truth. (Lock-in off: the reversals' lock-in error depends on the fringe phase at each
    reversal, which any change of the timing reshuffles like a new noise realization.)"""
    err0, sigma0 = _find("table.ripple_amplitude=0", "rlg.lock_in=0")
    err1, sigma1 = _find("table.ripple_amplitude=2", "table.ripple_harmonic=3",
                         "table.ripple_phase=40", "rlg.lock_in=0")
    # the 1σ: the calibrated random walk plus the reversal step measured on each find's data
    assert sigma1 == pytest.approx(sigma0, rel=0.02)
    assert abs(err1 - err0) < 0.3 * sigma0, (err0 / ARCSEC, err1 / ARCSEC, sigma0 / ARCSEC)
    assert abs(err1) < 4 * sigma1


def test_physics_sees_the_rippled_table_angle():
    """The board model's physics steps under ripple: each step's table angle, as the RLG model
    integrates it ((rate0 + rate1) / 2 * dt), equals the trajectory's exact angle over the step
    (the lock-in model's fringe phase follows the table), although the end rates alone would
    miss it by many counts."""
    dev = make_board("paper", seed=2, overrides={"table.ripple_amplitude": 1.0,
                                                  "table.ripple_harmonic": 2})
    model = dev.model
    gyro, calls = model.twin.gyro, []
    real = gyro.extra_angle

    def spy(dt, rate0, rate1, input_rate):
        calls.append((np.array(dt), np.array(rate0), np.array(rate1)))
        return real(dt, rate0, rate1, input_rate)

    gyro.extra_angle = spy
    board = open_board(device=dev)
    board.configure(bias_turns=2, bias_cpr=16384, mark_pos=0)
    board.stream(True)
    board.bias_start()
    board.collect(12)
    dt, r0, r1 = (np.concatenate(x) for x in zip(*calls))
    ticks = np.concatenate([[0], np.cumsum(np.rint(dt * CLOCK).astype(np.int64))])
    table, q = model.table, model.twin.q_rad
    exact = np.array([table.theta(int(b)) - table.theta(int(a))
                      for a, b in zip(ticks[:-1], ticks[1:])], dtype=np.float64) * 2 * math.pi / 2.0**64
    plain = np.array([(table.omega(int(a)) + table.omega(int(b) - 1)) * (b - a) / 2
                      for a, b in zip(ticks[:-1], ticks[1:])], dtype=np.float64) * 2 * math.pi / 2.0**64
    assert np.max(np.abs(0.5 * (r0 + r1) * dt - exact)) < 1e-3 * q
    assert np.max(np.abs(plain - exact)) > 10 * q
    assert np.sum(np.sign(r0) != np.sign(r1)) >= 2          # reversals among the steps
