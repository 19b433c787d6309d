"""A board opened for the procedures: what the host knows of the instrument (from the preset), the
latitude, the data file the records go to as they arrive, and, under ``--sim``, the twin's truth.
A session is a context manager: ``with session:`` closes it as the procedures do
(:func:`host.cleanup.finished`)."""

from __future__ import annotations

import contextvars
import logging
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .board import open_board, PlatformProfile
from .errors import NfError, UsageError
from .solvers import MAX_LATITUDE

if TYPE_CHECKING:
    from .board import Board
    from .datafile import DataWriter
    from .progress import Progress

__all__ = ["Instrument", "Session", "open_session", "COMMAND_LINE"]

#: The ``nf-host`` command line that runs the procedures (a list of words; None when they are
#: called from a script): data files record it in their header's ``config``.
COMMAND_LINE = contextvars.ContextVar("nf_command_line", default=None)

_TWO_PI = 2 * math.pi
_log = logging.getLogger("host.session")


def _short(v):
    """A field of an event for the log: floats to 6 digits."""
    return f"{v:.6g}" if isinstance(v, float) else v


@dataclass(frozen=True)
class Instrument:
    """What the host must know of the instrument (from the preset; SI)."""
    q: float                    #: RLG pulse equivalent, rad per count
    rlg_cpr: float              #: nominal RLG counts per table revolution
    bias_cpr: int               #: bias-encoder counts per revolution
    turns: int                  #: revolutions per direction
    plat_cpr: int               #: platform-encoder counts per revolution
    steps_per_count: float      #: platform motor steps per encoder count
    move_time: float            #: duration of a 180° platform move, s
    samples: int                #: default samples per fine position
    #: calibrated angle random walk, rad/sqrt(s) (``--arw``, e.g. from ``nf-host allan``); 0:
    #: measured on the find's own dwells (:mod:`host.noise`). Never the twin's preset: a real
    #: gyro's ARW is not known in advance, and the 1σ must say what the data show.
    arw: float = 0.0
    #: time of one bias-table revolution at its rate, s (the grain of ``--dwell``)
    revolution_time: float = 2.0

    @classmethod
    def from_preset(cls, preset, *, arw=None):
        """What the host knows of the instrument described by ``preset``; ``arw``: a
        calibrated angle random walk, rad/sqrt(s) (None: measured on the data)."""
        r, t, p = preset.rlg, preset.table, preset.platform
        return cls(q=r.pulse_equivalent, rlg_cpr=_TWO_PI / r.pulse_equivalent,
                   bias_cpr=t.counts_per_rev, turns=t.turns, plat_cpr=p.counts_per_rev,
                   steps_per_count=p.steps_per_rev / p.counts_per_rev,
                   move_time=preset.procedure.platform_move_time,
                   samples=preset.procedure.samples_per_position, arw=float(arw or 0.0),
                   revolution_time=_TWO_PI / t.rate)

    def profile(self):
        """A platform profile that turns 180° in about ``move_time``: 1/8 of it ramping each way."""
        steps = self.plat_cpr / 2 * self.steps_per_count
        t_ramp = self.move_time / 8
        v_max = steps / (self.move_time - t_ramp)
        return PlatformProfile(v_max=v_max, v_approach=max(v_max / 50, 10.0),
                               accel=v_max / t_ramp, steps_per_count=self.steps_per_count,
                               tolerance=1, settle=0.2, timeout=4 * self.move_time + 10,
                               follow_steps=max(8, math.ceil(8 * self.steps_per_count)))


class Session:
    """An open board with what the procedures need: instrument description, latitude (rad), the
    data file, the records received, and (under ``--sim``) the twin's truth (``true_azimuth``,
    ``true_latitude``, rad). ``with session:`` (or :meth:`close`) closes it."""

    def __init__(self, board: Board | None, instrument: Instrument, *, latitude: float,
                 truth: dict[str, float] | None = None, writer: DataWriter | None = None,
                 progress: Progress | None = None, clock_hz: int | None = None):
        self.board = board
        self._clock_hz = clock_hz       # without a board (a replay): the file's clock, Hz
        self.inst = instrument
        self.latitude = latitude
        self.truth = truth
        self.writer = writer
        self.progress = progress
        self.parts = []
        self.phase = "start-up"
        self.closed = False             # set by host.cleanup._finish

    def close(self) -> None:
        """Save the records received, close the data file and the board
        (:func:`host.cleanup._finish`); nothing if already closed."""
        from .cleanup import _finish
        _finish(self, None)

    def __enter__(self) -> Session:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        """The clean-up of :func:`host.cleanup.finished`: on an error or Ctrl-C stop the
        platform and the bias table first; the data file's end says why it ended."""
        from .cleanup import _finish
        _finish(self, exc)

    @property
    def clock_hz(self) -> int | None:
        return self._clock_hz if self.board is None else self.board.clock_hz

    def take(self):
        """Records queued by the link since the last call: saved first, then kept."""
        recs = self.board.link.take_records()
        if len(recs):
            if self.writer is not None:
                self.writer.write_records(recs)
            self.parts.append(recs)
        return recs

    def records(self):
        return np.concatenate(self.parts) if self.parts else np.zeros(0, self.board_dtype())

    def board_dtype(self):
        from contract.record import RECORD_DTYPE
        return RECORD_DTYPE

    def event(self, kind, **fields):
        """Note a step of the procedure: in the data file (with the records so far before it)
        and in the log (``-v``)."""
        _log.info("%s %s", kind, " ".join(f"{k}={_short(v)}" for k, v in fields.items()))
        if self.writer is not None:
            self.take()
            self.writer.event(kind, **fields)

    def iter_records(self):
        """Arrays of records as they arrive, each saved (data file) and kept before it is
        yielded; LinkTimeout after 30 s of board time without one."""
        for recs in self.board.iter_records(max_idle=30.0):
            if len(recs):
                if self.writer is not None:
                    self.writer.write_records(recs)
                self.parts.append(recs)
                yield recs

    def wait_records(self, count):
        """Receive until ``count`` more records have arrived; returns them."""
        got = []
        n = 0
        for recs in self.board.iter_records(max_idle=30.0):
            if self.writer is not None and len(recs):
                self.writer.write_records(recs)
            self.parts.append(recs)
            got.append(recs)
            n += len(recs)
            if n >= count:
                break
        got.append(self.take())
        return np.concatenate(got)

    def platform_angle(self):
        """The platform's angle now, rad in [0, 2*pi) (its encoder count)."""
        count = self.board.read_reg("PLAT_COUNT") % self.inst.plat_cpr
        return count / self.inst.plat_cpr * _TWO_PI

    def move_to(self, angle):
        """Turn the platform to ``angle`` (rad); returns the settled encoder position."""
        b = self.board
        target = round((angle % _TWO_PI) / _TWO_PI * self.inst.plat_cpr)
        here = b.read_reg("PLAT_COUNT")
        half = self.inst.plat_cpr // 2
        target = here + ((target - here + half) % self.inst.plat_cpr - half)
        self.event("platform_move", target=target, start=here)
        self.phase = f"the platform move to {math.degrees(angle % _TWO_PI):.3f}°"
        pos = b.move_platform(target, timeout=4 * self.inst.move_time + 20)
        self.take()
        return pos


