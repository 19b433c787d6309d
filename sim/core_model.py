"""Bit-exact reference model of the acquisition core (:class:`hdl.core.AcquisitionCore`).

It works on events, not clock cycles: the input is, for each pin, the ticks at which its level
changes, and the output is the list of records the gateware latches, field for field. Ticks
count system clock cycles from the release of reset; a pin level given for tick ``n`` is the one
sampled at the clock edge that ends cycle ``n``.

The pipeline is the gateware's: synchronizer (``SYNC_STAGES`` cycles), glitch filter (``hold``
cycles, pulses shorter than that removed), decoder register (1 cycle), then the latch in the
cycle the decoder shows the change.
"""

import heapq
from dataclasses import dataclass, field

import numpy as np

from contract.params import (PIN_NAMES, CoreParams, SYNC_STAGES, TIMEBASE_WIDTH, COUNT_WIDTH,
                             PHASE_WIDTH, SEQ_WIDTH, ERROR_COUNTER_WIDTH, LOST_COUNT_WIDTH,
                             LOST_TOTAL_WIDTH)
from contract.quadrature import quadrature_phase, REF_PHASE

__all__ = ["CoreModel", "ModelResult", "condition_line", "edges_from_levels"]


def _wrap_signed(value, width):
    value &= (1 << width) - 1
    return value - (1 << width) if value >> (width - 1) else value


def edges_from_levels(levels, names=PIN_NAMES):
    """Per-pin level changes ``{name: [(tick, level), ...]}`` of a ``(ticks, pins)`` 0/1 array.

    Pins are taken to be low before tick 0, as the synchronizers are after reset.
    """
    levels = np.asarray(levels, dtype=np.uint8)
    if levels.ndim != 2 or levels.shape[1] != len(names):
        raise ValueError(f"levels must be (ticks, {len(names)}), not {levels.shape}")
    padded = np.vstack([np.zeros((1, levels.shape[1]), np.uint8), levels])
    changes = np.diff(padded.astype(np.int8), axis=0) != 0
    out = {}
    for i, name in enumerate(names):
        ticks = np.nonzero(changes[:, i])[0]
        out[name] = [(int(t), int(levels[t, i])) for t in ticks]
    return out


def condition_line(transitions, hold):
    """Synchronize and glitch-filter one pin: ``[(tick, level)]`` -> ``[(cycle, level)]``.

    The result gives the cycles in which the filter output takes a new level. Pulses held for
    fewer than ``hold`` cycles are removed; a level still pending at the end of the stimulus is
    taken to be held.
    """
    out = []
    x = y = 0
    pending = None          # cycle from which x has differed from y
    for tick, level in transitions:
        level = int(level) & 1
        if level == x:
            continue
        cycle = tick + SYNC_STAGES
        if pending is not None and cycle >= pending + hold:
            y = x
            out.append((pending + hold, y))
            pending = None
        x = level
        pending = cycle if x != y else None
    if pending is not None:
        out.append((pending + hold, x))
    return out


@dataclass(frozen=True)
class _Event:
    """What one decoder shows in one cycle: step -1/0/+1 and strobes."""
    step: int
    ref: bool
    index: bool
    illegal: bool


def _decode(lines, enable_from):
    """Decoder events ``[(cycle, _Event)]`` from conditioned ``{'a','b','z'}`` transitions."""
    merged = sorted((cycle, name, level) for name, trans in lines.items() for cycle, level in trans)
    levels = {"a": 0, "b": 0, "z": 0}
    out = []
    i = 0
    while i < len(merged):
        cycle = merged[i][0]
        old = dict(levels)
        while i < len(merged) and merged[i][0] == cycle:
            levels[merged[i][1]] = merged[i][2]
            i += 1
        if cycle < enable_from:
            continue
        u_old = quadrature_phase(old["a"], old["b"])
        u_new = quadrature_phase(levels["a"], levels["b"])
        diff = (u_new - u_old) % 4
        step = {1: 1, 3: -1}.get(diff, 0)
        ref = (step == 1 and u_new == REF_PHASE) or (step == -1 and u_old == REF_PHASE)
        index = bool(levels["z"] and not old["z"])
        if step or index or diff == 2:
            out.append((cycle + 1, _Event(step, ref, index, diff == 2)))
    return out


