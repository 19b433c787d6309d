"""The host's public API for scripts: open the twin or a real board as a session, run a find on
it, get a typed :class:`FindResult`. ``nf-host find`` runs the same find (its procedure,
``host.procedures.find``, is :func:`host.session.open_session` and the body of :func:`find`), so a
script's result is the CLI's for the same board and options. SI throughout: angles in rad, rates
in rad/s, times in s.

::

    import math
    from host import api

    with api.open_twin(seed=3) as session:    # a board: api.open_device(latitude=math.radians(28.2))
        result = api.find(session, dwell=20.0)
    print(math.degrees(result.azimuth), result.azimuth_sigma)

``with session:`` closes the session whatever happens (:func:`host.cleanup.finished`: on an
error or Ctrl-C the platform and the bias table are stopped first; the records received are
saved and the data file closed with the reason). Failures the user can act on raise
:class:`NfError` subclasses (:mod:`host.errors`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

from . import gateware_check as _gw
from .errors import NfError
from .find_commands import _find_on
from .progress import Progress
from .results import CoarsePosition, FindResult, FineFind, Heading, NoiseSummary
from .session import Session, open_session

__all__ = ["open_twin", "open_device", "find", "Session", "FindResult", "Heading",
           "CoarsePosition", "NoiseSummary", "FineFind", "NfError", "ESTIMATOR_NAMES"]

#: The rate estimators a find may use (``estimator=``): "ordinary", "moving", "interpolated"
#: (the paper's), "optimal" (the default) and "gateware" (the moving average as the board's
#: accumulator computed it, :mod:`host.gateware_check`).
ESTIMATOR_NAMES: tuple[str, ...] = tuple(_gw.FIND_ESTIMATORS)

_Path = str | os.PathLike[str]


def open_twin(preset: _Path = "paper", *, seed: int | None = None,
              settings: Mapping[str, Any] | None = None, latitude: float | None = None,
              arw: float | None = None, out: _Path | None = None,
              progress: Progress | None = None) -> Session:
    """The twin (a simulated board, in-process) as an open session, as ``nf-host --sim``.

    ``preset``: a preset's name ("paper", "ideal") or TOML path; ``seed``: the twin's random
    seed (None: a fresh one); ``settings``: overrides of the preset, ``{"section.key": value}``
    in the preset's units (``docs/presets.md``), as ``--set``; ``latitude``: rad (default the
    preset's site); ``arw``: a calibrated angle random walk, rad/√s (None: measured on the
    find's dwells); ``out``: the data file the records are written to as they arrive;
    ``progress``: a :class:`host.progress.Progress` (None: none)."""
    return open_session(sim=True, preset=preset, seed=seed, settings=settings,
                        latitude=latitude, arw=arw, out=out, progress=progress)


def open_device(url: str | None = None, *, latitude: float, preset: _Path = "paper",
                settings: Mapping[str, Any] | None = None, arw: float | None = None,
                out: _Path | None = None, progress: Progress | None = None) -> Session:
    """A real board (or ``nf-host sim-board``) as an open session, as ``nf-host --device``.

    ``url``: ``ftdi://…``, ``socket://host:port``, a tty (None: the first FTDI bridge that
    answers as a north-finder board); ``latitude``: the site's, rad; ``preset``: the instrument's
    description (name or TOML path), ``settings`` its overrides; ``arw``, ``out``, ``progress``:
    as :func:`open_twin`'s. Raises :class:`host.errors.NoBoard` and the like."""
    return open_session(device=url, preset=preset, settings=settings, latitude=latitude,
                        arw=arw, out=out, progress=progress)


def find(session: Session, *, estimator: str = "optimal", samples: int | None = None,
         dwell: float | None = None, moving_points: int | None = None,
         target_sigma: float | None = None, east_angle: float | None = None,
         turns: int | None = None) -> FindResult:
    """One north find on the open ``session``, as ``nf-host find``: the platform homed to its
    index unless the board is homed (``result.homing``, :mod:`host.homing`), the coarse find, the
    east-west fine pair and the final solve; the bias table is stopped after it. The session
    stays open (close it with ``with session:``).

    ``estimator``: one of :data:`ESTIMATOR_NAMES`; ``samples`` (``-N``): full revolutions per
    fine position, or ``dwell`` (``--dwell``): seconds per fine position (neither: what a
    200-s find leaves after its coarse find, with the optimal estimator; else the preset's);
    ``moving_points`` (``-M``): the moving
    average's start points; ``target_sigma`` (``--target-sigma``): end a dwell once the live 1σ
    of the azimuth is at or below it, rad; ``east_angle`` (``--east``): the platform angle of
    east, rad, for the fine find alone (no coarse find); ``turns`` (``--turns``): bias-table
    revolutions each way in the fine dwells. Returns the :class:`FindResult` (azimuth of the
    platform zero and its 1σ, rad, ...)."""
    return _find_on(session, estimator=estimator, samples=samples, dwell=dwell,
                    moving_points=moving_points, target_sigma=target_sigma,
                    east_angle=east_angle, turns=turns)[0]
