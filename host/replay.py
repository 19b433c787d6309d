"""``replay``: a find recomputed from its data file: the dwells cut out of the records by the
file's dwell events, the last fine pair with the coarse positions before it in one weighted solve
(:func:`host.find._final_solve`), and the live 1σ as the find had it.
"""

import dataclasses
import math

from .errors import UsageError, FindFailed, DataFileError
from .samples import cycle_length
from .coarse import coarse_result
from .session import Instrument, Session, _check_latitude
from .dwell import Dwell, _estimate, whole_cycles_for, _ends_here
from .noise import residual_stats
from .live_sigma import _LiveSigma
from .find_result import _result
from .find import _final_solve, _check_estimator
from .gateware_check import recorded_checks, software_estimator
from .homing import Homing

_TWO_PI = 2 * math.pi


def replay(*, file, recover=False, estimator=None, moving_points=None, latitude=None,
           settings=None, arw=None, plot=None, progress=None):
    """Recompute a find from its data file: the last fine pair with the coarse positions before
    it, in one weighted solve, and the live 1σ as the find had it. By default as the live find
    did it (the estimator, M and ``--arw`` calibration of the header's ``config``); any of them
    can be changed. ``settings``: overrides of the header's preset (the instrument);
    ``plot``: the live 1σ and the result, as a find's."""
    from .datafile import read_datafile
    from sim.preset import with_overrides, PresetError
    data = read_datafile(file, recover=recover)
    header, records, events = data.header, data.records, data.events
    if not header.get("preset"):
        raise DataFileError(f"{file}: no preset in the header; cannot interpret the records")
    try:
        preset = with_overrides(header["preset"], settings)
    except PresetError as exc:
        raise UsageError(f"{exc} (see docs/presets.md)") from None
    live_options = ((header.get("config") or {}).get("options") or {})
    if estimator is None:
        estimator = live_options.get("estimator") or "optimal"
    _check_estimator(estimator)
    if moving_points is None:
        moving_points = live_options.get("moving_points")
    elif estimator not in ("moving", "gateware"):
        raise UsageError(f"-M is the moving average's; the {estimator} estimator has no start "
                         "points", hint="give --estimator moving with -M")
    if arw is None:
        arw = live_options.get("arw")
    inst = replay_instrument(header, preset, settings=settings, arw=arw)
    preset_turns = inst.turns
    turns = [ev.get("turns") for ev in events if ev.get("type") == "bias_turns"]
    if turns and turns[-1]:
        inst = dataclasses.replace(inst, turns=int(turns[-1]))
    lat = latitude
    if lat is None and header.get("latitude") is not None:
        lat = header["latitude"]["rad"]
    if lat is None:
        raise UsageError("the file has no latitude; give --latitude")
    lat = _check_latitude(lat)
    clock = _clock_of(header, preset)
    fine, coarse, plan, done = _last_find(file, header, events,
                                          _dwells_from_events(records, events, turns=preset_turns))
    session = Session(None, inst, latitude=lat, clock_hz=clock,
                      truth=(header.get("metadata") or {}).get("truth"))
    sw = software_estimator(estimator)     # the board's sums are not in the file: "gateware"
    c = (coarse_result(coarse, inst, estimator=sw, clock_hz=clock, latitude=lat)  # replays as

         if coarse else None)
    # the branch: the azimuth the find steered by (position 1 may be west), else east first
    az_hint = plan.get("azimuth") if plan else None
    sol, ests, angles, smps, coarse_ests = _final_solve(
        inst, latitude=lat, clock_hz=clock, fine=fine, coarse=coarse, estimator=estimator,
        moving_points=moving_points, az0=az_hint)
    az0 = az_hint if az_hint is not None else (math.pi / 2 - angles[0]) % _TWO_PI
    p1 = plan.get("p1") if plan and plan.get("p1") is not None else angles[0]
    live = _replay_live(session, fine, c, estimator=sw, m=moving_points, az0=az0, p1=p1,
                        target=live_options.get("target_sigma"))
    res = _result(sol, ests, angles, session, coarse=c, dwells=fine, samples=smps, live=live,
                  coarse_estimates=coarse_ests,
                  board_seconds=(done or {}).get("find_duration"),
                  gateware=recorded_checks(events),     # the live board's, as recorded
                  homing=_homing_of(events, plan))
    if plot is not None:
        from .plots import plot_live_sigma
        plot_live_sigma(plot, live.trace, target=live.target, result=res)
    return res


