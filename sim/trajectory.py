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

Table and RLG values are piecewise "affine-rate" sequences; their crossing searches
(:meth:`~sim.affine_rate.AffineRate.first_crossing`, ``last_crossing``) are in
:mod:`sim.affine_rate`, the platform's step record in :mod:`sim.platform_trajectory`.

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

from contract.emulator import ONE

from .affine_rate import affine_value, first_boundary, Crossing, AffineRate
from .platform_trajectory import PlatformTrajectory

__all__ = ["TableTrajectory", "RlgTrajectory", "PlatformTrajectory", "Crossing"]


class TableTrajectory(AffineRate):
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
        self._append(tick + n, affine_value(theta, omega, sign * alpha, n), target, 0)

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
            n = first_boundary(theta, omega, a, n_end, period)
            self._append(t0, theta, omega, a)
            if n is None or n == n_end:
                self._pending = (t0 + n_end, affine_value(theta, omega, a, n_end), target)
                if self._ramping:
                    self._ramping = False
                    self.knots.append(t0 + n_end)
            else:
                self._pending = (t0 + n, affine_value(theta, omega, a, n), omega + a * n)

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


class RlgTrajectory(AffineRate):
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
        theta = affine_value(x0, v0, a, n)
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
