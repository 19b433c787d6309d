"""Closed-form state of the instrument emulator (:mod:`hdl.emulator`, ``docs/twin.md`` §1).

Every quantity is an exact Python integer at any tick, without stepping tick by tick. Inputs are
given as the tick (cycle) in which the emulator sees them, in increasing tick order; the state
they change is the one from the next tick on, exactly as in the gateware:

- :class:`TableTrajectory` — ``set_drive(tick, en, dir)`` (the instrument's ``bias_en`` /
  ``bias_dir`` as seen in cycle ``tick``); ``theta``, ``omega``, ``bias_position``.
- :class:`RlgTrajectory` — ``set_rate(tick, r)`` (``rlg_rate`` from cycle ``tick`` on);
  ``phi``, ``rho``, ``position``.
- :class:`PlatformTrajectory` — ``add_step(tick, up)`` (a counted rising edge of ``plat_step`` in
  cycle ``tick``; the encoder moves at ``tick + 1``); ``pi``, ``position``.

With a servo-ripple table (``EmulatorParams.ripple``) the table's target speed steps at every
sector boundary the angle crosses; :class:`TableTrajectory` plans those segments lazily.

Table and RLG values are piecewise "affine-rate" sequences: on a segment starting at tick
``ta``, ``x[ta + n] = x0 + n*v0 + a*n*(n-1)/2``. Crossing searches (:meth:`first_crossing`,
:meth:`last_crossing`) find, segment by segment and within each segment on the monotone spans,
the first / last tick at which the value passes a boundary of an arithmetic set
``base + j*period``: O(log) per segment visited, and correct across reversals (where the value is
not monotonic, each monotone span is searched on its own).

Valid stimulus (what the acquisition core's glitch filters need; :mod:`sim.fast_core` relies on
it): successive position changes of each encoder at least ``hold`` ticks apart, i.e.

- bias table: ``omega_max + max|ripple| <= 2**(64 - bias_cpr_log2) // bias_hold``
  (:meth:`contract.emulator.EmulatorParams.max_omega`);
- RLG: ``|omega*rlg_cpr + r| <= (2**64 - |quad_skew|) // rlg_hold`` at every tick
  (:meth:`~contract.emulator.EmulatorParams.max_rlg_rate`);
- platform: ``plat_step_inc <= 2**32`` and counted step edges at least ``plat_hold`` ticks apart;
- no position change in ticks ``0 .. startup_cycles + max hold`` (the core's start-up).

Near a turning point (rate changing sign) two changes may come closer than that; the fast core
resolves those exactly.
"""

from bisect import bisect_right, bisect_left

import numpy as np

from contract.emulator import ONE, PLAT_ONE

__all__ = ["TableTrajectory", "RlgTrajectory", "PlatformTrajectory", "Crossing"]


def _val(x0, v0, a, n):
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
        x = _val(x0, v0, a, mid)
        if (x >= bound) if up else (x < bound):
            hi = mid
        else:
            lo = mid
    return hi


def _first_boundary(x0, v0, a, n_end, period):
    """Smallest ``n`` in ``1..n_end`` at which ``x(n)`` (``x0 + n*v0 + a*n*(n-1)/2``) lies in
    another cell ``[j*period, (j+1)*period)`` than ``x(n - 1)``, or None."""
    for na, nb, up in _split(v0, a, 0, n_end):
        xa, xb = _val(x0, v0, a, na), _val(x0, v0, a, nb)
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


class _AffineRate:
    """Crossing searches over :meth:`segment` (implemented by the subclasses)."""

    def segment(self, t):
        """``(ta, tb, x0, v0, a)`` of the segment holding the step from tick ``t`` to ``t + 1``
        (``ta <= t < tb``; ``tb`` None when open-ended)."""
        raise NotImplementedError

    def value(self, t):
        ta, _, x0, v0, a = self.segment(t)
        return _val(x0, v0, a, t - ta)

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
                xa, xb = _val(x0, v0, a, na), _val(x0, v0, a, nb)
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
                xa, xb = _val(x0, v0, a, na), _val(x0, v0, a, nb)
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