def open_session(*, device: str | None = None, sim: bool = False,
                 preset: str | os.PathLike[str] | None = None, seed: int | None = None,
                 settings: Mapping[str, Any] | None = None, latitude: float | None = None,
                 out: str | os.PathLike[str] | None = None, command: str = "find",
                 progress: Progress | None = None, arw: float | None = None,
                 config: Callable[[Instrument], dict[str, Any]] | None = None) -> Session:
    """Open the board (real at URL ``device``, or found; or the twin with ``sim``) and the data
    file ``out``; ``preset``: name or TOML path (default "paper"), ``settings`` its overrides
    (``{"section.key": value}``); ``latitude`` in rad (the twin's site by default; a real board
    needs it); ``arw``: a calibrated angle random walk, rad/sqrt(s) (None: measured on the
    find's dwells); ``config(instrument)``: the run's options and resolved configuration for
    the data file's header (with the command line, :data:`COMMAND_LINE`)."""
    from sim.preset import load_preset
    truth = None
    overrides = dict(settings or {})
    if sim:
        from sim.twin import make_board
        try:
            dev = make_board(preset or "paper", seed=seed, overrides=overrides)
        except (ValueError, OverflowError) as exc:      # PresetError is a ValueError
            raise UsageError(f"the twin cannot be built from this preset: {exc}",
                             hint="check the --preset and --set values (docs/presets.md)") from None
        the_preset = dev.model.twin.preset
        truth = {"true_azimuth": dev.model.twin.true_zero_azimuth(),
                 "true_latitude": the_preset.site.latitude}
        if latitude is None:
            latitude = the_preset.site.latitude
        latitude = _check_latitude(latitude)
        board = open_board(device=dev)
    else:
        the_preset = load_preset(preset or "paper", overrides)
        if latitude is not None:
            latitude = _check_latitude(latitude)
        try:
            board = open_board(device)
        except NfError as exc:      # without --latitude that is the first thing to say
            if latitude is None:
                raise _needs_latitude(f"; and the board did not open: {exc}") from None
            raise
    try:                    # the board is closed again if the rest fails (a data file, say)
        if sim:
            inst = Instrument.from_preset(the_preset, arw=arw)
        elif getattr(getattr(board, "info", None), "selftest", False):   # host.selftest
            from . import selftest
            try:
                latitude = selftest.latitude(latitude)
            except ValueError as exc:
                raise UsageError(str(exc), hint="leave out --latitude on a self-test board") from None
            inst, truth = selftest.instrument(arw=arw), selftest.truth()
            _log.warning("%s", selftest.NOTE)
        else:
            if latitude is None:
                raise _needs_latitude("")
            inst = Instrument.from_preset(the_preset, arw=arw)
        writer = None
        if out is not None:
            from .datafile import DataWriter
            conf = {"command_line": COMMAND_LINE.get(), **(config(inst) if config else {})}
            writer = DataWriter(out, command=command, preset=the_preset.to_dict(),
                                board=board.status() if hasattr(board, "status") else None,
                                latitude=latitude, metadata={"truth": truth} if truth else None,
                                config=conf)
    except BaseException:
        board.close()
        raise
    return Session(board, inst, latitude=latitude, truth=truth, writer=writer, progress=progress)


def _needs_latitude(more):
    return UsageError(f"a real board needs --latitude (the site's latitude){more}",
                      hint="give it in degrees, e.g. --latitude 28.2 (north positive); a "
                           "self-test board needs none")


def _check_latitude(latitude):
    """UsageError unless ``latitude`` (rad) is a finite number within ±85°."""
    if latitude is None or not math.isfinite(latitude) or abs(latitude) > MAX_LATITUDE:
        deg = "?" if latitude is None or not math.isfinite(latitude) else f"{math.degrees(latitude):.3f}"
        raise UsageError(f"latitude {deg}° is outside ±{math.degrees(MAX_LATITUDE):g}°: the "
                         "horizontal Earth rate (cos latitude) is too small there to find north",
                         hint="give the site's latitude with --latitude DEG")
    return float(latitude)
