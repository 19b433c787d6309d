"""Azimuth from the rates measured at two or more platform positions, and its sigma (eqs. 3-8).

Conventions: azimuths and headings are clockwise from true north, in [0, 2*pi). The platform
angle ``p`` (rad, from the platform encoder, counts increasing clockwise seen from above; see
:func:`host.samples.platform_angle`) turns the sensitive axis with it, so at platform angle ``p``
the axis points at heading ``h = az0 + p``, ``az0`` being the azimuth of the platform's zero
(the instrument's reference direction). A gyro rate at heading ``h`` is
``w = B + Omega_h*cos(h)``, ``Omega_h = scale * Omega_e * cos(latitude)``, ``B`` the gyro bias.

Two positions (:func:`two_position`), exact for any platform angles ``p1``, ``p2``: with
``D = p2 - p1`` and the mid heading ``h_m = az0 + (p1 + p2)/2``,
``w1 - w2 = 2*Omega_h*sin(D/2)*sin(h_m)``, so ``h_m = asin(x)`` or ``pi - asin(x)`` with
``x = (w1 - w2) / (2*Omega_h*sin(D/2))``; for ``D = pi`` this is eq. 3, ``h1 = acos(x)``.
Assuming ``D = pi`` when it is ``pi + e`` costs ``e/2`` of azimuth. The branch is the one that
puts position 1's axis in the eastern half (``sin h1 >= 0``, the paper's arccos), or the one
nearest ``az0_hint`` (e.g. the coarse find). Its sigma generalises eqs. 4-6:
``sigma = sqrt(s1^2 + s2^2) / |2*Omega_h*sin(D/2)*cos(h_m)|``.

N positions (:func:`n_position`, the coarse find): ``w_i = B + X*cos(p_i) - Y*sin(p_i)`` with
``X = Omega_h*cos(az0)``, ``Y = Omega_h*sin(az0)``, linear least squares, ``az0 = atan2(Y, X)``.
"""

import math
from dataclasses import dataclass

import numpy as np

from .estimators import quantization_term
from .units import OMEGA_E, DEG, wrap_2pi, wrap_pi

__all__ = ["LatitudeError", "MAX_LATITUDE", "horizontal_earth_rate", "TwoPositionSolution",
           "two_position", "two_position_from_estimates", "joint_solve", "joint_sigma", "NPositionSolution", "n_position", "sigma_gyro", "sigma_azimuth_eq6",
           "sigma_azimuth_eq8", "eq8_terms"]

#: Largest |latitude| the method is used at, rad: beyond it the horizontal Earth rate is too small.
MAX_LATITUDE = 85.0 * DEG


class LatitudeError(ValueError):
    """The latitude is out of range for gyrocompassing."""


def horizontal_earth_rate(latitude, *, scale=1.0):
    """``scale * Omega_e * cos(latitude)``, rad/s; LatitudeError beyond +/-85 degrees."""
    latitude = float(latitude)
    if not math.isfinite(latitude) or abs(latitude) > MAX_LATITUDE:
        raise LatitudeError(
            f"latitude {latitude / DEG:.3f}° is outside ±85°: the horizontal Earth rate "
            f"Omega_e*cos(latitude) is too small to find north (give the latitude in rad)")
    return scale * OMEGA_E * math.cos(latitude)


@dataclass(frozen=True)
class TwoPositionSolution:
    azimuth: float                  #: azimuth of the platform zero, rad in [0, 2*pi)
    headings: tuple                 #: headings of the sensitive axis at positions 1 and 2, rad
    sigma_azimuth: float | None     #: 1-sigma of all three, rad (None without sigma_w)
    bias: float                     #: gyro bias B, rad/s
    omega_h: float                  #: horizontal Earth rate used, rad/s
    platform_angles: tuple          #: p1, p2, rad
    sine: float                     #: x = sin(h_m) before clipping
    clipped: bool                   #: |x| > 1 (noise or a wrong latitude): clipped to +/-1


def two_position(w1, w2, *, p1, p2, latitude, sigma_w1=None, sigma_w2=None, az0_hint=None,
                 scale=1.0):
    """Exact two-position solution (see the module doc).

    ``w1``, ``w2``: rates at the two positions, rad/s; ``p1``, ``p2``: the measured platform
    angles, rad; ``latitude`` rad; ``sigma_w1``, ``sigma_w2``: the rates' 1-sigma, rad/s (e.g.
    the estimators' ``sigma``); ``az0_hint``: approximate azimuth of the platform zero, rad, to
    pick the branch; ``scale``: the gyro's scale factor K of eq. 1.
    """
    omega_h = horizontal_earth_rate(latitude, scale=scale)
    delta = float(p2) - float(p1)
    half = math.sin(delta / 2)
    if abs(half) < math.sin(DEG):
        raise ValueError("the two platform angles are less than 2° apart")
    mid = float(p1) + delta / 2
    x = (float(w1) - float(w2)) / (2 * omega_h * half)
    xc = min(max(x, -1.0), 1.0)
    branches = (math.asin(xc), math.pi - math.asin(xc))
    if az0_hint is None:
        h_m = max(branches, key=lambda h: math.sin(h - delta / 2))
    else:
        h_m = min(branches, key=lambda h: abs(wrap_pi(h - mid - az0_hint)))
    az0 = wrap_2pi(h_m - mid)
    h1, h2 = wrap_2pi(h_m - delta / 2), wrap_2pi(h_m + delta / 2)
    bias = (float(w1) + float(w2)) / 2 - omega_h * (math.cos(h1) + math.cos(h2)) / 2
    sigma = None
    if sigma_w1 is not None and sigma_w2 is not None:
        gain = abs(2 * omega_h * half * math.cos(h_m))
        sigma = math.hypot(sigma_w1, sigma_w2) / gain if gain > 0 else math.inf
    return TwoPositionSolution(azimuth=az0, headings=(h1, h2), sigma_azimuth=sigma, bias=bias,
                               omega_h=omega_h, platform_angles=(float(p1), float(p2)), sine=x,
                               clipped=abs(x) > 1)


