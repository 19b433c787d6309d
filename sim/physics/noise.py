"""Gyro noise processes, integrated over arbitrary (variable-length) time steps.

Every process is stateful (a call continues where the previous one stopped) and vectorised: given
the lengths ``dt`` of n consecutive steps (s) it returns the integral of its rate over each step
(rad). Conventions are those of IEEE Std 952 (Allan deviation ``sigma(tau)`` of the rate):

- angle random walk ``N`` (rad/sqrt(s)): white rate, ``sigma = N / sqrt(tau)``;
- rate random walk ``K`` (rad/s/sqrt(s)): the rate is a Wiener process, ``sigma = K sqrt(tau/3)``;
- bias instability ``B`` (rad/s): flicker rate with two-sided PSD ``B**2 / (2 pi f)`` over a band,
  Allan floor ``sqrt(2 ln 2 / pi) B = 0.664 B``. It is a sum of Gauss-Markov (Ornstein-Uhlenbeck)
  terms with correlation times spread evenly in log over ``[tau_min, tau_max]``, each of variance
  ``B**2 ln(rho) / pi`` (``rho`` the ratio of neighbouring times); the sum is evaluated on its own
  grid of ``tau_min / 10`` and linearly interpolated, so its cost does not depend on the caller's
  steps. The floor holds within a few percent for ``10 tau_min < tau < tau_max / 10``.
"""

import math

import numpy as np

__all__ = ["linear_recurrence", "ou_allan_variance", "flicker_terms", "AngleRandomWalk",
           "RateRandomWalk", "FlickerRate", "FLICKER_FLOOR"]

#: Allan-deviation floor of flicker rate noise per unit of bias instability, sqrt(2 ln 2 / pi).
FLICKER_FLOOR = math.sqrt(2.0 * math.log(2.0) / math.pi)

# Grid nodes of the flicker sum are drawn in blocks of this many.
_NODE_BLOCK = 4096

# Largest decay (in e-folds) within one block of linear_recurrence; exp(500) is far from overflow.
_BLOCK_DECAY = 500.0


def linear_recurrence(a, e, x0):
    """``x[i+1] = a[i] * x[i] + e[i]`` for ``x[0] = x0``; returns ``x[1:]`` (vectorised).

    ``a`` (scalar or array, each in (0, 1]) and ``e`` arrays of length n. Computed by cumulative
    sums in blocks of bounded decay, so it is stable for any length.
    """
    e = np.asarray(e, dtype=float)
    n = e.size
    out = np.empty(n)
    if n == 0:
        return out
    decay = -np.log(np.broadcast_to(np.asarray(a, dtype=float), e.shape))
    c = np.cumsum(decay)
    start, x = 0, float(x0)
    while start < n:
        base = c[start - 1] if start else 0.0
        stop = max(int(np.searchsorted(c, base + _BLOCK_DECAY, side="right")), start + 1)
        cc = c[start:stop] - base
        grow = np.exp(cc)
        out[start:stop] = (x + np.cumsum(e[start:stop] * grow)) / grow
        x = out[stop - 1]
        start = stop
    return out


def ou_allan_variance(tau, variance, tc):
    """Allan variance ((rad/s)^2) of a Gauss-Markov rate of ``variance`` and correlation time ``tc``."""
    u = np.asarray(tau, dtype=float) / tc
    return variance / u**2 * (2.0 * u - 3.0 + 4.0 * np.exp(-u) - np.exp(-2.0 * u))


def flicker_terms(b, *, tau_min, tau_max, per_decade):
    """Correlation times (s) and variances ((rad/s)^2) of the Gauss-Markov sum for instability ``b``."""
    if not 0 < tau_min <= tau_max:
        raise ValueError("need 0 < tau_min <= tau_max")
    if per_decade <= 0:
        raise ValueError("per_decade must be positive")
    count = max(int(round(per_decade * math.log10(tau_max / tau_min))) + 1, 1)
    taus = np.geomspace(tau_min, tau_max, count)
    log_ratio = math.log(taus[1] / taus[0]) if count > 1 else math.log(10.0) / per_decade
    return taus, np.full(count, b * b * log_ratio / math.pi)


class AngleRandomWalk:
    """White rate noise of density ``arw`` (rad/sqrt(s)); angle increments per step (rad)."""

    def __init__(self, arw, *, rng):
        self.arw = float(arw)
        self._rng = rng

    def angle(self, dt):
        dt = np.asarray(dt, dtype=float)
        if self.arw == 0.0:
            return np.zeros(dt.shape)
        return self.arw * np.sqrt(dt) * self._rng.standard_normal(dt.shape)


