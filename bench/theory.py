"""Eq. 8's predictions for the bench: sigma of the azimuth against find time for the ordinary
and moving averages and the quantization-free limit, from the preset's gyro (SI in, rad out).

A find of time ``T_find`` has two dwells of ``t = (T_find - move_time)/2`` (eq. 8's ``T`` is the
integration time ``2t``: the paper's T = 200 s includes the 8-s move), each of
``n = t/sample_time`` revolutions. Q is :func:`host.estimators.quantization_term` (ordinary:
sqrt(2); moving, M = :func:`host.estimators.default_m`) times the rounding's sd ``q/sqrt(12)``;
Rw is the preset's ARW; B (a bias residual that does not cancel between the positions) is 0
unless given. The limit is eq. 8 with Q = 0.
"""

import math

from host.estimators import quantization_term, default_m, QUANTIZATION_VAR
from host.solvers import sigma_azimuth_eq8

__all__ = ["KINDS", "dwell_of_find", "eq8_sigma", "eq8_find_time_for"]

#: The curves drawn: ordinary average, moving average, quantization-free limit.
KINDS = ("ordinary", "moving", "limit")


def dwell_of_find(find_time, *, move_time=8.0):
    """Dwell time per position, s, of a find of ``find_time`` s."""
    t = (find_time - move_time) / 2
    if t <= 0:
        raise ValueError(f"a find of {find_time} s leaves no dwell after a {move_time}-s move")
    return t


def eq8_sigma(find_time, *, kind, arw, q, latitude, move_time=8.0, sample_time=2.0, bias=0.0):
    """Eq. 8's azimuth sigma, rad, of a find of ``find_time`` s for ``kind`` in :data:`KINDS`
    (``arw`` rad/sqrt(s), ``q`` rad per count, ``latitude`` rad, ``bias`` rad/s)."""
    t = dwell_of_find(find_time, move_time=move_time)
    if kind == "limit":
        quant = 0.0
    else:
        n = max(1, round(t / sample_time))
        m = None if kind == "ordinary" else default_m(n)
        if kind not in ("ordinary", "moving"):
            raise ValueError(f"kind must be one of {KINDS}, not {kind!r}")
        quant = quantization_term(n, m) * math.sqrt(QUANTIZATION_VAR) * q
    return sigma_azimuth_eq8(bias=bias, random_walk=arw, quantization=quant, total_time=2 * t,
                             latitude=latitude)


def eq8_find_time_for(target, *, kind, arw, q, latitude, move_time=8.0, sample_time=2.0,
                      bias=0.0, t_max=1e5):
    """The shortest find time, s, whose eq. 8 sigma is ``target`` (rad), by bisection (the sigma
    falls with time; for the averages, through whole revolutions, so the answer is to about one
    revolution)."""
    def f(tf):
        return eq8_sigma(tf, kind=kind, arw=arw, q=q, latitude=latitude, move_time=move_time,
                         sample_time=sample_time, bias=bias) - target
    lo, hi = move_time + 2 * sample_time, t_max
    if f(lo) <= 0:
        return lo
    if f(hi) > 0:
        raise ValueError("the target is not reached within t_max")
    for _ in range(100):
        mid = (lo + hi) / 2
        if f(mid) > 0:
            lo = mid
        else:
            hi = mid
    return hi
