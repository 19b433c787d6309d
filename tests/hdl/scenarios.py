"""Stimulus for the core bench: encoder and RLG motion as pin changes, and an independent
oracle that reads the expected mark crossings straight off the motion.

A scenario is pure data (pin changes in ticks), so the same one drives the RTL under cocotb and
the reference model in :mod:`sim.core_model`.
"""

from dataclasses import dataclass, field

import numpy as np

from sim.stimulus import quadrature_edges, add_pulse, add_jump, merge_pins

START_TICK = 100        # first movement, well after the decoders' start-up


@dataclass
class Motion:
    """An encoder's path: it is at ``start`` before ``ticks[0]`` and steps by ``steps[i]`` at
    ``ticks[i]`` (pin ticks)."""
    ticks: np.ndarray
    steps: np.ndarray
    start: int = 0

    def positions(self):
        return self.start + np.cumsum(self.steps)

    def position_at(self, tick):
        """Position after every step at or before ``tick``."""
        n = np.searchsorted(self.ticks, tick, side="right")
        return int(self.start + self.steps[:n].sum())

    @property
    def end(self):
        return int(self.ticks[-1]) if len(self.ticks) else 0


@dataclass
class Scenario:
    edges: dict
    end_tick: int
    controls: dict = field(default_factory=dict)
    bias: Motion = None
    rlg: Motion = None
    plat: Motion = None
    bias_index_pos: int = 0


def walk(rng, n, *, start_tick, min_gap, max_gap, p_reverse, direction=1):
    """Random walk of ``n`` steps: gaps uniform in min_gap..max_gap, reversing with
    probability ``p_reverse`` per step."""
    gaps = rng.integers(min_gap, max_gap + 1, n)
    ticks = start_tick + np.cumsum(gaps)
    flips = rng.random(n) < p_reverse
    dirs = direction * np.where(np.cumsum(flips) % 2 == 0, 1, -1)
    return ticks.astype(np.int64), dirs.astype(np.int64)


def bias_walk(rng, n, *, start, mark_edge, cpr, start_tick, min_gap, max_gap, p_reverse,
              p_chatter):
    """Bias-table path with reversals anywhere and chatter bursts across the mark.

    ``mark_edge`` is the absolute position on the upper side of the mark edge.
    """
    ticks, steps = [], []
    t, pos, d = start_tick, start, 1
    while len(steps) < n:
        if rng.random() < p_reverse:
            d = -d
        at_edge = (pos - mark_edge) % cpr in (0, cpr - 1)
        if at_edge and rng.random() < p_chatter:
            for _ in range(int(rng.integers(2, 7))):
                t += int(rng.integers(min_gap, min_gap + 4))
                ticks.append(t)
                steps.append(d)
                pos += d
                d = -d
        t += int(rng.integers(min_gap, max_gap + 1))
        ticks.append(t)
        steps.append(d)
        pos += d
    return Motion(np.array(ticks, np.int64), np.array(steps, np.int64), start)


def rlg_following(rng, bias, *, start_tick, end_tick, min_gap, max_gap, fast_bursts=0):
    """RLG path whose direction follows the bias table's, with bursts at ``min_gap``."""
    n = int((end_tick - start_tick) / ((min_gap + max_gap) / 2)) + 10
    gaps = rng.integers(min_gap, max_gap + 1, n)
    for _ in range(fast_bursts):
        i = int(rng.integers(0, n - 400))
        gaps[i:i + 400] = min_gap
    ticks = start_tick + np.cumsum(gaps)
    ticks = ticks[ticks <= end_tick]
    bias_dir_idx = np.searchsorted(bias.ticks, ticks, side="right") - 1
    dirs = np.where(bias_dir_idx >= 0, bias.steps[np.clip(bias_dir_idx, 0, None)], 1)
    return Motion(ticks.astype(np.int64), dirs.astype(np.int64), 0)


