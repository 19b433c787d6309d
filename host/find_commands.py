"""The subcommands that find north on a board: ``find`` (one find), ``campaign`` (finds in a row
and their spread) and ``sweep`` (fine finds with the platform stepped across east: linearity).
Each opens a session, runs :func:`host.find._run_find` (``find``: :func:`_find_on`, the body of
:func:`host.api.find`) and cleans up (:func:`host.cleanup.finished`) whatever happens.
"""

from __future__ import annotations

import math

import numpy as np

from .session import Session, open_session
from .cleanup import _step, finished, _link_summary
from .find import (fine_find, _run_find, _find_and_fine, _samples_of, _find_config,
                   _check_estimator)
from .results import FindResult, FineFind

_TWO_PI = 2 * math.pi


def _find_on(session: Session, *, estimator: str = "optimal", samples: int | None = None,
             dwell: float | None = None, moving_points: int | None = None,
             target_sigma: float | None = None, east_angle: float | None = None,
             turns: int | None = None) -> tuple[FindResult, FineFind]:
    """One find on the open ``session`` (:func:`host.api.find`'s options), the bias table
    stopped after it, the link's counters in its result; the session stays open. Returns the
    result and the fine find (its live 1σ for the plot)."""
    _check_estimator(estimator)
    res, fine = _find_and_fine(session, estimator=estimator,
                               samples=_samples_of(samples, dwell, session.inst),
                               moving_points=moving_points, east_angle=east_angle,
                               progress=session.progress, target_sigma=target_sigma, turns=turns)
    session.board.bias_stop()
    res["link"] = _link_summary(session)
    return FindResult.from_dict(res), fine


def find(*, device=None, sim=False, preset=None, seed=None, settings=None, latitude=None,
         estimator="optimal", samples=None, moving_points=None, dwell=None, target_sigma=None,
         east_angle=None, arw=None, turns=None, out=None, plot=None,
         progress=None) -> FindResult:
    """One north find; returns the azimuth of the platform zero with its 1σ (a
    :class:`host.results.FindResult`). ``arw``: a calibrated angle random walk, rad/sqrt(s)
    (default: measured on the find's dwells)."""
    _check_estimator(estimator)
    s = open_session(device=device, sim=sim, preset=preset, seed=seed, settings=settings,
                     latitude=latitude, out=out, command="find", progress=progress,
                     arw=arw, config=_find_config(
                         estimator=estimator, samples=samples, dwell=dwell,
                         moving_points=moving_points, target_sigma=target_sigma,
                         east_angle=east_angle, arw=arw, turns=turns))
    with finished(s):
        res, fine = _find_on(s, estimator=estimator, samples=samples, dwell=dwell,
                             moving_points=moving_points, target_sigma=target_sigma,
                             east_angle=east_angle, turns=turns)
    if plot is not None:
        from .plots import plot_live_sigma
        plot_live_sigma(plot, fine.live.trace, target=target_sigma, result=res)
    return res


def campaign(*, runs=10, device=None, sim=False, preset=None, seed=None, settings=None,
             latitude=None, estimator="optimal", samples=None, moving_points=None, dwell=None,
             target_sigma=None, east_angle=None, arw=None, turns=None, out=None, plot=None, progress=None):
    """``runs`` finds in a row on one board (paper Fig. 3): each run's result; their mean
    azimuth with the 1σ of the mean (from their spread); the spread (standard deviation of
    one find) and the rms of the 1σ the finds reported."""
    s = open_session(device=device, sim=sim, preset=preset, seed=seed, settings=settings,
                     latitude=latitude, out=out, command="campaign", progress=progress,
                     arw=arw, config=_find_config(
                         estimator=estimator, samples=samples, dwell=dwell,
                         moving_points=moving_points, target_sigma=target_sigma,
                         east_angle=east_angle, arw=arw, turns=turns, runs=runs))
    with finished(s):
        results = []
        for i in range(runs):
            results.append(_run_find(s, estimator=estimator, samples=_samples_of(samples, dwell, s.inst),
                                     moving_points=moving_points, east_angle=east_angle,
                                     progress=progress, target_sigma=target_sigma,
                                     turns=turns))
        s.board.bias_stop()
        az = np.array([r["azimuth"] for r in results])
        mean = math.atan2(np.sin(az).mean(), np.cos(az).mean()) % _TWO_PI
        dev = (az - mean + math.pi) % _TWO_PI - math.pi
        spread = float(np.std(dev, ddof=1)) if runs > 1 else None
        reported = np.array([r["azimuth_sigma"] for r in results], float)
        out_res = {"runs": results, "azimuth": mean,
                   "azimuth_sigma": spread / math.sqrt(runs) if spread is not None else None,
                   "spread_sigma": spread,
                   "rms_reported_sigma": float(np.sqrt(np.mean(reported ** 2))),
                   "homing": results[0]["homing"]}     # the first find homed, the others did not
        if s.truth:
            out_res["true_azimuth"] = s.truth["true_azimuth"]
        out_res["link"] = _link_summary(s)
    if plot is not None:
        from .plots import plot_campaign
        plot_campaign(plot, out_res)
    return out_res


def sweep(*, step_angle, count, device=None, sim=False, preset=None, seed=None, settings=None,
          latitude=None, estimator="optimal", samples=None, moving_points=None, dwell=None,
          target_sigma=None, east_angle=None, arw=None, turns=None, out=None, plot=None, progress=None):
    """Linearity near east (paper Fig. 5): ``count`` fine finds, the first position stepped by
    ``step_angle`` each time; the measured heading at position 1 against the step number."""
    s = open_session(device=device, sim=sim, preset=preset, seed=seed, settings=settings,
                     latitude=latitude, out=out, command="sweep", progress=progress,
                     arw=arw, config=_find_config(
                         estimator=estimator, samples=samples, dwell=dwell,
                         moving_points=moving_points, target_sigma=target_sigma,
                         east_angle=east_angle, arw=arw, turns=turns, step_angle=step_angle,
                         count=count))
    n = _samples_of(samples, dwell, s.inst)
    with finished(s):
        first = _run_find(s, estimator=estimator, samples=n, moving_points=moving_points,
                          east_angle=east_angle, progress=progress, target_sigma=target_sigma,
                          turns=turns)
        p_east = (math.pi / 2 - first["azimuth"]) % _TWO_PI    # position 1 may have been west
        xs, ys, sig = [], [], []
        for i in range(count):
            _step(progress, i, count, "sweep")
            sol = fine_find(s, az0=first["azimuth"], estimator=estimator, samples=n,
                            moving_points=moving_points, p1=p_east + i * step_angle,
                            target_sigma=target_sigma).solution
            xs.append(i)
            ys.append(((sol.headings[0] - math.pi / 2 + math.pi) % _TWO_PI) - math.pi)
            sig.append(sol.sigma_azimuth)
        s.board.bias_stop()
        x = np.array(xs, float)
        slope, intercept = np.polyfit(x, np.array(ys), 1) if count > 1 else (math.nan, ys[0])
        res = {"steps": xs, "heading_offset_angle": ys, "heading_sigma": sig,
               "step_angle": step_angle, "slope_angle": float(slope),
               "intercept_angle": float(intercept), "homing": first["homing"]}
    if plot is not None:
        from .plots import plot_sweep
        plot_sweep(plot, res)
    return res