class TableTrajectory(_AffineRate):
    """Bias-table angle ``theta`` (2^-64 rev) and velocity ``omega`` (2^-64 rev/tick) under the
    drive changes given by :meth:`set_drive`; the emulator parameters are ``params``
    (:class:`contract.emulator.EmulatorParams`).

    Without servo ripple a drive change gives at most two segments (ramp, then constant). With
    ripple (``params.ripple``) the target changes at every sector boundary the angle crosses
    while the drive is on, so segments are planned lazily, one sector crossing or ramp end at a
    time, as far as a query needs; a drive change discards the plan from its tick on."""

    def __init__(self, params):
        self.params = params
        self._ts = [0]                  # segment starts
        self._x0 = [params.theta0]      # theta at the start
        self._v0 = [0]                  # omega at the start
        self._a = [0]                   # omega change per tick within the segment
        self._last_drive = 0
        self.drive = (0, 0)
        #: Every drive change given, ``(tick, en, dir)``, in order.
        self.changes = []
        #: Ticks at which the drive changed or omega first reached its target after that (the
        #: ripple-free segment starts; with ripple the later sector steps are left out): where
        #: a physics step should break. Complete below a tick once :meth:`plan` reached it.
        self.knots = [0]
        self._ripple = any(params.ripple)
        self._pending = None            # (tick, theta, omega) where the plan stops (ripple)
        self._ramping = False           # (ripple) the drive change's ramp has not ended yet

    def target(self, en, direction):
        """Nominal target velocity of the drive (ripple-free)."""
        return (self.params.omega_max if direction else -self.params.omega_max) if en else 0

    def set_drive(self, tick, en, direction):
        """``bias_en``, ``bias_dir`` = ``en``, ``direction`` from cycle ``tick`` on (ticks in
        increasing order; a later call for the same tick replaces the earlier)."""
        if tick < self._last_drive:
            raise ValueError(f"drive change at {tick} before the last one ({self._last_drive})")
        theta, omega = self.theta(tick), self.omega(tick)      # (planned with the old drive)
        self._last_drive = tick
        self.drive = (int(bool(en)), int(bool(direction)))
        self.changes.append((tick, *self.drive))
        target = self.target(en, direction)
        i = bisect_left(self._ts, tick)
        del self._ts[i:], self._x0[i:], self._v0[i:], self._a[i:]
        d = target - omega
        alpha = self.params.alpha
        n = -(-abs(d) // alpha)              # ticks until omega reaches the target
        del self.knots[bisect_left(self.knots, tick):]
        self.knots.append(tick)
        if self._ripple and en:
            self._pending = (tick, theta, omega)
            self._ramping = True
            return
        if n:
            self.knots.append(tick + n)
        self._pending = None
        self._ramping = False
        if d == 0:
            self._append(tick, theta, omega, 0)
            return
        sign = 1 if d > 0 else -1
        self._append(tick, theta, omega, sign * alpha)
        self._append(tick + n, _val(theta, omega, sign * alpha, n), target, 0)

    def _append(self, t, x0, v0, a):
        self._ts.append(t)
        self._x0.append(x0)
        self._v0.append(v0)
        self._a.append(a)

    def _plan(self, t):
        """Plans the rippled motion until a segment starts after tick ``t``."""
        p = self.params
        period = ONE >> p.ripple_log2
        en, direction = self.drive
        while self._pending is not None and self._pending[0] <= t:
            t0, theta, omega = self._pending
            target = p.target(en, direction, theta)
            if omega == target:            # constant until the next sector boundary
                if omega > 0:
                    n = -(-(((theta // period) + 1) * period - theta) // omega)
                else:
                    n = (theta - (theta // period) * period) // -omega + 1
                self._append(t0, theta, omega, 0)
                self._pending = (t0 + n, theta + n * omega, omega)
                self._ramping = False
                continue
            a = p.alpha if target > omega else -p.alpha
            n_end = -(-abs(target - omega) // p.alpha)
            n = _first_boundary(theta, omega, a, n_end, period)
            self._append(t0, theta, omega, a)
            if n is None or n == n_end:
                self._pending = (t0 + n_end, _val(theta, omega, a, n_end), target)
                if self._ramping:
                    self._ramping = False
                    self.knots.append(t0 + n_end)
            else:
                self._pending = (t0 + n, _val(theta, omega, a, n), omega + a * n)

    def plan(self, t):
        """Makes the segments (and :attr:`knots`) final up to tick ``t``."""
        if self._pending is not None:
            self._plan(t)

    def segment(self, t):
        if self._pending is not None:
            self._plan(t)
        i = bisect_right(self._ts, t) - 1
        if i + 1 < len(self._ts):
            tb = self._ts[i + 1]
        else:
            tb = None if self._pending is None else self._pending[0]
        return self._ts[i], tb, self._x0[i], self._v0[i], self._a[i]

    def theta(self, t):
        """Table angle at tick ``t``, 2^-64 rev (unbounded)."""
        return self.value(t)

    def omega(self, t):
        """Table velocity at tick ``t``, 2^-64 rev per tick: ``theta(t+1) - theta(t)``."""
        return self.rate(t)

    def bias_position(self, t):
        """Bias-encoder position at tick ``t``, counts (unbounded)."""
        return self.params.bias_position(self.value(t))

    def pins(self, t):
        """(A, B, Z) of the bias encoder at tick ``t``."""
        return self.params.bias_pins(self.value(t))

    def next_bias_crossing(self, t0, t_limit, pos, period=None):
        """First tick in ``[t0, t_limit)`` at which the bias position crosses the boundary
        between ``pos - 1`` and ``pos`` (or one ``j*period`` counts from it): ``(tick, up)`` or
        None."""
        d = self.params.bias_count
        c = self.first_crossing(t0, t_limit, pos * d, (period or 1 << 80) * d)
        return None if c is None else (c.tick, c.up)

    def next_bias_position(self, t0, t_limit, pos, period=None):
        """First tick in ``[t0, t_limit)`` at which the bias position becomes ``pos`` (or one
        ``j*period`` counts from it), from either side, or None."""
        t = t0
        while t < t_limit:
            cands = []
            for boundary, entering_up in ((pos, True), (pos + 1, False)):
                c = self.next_bias_crossing(t, t_limit, boundary, period)
                if c is not None:
                    cands.append((c[0], c[1] == entering_up))
            if not cands:
                return None
            tick, entering = min(cands)
            if entering:
                return tick
            t = tick + 1
        return None

    def next_bias_change(self, t0, t_limit):
        """First tick in ``[t0, t_limit)`` at which the bias position changes: ``(tick, up)``."""
        return self.next_bias_crossing(t0, t_limit, 0, 1)


class RlgTrajectory(_AffineRate):
    """RLG ``rho = theta * rlg_cpr + phi`` (2^-64 count) of table ``table`` and the input-rate
    schedule given by :meth:`set_rate`."""

    def __init__(self, params, table):
        self.params = params
        self.table = table
        self._ts = [0]                  # rate segment starts
        self._phi = [params.phi0]       # phi at the start
        self._r = [0]                   # rate in the segment
        self._last_set = 0

    def set_rate(self, tick, r):
        """``rlg_rate`` = ``r`` (2^-64 count per tick) from cycle ``tick`` on (ticks in
        increasing order)."""
        if tick < self._last_set:
            raise ValueError(f"rate change at {tick} before the last one ({self._last_set})")
        self._last_set = tick
        last = self._ts[-1]
        r = int(r)
        if tick == last:
            if len(self._ts) > 1 and self._r[-2] == r:
                self._ts.pop(), self._phi.pop(), self._r.pop()
            else:
                self._r[-1] = r
            return
        if r == self._r[-1]:
            return
        self._phi.append(self._phi[-1] + self._r[-1] * (tick - last))
        self._ts.append(tick)
        self._r.append(r)

    @property
    def segments(self):
        """Number of rate segments."""
        return len(self._ts)

    def phi(self, t):
        """Input angle at tick ``t``, 2^-64 count."""
        k = bisect_right(self._ts, t) - 1
        return self._phi[k] + self._r[k] * (t - self._ts[k])

    def input_rate(self, t):
        """``rlg_rate`` at tick ``t``."""
        return self._r[bisect_right(self._ts, t) - 1]

    def segment(self, t):
        cpr = self.params.rlg_cpr
        ta_t, tb_t, x0, v0, a = self.table.segment(t)
        k = bisect_right(self._ts, t) - 1
        ta_r = self._ts[k]
        tb_r = self._ts[k + 1] if k + 1 < len(self._ts) else None
        ta = max(ta_t, ta_r)
        tb = tb_t if tb_r is None else tb_r if tb_t is None else min(tb_t, tb_r)
        n = ta - ta_t
        theta = _val(x0, v0, a, n)
        omega = v0 + a * n
        phi = self._phi[k] + self._r[k] * (ta - ta_r)
        return ta, tb, theta * cpr + phi, omega * cpr + self._r[k], a * cpr

    def rho(self, t):
        """RLG angle at tick ``t``, 2^-64 count."""
        return self.table.theta(t) * self.params.rlg_cpr + self.phi(t)

    def total_rate(self, t):
        """``rho(t+1) - rho(t)``: table share plus input rate."""
        return self.table.omega(t) * self.params.rlg_cpr + self.input_rate(t)

    def position(self, t):
        """RLG position at tick ``t``, counts (unbounded)."""
        return self.params.rlg_position(self.rho(t))

    def pins(self, t):
        return self.params.rlg_pins(self.rho(t))

    def last_ref_crossing(self, t_end, t_min=1):
        """Last crossing of a reference boundary (between positions ``4j`` and ``4j + 1``) at a
        tick in ``[t_min, t_end)``: ``(tick, up, 4j + 1)`` or None."""
        base = ONE + self.params.quad_skew
        c = self.last_crossing(t_end, t_min, base, 4 * ONE)
        return None if c is None else (c.tick, c.up, (c.value - base) // ONE + 1)

    def next_ref_crossing(self, t0, t_limit):
        """First reference-boundary crossing in ``[t0, t_limit)``: ``(tick, up, 4j + 1)``."""
        base = ONE + self.params.quad_skew
        c = self.first_crossing(t0, t_limit, base, 4 * ONE)
        return None if c is None else (c.tick, c.up, (c.value - base) // ONE + 1)


class PlatformTrajectory:
    """Platform angle ``pi`` (2^-32 count) from counted step pulses.

    Steps are kept as numpy ``int64`` chunks (a 180° move of the paper's platform is 288k steps;
    Python lists of ints would cost tens of MB per move)."""

    def __init__(self, params):
        self.params = params
        self._chunks_t = []             # arrays of the cycles of the counted rising edges
        self._chunks_pi = []            # arrays of pi after each of those steps
        self._starts = []               # first tick of each chunk
        self._n = 0
        self.index_entries = []         # ticks at which the position enters the index state

    def add_step(self, tick, up):
        """A counted step (rising ``plat_step`` with ``plat_en``, not stalled) seen in cycle
        ``tick``, ``up`` = ``plat_dir``; the encoder moves at ``tick + 1``."""
        self.add_steps([tick], [up])

    def _last(self):
        """(tick, pi) of the last step, or (-1, pi0)."""
        if not self._chunks_t:
            return -1, self.params.pi0
        return int(self._chunks_t[-1][-1]), int(self._chunks_pi[-1][-1])

    def add_steps(self, ticks, ups):
        """Several steps at once (ticks strictly increasing, after every earlier step)."""
        ticks = np.asarray(ticks, dtype=np.int64).reshape(-1)
        if not ticks.size:
            return
        prev, start = self._last()
        if ticks[0] <= prev or np.any(np.diff(ticks) <= 0):
            raise ValueError("step ticks must increase strictly")
        inc = self.params.plat_step_inc
        ups = np.asarray(ups, dtype=bool).reshape(-1)
        if ups.shape != ticks.shape:
            raise ValueError("ticks and ups differ in length")
        pis = start + np.cumsum(np.where(ups, inc, -inc).astype(np.int64))
        p = self.params
        mask, idx = (1 << p.plat_cpr_log2) - 1, p.plat_index_pos
        pos = pis >> 32
        old = np.concatenate([[start >> 32], pos[:-1]])
        hits = np.nonzero((pos != old) & ((pos & mask) == idx))[0]
        self.index_entries.extend((ticks[hits] + 1).tolist())
        self._chunks_t.append(ticks)
        self._chunks_pi.append(pis)
        self._starts.append(int(ticks[0]))
        self._n += len(ticks)

    def truncate(self, tick):
        """Takes back every step counted after cycle ``tick``; returns how many."""
        removed = 0
        while self._chunks_t and self._chunks_t[-1][0] > tick:
            removed += len(self._chunks_t.pop())
            self._chunks_pi.pop()
            self._starts.pop()
        if self._chunks_t:
            keep = int(np.searchsorted(self._chunks_t[-1], tick, side="right"))
            removed += len(self._chunks_t[-1]) - keep
            self._chunks_t[-1] = self._chunks_t[-1][:keep]
            self._chunks_pi[-1] = self._chunks_pi[-1][:keep]
            if not keep:
                self._chunks_t.pop(), self._chunks_pi.pop(), self._starts.pop()
        self._n -= removed
        self.index_entries = [t for t in self.index_entries if t <= tick + 1]
        return removed

    @property
    def steps(self):
        return self._n

    def step_list(self):
        """``(ticks, pis)``: every counted step's cycle and pi after it, as Python lists."""
        if not self._chunks_t:
            return [], []
        return (np.concatenate(self._chunks_t).tolist(), np.concatenate(self._chunks_pi).tolist())

    def pi(self, t):
        """Platform angle at tick ``t``, 2^-32 count."""
        k = bisect_left(self._starts, t) - 1          # last chunk with a step before cycle t
        if k < 0:
            return self.params.pi0
        i = int(np.searchsorted(self._chunks_t[k], t, side="left"))   # its steps before cycle t
        return int(self._chunks_pi[k][i - 1])

    def position(self, t):
        """Platform-encoder position at tick ``t``, counts (unbounded)."""
        return self.pi(t) >> 32

    def pins(self, t):
        return self.params.plat_pins(self.pi(t))

    def first_index_entry(self, t0):
        """First tick >= ``t0`` at which the position enters the index state, or None."""
        i = bisect_left(self.index_entries, t0)
        return self.index_entries[i] if i < len(self.index_entries) else None