def two_position_from_estimates(est1, est2, *, p1, p2, latitude, az0_hint=None, scale=1.0):
    """:func:`two_position` from two :class:`host.estimators.RateEstimate` (made with ``q`` and
    ``clock_hz``): their rates, and their sigmas from the dwells' own scatter (or the noise
    model they were given)."""
    if est1.rate is None or est2.rate is None:
        raise ValueError("the estimates need q and clock_hz for rates in rad/s")
    return two_position(est1.rate, est2.rate, p1=p1, p2=p2, latitude=latitude,
                        sigma_w1=est1.sigma, sigma_w2=est2.sigma, az0_hint=az0_hint, scale=scale)


def joint_sigma(azimuth, p, sigma_w, *, latitude, scale=1.0):
    """The 1σ of the azimuth of :func:`joint_solve` at ``azimuth`` (rad) for rates of 1-sigma
    ``sigma_w`` (rad/s) at platform angles ``p`` (rad): from its Fisher matrix in (az0, B). Two
    positions 180° apart at east and west give eq. 6, ``hypot(s1, s2) / (2*Omega_h)``."""
    omega_h = horizontal_earth_rate(latitude, scale=scale)
    h = float(azimuth) + np.asarray(p, dtype=np.float64)
    wt = 1.0 / np.asarray(sigma_w, dtype=np.float64)
    jac = np.column_stack([-omega_h * np.sin(h), np.ones_like(h)]) * wt[:, None]
    return float(math.sqrt(np.linalg.inv(jac.T @ jac)[0, 0]))


def joint_solve(first, w, p, sigma_w, *, latitude, scale=1.0, iterations=8):
    """One weighted solve over every position of a find: the fine pair's
    :class:`TwoPositionSolution` ``first`` refined with the rates ``w`` (rad/s, 1-sigma
    ``sigma_w``) at platform angles ``p`` (rad) of all positions, the fine pair among them.

    Model: ``w_i = B + Omega_h*cos(az0 + p_i)`` with ``Omega_h`` known (the latitude), so only
    ``az0`` and one bias ``B`` are fitted (Gauss-Newton from ``first``): every position adds
    ``Omega_h^2 sin^2(h_i) / sigma_i^2`` to the azimuth's information, most near east and west,
    none at north or south. With the fine pair alone this is :func:`two_position` (two equations,
    two unknowns); the positions must share the bias, i.e. be taken with the same bias cycle.
    Returns a :class:`TwoPositionSolution` whose ``headings`` are those of the first two
    positions (the fine pair: give them first) and whose sigma is the weighted solve's."""
    w = np.asarray(w, dtype=np.float64)
    p = np.asarray(p, dtype=np.float64)
    sw = np.asarray(sigma_w, dtype=np.float64)
    if not (w.shape == p.shape == sw.shape) or len(w) < 2 or np.any(~(sw > 0)):
        raise ValueError("need a rate, a platform angle and a 1-sigma > 0 for every position")
    omega_h = horizontal_earth_rate(latitude, scale=scale)
    az, bias = float(first.azimuth), float(first.bias)
    wt = 1.0 / sw
    for _ in range(iterations):
        h = az + p
        resid = w - (bias + omega_h * np.cos(h))
        jac = np.column_stack([-omega_h * np.sin(h), np.ones_like(h)]) * wt[:, None]
        step, *_ = np.linalg.lstsq(jac, resid * wt, rcond=None)
        az, bias = az + float(step[0]), bias + float(step[1])
        if abs(step[0]) < 1e-12:
            break
    az0 = wrap_2pi(az)
    sigma = joint_sigma(az0, p, sw, latitude=latitude, scale=scale)
    return TwoPositionSolution(azimuth=az0, headings=(wrap_2pi(az0 + p[0]), wrap_2pi(az0 + p[1])),
                               sigma_azimuth=sigma, bias=bias,
                               omega_h=omega_h, platform_angles=(float(p[0]), float(p[1])),
                               sine=first.sine, clipped=first.clipped)