@dataclass
class ModelResult:
    """Records (dicts of leaf record fields, as :func:`contract.record.record_from_int` gives) and the
    core's status at the end of the stimulus."""
    records: list
    lost_total: int
    counts: dict
    errors: dict
    index_seen: bool
    plat_homed: bool
    phase: int
    seq: int


class CoreModel:
    """Reference model of :class:`hdl.core.AcquisitionCore` with parameters ``params``.

    ``bias_cpr`` and ``mark_pos`` are the values on the core's inputs of the same names.
    """

    def __init__(self, params=CoreParams(), *, bias_cpr, mark_pos):
        if not 1 <= bias_cpr < (1 << PHASE_WIDTH):
            raise ValueError(f"bias_cpr must be 1..{(1 << PHASE_WIDTH) - 1}")
        if not 0 <= mark_pos < bias_cpr:
            raise ValueError("mark_pos must be in 0..bias_cpr-1")
        self.params = params
        self.bias_cpr = bias_cpr
        self.mark_pos = mark_pos

    def run(self, edges, *, controls=None, stall=None):
        """Records latched for the pin changes ``edges`` (``{pin: [(tick, level), ...]}``).

        ``controls`` gives changes of the synchronous inputs ``plat_moving`` and ``seq_state``
        as ``{name: [(tick, value), ...]}`` (value in force from that tick's cycle on).
        ``stall=(start, stop)`` models a reader that takes nothing in cycles ``start..stop-1``
        with the FIFO empty at ``start``; outside it the reader takes every record at once.
        """
        p = self.params
        holds = {"rlg": p.rlg_hold, "bias": p.bias_hold, "plat": p.plat_hold}
        groups = {}
        for group in ("rlg", "bias", "plat"):
            lines = {}
            for ch in "abz":
                name = f"{group}_{ch}"
                if name in PIN_NAMES:
                    lines[ch] = condition_line(sorted(edges.get(name, ())), holds[group])
            groups[group] = _decode(lines, p.startup_cycles)

        control_changes = []
        for name, changes in (controls or {}).items():
            if name not in ("plat_moving", "seq_state"):
                raise KeyError(f"unknown control input {name!r}")
            control_changes += [(tick, name, value) for tick, value in changes]
        control_changes.sort()

        streams = [[(cycle, group, ev) for cycle, ev in evs] for group, evs in groups.items()]
        timeline = heapq.merge(*streams, key=lambda item: item[0])
        return self._latch(timeline, control_changes, stall)

    def _latch(self, timeline, control_changes, stall):
        p = self.params
        lat_rlg, lat_bias = p.latency(p.rlg_hold), p.latency(p.bias_hold)
        tb_mask = (1 << TIMEBASE_WIDTH) - 1
        cpr, mark_pos = self.bias_cpr, self.mark_pos
        last_phase = cpr - 1
        before_mark = last_phase if mark_pos == 0 else mark_pos - 1

        counts = {"rlg": p.rlg_init, "bias": p.bias_init, "plat": p.plat_init}
        errors = {"rlg": p.errors_init, "bias": p.errors_init, "plat": p.errors_init}
        t_ref0 = t_ref1 = 0
        rlg_ref = 0
        ref_dir0 = ref_dir1 = 0
        ref_since_mark = False
        phase = 0
        index_seen = plat_homed = False
        prev_canon, have_prev = 0, False
        pend = {"rlg": False, "bias": False, "plat": False}
        pend_lost = 0
        lost_total = p.lost_init
        seq = p.seq_init
        controls = {"plat_moving": 0, "seq_state": 0}
        ci = 0
        occupancy = 0
        records = []

        cycle_events = {}
        current = None

        def flush(cycle, evs):
            nonlocal t_ref0, t_ref1, rlg_ref, ref_dir0, ref_dir1, ref_since_mark, phase
            nonlocal index_seen, plat_homed, prev_canon, have_prev, pend_lost, lost_total, seq
            nonlocal ci, occupancy
            while ci < len(control_changes) and control_changes[ci][0] <= cycle:
                controls[control_changes[ci][1]] = control_changes[ci][2]
                ci += 1
            none = _Event(0, False, False, False)
            rlg, bias, plat = (evs.get(g, none) for g in ("rlg", "bias", "plat"))
            for g, ev in (("rlg", rlg), ("bias", bias), ("plat", plat)):
                counts[g] = _wrap_signed(counts[g] + ev.step, COUNT_WIDTH)
                if ev.illegal:
                    errors[g] = (errors[g] + 1) & ((1 << ERROR_COUNTER_WIDTH) - 1)
            now = (p.timebase_init + cycle) & tb_mask

            mark_up = index_seen and bias.step == 1 and phase == before_mark
            mark_down = index_seen and bias.step == -1 and phase == mark_pos
            mark = mark_up or mark_down
            err = {g: pend[g] or ev.illegal for g, ev in (("rlg", rlg), ("bias", bias), ("plat", plat))}
            written = False
            if mark:
                canon = _wrap_signed(counts["bias"] + (1 if mark_down else 0), COUNT_WIDTH)
                if stall is not None and stall[0] <= cycle < stall[1]:
                    ready = occupancy < p.fifo_depth
                elif stall is not None and stall[1] <= cycle < stall[1] + p.fifo_depth + 4:
                    raise ValueError("model: a mark while the FIFO drains after a stall is not modelled")
                else:
                    ready = True
                rec = {
                    "seq": seq,
                    "dir": int(mark_up), "first": int(not have_prev), "lost": int(pend_lost != 0),
                    "rlg_err": int(err["rlg"]), "bias_err": int(err["bias"]),
                    "plat_err": int(err["plat"]), "rlg_stale": int(not ref_since_mark),
                    "plat_moving": controls["plat_moving"] & 1, "plat_homed": int(plat_homed),
                    "ref_dir0": ref_dir0, "ref_dir1": ref_dir1,
                    "seq_state": controls["seq_state"] & 7, "reserved": 0,
                    "lost_count": pend_lost,
                    "t_mark": (now - lat_bias) & tb_mask,
                    "t_ref0": t_ref0, "t_ref1": t_ref1,
                    "rlg_mark": counts["rlg"], "rlg_ref": rlg_ref,
                    "bias_delta": _wrap_signed(canon - prev_canon, COUNT_WIDTH) if have_prev else 0,
                    "plat_pos": counts["plat"],
                }
                if ready:
                    records.append(rec)
                    written = True
                    if stall is not None and stall[0] <= cycle < stall[1]:
                        occupancy += 1
                else:
                    lost_total = (lost_total + 1) & ((1 << LOST_TOTAL_WIDTH) - 1)
                    pend_lost = min(pend_lost + 1, (1 << LOST_COUNT_WIDTH) - 1)
                seq = (seq + 1) & ((1 << SEQ_WIDTH) - 1)
                prev_canon, have_prev = canon, True
                ref_since_mark = rlg.ref
            elif rlg.ref:
                ref_since_mark = True
            if written:
                pend.update(dict.fromkeys(pend, False))
                pend_lost = 0
            else:
                pend.update(err)

            if rlg.ref:
                t_ref0, ref_dir0 = t_ref1, ref_dir1
                t_ref1 = (now - lat_rlg) & tb_mask
                ref_dir1 = int(rlg.step == 1)
                rlg_ref = _wrap_signed(counts["rlg"] + (1 if rlg.step == -1 else 0), COUNT_WIDTH)

            if bias.index and not index_seen:
                phase, index_seen = 0, True
            elif bias.step == 1:
                phase = 0 if phase >= last_phase else phase + 1
            elif bias.step == -1:
                phase = last_phase if phase == 0 else phase - 1

            if plat.index:
                if not plat_homed:
                    counts["plat"] = 0      # the decoder's load: the count of this cycle is 0
                plat_homed = True

        for cycle, group, ev in timeline:
            if cycle != current:
                if current is not None:
                    flush(current, cycle_events)
                current, cycle_events = cycle, {}
            cycle_events[group] = ev
        if current is not None:
            flush(current, cycle_events)

        return ModelResult(records=records, lost_total=lost_total, counts=dict(counts),
                           errors=dict(errors), index_seen=index_seen, plat_homed=plat_homed,
                           phase=phase, seq=seq)
