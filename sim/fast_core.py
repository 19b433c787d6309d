"""Records of the acquisition core computed analytically from the emulator's trajectories.

:class:`FastCore` gives, mark by mark, what :class:`sim.core_model.CoreModel` gives for the pin
levels of the same :mod:`sim.trajectory` objects, field for field, with a few crossing searches
per record instead of one event per pin edge. The pipeline timing is the core's
(:meth:`contract.params.CoreParams.latency`): a pin change at tick ``tau`` reaches the latch in cycle
``tau + SYNC_STAGES + hold + 1``, so with ``L_x`` the latency of encoder ``x`` a mark crossing at
pin tick ``c`` is latched in cycle ``M = c + L_bias`` and sees

- RLG count: the RLG position at pin tick ``c + L_bias - L_rlg``; reference edges: those at pin
  ticks ``< c + L_bias - L_rlg``; ``rlg_stale``: none since ``c' + L_bias - L_rlg`` (``c'`` the
  previous mark);
- platform count: the position at ``c + L_bias - L_plat``, zeroed at its first index;
- ``plat_moving`` / ``seq_state``: the control values in force in cycle ``M``.

Glitch filter: a crossing and its return across the same boundary less than ``hold`` ticks later
(a turning point right on a boundary) both vanish, as in the gateware; chains of such crossings
are paired in order. This is resolved exactly by looking at the few ticks around each crossing.
It assumes a valid stimulus (:mod:`sim.trajectory`): away from turning points successive changes
are at least ``hold`` apart, so decoder errors cannot occur and the ``*_err`` flags are 0.

FIFO: every mark is returned (the core's ``mark`` strobe and ``mark_record`` carry them all) with
``lost = 0`` and ``lost_count = 0``; ``seq`` counts every mark. A caller that models the record
FIFO drops the records it has no room for, adds each to its ``lost_total``, and on the next record
it keeps sets ``lost = 1`` and ``lost_count = min(records dropped since the last kept, 255)``.
"""

from bisect import bisect_right
from dataclasses import dataclass

from contract.emulator import ONE
from contract.params import (CoreParams, SYNC_STAGES, TIMEBASE_WIDTH, COUNT_WIDTH, PHASE_WIDTH,
                             SEQ_WIDTH)

__all__ = ["FastCore", "Mark", "ControlSchedule"]


def _wrap32(value):
    value &= (1 << COUNT_WIDTH) - 1
    return value - (1 << COUNT_WIDTH) if value >> (COUNT_WIDTH - 1) else value


@dataclass(frozen=True)
class Mark:
    """One mark crossing.

    ``tick``: pin tick of the crossing (``t_mark - timebase_init``); ``cycle``: the cycle in
    which the latch takes it; ``strobe``: ``cycle + 1``, when the core's ``mark`` output and
    ``mark_record`` show it (what the sequencer and accumulator consume); ``up``: direction;
    ``record``: the record fields as :func:`contract.record.record_from_int` gives them.
    """
    tick: int
    cycle: int
    strobe: int
    up: bool
    record: dict


class ControlSchedule:
    """``(plat_moving, seq_state)`` in force in a cycle, from change lists
    ``{"plat_moving": [(tick, value)], "seq_state": [...]}`` (the form CoreModel takes)."""

    def __init__(self, changes=None):
        self._lists = {}
        for name in ("plat_moving", "seq_state"):
            items = sorted((changes or {}).get(name, ()))
            self._lists[name] = ([t for t, _ in items], [v for _, v in items])
        unknown = set(changes or {}) - set(self._lists)
        if unknown:
            raise KeyError(f"unknown control inputs {sorted(unknown)}")

    def value(self, name, cycle):
        ticks, values = self._lists[name]
        i = bisect_right(ticks, cycle)
        return values[i - 1] if i else 0

    def __call__(self, cycle):
        return self.value("plat_moving", cycle), self.value("seq_state", cycle)


class _Filter:
    """The glitch filter's view of one encoder's position ``pos(t)`` (hold ``hold`` ticks)."""

    def __init__(self, pos, hold):
        self.pos = pos
        self.hold = hold

    def _crosses(self, b, u):
        return (self.pos(u - 1) >= b) != (self.pos(u) >= b)

    def chain(self, b, c):
        """Crossings of boundary ``b`` (between ``b - 1`` and ``b``) linked to the one at ``c``
        by gaps shorter than ``hold``, in tick order."""
        h = self.hold
        before, u = [], c
        while True:
            w = next((w for w in range(u - 1, u - h, -1) if self._crosses(b, w)), None)
            if w is None:
                break
            before.append(w)
            u = w
        after, u = [], c
        while True:
            w = next((w for w in range(u + 1, u + h) if self._crosses(b, w)), None)
            if w is None:
                break
            after.append(w)
            u = w
        return before[::-1] + [c] + after

    def passes(self, b, c):
        """Whether the crossing of boundary ``b`` at ``c`` reaches the decoder."""
        if self.hold <= 1:
            return True
        ch = self.chain(b, c)
        i = ch.index(c)
        return i % 2 == 0 and i + 1 == len(ch)

    def position(self, x):
        """Position the decoder has counted for the pin changes at ticks <= ``x``."""
        p = self.pos(x)
        for u in range(x - self.hold + 2, x + 1):
            p0, p1 = self.pos(u - 1), self.pos(u)
            if p0 != p1:
                ch = self.chain(max(p0, p1), u)
                i = ch.index(u)
                if i % 2 == 0 and i + 1 < len(ch) and ch[i + 1] > x:
                    p -= p1 - p0
        return p