class RateRandomWalk:
    """Rate random walk of density ``rrw`` (rad/s/sqrt(s)), exact over each step.

    The rate ``rate`` (rad/s) starts at 0; each step draws the rate change and the integral of the
    Wiener path over the step jointly (variances dt, dt^3/3, covariance dt^2/2).
    """

    def __init__(self, rrw, *, rng):
        self.rrw = float(rrw)
        self.rate = 0.0
        self._rng = rng

    def angle(self, dt):
        dt = np.asarray(dt, dtype=float)
        if self.rrw == 0.0:
            return np.zeros(dt.shape)
        z1 = self._rng.standard_normal(dt.shape)
        z2 = self._rng.standard_normal(dt.shape)
        step = np.sqrt(dt) * z1
        inner = dt**1.5 * (0.5 * z1 + z2 / (2.0 * math.sqrt(3.0)))
        rates = self.rate + self.rrw * np.concatenate(([0.0], np.cumsum(step)))
        self.rate = float(rates[-1])
        return rates[:-1] * dt + self.rrw * inner


class FlickerRate:
    """Bias instability: a sum of Gauss-Markov rates on a grid, linear between grid nodes.

    ``b`` (rad/s) the bias instability, band ``[tau_min, tau_max]`` (s), ``per_decade`` terms per
    decade. The terms start from their stationary distribution.
    """

    def __init__(self, b, *, tau_min, tau_max, per_decade, rng):
        self.b = float(b)
        self._rng = rng
        self.time = 0.0
        if self.b == 0.0:
            return
        self.taus, self.variances = flicker_terms(self.b, tau_min=tau_min, tau_max=tau_max,
                                                  per_decade=per_decade)
        self.grid = tau_min / 10.0
        self._decay = np.exp(-self.grid / self.taus)
        self._kick = np.sqrt(self.variances * (1.0 - self._decay**2))
        self._state = np.sqrt(self.variances) * rng.standard_normal(self.taus.size)
        # Buffer of grid nodes: node k at time (self._node0 + k) * grid, values and the cumulative
        # integral of the linear interpolant from node 0.
        self._node0 = 0
        self._values = np.array([self._state.sum()])
        self._cumulative = np.zeros(1)

    @property
    def rate(self):
        """Current flicker rate (rad/s)."""
        if self.b == 0.0:
            return 0.0
        return float(self._integral_and_rate(np.array([self.time]))[1][0])

    def _extend(self, n_new):
        kicks = self._kick[:, None] * self._rng.standard_normal((self.taus.size, n_new))
        nodes = np.empty((self.taus.size, n_new))
        for k in range(self.taus.size):
            nodes[k] = linear_recurrence(self._decay[k], kicks[k], self._state[k])
        self._state = nodes[:, -1].copy()
        values = nodes.sum(axis=0)
        prev = np.concatenate(([self._values[-1]], values[:-1]))
        cum = self._cumulative[-1] + np.cumsum(0.5 * (prev + values) * self.grid)
        self._values = np.concatenate((self._values, values))
        self._cumulative = np.concatenate((self._cumulative, cum))

    def _integral_and_rate(self, times):
        pos = times / self.grid - self._node0
        idx = np.clip(np.floor(pos).astype(np.int64), 0, self._values.size - 2)
        s = (pos - idx) * self.grid
        y0 = self._values[idx]
        slope = (self._values[idx + 1] - y0) / self.grid
        return self._cumulative[idx] + y0 * s + 0.5 * slope * s * s, y0 + slope * s

    def angle(self, dt):
        dt = np.asarray(dt, dtype=float)
        if self.b == 0.0 or dt.size == 0:
            self.time += float(dt.sum())
            return np.zeros(dt.shape)
        times = self.time + np.concatenate(([0.0], np.cumsum(dt)))
        last_node = int(math.floor(times[-1] / self.grid)) + 1
        missing = last_node - (self._node0 + self._values.size - 1)
        if missing > 0:
            # Whole blocks of nodes, so that the draws do not depend on how time is split.
            self._extend(-(-missing // _NODE_BLOCK) * _NODE_BLOCK)
        integral, _ = self._integral_and_rate(times)
        self.time = float(times[-1])
        # Drop nodes before the current time (keep the one at or before it).
        keep = max(int(math.floor(self.time / self.grid)) - self._node0, 0)
        keep = min(keep, self._values.size - 2)
        if keep > 0:
            self._node0 += keep
            self._values = self._values[keep:]
            self._cumulative = self._cumulative[keep:] - self._cumulative[keep]
        return np.diff(integral)