def _last_find(file, header, events, dwells):
    """The last find of a data file: ``(fine pair, coarse dwells before it, its fine_find
    event, its result event)`` (the dwells as :class:`host.dwell.Dwell`; events as dicts or
    None); FindFailed with a hint when the file holds no complete fine pair."""
    fine = [d for d in dwells if d[0].startswith("fine")]
    if len(fine) < 2:
        made_by = header.get("command")
        if made_by not in ("find", "campaign", "sweep"):
            hint = (f"it was written by nf-host {made_by or '?'}, not by a find: for a "
                    f"recording's noise run nf-host allan {file}")
        else:
            end = events[-1].get("reason") if events else None
            hint = (f"the find ended ({end or 'the file was not closed'}) before its second fine "
                    "dwell was complete: find again")
        raise FindFailed(f"{file}: holds {len(fine)} complete fine dwells, a find needs 2",
                         hint=hint)
    fine = fine[-2:]
    first_fine = next(i for i, d in enumerate(dwells) if d is fine[0])
    coarse, seen = [], set()
    for d in reversed(dwells[:first_fine]):
        if not d[0].startswith("coarse"):
            break
        base = d[0].split(".")[0]           # a repeated coarse dwell: its last attempt
        if base not in seen:
            seen.add(base)
            coarse.insert(0, d)
    starts = [i for i, ev in enumerate(events) if ev.get("type") == "dwell_start"
              and ev.get("label") == fine[0][0]]
    ends = [i for i, ev in enumerate(events) if ev.get("type") == "dwell_end"
            and ev.get("label") == fine[1][0]]
    plan = next((ev for ev in reversed(events[:starts[-1]]) if ev.get("type") == "fine_find"),
                None) if starts else None
    done = next((ev for ev in events[ends[-1]:] if ev.get("type") == "result"),
                None) if ends else None
    return [d for _, d in fine], [d for _, d in coarse], plan, done


def _homing_of(events, plan):
    """The :class:`host.homing.Homing` of the find whose ``fine_find`` event is ``plan``: the
    last ``homing`` event before it (None: none, or a file from before homing)."""
    if plan is None:
        return None
    i = next(i for i, ev in enumerate(events) if ev is plan)
    ev = next((ev for ev in reversed(events[:i]) if ev.get("type") == "homing"), None)
    if ev is None or any(f.name not in ev for f in dataclasses.fields(Homing)):
        return None
    return Homing.from_dict(ev)


def _replay_live(session, fine, coarse, *, estimator, m, az0, p1, target):
    """The live 1σ of a recorded find (:class:`_LiveSigma`), fed the fine dwells' samples
    revolution by revolution as the find received them."""
    inst = session.inst
    whole = whole_cycles_for(estimator)
    live = _LiveSigma(session, estimator=estimator, m=m, target=target, progress=None, total=0,
                      az0=az0, p1=p1,
                      extra=[] if coarse is None else list(zip(coarse.angles, coarse.samples)))
    if coarse is not None:
        live.pool = [residual_stats(x) for x in coarse.samples]
    period = cycle_length(inst.turns)
    for i, d in enumerate(fine):
        e, smp = _estimate(d, inst, estimator=estimator, m=m, clock_hz=session.clock_hz,
                           label=f"fine position {i + 1}")
        for n in range(1, len(smp) + 1):
            live(smp[:n], n, _ends_here(smp.s, n, period=period, whole_cycles=whole))
        if i == 0:
            live.first_done(e, smp)
    return live


def replay_instrument(header, preset, *, settings=None, arw=None):
    """The instrument a data file's records were taken with: a self-test board's emulated one
    (host.selftest; its truth in the header says so), else the header's ``preset`` (with
    ``settings``, which a self-test board's file does not take)."""
    truth = (header.get("metadata") or {}).get("truth") or {}
    if truth.get("selftest"):
        from . import selftest
        if settings:
            raise UsageError("this data file is a self-test board's: its instrument is the one "
                             "emulated on the board (contract/selftest.py), not a preset",
                             hint="leave out --set")
        return selftest.instrument(arw=arw)
    return Instrument.from_preset(preset, arw=arw)


def _clock_of(header, preset):
    board = header.get("board") or {}
    ident = board.get("identification") or board.get("info") or board
    return ident.get("clock_hz") or preset.board.clock_hz


def _dwells_from_events(records, events, *, turns):
    """``[(label, Dwell)]`` of each dwell bracketed by dwell_start/dwell_end events (events
    carry the count of records written before them as ``records_before``; dwell_end the samples
    used and the bias table's turns; files from before those keys: the bias cycles used and
    the turns of the last bias_turns event, else ``turns``)."""
    out, start = [], {}
    for ev in events:
        kind = ev.get("type")
        at = ev.get("records_before")
        if kind == "bias_turns" and ev.get("turns"):
            turns = int(ev["turns"])
        elif kind == "dwell_start" and at is not None:
            start[ev.get("label")] = (at - int(ev.get("lead") or 0), ev.get("cycles"))
        elif kind == "dwell_end" and ev.get("label") in start and at is not None:
            a, cyc = start.pop(ev["label"])
            t = int(ev.get("turns") or turns)
            length = ev.get("samples")
            if length is None:
                cyc = ev.get("cycles", cyc)
                length = None if cyc is None else int(cyc) * cycle_length(t)
            out.append((ev["label"], Dwell(records=records[a:at], length=length, turns=t)))
    return out