class FastCore:
    """The acquisition core with parameters ``params`` and inputs ``bias_cpr``, ``mark_pos``,
    mark by mark (see the module docstring for what it assumes and leaves to the caller)."""

    def __init__(self, params=CoreParams(), *, bias_cpr, mark_pos):
        if not 1 <= bias_cpr < (1 << PHASE_WIDTH):
            raise ValueError(f"bias_cpr must be 1..{(1 << PHASE_WIDTH) - 1}")
        if not 0 <= mark_pos < bias_cpr:
            raise ValueError("mark_pos must be in 0..bias_cpr-1")
        self.params = params
        self.bias_cpr = bias_cpr
        self.mark_pos = mark_pos
        p = params
        self.lat = {"rlg": p.latency(p.rlg_hold), "bias": p.latency(p.bias_hold),
                    "plat": p.latency(p.plat_hold)}
        # first pin tick whose changes the decoders count (they are enabled from startup_cycles)
        self.t_en = {g: p.startup_cycles - SYNC_STAGES - h for g, h in
                     (("rlg", p.rlg_hold), ("bias", p.bias_hold), ("plat", p.plat_hold))}
        self._started = False
        self._t = self.t_en["bias"]          # next pin tick to search for bias crossings
        self.index_tick = None               # pin tick of the first bias index
        self.index_position = None           # bias position there (phase 0)
        self._plat_index = None
        self.marks = 0                       # marks so far
        self._prev_canon = 0
        self._x_prev = self.t_en["rlg"]      # RLG pin tick the previous mark saw up to
        self._refs = []                      # the last two RLG reference edges seen by a mark

    # --- start-up ---------------------------------------------------------------------------
    def _start(self, table, rlg, platform):
        p = self.params
        quiet = self._quiet()
        d = table.params.bias_count
        skew = rlg.params.quad_skew
        moved = (table.first_crossing(1, quiet + 1, 0, d) is not None
                 or rlg.first_crossing(1, quiet + 1, 0, 2 * ONE) is not None
                 or rlg.first_crossing(1, quiet + 1, ONE + skew, 2 * ONE) is not None
                 or any(platform.position(t) != platform.position(0) for t in range(quiet + 1)))
        if moved:
            raise ValueError(f"a position changes in ticks 1..{quiet}: start-up not modelled")
        self._bias = _Filter(table.bias_position, p.bias_hold)
        self._rlg = _Filter(rlg.position, p.rlg_hold)
        self.base = {"bias": table.bias_position(0), "rlg": rlg.position(0),
                     "plat": platform.position(0)}
        self._started = True

    def _quiet(self):
        """Ticks after reset in which no position may change (the decoders' start-up)."""
        p = self.params
        return p.startup_cycles

    # --- searches ----------------------------------------------------------------------------
    def _find_index(self, table, t_hi):
        """The first bias index (entering position ``bias_index_pos``) before ``t_hi``."""
        tp = table.params
        d, idx = tp.bias_count, tp.bias_index_pos
        while self._t < t_hi:
            ups = table.first_crossing(self._t, t_hi, idx * d, ONE)          # entering from below
            downs = table.first_crossing(self._t, t_hi, (idx + 1) * d, ONE)  # ... from above
            # (different boundaries: never crossed in the same tick)
            cands = [(c, c.up) for c in (ups,) if c is not None] + \
                    [(c, not c.up) for c in (downs,) if c is not None]
            if not cands:
                self._t = t_hi
                return False
            c, entering = min(cands)
            self._t = c.tick + 1
            if entering and self._bias.passes(c.value // d, c.tick):
                self.index_tick = c.tick
                self.index_position = table.bias_position(c.tick)
                return True
        return False

    def _passed_refs(self, rlg, t_end, t_min, n):
        """The last ``n`` reference edges reaching the decoder at pin ticks in ``[t_min, t_end)``,
        latest first: ``(tick, up, boundary)``."""
        out = []
        while len(out) < n:
            c = rlg.last_ref_crossing(t_end, t_min)
            if c is None:
                break
            if self._rlg.passes(c[2], c[0]):
                out.append(c)
            t_end = c[0]
        return out

    def peek_cycle(self, table, rlg, platform, *, until):
        """The latch cycle of the next mark if it is ``<= until``, else None, without taking it:
        the same search as :meth:`next_mark` (it looks at the table only, so the RLG and platform
        inputs need not be final yet beyond the start-up ticks)."""
        lat = self.lat["bias"]
        if until <= self._quiet() + lat:
            return None
        if not self._started:
            self._start(table, rlg, platform)
        t_hi = until - lat + 1
        if self.index_tick is None and not self._find_index(table, t_hi):
            return None
        d = table.params.bias_count
        base = (self.index_position + self.mark_pos) * d
        t = self._t
        while t < t_hi:
            c = table.first_crossing(t, t_hi, base, self.bias_cpr * d)
            if c is None:
                return None
            t = c.tick + 1
            if self._bias.passes(c.value // d, c.tick):
                return c.tick + lat
        return None

    def next_mark(self, table, rlg, platform, *, until, controls=None):
        """The next mark latched in a cycle ``<= until``, or None (then the search resumes from
        there on the next call). Every input of the trajectories must be final for the cycles
        before ``until``; after a mark is returned, inputs may still be changed for cycles
        ``>= mark.cycle`` (the record looked no further than ``mark.cycle - 4``), so a caller
        may search with a far ``until`` and react to each mark (a sequencer reversing the
        table). ``controls(cycle) -> (plat_moving, seq_state)`` (e.g. a
        :class:`ControlSchedule`), evaluated at ``mark.cycle``; None means both 0."""
        t_hi = until - self.lat["bias"] + 1        # crossings at pin ticks < t_hi
        if until <= self._quiet() + self.lat["bias"]:
            return None
        if not self._started:
            self._start(table, rlg, platform)
        if self.index_tick is None and not self._find_index(table, t_hi):
            return None
        d = table.params.bias_count
        base = (self.index_position + self.mark_pos) * d
        while self._t < t_hi:
            c = table.first_crossing(self._t, t_hi, base, self.bias_cpr * d)
            if c is None:
                self._t = t_hi
                return None
            self._t = c.tick + 1
            b = c.value // d
            if self._bias.passes(b, c.tick):
                return self._record(c.tick, c.up, b, rlg, platform, controls)
        return None

    def _record(self, tick, up, b, rlg, platform, controls):
        p = self.params
        lat = self.lat
        tb_mask = (1 << TIMEBASE_WIDTH) - 1
        cycle = tick + lat["bias"]
        # RLG
        x = tick + lat["bias"] - lat["rlg"]
        rlg_count = _wrap32(p.rlg_init + self._rlg.position(x) - self.base["rlg"])
        new = self._passed_refs(rlg, x, self._x_prev, 2)
        refs = (self._refs + new[::-1])[-2:]          # oldest first
        stale = not new
        self._refs, self._x_prev = refs, x
        ref1 = refs[-1] if refs else None
        ref0 = refs[-2] if len(refs) > 1 else None
        # platform
        xp = tick + lat["bias"] - lat["plat"]
        if self._plat_index is None:
            self._plat_index = platform.first_index_entry(self.t_en["plat"])
        e = self._plat_index
        homed = e is not None and e < xp
        if homed:
            plat_pos = _wrap32(platform.position(xp) - platform.position(e))
        else:
            plat_pos = _wrap32(p.plat_init + platform.position(xp) - self.base["plat"])
        # bias
        canon = _wrap32(p.bias_init + b - self.base["bias"])
        first = self.marks == 0
        delta = 0 if first else _wrap32(canon - self._prev_canon)
        self._prev_canon = canon
        moving, state = controls(cycle) if controls is not None else (0, 0)
        rec = {
            "seq": (p.seq_init + self.marks) & ((1 << SEQ_WIDTH) - 1),
            "dir": int(up), "first": int(first), "lost": 0,
            "rlg_err": 0, "bias_err": 0, "plat_err": 0, "rlg_stale": int(stale),
            "plat_moving": int(moving) & 1, "plat_homed": int(homed),
            "ref_dir0": int(ref0[1]) if ref0 else 0, "ref_dir1": int(ref1[1]) if ref1 else 0,
            "seq_state": int(state) & 7, "reserved": 0, "lost_count": 0,
            "t_mark": (p.timebase_init + tick) & tb_mask,
            "t_ref0": (p.timebase_init + ref0[0]) & tb_mask if ref0 else 0,
            "t_ref1": (p.timebase_init + ref1[0]) & tb_mask if ref1 else 0,
            "rlg_mark": rlg_count,
            "rlg_ref": _wrap32(p.rlg_init + ref1[2] - self.base["rlg"]) if ref1 else 0,
            "bias_delta": delta,
            "plat_pos": plat_pos,
        }
        self.marks += 1
        return Mark(tick=tick, cycle=cycle, strobe=cycle + 1, up=bool(up), record=rec)
