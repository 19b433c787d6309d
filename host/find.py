"""The find algorithm: the bias table started at the find's cycle, the coarse find
(:mod:`host.coarse`), the east-west two-position fine find (:func:`fine_find`: the sensitive axis
turned to east or west, one dwell, a 180° turn, a second dwell; the exact two-position solution
with the two measured platform angles, :func:`host.solvers.two_position`), and the final solve
(:func:`_final_solve`: one weighted solve over every position, coarse ones included,
:func:`host.solvers.joint_solve`). :func:`_find_and_fine` is one whole find on an open session
(:func:`_run_find`: its result dict alone); :func:`_find_config` is the find's options for the
data file's header.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

from contract.registers import REGISTERS
from contract.accumulator import N_MAX
from .errors import UsageError
from . import estimators as est
from .samples import cycle_length, platform_angle
from .solvers import two_position, joint_solve
from .coarse import find_turns, coarse_find, fine_samples_for_budget, nearer_of_east_west
from .dwell import _estimate, _cycles, _dwell, estimate_dwells, whole_cycles_for
from .noise import residual_stats
from .cleanup import _step
from .live_sigma import _LiveSigma
from .find_result import _result
from .homing import home_session
from .results import FineFind
from . import gateware_check as gw

if TYPE_CHECKING:
    from .coarse import CoarseResult
    from .progress import Progress
    from .session import Session

_TWO_PI = 2 * math.pi


def fine_find(session: Session, *, az0: float, estimator: str = "optimal",
              samples: int | None = None, moving_points: int | None = None,
              p1: float | None = None, progress: Progress | None = None,
              target_sigma: float | None = None, coarse: CoarseResult | None = None) -> FineFind:
    """The east-west two-position fine find around the coarse azimuth ``az0`` (rad).

    ``samples``: full revolutions per position (default the preset's; rounded to whole bias
    cycles for every estimator but the optimal one, :func:`host.dwell.whole_cycles_for`);
    ``target_sigma`` (rad): end a dwell early, where it may end, once the live 1σ of the
    azimuth (:class:`_LiveSigma`) is at or below it. ``coarse``: the coarse find
    (:class:`host.coarse.CoarseResult`), whose positions the live σ counts. Without ``p1``
    (rad) the sensitive axis goes first to east or to west, whichever is nearer. Returns the
    :class:`host.results.FineFind`: the solution, the two rate estimates, platform angles and
    :class:`host.dwell.Dwell`, the live σ, and the check of the board's accumulator on each dwell
    (:mod:`host.gateware_check`; ``estimator="gateware"``: the rates are the board's)."""
    inst = session.inst
    sw = gw.software_estimator(estimator)
    n = samples or inst.samples
    if p1 is None:
        p1 = nearer_of_east_west(az0, session.platform_angle())
    whole = whole_cycles_for(estimator)
    total = _cycles(n, inst) * cycle_length(inst.turns) if whole else n
    if estimator == gw.GATEWARE and total > N_MAX:
        raise UsageError(f"a dwell of {total} samples is more than the gateware accumulator's "
                         f"{N_MAX}", hint="give a shorter -N or --dwell, or --estimator moving")
    if sw == "moving" and moving_points is not None and moving_points > total:
        raise UsageError(f"-M {moving_points} is more than the {total} samples of a dwell: the "
                         f"moving average needs 1 <= M <= N",
                         hint=f"give -M {total // 3} (about a third of N) or a longer dwell")
    extra = [] if coarse is None else list(zip(coarse.angles, coarse.samples))
    live = _LiveSigma(session, estimator=sw, m=moving_points, target=target_sigma,
                      progress=progress, total=total, az0=az0, p1=p1,
                      extra=extra)
    if coarse is not None:          # the noise model pooled over the dwells so far
        live.pool = [residual_stats(s) for s in coarse.samples]
    session.event("fine_find", azimuth=az0, p1=p1)
    angles, ests, dwells, checks, accs = [], [], [], [], []
    known = [] if coarse is None else list(coarse.samples)     # the K of ACC_K is from them
    for i, p in enumerate((p1, p1 + math.pi)):
        _step(progress, 0, live.total, f"fine find {i + 1}/2: platform move")
        session.move_to(p)
        armed = gw.arm(session, total, estimator=estimator, moving_points=moving_points,
                       k=gw.best_k(inst, known))
        d = _dwell(session, n, f"fine{i + 1}", live=live, whole_cycles=whole)
        e, smp = _estimate(d, inst, estimator=sw, m=moving_points,
                           clock_hz=session.clock_hz, label=f"fine position {i + 1}")
        entry, acc = gw.check(session, armed, d, position=i + 1,
                              mark0_seq=int(smp.records["seq"][0]), length=len(smp))
        checks.append(entry)
        accs.append(acc)
        known.append(smp)
        ests.append(e)
        dwells.append(d)
        angles.append(platform_angle(smp, plat_cpr=inst.plat_cpr))
        if i == 0:
            live.first_done(e, smp)
    # the final rates with one noise model measured on both dwells
    pairs = estimate_dwells(dwells, inst, estimator=sw, m=moving_points,
                            clock_hz=session.clock_hz, labels=["fine position 1", "fine position 2"])
    ests = [e for e, _ in pairs]
    if estimator == gw.GATEWARE:
        ests = gw.gateware_estimates(ests, [s for _, s in pairs], accs, checks, inst=inst,
                                     clock_hz=session.clock_hz)
    sol = two_position(ests[0].rate, ests[1].rate, p1=angles[0], p2=angles[1],
                       latitude=session.latitude, sigma_w1=ests[0].sigma, sigma_w2=ests[1].sigma,
                       az0_hint=az0)
    return FineFind(solution=sol, estimates=ests, angles=angles, dwells=dwells, live=live,
                    gateware_check=checks, accumulators=accs)


def _check_estimator(estimator: str) -> None:
    """UsageError unless ``estimator`` is one of :data:`host.gateware_check.FIND_ESTIMATORS`
    (:data:`host.estimators.ESTIMATORS` and the board's, "gateware")."""
    if estimator not in gw.FIND_ESTIMATORS:
        raise UsageError(f"unknown estimator {estimator!r}; choose from "
                         f"{sorted(gw.FIND_ESTIMATORS)}")


def compare_estimators(session, dwells, angles, *, az0, moving_points=None):
    """The azimuth of every estimator on the same two :class:`host.dwell.Dwell`:
    ``{name: azimuth}``."""
    out = {}
    for name in est.ESTIMATORS:
        pair = [e for e, _ in estimate_dwells(dwells, session.inst,
                                              estimator=name, m=moving_points,
                                              clock_hz=session.clock_hz)]
        sol = two_position(pair[0].rate, pair[1].rate, p1=angles[0], p2=angles[1],
                           latitude=session.latitude, az0_hint=az0)
        out[name] = sol.azimuth
    return out


def _final_solve(inst, *, latitude, clock_hz, fine, coarse, estimator, moving_points, az0,
                 board=None):
    """The fine pair's rates and, after a coarse find, one weighted solve over every position
    (:func:`host.solvers.joint_solve`), with one noise model pooled over all dwells. ``fine``,
    ``coarse``: the :class:`host.dwell.Dwell` of the fine pair and of the coarse positions; ``az0``:
    the azimuth the find steered by (the branch; None: position 1 at east); ``board``
    (``estimator="gateware"``): ``board(estimates, samples)`` gives the fine pair's rates from
    the board's accumulator (without it: the software moving average of the records). Returns
    ``(solution, fine estimates, fine platform angles, fine samples, coarse estimates)``."""
    dwells = list(fine) + list(coarse)
    labels = ["fine position 1", "fine position 2"] + [
        f"coarse position {i + 1}" for i in range(len(dwells) - 2)]
    pairs = estimate_dwells(dwells, inst, estimator=gw.software_estimator(estimator),
                            m=moving_points, clock_hz=clock_hz, labels=labels)
    ests = [e for e, _ in pairs]
    if board is not None:
        ests[:2] = board(ests[:2], [s for _, s in pairs[:2]])
    angles = [platform_angle(s, plat_cpr=inst.plat_cpr) for _, s in pairs]
    if az0 is None:
        az0 = (math.pi / 2 - angles[0]) % _TWO_PI
    sol = two_position(ests[0].rate, ests[1].rate, p1=angles[0], p2=angles[1],
                       latitude=latitude, sigma_w1=ests[0].sigma, sigma_w2=ests[1].sigma,
                       az0_hint=az0)
    if len(ests) > 2:
        sol = joint_solve(sol, [e.rate for e in ests], angles, [e.sigma for e in ests],
                          latitude=latitude)
    return sol, ests[:2], angles[:2], [s for _, s in pairs[:2]], ests[2:]


def _run_find(session, **options):
    """One whole find on an open session (:func:`_find_and_fine`): the result dict."""
    return _find_and_fine(session, **options)[0]


def _find_and_fine(session: Session, *, estimator: str, samples: int | None,
                   moving_points: int | None, east_angle: float | None,
                   progress: Progress | None, coarse: bool = True,
                   target_sigma: float | None = None,
                   turns: int | None = None) -> tuple[dict[str, Any], FineFind]:
    """One whole find on an open session: the platform homed to its index if the board is not
    (:func:`host.homing.home_session`), the bias table at the find's cycle, the coarse find
    (unless ``east_angle``, rad, says where east is), the fine find and the final solve.
    Returns the result dict (:func:`host.find_result._result`) and the fine find."""
    b = session.board
    coarse_turns, fine_turns = find_turns(estimator, turns, session.inst.turns)
    session.inst = dataclasses.replace(
        session.inst, turns=coarse_turns if east_angle is None else fine_turns)
    inst = session.inst
    b.configure(bias_turns=inst.turns, bias_cpr=inst.bias_cpr, mark_pos=0,
                acc_k=inst.rlg_cpr, bias_mark_timeout=max(10.0, 4 * inst.revolution_time))
    b.set_platform_profile(inst.profile())
    homing = home_session(session)      # before the find's clock: its duration is its own
    t0 = b.board_time()
    b.stream(True)
    session.event("bias_turns", turns=inst.turns)
    if not REGISTERS["BIAS_STATUS"].unpack(b.read_reg("BIAS_STATUS"))["motor_en"]:
        b.bias_start()
        session.event("bias_start")
        session.wait_records(1)     # the table runs (the first revolution is not a sample)
    c = None
    if east_angle is None:
        c = coarse_find(session, estimator=gw.software_estimator(estimator),
                        step=lambda d, n, lb: _step(progress, d, n, lb))
        az0 = c.azimuth
        if fine_turns != inst.turns:    # the half cycle in progress ends during the move
            b.configure(bias_turns=fine_turns)
            session.inst = inst = dataclasses.replace(inst, turns=fine_turns)
            session.event("bias_turns", turns=fine_turns)
        here = session.platform_angle()
        p1 = nearer_of_east_west(az0, here)
        if samples is None and not whole_cycles_for(estimator):   # the paper's: its 48
            samples = fine_samples_for_budget(
                session, coarse=c, elapsed=b.board_time() - t0,
                move_to_east=(p1 - here + math.pi) % _TWO_PI - math.pi, turns=fine_turns)
    else:
        p1 = east_angle
        az0 = (math.pi / 2 - east_angle) % _TWO_PI
    fine = fine_find(session, az0=az0, estimator=estimator, samples=samples,
                     moving_points=moving_points, p1=p1, progress=progress,
                     target_sigma=target_sigma, coarse=c)
    def board(es, smps):            # --estimator gateware: the fine pair's rates, the board's
        return gw.gateware_estimates(es, smps, fine.accumulators, fine.gateware_check,
                                     inst=inst, clock_hz=session.clock_hz)
    sol, ests, angles, smps, coarse_ests = _final_solve(
        inst, latitude=session.latitude, clock_hz=session.clock_hz,
        fine=fine.dwells, coarse=c.dwells if c is not None else (), estimator=estimator,
        moving_points=moving_points, az0=az0,
        board=board if estimator == gw.GATEWARE else None)
    res = _result(sol, ests, angles, session, coarse=c, board_seconds=b.board_time() - t0,
                  dwells=fine.dwells, samples=smps, live=fine.live,
                  coarse_estimates=coarse_ests, gateware=fine.gateware_check, homing=homing)
    session.event("result", azimuth=res["azimuth"], azimuth_sigma=res["azimuth_sigma"],
                  find_duration=res["find_duration"])
    return res, fine


def _samples_of(samples, dwell, inst):
    """Full revolutions per fine position: ``samples``, or ``dwell`` seconds in revolutions of
    the bias table at its rate (None: the find's time budget, or the preset's)."""
    if dwell is not None:
        return max(2, round(dwell / inst.revolution_time))
    return samples


def _find_config(*, estimator, samples, dwell, moving_points, target_sigma, east_angle, arw,
                 turns, **more):
    """``config(instrument)`` for the data file's header: the find's options as given and as
    resolved on the instrument (SI: rad, s; ``arw`` rad/√s; None: not given, the default)."""
    def config(inst):
        coarse_turns, fine_turns = find_turns(estimator, turns, inst.turns)
        revs = _samples_of(samples, dwell, inst)
        whole = whole_cycles_for(estimator)
        return {
            "options": {"estimator": estimator, "samples": samples, "dwell": dwell,
                        "moving_points": moving_points, "target_sigma": target_sigma,
                        "east_angle": east_angle, "arw": arw, "turns": turns, **more},
            "resolved": {
                "estimator": estimator, "moving_points": moving_points,
                "coarse_find": east_angle is None,
                "revolutions_per_position": (2 * fine_turns * _cycles(revs, inst) if whole
                                             and revs else revs),
                "cycles_per_position": (_cycles(revs, inst) if whole and revs else None),
                "whole_cycles": whole,
                "coarse_turns": coarse_turns if east_angle is None else None,
                "fine_turns": fine_turns,
                "revolution_time": inst.revolution_time,
                "noise": "calibration (--arw)" if arw else "measured on the find's dwells"},
            "note": ("revolutions_per_position None: what the find's time budget leaves after "
                     "the coarse find; each dwell_start event says the revolutions it planned"),
        }
    return config
