"""Statistics of the bench: RMS scatter with its confidence interval, the straight-line fit of
the linearity sweep, and the fit of sigma against time used to find the time for a target sigma.
Pure functions of numpy arrays; units are the caller's."""

import math

import numpy as np

__all__ = ["rms", "chi2_quantile", "rms_interval", "line_fit", "fit_sigma_curve",
           "sigma_curve", "time_for_sigma"]


def rms(x):
    """Root mean square of ``x`` (the scatter about the truth, not about the mean)."""
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0:
        raise ValueError("rms of no values")
    return float(np.sqrt(np.mean(x * x)))


def chi2_quantile(p, dof):
    """Quantile ``p`` of the chi-square distribution with ``dof`` degrees of freedom
    (Wilson-Hilferty: a normal approximation of the cube root, within 1 % from ``dof`` = 5)."""
    if not 0 < p < 1 or dof <= 0:
        raise ValueError("need 0 < p < 1 and dof > 0")
    z = _normal_quantile(p)
    c = 2.0 / (9.0 * dof)
    return dof * (1.0 - c + z * math.sqrt(c)) ** 3


def _normal_quantile(p):
    """Standard normal quantile by bisection on erf (no scipy)."""
    lo, hi = -10.0, 10.0
    for _ in range(200):
        mid = (lo + hi) / 2
        if 0.5 * (1 + math.erf(mid / math.sqrt(2))) < p:
            lo = mid
        else:
            hi = mid
    return (lo + hi) / 2


def rms_interval(x, *, level=0.6827):
    """``(rms, low, high)``: the RMS of ``n`` errors of zero mean and the two-sided ``level``
    interval of the true sigma, from ``n * rms^2 / sigma^2`` ~ chi-square(n)."""
    x = np.asarray(x, dtype=np.float64)
    n = x.size
    r = rms(x)
    tail = (1 - level) / 2
    low = r * math.sqrt(n / chi2_quantile(1 - tail, n))
    high = r * math.sqrt(n / chi2_quantile(tail, n))
    return r, low, high


def line_fit(x, y):
    """Least-squares line ``y = slope*x + intercept``: ``{"slope", "intercept", "sigma_slope",
    "sigma_intercept", "residual_rms", "n"}`` (sigmas from the residual scatter, n - 2 dof)."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    n = x.size
    if n < 2 or y.size != n:
        raise ValueError("need at least two (x, y) pairs of equal length")
    xm, ym = x.mean(), y.mean()
    sxx = float(np.sum((x - xm) ** 2))
    if sxx == 0:
        raise ValueError("all x are equal")
    slope = float(np.sum((x - xm) * (y - ym)) / sxx)
    intercept = float(ym - slope * xm)
    resid = y - (slope * x + intercept)
    s2 = float(resid @ resid) / (n - 2) if n > 2 else 0.0
    return {"slope": slope, "intercept": intercept, "sigma_slope": math.sqrt(s2 / sxx),
            "sigma_intercept": math.sqrt(s2 * (1.0 / n + xm * xm / sxx)),
            "residual_rms": math.sqrt(float(resid @ resid) / n), "n": int(n)}


def fit_sigma_curve(t, sigma):
    """Fit ``sigma(t)^2 = a/t + b/t^2`` (random walk and quantization, eq. 7) to measured points
    by least squares on sigma^2 with weights 1/sigma^4 (equal relative errors), a, b >= 0.
    Returns ``(a, b)``."""
    t = np.asarray(t, dtype=np.float64)
    s2 = np.asarray(sigma, dtype=np.float64) ** 2
    if t.size < 1 or t.size != s2.size or np.any(t <= 0):
        raise ValueError("need points with t > 0")
    w = 1.0 / s2
    x = np.column_stack([1.0 / t, 1.0 / t ** 2]) * w[:, None]
    if t.size >= 2:
        (a, b), *_ = np.linalg.lstsq(x, s2 * w, rcond=None)
        if a >= 0 and b >= 0:
            return float(a), float(b)
    fits = []
    for col in (0, 1):
        c = float(x[:, col] @ (s2 * w) / (x[:, col] @ x[:, col]))
        c = max(c, 0.0)
        r = x[:, col] * c - s2 * w
        fits.append((float(r @ r), col, c))
    _, col, c = min(fits)
    return (c, 0.0) if col == 0 else (0.0, c)


def sigma_curve(t, a, b):
    """``sqrt(a/t + b/t^2)``."""
    t = np.asarray(t, dtype=np.float64)
    return np.sqrt(a / t + b / t ** 2)


def time_for_sigma(target, a, b):
    """The ``t`` where ``sqrt(a/t + b/t^2)`` equals ``target`` (the positive root in 1/t)."""
    if target <= 0 or (a <= 0 and b <= 0):
        raise ValueError("need target > 0 and a or b > 0")
    s2 = target * target
    if b == 0:
        return a / s2
    u = (-a + math.sqrt(a * a + 4 * b * s2)) / (2 * b)
    return 1.0 / u