def random_scenario(seed, *, n_rlg, params, cpr, mark_pos):
    """Everything at once: reversals, chatter, illegal jumps, glitches, fast RLG bursts,
    platform moves and homing, control inputs changing."""
    rng = np.random.default_rng(seed)
    rlg_gap = (2, 12)
    duration = int(n_rlg * sum(rlg_gap) / 2 * 1.05)
    index_pos = 5
    start = int(rng.integers(10, 10 + cpr))
    bias_gap = (params.bias_hold + 1, 120)
    n_bias = int(duration / (sum(bias_gap) / 2))
    bias = bias_walk(rng, n_bias, start=start, mark_edge=index_pos + mark_pos, cpr=cpr,
                     start_tick=START_TICK, min_gap=bias_gap[0], max_gap=bias_gap[1],
                     p_reverse=1 / 70, p_chatter=0.05)
    end = bias.end
    rlg = rlg_following(rng, bias, start_tick=START_TICK, end_tick=end, min_gap=rlg_gap[0],
                        max_gap=rlg_gap[1], fast_bursts=5)
    pt, ps = walk(rng, 400, start_tick=START_TICK, min_gap=params.plat_hold + 1, max_gap=2 * end // 400,
                  p_reverse=0.02, direction=-1)
    keep = pt < end
    plat = Motion(pt[keep], ps[keep], 3)

    edges = merge_pins(
        quadrature_edges(bias.ticks, bias.steps, start=bias.start, index_pos=index_pos, cpr=cpr,
                         prefix="bias_"),
        quadrature_edges(rlg.ticks, rlg.steps, start=rlg.start, prefix="rlg_"),
        quadrature_edges(plat.ticks, plat.steps, start=plat.start, index_pos=-60, cpr=1 << 20,
                         prefix="plat_"),
    )
    # illegal two-channel jumps
    for pair, count in (("rlg", 6), ("plat", 2), ("bias", 1)):
        for _ in range(count):
            for _attempt in range(50):
                tick = int(rng.integers(START_TICK + 1000, end - 1000))
                try:
                    edges = add_jump(edges, f"{pair}_a", f"{pair}_b", tick)
                    break
                except ValueError:
                    continue
    # glitches: mostly shorter than the filter, some exactly as long
    holds = {"rlg": params.rlg_hold, "bias": params.bias_hold, "plat": params.plat_hold}
    for _ in range(40):
        name = str(rng.choice(["rlg_a", "rlg_b", "bias_a", "bias_b", "bias_z", "plat_a", "plat_b",
                               "plat_z"]))
        hold = holds[name.split("_")[0]]
        width = int(rng.integers(1, hold + 1))
        tick = int(rng.integers(START_TICK, end))
        try:
            edges[name] = add_pulse(edges.get(name, []), tick, width)
        except ValueError:
            pass
    controls = {
        "plat_moving": sorted((int(t), int(i % 2 == 0)) for i, t in
                              enumerate(np.sort(rng.integers(START_TICK, end, 12)))),
        "seq_state": sorted((int(t), int(rng.integers(0, 8))) for t in rng.integers(START_TICK, end, 12)),
    }
    return Scenario(edges, end + 200, controls, bias, rlg, plat, index_pos)


def directed_scenario(bias, *, cpr, index_pos, rlg=None, plat=None, end_pad=200):
    """A scenario from given motions (no glitches, no controls)."""
    groups = [quadrature_edges(bias.ticks, bias.steps, start=bias.start, index_pos=index_pos,
                               cpr=cpr, prefix="bias_")]
    if rlg is not None:
        groups.append(quadrature_edges(rlg.ticks, rlg.steps, start=rlg.start, prefix="rlg_"))
    if plat is not None:
        groups.append(quadrature_edges(plat.ticks, plat.steps, start=plat.start, prefix="plat_"))
    end = max(m.end for m in (bias, rlg, plat) if m is not None)
    return Scenario(merge_pins(*groups), end + end_pad, {}, bias, rlg, plat, index_pos)


def expected_crossings(bias, *, cpr, index_pos, mark_pos):
    """Oracle: (pin tick, direction, canonical position) of every mark crossing of the path,
    read straight off the positions. The index is seen the first time the path enters the
    index state; the mark is the edge just below ``index_pos + mark_pos`` (mod cpr)."""
    pos = bias.start
    seen = (pos - index_pos) % cpr == 0 and False
    out = []
    for tick, step in zip(bias.ticks.tolist(), bias.steps.tolist()):
        new = pos + step
        if seen:
            upper = max(pos, new)
            if (upper - index_pos - mark_pos) % cpr == 0:
                out.append((tick, 1 if step > 0 else 0, upper))
        if (new - index_pos) % cpr == 0:
            seen = True
        pos = new
    return out


def steady(start_tick, n, gap, direction=1, start=0):
    """``n`` steps every ``gap`` ticks in one direction."""
    ticks = start_tick + gap * np.arange(1, n + 1, dtype=np.int64)
    return Motion(ticks, np.full(n, direction, np.int64), start)


def concat(*motions):
    """One path made of several pieces played one after the other (starts of later pieces ignored)."""
    ticks = np.concatenate([m.ticks for m in motions])
    if np.any(np.diff(ticks) <= 0):
        raise ValueError("pieces overlap in time")
    return Motion(ticks, np.concatenate([m.steps for m in motions]), motions[0].start)


def expected_ref_edges(rlg):
    """Oracle: (pin tick, direction, canonical position) of every RLG reference edge, i.e. every
    step between positions 4k and 4k+1 (states (0,0) and (1,0)); canonical is the 4k+1 side."""
    out = []
    pos = rlg.start
    for tick, step in zip(rlg.ticks.tolist(), rlg.steps.tolist()):
        new = pos + step
        upper = max(pos, new)
        if upper % 4 == 1:
            out.append((tick, 1 if step > 0 else 0, upper))
        pos = new
    return out
