"""The twin's lock-in at the bias-table reversals against scipy's ODE solver, at the paper preset.

Reference: the Adler equation ``dpsi/dt = g (d - L sin psi)``, ``d = (1 + k + a sgn u) u + b``
(``u`` table + input rate, rad/s; ``g = 2 pi / fringe``), integrated by ``solve_ivp`` (DOP853,
rtol 1e-10) through the ramp, and at constant rate by whole beat periods ``2 pi / (g w)``,
``w = sqrt(d^2 - L^2)``, plus ``solve_ivp`` over the remainder. The lock-in error of a step is the
RLG angle minus the integral of ``d``. First-order (Fresnel) estimate for a linear sweep at
``alpha`` through zero: ``-L sqrt(pi / (g alpha)) (sin psi0 +- cos psi0)`` with ``psi0`` the free
phase at the turning point, RMS over ``psi0`` ``L sqrt(pi / (g alpha))`` (0.047" at the preset).
A dwell's six reversals against that first-order map (exact drive integrals between turning
points, the cruise's beat deficit): how they add or cancel with the Earth rate.
"""

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sim.physics.rlg import RlgModel
from sim.preset import load_preset

DEG = math.pi / 180.0
ARCSEC = DEG / 3600.0
#: The paper preset's RLG without random noise (bias, scale factor and asymmetry kept).
PARAMS = dataclasses.replace(load_preset("paper").rlg, arw=0.0, bias_instability=0.0, rrw=0.0)
TABLE = load_preset("paper").table
G = 2.0 * math.pi / PARAMS.fringe
FRINGE = PARAMS.fringe
#: Earth rate about the sensitive axis 30' off east at 28.2 deg latitude, rad/s.
OFF_EAST = 7.2921159e-5 * math.cos(28.2 * DEG) * math.sin(0.5 * DEG)


def drive(u):
    p = PARAMS
    return (1.0 + p.scale_factor_error) * u + p.scale_factor_asymmetry * np.abs(u) + p.bias


def reference_advance(phase, u0, u1, span):
    """Fringe-phase advance (rad) over ``span`` s with u linear from u0 to u1 (rad/s)."""
    lock = PARAMS.lock_in
    if u0 == u1:
        d = float(drive(u0))
        w = math.sqrt(d * d - lock * lock)
        period = 2.0 * math.pi / (G * w)
        beats = math.floor(span / period)
        whole, span = math.copysign(2.0 * math.pi * beats, d), span - beats * period
    else:
        whole = 0.0
    if span <= 0:
        return whole
    sol = solve_ivp(lambda t, y: G * (drive(u0 + (u1 - u0) * t / span) - lock * np.sin(y)),
                    (0.0, span), [phase], method="DOP853", rtol=1e-10, atol=1e-10)
    return whole + float(sol.y[0, -1]) - phase


def drive_integral(u0, u1, span):
    """Integral of d over the step (u linear, possibly through zero), rad."""
    p = PARAMS
    mean = 0.5 * (u0 + u1) * span
    if u0 * u1 >= 0:
        absolute = abs(mean)
    else:
        absolute = (u0 * u0 + u1 * u1) / (2.0 * abs(u1 - u0)) * span
    return (1.0 + p.scale_factor_error) * mean + p.scale_factor_asymmetry * absolute \
        + p.bias * span


def twin_step(model, u0, u1, span, input_rate):
    """The twin's lock-in error (rad) of one step, table rate u - input linear."""
    extra = model.extra_angle(np.array([span]), np.array([u0 - input_rate]),
                              np.array([u1 - input_rate]), np.array([input_rate]))[0]
    return extra + 0.5 * (u0 + u1 - 2 * input_rate) * span - drive_integral(u0, u1, span)


def reference_step(phase, u0, u1, span):
    return reference_advance(phase, u0, u1, span) / G - drive_integral(u0, u1, span)


def fresnel_rms():
    return PARAMS.lock_in * math.sqrt(math.pi / (G * TABLE.accel))


# -- one reversal ------------------------------------------------------------------------------

