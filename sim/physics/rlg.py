"""Ring-laser-gyro error model: the RLG angle beyond the bias table's nominal share, per step.

The caller (board model, RTL bench) gives n consecutive steps: length ``dt[i]`` (s), table rate
linear from ``rate0[i]`` to ``rate1[i]`` (rad/s) and the true input rate ``input_rate[i]`` (rad/s,
constant in the step). With ``u(t) = table(t) + input`` the true total rate, the RLG is driven by

    d(t) = (1 + k + a sgn u) u + bias + noise_i / dt_i          (rad/s)

(scale-factor error ``k`` and asymmetry ``a``, so ``K+ = 1 + k + a``, ``K- = 1 + k - a``; noise
is angle random walk, bias instability and rate random walk, see :mod:`sim.physics.noise`,
constant within a step). Without lock-in the measured angle is the integral of ``d``. With
lock-in ``L`` the fringe phase ``psi = 2 pi angle / fringe`` (one fringe = 4 x4 counts) follows
the Adler equation ``dpsi/dt = g (d - L sin psi)``, ``g = 2 pi / fringe``:

- where ``|d|`` stays above a band ``W = band * max(L, sqrt(|dd/dt| / g))`` (or ``d`` is
  constant and above ``L``) the phase is advanced in closed form: the uniformly rotating phase
  ``theta`` of the constant-rate solution (``tan(theta/2) = (|d| tan(psi/2) - L) / w``,
  ``w = sqrt(d^2 - L^2)``) advances by ``g * integral(w dt)``, exact for constant ``d``,
  adiabatic for slowly varying ``d``; vectorised over the steps;
- where ``d`` is constant and ``|d| <= L`` (locked) the exact Riccati (Moebius) solution is used;
- elsewhere (reversals through zero) the Adler equation is integrated by RK4 with sub-steps of at
  most ``substep`` rad of phase.

The readout quadrature imbalance ``quad_skew`` is applied by the board (emulator), not here.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from .noise import AngleRandomWalk, FlickerRate, RateRandomWalk

__all__ = ["RlgParams", "RlgModel", "FRINGE_COUNTS"]

#: x4 counts per beat fringe (quadrature decoding of A/B).
FRINGE_COUNTS = 4

_ARCSEC = math.pi / 648000.0


def _f(default, unit):
    return field(default=default, metadata={"unit": unit})


@dataclass(frozen=True)
class RlgParams:
    """RLG error parameters, SI (the preset's units in ``metadata['unit']``)."""
    #: Angle of one x4 count, rad.
    pulse_equivalent: float = _f(0.6 * _ARCSEC, "arcsec")
    #: Scale-factor error k (measured/true - 1, mean of both directions), fraction.
    scale_factor_error: float = _f(0.0, "ppm")
    #: Scale-factor asymmetry a = (K+ - K-) / 2, fraction.
    scale_factor_asymmetry: float = _f(0.0, "ppm")
    #: Constant bias, rad/s.
    bias: float = _f(0.0, "deg/h")
    #: Angle random walk N, rad/sqrt(s).
    arw: float = _f(0.0, "deg/sqrt(h)")
    #: Bias instability B (flicker; Allan floor 0.664 B), rad/s.
    bias_instability: float = _f(0.0, "deg/h")
    #: Shortest correlation time of the flicker's Gauss-Markov terms, s.
    bi_tau_min: float = _f(1.0, "s")
    #: Longest correlation time of the flicker's Gauss-Markov terms, s.
    bi_tau_max: float = _f(1.0e5, "s")
    #: Gauss-Markov terms per decade of correlation time.
    bi_per_decade: float = _f(2.0, "1")
    #: Rate random walk K, rad/s/sqrt(s).
    rrw: float = _f(0.0, "deg/h/sqrt(h)")
    #: Lock-in rate L of the Adler equation, rad/s (0: no lock-in).
    lock_in: float = _f(0.0, "deg/s")
    #: Width of the finely integrated band, in units of max(L, sqrt(|dd/dt| / g)).
    adler_band: float = _f(8.0, "1")
    #: Largest RK4 sub-step of the fine integration, rad of fringe phase.
    adler_substep: float = _f(0.5, "rad")
    #: Readout quadrature imbalance: shift of every odd count boundary, counts (given to the board).
    quad_skew: float = _f(0.0, "count")

    def __post_init__(self):
        if not self.pulse_equivalent > 0:
            raise ValueError("pulse_equivalent must be positive")
        for name in ("arw", "bias_instability", "rrw", "lock_in"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0")
        if abs(self.scale_factor_error) >= 0.1 or abs(self.scale_factor_asymmetry) >= 0.1:
            raise ValueError("scale-factor error and asymmetry must be below 0.1 (1e5 ppm)")
        if not 0 < self.bi_tau_min <= self.bi_tau_max or not self.bi_per_decade > 0:
            raise ValueError("need 0 < bi_tau_min <= bi_tau_max and bi_per_decade > 0")
        if not self.adler_band >= 2:
            raise ValueError("adler_band must be >= 2")
        if not 0 < self.adler_substep <= 1:
            raise ValueError("adler_substep must be in (0, 1] rad")
        if not -0.5 < self.quad_skew < 0.5:
            raise ValueError("quad_skew must be within (-0.5, 0.5) count")

    @property
    def fringe(self):
        """Angle of one beat fringe, rad."""
        return FRINGE_COUNTS * self.pulse_equivalent


def _abs_integral(u0, u1, dt):
    """Integral of |u| over a step where u is linear from u0 to u1."""
    same = u0 * u1 >= 0
    span = np.where(same, 1.0, np.abs(u1 - u0))
    return np.where(same, np.abs(u0 + u1) * 0.5, (u0 * u0 + u1 * u1) / (2.0 * span)) * dt


def _deficit(d, lock):
    """w - d = -sgn(d) L^2 / (|d| + w): the mean lock-in loss at constant rate d."""
    a = np.abs(d)
    return -np.sign(d) * lock * lock / (a + np.sqrt((a - lock) * (a + lock)))


def _deficit_integral(d0, d1, dt, lock):
    """Integral of the deficit over steps where d is linear from d0 to d1 (|d| > L, one sign)."""
    out = _deficit(d0, lock)
    moving = np.flatnonzero(d1 != d0)
    if moving.size:
        a, b = d0[moving], d1[moving]
        small = np.abs(b - a) <= 1e-3 * np.minimum(np.abs(a), np.abs(b))
        simpson = (out[moving] + 4.0 * _deficit(0.5 * (a + b), lock) + _deficit(b, lock)) / 6.0

        def prim(d):
            m = np.abs(d)
            s = m + np.sqrt((m - lock) * (m + lock))
            return -0.5 * lock * lock * (m / s + np.log(s / lock))

        exact = (prim(b) - prim(a)) / np.where(small, 1.0, b - a)
        out[moving] = np.where(small, simpson, exact)
    return out * dt


def _geometric(d, lock):
    """asin(L / d): minus the drift of the uniform phase theta per change of d (first adiabatic order).

    At fixed psi the mean over theta of d(theta)/d(d) is L / (|d| w), whose integral is
    -asin(L / d) (up to a constant on each sign of d).
    """
    return np.arcsin(lock / np.asarray(d, dtype=float))


def _theta_of_psi(psi, d, lock):
    """Uniform phase theta in (-pi, pi] of fringe phase psi in (-pi, pi] at constant rate d."""
    s = np.sign(d)
    a = np.abs(d)
    w = np.sqrt((a - lock) * (a + lock))
    return s * 2.0 * np.arctan((a * np.tan(s * psi / 2.0) - lock) / w)


def _psi_of_theta(theta, d, lock):
    """Inverse of :func:`_theta_of_psi`."""
    s = np.sign(d)
    a = np.abs(d)
    w = np.sqrt((a - lock) * (a + lock))
    return s * 2.0 * np.arctan((w * np.tan(s * theta / 2.0) + lock) / a)


def _wrap(x):
    """Angle wrapped into [-pi, pi)."""
    return np.remainder(np.asarray(x) + math.pi, 2.0 * math.pi) - math.pi


class RlgModel:
    """Stateful RLG error model; see the module docstring. ``rng`` a numpy Generator."""

    def __init__(self, params, *, rng, phase=None):
        self.params = params
        self._rng = rng
        self._arw = AngleRandomWalk(params.arw, rng=rng)
        self._flicker = FlickerRate(params.bias_instability, tau_min=params.bi_tau_min,
                                    tau_max=params.bi_tau_max, per_decade=params.bi_per_decade,
                                    rng=rng)
        self._rrw = RateRandomWalk(params.rrw, rng=rng)
        self._g = 2.0 * math.pi / params.fringe
        #: Fringe phase (rad, in [-pi, pi)); only meaningful with lock-in.
        self.phase = float(rng.uniform(-math.pi, math.pi)) if phase is None else float(phase)
        #: Simulated time, s.
        self.time = 0.0

    def extra_angle(self, dt, rate0, rate1, input_rate):
        """RLG angle minus the nominal table rotation ``(rate0 + rate1) / 2 * dt`` per step, rad."""
        dt, rate0, rate1, input_rate = np.broadcast_arrays(
            *(np.asarray(x, dtype=float) for x in (dt, rate0, rate1, input_rate)))
        if dt.ndim != 1:
            raise ValueError("extra_angle takes 1-d arrays of one length")
        if dt.size and not np.all(dt > 0):
            raise ValueError("every step length dt must be positive")
        p = self.params
        k, a = p.scale_factor_error, p.scale_factor_asymmetry
        table = 0.5 * (rate0 + rate1) * dt
        u0, u1 = rate0 + input_rate, rate1 + input_rate
        true_int = table + input_rate * dt
        abs_int = _abs_integral(u0, u1, dt)
        errors = p.bias * dt + self._arw.angle(dt) + self._flicker.angle(dt) + self._rrw.angle(dt)
        extra = k * true_int + input_rate * dt + a * abs_int + errors
        if p.lock_in > 0 and dt.size:
            drive_int = (1.0 + k) * true_int + a * abs_int + errors
            extra = extra + self._lock_in(dt, u0, u1, drive_int, errors / dt)
        self.time += float(dt.sum())
        return extra

    # -- lock-in ------------------------------------------------------------------------------

    def _drive(self, u, c):
        p = self.params
        return (1.0 + p.scale_factor_error) * u + p.scale_factor_asymmetry * np.abs(u) + c

    def _band(self, slope):
        p = self.params
        return p.adler_band * np.maximum(p.lock_in, np.sqrt(np.abs(slope) / self._g))

    def _lock_in(self, dt, u0, u1, drive_int, c):
        """Lock-in correction (rad): Adler angle minus the integral of the drive, per step."""
        lock = self.params.lock_in
        d0, d1 = self._drive(u0, c), self._drive(u1, c)
        const = d0 == d1
        through = (u0 * u1 <= 0) & ~((u0 == 0) & (u1 == 0)) | (d0 * d1 <= 0)
        lowest = np.where(through & ~const, 0.0, np.minimum(np.abs(d0), np.abs(d1)))
        fast = (lowest > lock * (1.0 + 1e-9)) & (const | (lowest >= self._band((d1 - d0) / dt)))
        corr = np.empty(dt.size)
        start = 0
        for i in np.flatnonzero(~fast):
            if i > start:
                corr[start:i] = self._chunk(dt[start:i], d0[start:i], d1[start:i],
                                            drive_int[start:i])
            corr[i] = self._single(dt[i], u0[i], u1[i], c[i]) / self._g - drive_int[i]
            start = i + 1
        if start < dt.size:
            corr[start:] = self._chunk(dt[start:], d0[start:], d1[start:], drive_int[start:])
        return corr

    def _chunk(self, dt, d0, d1, drive_int):
        """Closed-form phase advance over consecutive steps with |d| well above lock-in."""
        lock, g = self.params.lock_in, self._g
        bound = np.concatenate((d0[:1], d1))
        deficit = _deficit_integral(d0, d1, dt, lock)
        theta0 = float(_theta_of_psi(self.phase, bound[0], lock))
        geometric = -np.diff(_geometric(bound, lock))
        step = np.remainder(g * drive_int, 2.0 * math.pi) + g * deficit + geometric
        theta = _wrap(theta0 + np.concatenate(([0.0], np.cumsum(step))))
        psi = _psi_of_theta(theta, bound, lock)
        periodic = _wrap(psi - theta)
        periodic[0] = float(_wrap(self.phase - theta0))
        self.phase = float(_wrap(psi[-1]))
        return deficit + (geometric + np.diff(periodic)) / g

    def _single(self, dt, u0, u1, c):
        """Phase advance (rad, unwrapped) over one step near or through lock-in."""
        d0, d1 = float(self._drive(u0, c)), float(self._drive(u1, c))
        lock = self.params.lock_in
        if d0 == d1:
            if abs(d0) > lock * (1.0 + 1e-9):
                return self._closed(dt, d0, d1)
            return self._locked(dt, d0)
        # Pieces between the kink of the asymmetric scale factor (u = 0) and the band edges.
        cuts = [0.0, dt]
        if u0 * u1 < 0:
            cuts.append(dt * u0 / (u0 - u1))
        width = float(self._band((d1 - d0) / dt))
        cuts.sort()
        total = 0.0
        for ta, tb in zip(cuts[:-1], cuts[1:]):
            if tb <= ta:
                continue
            da, db = self._drive_at(ta, dt, u0, u1, c), self._drive_at(tb, dt, u0, u1, c)
            total += self._piece(tb - ta, da, db, width)
        return total

    def _drive_at(self, t, dt, u0, u1, c):
        return float(self._drive(u0 + (u1 - u0) * t / dt, c))

    def _piece(self, span, da, db, width):
        """Phase advance over a piece where d is linear from da to db."""
        cuts = [0.0, span]
        if da != db:
            for level in (width, -width):
                t = span * (level - da) / (db - da)
                if 0.0 < t < span:
                    cuts.append(t)
        cuts.sort()
        total = 0.0
        for ta, tb in zip(cuts[:-1], cuts[1:]):
            if tb <= ta:
                continue
            ea = da + (db - da) * ta / span
            eb = da + (db - da) * tb / span
            if min(abs(ea), abs(eb)) >= width * (1.0 - 1e-12) and ea * eb > 0:
                total += self._closed(tb - ta, ea, eb)
            else:
                total += self._rk4(tb - ta, ea, eb)
        return total

    def _closed(self, span, da, db):
        """Closed-form phase advance over a segment with |d| above lock-in, d linear da -> db."""
        lock, g = self.params.lock_in, self._g
        theta0 = float(_theta_of_psi(self.phase, da, lock))
        integral = 0.5 * (da + db) * span + float(_deficit_integral(
            np.array([da]), np.array([db]), span, lock)[0])
        big = g * integral + float(_geometric(da, lock) - _geometric(db, lock))
        turns = math.floor(big / (2.0 * math.pi))
        theta1 = theta0 + (big - 2.0 * math.pi * turns)
        psi1 = float(_psi_of_theta(_wrap(theta1), db, lock))
        advance = 2.0 * math.pi * turns + (theta1 - float(_wrap(theta1))) + psi1 - self.phase
        self.phase = float(_wrap(psi1))
        return advance

    def _locked(self, span, d):
        """Exact phase advance at constant |d| <= L (Riccati equation as a Moebius map)."""
        lock, g = self.params.lock_in, self._g
        lam2 = 0.25 * g * g * (lock * lock - d * d)
        lam = math.sqrt(max(lam2, 0.0))
        ratio = math.tanh(lam * span) / lam if lam > 0 else span
        a11, a12 = 0.5j * g * d * ratio, 0.5 * g * lock * ratio
        z0 = complex(math.cos(self.phase), math.sin(self.phase))
        z1 = ((1.0 + a11) * z0 + a12) / (a12 * z0 + (1.0 - a11))
        step = math.atan2((z1 / z0).imag, (z1 / z0).real)
        rate = d - lock * math.sin(self.phase)
        if rate > 0 and step < -1e-9:
            step += 2.0 * math.pi
        elif rate < 0 and step > 1e-9:
            step -= 2.0 * math.pi
        self.phase = float(_wrap(self.phase + step))
        return step

    def _rk4(self, span, da, db):
        """Phase advance by RK4 over a segment, d linear from da to db."""
        g, lock = self._g, self.params.lock_in
        rate_max = g * (max(abs(da), abs(db)) + lock)
        n = max(1, math.ceil(span * rate_max / self.params.adler_substep))
        h = span / n
        ga, gs, gl = g * da, g * (db - da) / span, g * lock
        sin = math.sin
        psi = self.phase
        for i in range(n):
            t = i * h
            f0 = ga + gs * t
            fm = f0 + gs * 0.5 * h
            k1 = f0 - gl * sin(psi)
            k2 = fm - gl * sin(psi + 0.5 * h * k1)
            k3 = fm - gl * sin(psi + 0.5 * h * k2)
            k4 = f0 + gs * h - gl * sin(psi + h * k3)
            psi += h * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0
        advance = psi - self.phase
        self.phase = float(_wrap(psi))
        return advance