@dataclass(frozen=True)
class NPositionSolution:
    azimuth: float                      #: azimuth of the platform zero, rad in [0, 2*pi)
    headings: np.ndarray                #: heading of the sensitive axis at each position, rad
    sigma_azimuth: float | None         #: from sigma_w (None without it)
    sigma_azimuth_scatter: float | None #: from the residual scatter (None with 3 positions)
    bias: float                         #: B, rad/s
    omega_h: float                      #: fitted amplitude hypot(X, Y), rad/s
    omega_h_expected: float | None      #: Omega_e*cos(latitude) if the latitude was given
    residuals: np.ndarray               #: w_i - model, rad/s


def n_position(w, p, *, sigma_w=None, latitude=None):
    """Least squares over N >= 3 positions (see the module doc).

    ``w``: rates, rad/s; ``p``: platform angles, rad; ``sigma_w``: the rates' 1-sigma (scalar or
    per position), which weights the fit; ``latitude`` (rad) is checked and gives the expected
    amplitude. The azimuth's sigma comes from ``sigma_w`` and, with more than 3 positions, from
    the residual scatter.
    """
    w = np.asarray(w, dtype=np.float64)
    p = np.asarray(p, dtype=np.float64)
    if w.shape != p.shape or w.ndim != 1 or len(w) < 3:
        raise ValueError("need the rates and platform angles of at least 3 positions")
    expected = horizontal_earth_rate(latitude) if latitude is not None else None
    x = np.column_stack([np.ones_like(p), np.cos(p), -np.sin(p)])
    sw = None if sigma_w is None else np.broadcast_to(np.asarray(sigma_w, np.float64), w.shape)
    wt = np.ones_like(w) if sw is None else 1.0 / sw
    xw = x * wt[:, None]
    if np.linalg.matrix_rank(xw) < 3:
        raise ValueError("the platform angles do not determine the azimuth (too few distinct)")
    beta, *_ = np.linalg.lstsq(xw, w * wt, rcond=None)
    bias, cx, cy = (float(v) for v in beta)
    resid = w - x @ beta
    amp2 = cx * cx + cy * cy
    jac = np.array([0.0, -cy, cx]) / amp2               # d atan2(Y, X) / d(B, X, Y)
    cov_unit = np.linalg.inv(xw.T @ xw)
    sigma = float(math.sqrt(jac @ cov_unit @ jac)) if sw is not None else None
    scatter = None
    if len(w) > 3:
        s2 = float(np.sum((resid * wt) ** 2)) / (len(w) - 3)     # reduced chi^2 if weighted
        scatter = float(math.sqrt(s2 * (jac @ cov_unit @ jac)))
    az0 = wrap_2pi(math.atan2(cy, cx))
    return NPositionSolution(azimuth=az0, headings=wrap_2pi(az0 + p), sigma_azimuth=sigma,
                             sigma_azimuth_scatter=scatter, bias=bias,
                             omega_h=math.sqrt(amp2), omega_h_expected=expected, residuals=resid)


def sigma_gyro(*, bias, random_walk, quantization, t):
    """Eq. 7: ``sqrt(B^2 + Rw^2/t + Q^2/t^2)``, rad/s; B rad/s, Rw rad/sqrt(s), Q rad, t s."""
    return math.sqrt(bias ** 2 + random_walk ** 2 / t + quantization ** 2 / t ** 2)


def sigma_azimuth_eq6(sigma_g1, sigma_g2=None, *, latitude, scale=1.0):
    """Eq. 6: ``sqrt(s1^2 + s2^2) / (2*Omega_h)`` (s2 = s1 if not given), rad; near east."""
    sigma_g2 = sigma_g1 if sigma_g2 is None else sigma_g2
    return math.hypot(sigma_g1, sigma_g2) / (2 * horizontal_earth_rate(latitude, scale=scale))


def sigma_azimuth_eq8(*, bias, random_walk, quantization, total_time, latitude, scale=1.0):
    """Eq. 8: ``(sqrt(2)/2) * sqrt(B^2 + 2*Rw^2/T + 4*Q^2/T^2) / Omega_h``, rad: eq. 6 with eq. 7
    at each position's ``t = T/2`` (``total_time`` T, s; B, Rw, Q as in :func:`sigma_gyro`)."""
    t = total_time / 2
    sg = sigma_gyro(bias=bias, random_walk=random_walk, quantization=quantization, t=t)
    return sigma_azimuth_eq6(sg, latitude=latitude, scale=scale)


def eq8_terms(noise, *, q, clock_hz, n, m=None):
    """Eq. 7's Rw (rad/sqrt(s)) and Q (rad) from a :class:`host.estimators.NoiseModel`, for N
    samples of equal duration per position and the ordinary (``m=None``) or moving average:
    ``{"random_walk": ..., "quantization": ...}``. Q is :func:`host.estimators.quantization_term`
    times the mark error's sd; Rw is the ordinary average's (the moving average's effective time
    is a little shorter, so eq. 8 is first-order for it)."""
    return {"random_walk": noise.random_walk(q=q, clock_hz=clock_hz),
            "quantization": quantization_term(n, m) * noise.white_sd(q=q)}