@pytest.mark.parametrize("phase", [-2.2, 0.9])
def test_full_reversal_as_the_board_steps_it(phase):
    # +180 -> -180 deg/s at 5000 deg/s^2, cut at an arbitrary 0.1-s grid point as the board does.
    w, alpha = TABLE.rate, TABLE.accel
    ramp = 2 * w / alpha
    cut = 0.0232
    u_cut = w - alpha * cut
    model = RlgModel(PARAMS, rng=np.random.default_rng(0), phase=phase)
    twin = twin_step(model, w, u_cut, cut, 0.0) + twin_step(model, u_cut, -w, ramp - cut, 0.0)
    ref = reference_step(phase, w, -w, ramp)
    assert abs(ref) > 0.1 * fresnel_rms()                  # the lock-in error is there
    assert twin == pytest.approx(ref, abs=2e-4 * FRINGE)


def _window_errors(phases, *, half_width=20.0 * DEG, input_rate=0.0):
    w, alpha = half_width, TABLE.accel
    span = 2 * w / alpha
    twin, ref = [], []
    for phase in phases:
        model = RlgModel(PARAMS, rng=np.random.default_rng(0), phase=phase)
        twin.append(twin_step(model, w + input_rate, -w + input_rate, span, input_rate))
        ref.append(reference_step(phase, w + input_rate, -w + input_rate, span))
    return np.array(twin), np.array(ref)


def test_reversal_errors_over_entry_phases_match_the_reference_and_fresnel():
    phases = np.linspace(-math.pi, math.pi, 24, endpoint=False) + 0.05
    twin, ref = _window_errors(phases)
    assert np.max(np.abs(twin - ref)) < 2e-4 * FRINGE
    rms = math.sqrt(np.mean(ref**2))
    # The first-order estimate holds within its second-order terms (phase error ~0.17 rad).
    assert rms == pytest.approx(fresnel_rms(), rel=0.15)
    assert rms == pytest.approx(0.047 * ARCSEC, rel=0.15)
    assert abs(np.mean(ref)) < 0.1 * rms                    # random in sign over the phase
    assert math.sqrt(np.mean(twin**2)) == pytest.approx(rms, rel=0.01)


def test_reversal_errors_do_not_depend_on_the_earth_rate_at_fixed_phase():
    # 30' off east shifts the turning point by ~0.1 us: the error per reversal is the same
    # function of the entry phase; what the offset changes is the phase between reversals.
    phases = np.array([-2.0, 0.3, 2.5])
    _, at_east = _window_errors(phases)
    twin, off = _window_errors(phases, input_rate=OFF_EAST)
    assert off == pytest.approx(at_east, abs=2e-3 * FRINGE)
    assert twin == pytest.approx(off, abs=2e-4 * FRINGE)


# -- bias cycles as the board gives them --------------------------------------------------------

