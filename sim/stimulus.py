"""Pin-level stimulus: quadrature channels from positions, glitches, illegal jumps.

Everything here speaks the form the core model and the benches take: per pin, a sorted list of
``(tick, level)`` level changes, pins low before the first. The channel convention is
:mod:`contract.quadrature`'s.
"""

import numpy as np

__all__ = ["quadrature_edges", "normalize", "add_pulse", "add_jump", "merge_pins"]


def normalize(transitions):
    """Sort ``(tick, level)`` changes, keep the last level given for a tick, drop non-changes."""
    by_tick = {}
    for tick, level in transitions:
        if tick < 0:
            raise ValueError(f"negative tick {tick}")
        by_tick[int(tick)] = int(level) & 1
    out, level = [], 0
    for tick in sorted(by_tick):
        if by_tick[tick] != level:
            level = by_tick[tick]
            out.append((tick, level))
    return out


def quadrature_edges(ticks, steps, *, start=0, index_pos=None, cpr=None, prefix=""):
    """Channel changes of an encoder that starts at ``start`` and steps by ``steps[i]`` (+1/-1)
    at ``ticks[i]``.

    With ``index_pos`` and ``cpr`` the index Z is high in the one state where
    ``(position - index_pos) % cpr == 0`` (an index gated to one quadrature state).
    Returns ``{prefix+'a': [...], prefix+'b': [...], prefix+'z': [...]}``.
    """
    ticks = np.asarray(ticks, dtype=np.int64)
    steps = np.asarray(steps, dtype=np.int64)
    if ticks.shape != steps.shape:
        raise ValueError("ticks and steps differ in length")
    if np.any(np.diff(ticks) <= 0):
        raise ValueError("ticks must increase strictly")
    if not np.all(np.abs(steps) == 1):
        raise ValueError("steps must be +1 or -1")
    positions = start + np.cumsum(steps)
    all_ticks = np.concatenate([[0], ticks])
    all_pos = np.concatenate([[start], positions])
    u = np.mod(all_pos, 4)
    a = ((u == 1) | (u == 2)).astype(np.uint8)
    b = ((u == 2) | (u == 3)).astype(np.uint8)
    out = {prefix + "a": _changes(all_ticks, a), prefix + "b": _changes(all_ticks, b)}
    if index_pos is not None:
        z = (np.mod(all_pos - index_pos, cpr) == 0).astype(np.uint8)
        out[prefix + "z"] = _changes(all_ticks, z)
    return out


def _changes(ticks, levels):
    prev = np.concatenate([[0], levels[:-1]])
    idx = np.nonzero(levels != prev)[0]
    return [(int(ticks[i]), int(levels[i])) for i in idx]


def add_pulse(transitions, tick, width):
    """Invert a line for ``width`` ticks from ``tick`` (a glitch), returning new changes."""
    level = 0
    for t, lv in transitions:
        if t > tick:
            break
        level = lv
    after = level
    for t, lv in transitions:
        if t > tick + width:
            break
        after = lv
    inner = [(t, lv) for t, lv in transitions if tick <= t < tick + width]
    if inner:
        raise ValueError("a pulse must not overlap a real edge of the line")
    return normalize(list(transitions) + [(tick, 1 - level), (tick + width, after)])


def add_jump(pins, a_name, b_name, tick):
    """Toggle both channels of a quadrature pair at ``tick`` (an illegal two-channel change)."""
    out = dict(pins)
    for name in (a_name, b_name):
        trans = pins.get(name, [])
        level = 0
        for t, lv in trans:
            if t >= tick:
                break
            level = lv
        if any(t == tick for t, _ in trans):
            raise ValueError(f"{name} already changes at tick {tick}")
        out[name] = normalize(list(trans) + [(tick, 1 - level)] +
                              [(t, lv ^ 1) for t, lv in trans if t > tick])
    return out


def merge_pins(*groups):
    """Union of several ``{pin: changes}`` dicts (pins must not repeat)."""
    out = {}
    for group in groups:
        for name, trans in group.items():
            if name in out:
                raise ValueError(f"pin {name} given twice")
            out[name] = normalize(trans)
    return out
