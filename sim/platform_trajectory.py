"""Closed-form platform angle of the instrument emulator (:mod:`hdl.emulator`, ``docs/twin.md``
§1) from its counted step pulses: :class:`PlatformTrajectory`, one of the trajectories of
:mod:`sim.trajectory` (importable from there).
"""

from bisect import bisect_left

import numpy as np

__all__ = ["PlatformTrajectory"]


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
        self.index_wired = True         # False: the index line Z stays low (a lost index)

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
        if self.index_wired:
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
        a, b, z = self.params.plat_pins(self.pi(t))
        return a, b, z if self.index_wired else 0

    def lose_index(self, tick):
        """The index line stays low from cycle ``tick`` on: no index entry after it."""
        self.index_wired = False
        self.index_entries = [t for t in self.index_entries if t <= tick]

    def first_index_entry(self, t0):
        """First tick >= ``t0`` at which the position enters the index state, or None."""
        i = bisect_left(self.index_entries, t0)
        return self.index_entries[i] if i < len(self.index_entries) else None