def cycle_steps(cycles, *, input_rate, window=20.0 * DEG, grid=0.1):
    """(u0, u1, span) of the twin's steps over ``cycles`` bias cycles (8 turns each way at the
    preset's rate and accel), the cruise on a ``grid``-s grid, every ramp cut at |u| = window."""
    w, alpha = TABLE.rate, TABLE.accel
    cruise = TABLE.turns * 2 * math.pi / w - w / alpha      # between ramps, s (ramps' angle +-)
    steps = []
    for sign in [1, -1] * cycles:
        n = int(cruise // grid)
        steps += [(sign * w, sign * w, grid)] * n + [(sign * w, sign * w, cruise - n * grid)]
        for a, b in ((w, window), (window, -window), (-window, -w)):
            steps.append((sign * a, sign * b, abs(b - a) / alpha))
    return [(a + input_rate, b + input_rate, span) for a, b, span in steps]


@pytest.mark.parametrize("input_rate", [0.0, OFF_EAST])
def test_cycles_in_the_twin_step_by_step_against_the_reference(input_rate):
    # Each window through zero and a sample of cruise steps, from the twin's own phase there:
    # phase continuity across steps and calls, step partition, the board's profile.
    model = RlgModel(PARAMS, rng=np.random.default_rng(0), phase=0.7)
    total_twin, windows = 0.0, []
    for i, (u0, u1, span) in enumerate(cycle_steps(2, input_rate=input_rate)):
        phase = model.phase
        err = twin_step(model, u0, u1, span, input_rate)
        total_twin += err
        through = u0 * u1 < 0
        if through or (u0 == u1 and i % 37 == 0):
            ref = reference_step(phase, u0, u1, span)
            assert err == pytest.approx(ref, abs=2e-4 * FRINGE), (i, u0, u1, span)
            if through:
                windows.append(ref)
    assert len(windows) == 4
    # Over the cycles: the reversal errors plus the cruise's -sgn(u) L^2/(2|u|) (alternating).
    assert abs(total_twin - sum(windows)) < 0.05 * FRINGE


# -- a dwell's reversals: coherence set by the phase advance per cycle --------------------------

def dwell_profile(input_rate, reversals=6):
    """Knots (t, u) of a dwell: from the start of a forward cruise, ``reversals`` reversals,
    8 turns between turning points, u = table + input rate (rad/s)."""
    w, alpha = TABLE.rate, TABLE.accel
    cruise = TABLE.turns * 2 * math.pi / w - w / alpha
    ramp = 2 * w / alpha
    t, u, sign = [0.0], [w], 1
    for _ in range(reversals):
        t += [t[-1] + cruise, t[-1] + cruise + ramp]
        u += [sign * w, -sign * w]
        sign = -sign
    t.append(t[-1] + cruise)
    u.append(sign * w)
    return np.array(t), np.array(u) + input_rate


def first_order_dwell(phase, t, u):
    """The dwell's summed reversal errors (rad) by the first-order map: at each turning point
    the Fresnel error, between them the exact drive integral less the cruise's beat deficit."""
    lock = PARAMS.lock_in
    amp = lock * math.sqrt(math.pi / (G * TABLE.accel))
    # knots with the zero crossings, and the drive's integral up to each
    ts, us, turns = [t[0]], [u[0]], []
    for (ta, tb), (ua, ub) in zip(zip(t[:-1], t[1:]), zip(u[:-1], u[1:])):
        if ua * ub < 0:
            ts.append(ta + (tb - ta) * ua / (ua - ub))
            us.append(0.0)
            turns.append(len(ts) - 1)
        ts.append(tb)
        us.append(ub)
    ts, ds = np.array(ts), drive(np.array(us))
    integral = np.concatenate(([0.0], np.cumsum(0.5 * (ds[1:] + ds[:-1]) * np.diff(ts))))
    deficit = np.zeros(len(ts))
    for i in range(1, len(ts)):
        if us[i] == us[i - 1]:
            d = ds[i]
            deficit[i] = (math.copysign(math.sqrt(d * d - lock * lock), d) - d) * (ts[i] - ts[i - 1])
    free = integral + np.cumsum(deficit)
    total, shift = 0.0, 0.0
    for i in turns:
        psi = phase + G * (free[i] + shift)
        down = us[i - 1] > 0
        err = -amp * (math.sin(psi) + (-1.0 if down else 1.0) * math.cos(psi))
        total += err
        shift += err
    return total


def twin_dwell(phase, t, u, input_rate):
    """The twin's summed reversal errors over the dwell (rad), cruise deficits taken out."""
    model = RlgModel(PARAMS, rng=np.random.default_rng(0), phase=phase)
    lock, total = PARAMS.lock_in, 0.0
    for (ta, tb), (ua, ub) in zip(zip(t[:-1], t[1:]), zip(u[:-1], u[1:])):
        err = twin_step(model, ua, ub, tb - ta, input_rate)
        if ua == ub:
            d = float(drive(ua))
            err -= (math.copysign(math.sqrt(d * d - lock * lock), d) - d) * (tb - ta)
        total += err
    return total


def test_dwell_errors_add_or_cancel_with_the_earth_rate_as_the_first_order_map_says():
    # Two Earth rates about the axis, 0.2 fringe per bias cycle apart: the dwell's six reversal
    # errors nearly cancel at one and add coherently at the other (docs/twin.md, section 4).
    # Independent reversals would give sqrt(6) times one reversal's RMS at both.
    cycle = 2 * (TABLE.turns * 2 * math.pi / TABLE.rate + TABLE.rate / TABLE.accel)
    phases = np.linspace(-math.pi, math.pi, 16, endpoint=False)
    rms = {}
    for label, fringes in (("cancel", 0.3), ("add", 0.5)):
        input_rate = fringes * FRINGE / cycle
        t, u = dwell_profile(input_rate)
        twin = np.array([twin_dwell(p, t, u, input_rate) for p in phases])
        ref = np.array([first_order_dwell(p, t, u) for p in phases])
        assert twin == pytest.approx(ref, abs=0.25 * fresnel_rms())
        rms[label] = math.sqrt(np.mean(twin**2))
        assert rms[label] == pytest.approx(math.sqrt(np.mean(ref**2)), rel=0.15)
    assert rms["cancel"] < 0.7 * fresnel_rms()
    assert rms["add"] > 1.2 * math.sqrt(6) * fresnel_rms()
