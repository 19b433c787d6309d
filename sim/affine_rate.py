"""Piecewise "affine-rate" integer sequences and their boundary-crossing searches, the
arithmetic under :class:`sim.trajectory.TableTrajectory` and
:class:`sim.trajectory.RlgTrajectory`.

On a segment starting at tick ``ta``, ``x[ta + n] = x0 + n*v0 + a*n*(n-1)/2``. The crossing
searches (:meth:`AffineRate.first_crossing`, :meth:`AffineRate.last_crossing`) find, segment by
segment and within each segment on the monotone spans, the first / last tick at which the value
passes a boundary of an arithmetic set ``base + j*period``: O(log) per segment visited, and
correct across reversals (where the value is not monotonic, each monotone span is searched on its
own).
"""

import abc

__all__ = ["affine_value", "first_boundary", "Crossing", "AffineRate"]


def affine_value(x0, v0, a, n):
    """``x0 + n*v0 + a*n*(n-1)/2``: the value ``n`` ticks into a segment."""
    return x0 + n * v0 + a * (n * (n - 1) // 2)


def _split(v0, a, n0, n1):
    """Steps ``n0..n1-1`` (rate ``v0 + a*n``) as monotone spans ``(n_start, n_end, up)``:
    ``up`` spans have rates >= 0, the others < 0. At most two spans (the rate is affine)."""
    if n1 <= n0:
        return []
    up0 = v0 + a * n0 >= 0
    nz = None
    if a > 0 and not up0:
        nz = -(v0 // a)                 # first n with v0 + a*n >= 0
    elif a < 0 and up0:
        nz = v0 // (-a) + 1             # first n with v0 + a*n < 0
    if nz is None or nz >= n1:
        return [(n0, n1, up0)]
    return [(n0, nz, up0), (nz, n1, not up0)]


def _reach(x0, v0, a, lo, hi, bound, up):
    """Smallest ``n`` in ``(lo, hi]`` with ``x(n) >= bound`` (``up``) / ``x(n) < bound`` on a
    monotone span where ``lo`` fails and ``hi`` satisfies the condition."""
    while hi - lo > 1:
        mid = (lo + hi) // 2
        x = affine_value(x0, v0, a, mid)
        if (x >= bound) if up else (x < bound):
            hi = mid
        else:
            lo = mid
    return hi


def first_boundary(x0, v0, a, n_end, period):
    """Smallest ``n`` in ``1..n_end`` at which ``x(n)`` (``x0 + n*v0 + a*n*(n-1)/2``) lies in
    another cell ``[j*period, (j+1)*period)`` than ``x(n - 1)``, or None."""
    for na, nb, up in _split(v0, a, 0, n_end):
        xa, xb = affine_value(x0, v0, a, na), affine_value(x0, v0, a, nb)
        if up:
            bound = (xa // period + 1) * period
            if bound <= xb:
                return _reach(x0, v0, a, na, nb, bound, True)
        else:
            bound = (xa // period) * period
            if bound > xb:
                return _reach(x0, v0, a, na, nb, bound, False)
    return None


class Crossing(tuple):
    """``(tick, up, value)``: at ``tick`` the value passed boundary ``value`` (from ``tick - 1``),
    upwards (``x[tick-1] < value <= x[tick]``) or downwards (``x[tick-1] >= value > x[tick]``)."""
    __slots__ = ()

    def __new__(cls, tick, up, value):
        return super().__new__(cls, (tick, up, value))

    tick = property(lambda self: self[0])
    up = property(lambda self: self[1])
    value = property(lambda self: self[2])


class AffineRate(abc.ABC):
    """Crossing searches over :meth:`segment`, which each trajectory defines."""

    @abc.abstractmethod
    def segment(self, t):
        """``(ta, tb, x0, v0, a)`` of the segment holding the step from tick ``t`` to ``t + 1``
        (``ta <= t < tb``; ``tb`` None when open-ended)."""

    def value(self, t):
        ta, _, x0, v0, a = self.segment(t)
        return affine_value(x0, v0, a, t - ta)

    def rate(self, t):
        """``x[t + 1] - x[t]``."""
        ta, _, _, v0, a = self.segment(t)
        return v0 + a * (t - ta)

    def first_crossing(self, t0, t_limit, base, period):
        """First :class:`Crossing` at a tick in ``[t0, t_limit)`` of the boundaries
        ``base + j*period`` (any integer j), or None. ``t0 >= 1``."""
        if t0 < 1:
            raise ValueError("crossings start at tick 1")
        s = t0 - 1
        while s < t_limit - 1:
            ta, tb, x0, v0, a = self.segment(s)
            s_end = t_limit - 1 if tb is None else min(tb, t_limit - 1)
            for na, nb, up in _split(v0, a, s - ta, s_end - ta):
                xa, xb = affine_value(x0, v0, a, na), affine_value(x0, v0, a, nb)
                if up:
                    bound = base + ((xa - base) // period + 1) * period       # smallest > xa
                    if bound <= xb:
                        return Crossing(ta + _reach(x0, v0, a, na, nb, bound, True), True, bound)
                else:
                    bound = base + ((xa - base) // period) * period           # largest <= xa
                    if bound > xb:
                        return Crossing(ta + _reach(x0, v0, a, na, nb, bound, False), False, bound)
            s = s_end
        return None

    def last_crossing(self, t_end, t_min, base, period):
        """Last :class:`Crossing` at a tick in ``[t_min, t_end)`` of the boundaries
        ``base + j*period``, or None. ``t_min >= 1``."""
        if t_min < 1:
            raise ValueError("crossings start at tick 1")
        s_hi = t_end - 1                 # steps t_min-1 .. t_end-2
        while s_hi > t_min - 1:
            ta, tb, x0, v0, a = self.segment(s_hi - 1)
            s_lo = max(ta, t_min - 1)
            for na, nb, up in reversed(_split(v0, a, s_lo - ta, s_hi - ta)):
                xa, xb = affine_value(x0, v0, a, na), affine_value(x0, v0, a, nb)
                if up:
                    bound = base + ((xb - base) // period) * period           # largest <= xb
                    if bound > xa:
                        return Crossing(ta + _reach(x0, v0, a, na, nb, bound, True), True, bound)
                else:
                    bound = base + ((xb - base) // period + 1) * period       # smallest > xb
                    if bound <= xa:
                        return Crossing(ta + _reach(x0, v0, a, na, nb, bound, False), False, bound)
            s_hi = s_lo
        return None
