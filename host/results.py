"""The typed results of a find: :class:`FindResult` (what ``nf-host find`` reports: the dict of
:func:`host.find_result._result`, and the link's counters, with every field typed), its parts
(:class:`Heading`, :class:`CoarsePosition`, :class:`NoiseSummary`), and :class:`FineFind` (what
the east-west fine find, :func:`host.find.fine_find`, hands back). SI throughout: angles in rad,
rates in rad/s, times in s.

``FindResult.to_dict()`` is the result's dict exactly (the same keys in the same order, the same
values): ``--json``, the human report (:mod:`host.output`) and ``docs/cli.md``'s tables are made
from it; :meth:`FindResult.from_dict` reads one back. A FindResult is also a read-only mapping of
that dict (``res["azimuth"]``, ``res.get("live_sigma")``, ``"link" in res``, ``dict(res)``), as
the procedures' results were dicts before it, so scripts that index them keep working.
"""

from __future__ import annotations

import dataclasses
from collections.abc import ItemsView, Iterator, KeysView, Mapping, ValuesView
from dataclasses import dataclass, field
from typing import Any

from .dwell import Dwell
from .estimators import RateEstimate
from .homing import Homing
from .live_sigma import _LiveSigma
from .solvers import TwoPositionSolution

__all__ = ["FindResult", "Heading", "CoarsePosition", "NoiseSummary", "FineFind"]


def _fields_dict(obj: Any) -> dict[str, Any]:
    """The fields of the dataclass ``obj`` in their order, as a dict; a field whose default is
    None is left out while it is None (the result dict has no such key then)."""
    out = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if value is None and f.default is None:
            continue
        out[f.name] = value
    return out


@dataclass(frozen=True)
class Heading:
    """One fine position of a find."""
    position: int                   #: 1 or 2
    platform_angle: float           #: the platform's angle measured there, rad
    heading: float                  #: heading of the gyro's sensitive axis, rad in [0, 2*pi)
    sigma: float | None             #: its 1σ (the azimuth's), rad

    def to_dict(self) -> dict[str, Any]:
        return _fields_dict(self)


@dataclass(frozen=True)
class CoarsePosition:
    """One position of the coarse find."""
    position: int                   #: 1, 2, ...
    platform_angle: float           #: the platform's angle measured there, rad
    rate: float                     #: the rate measured there, rad/s
    rate_sigma: float | None        #: its 1σ, rad/s
    duration: float | None          #: seconds of the samples used (None: no board clock)

    def to_dict(self) -> dict[str, Any]:
        return _fields_dict(self)


@dataclass(frozen=True)
class NoiseSummary:
    """Where the find's 1σ comes from: the noise model, measured on the find's dwells or
    calibrated (``--arw``)."""
    source: str                     #: "measured on the find's dwells" or "calibration (--arw)"
    random_walk_deg_per_sqrt_h: float | None = None   #: angle random walk, °/√h
    reversal_step_counts: float | None = None         #: 1σ of a reversal's lock-in step, counts

    def to_dict(self) -> dict[str, Any]:
        return _fields_dict(self)


@dataclass(frozen=True, kw_only=True, eq=False)
class FindResult(Mapping[str, Any]):
    """One north find's result (``nf-host find``, :func:`host.api.find`, ``host.procedures.find``).

    Angles in rad (azimuths and headings in [0, 2*pi), clockwise from true north), rates in
    rad/s, times in s (board time). The fields with a None default are absent from the dict
    (:meth:`to_dict`) while None. Lists of one value per fine position hold two values (position
    1, then 2). Compared with ``==`` a FindResult is its dict."""
    azimuth: float                  #: azimuth of the platform zero, rad
    azimuth_sigma: float | None     #: its 1σ, rad
    headings: list[Heading]         #: the two fine positions
    estimator: str                  #: the rate estimator (one of host.estimators.ESTIMATORS)
    samples_used: list[int]         #: samples used, per fine position
    samples_left_out: list[int]     #: samples left out, per fine position
    left_out_reasons: list[str]     #: why, per fine position ("none", or "seq_gap 1, ...")
    rates: list[float]              #: rate measured at each fine position, rad/s
    rate_sigmas: list[float | None]  #: their 1σ, rad/s
    gyro_bias: float                #: the gyro's bias, rad/s
    latitude: float                 #: the site's latitude, rad
    turns_each_way: int             #: bias-table revolutions each way during the fine dwells
    noise: NoiseSummary             #: where the 1σ comes from
    #: bias cycles of each fine dwell (a fraction when an optimal dwell ended between cycles)
    cycles_per_position: list[int | float | None] | None = None
    #: [first, last] record of each fine dwell, board time s
    dwell_board_time: list[list[float]] | None = None
    revolutions_per_position: list[int] | None = None   #: full revolutions used per fine dwell
    position_duration: list[float] | None = None        #: seconds of each fine dwell used
    #: the live 1σ of the azimuth at each point a fine dwell could end, rad (the last: the final)
    live_sigma: list[float] | None = None
    target_sigma: float | None = None                   #: ``--target-sigma``, rad
    coarse_azimuth: float | None = None     #: the coarse find's azimuth (bias taken as 0), rad
    coarse_positions: list[CoarsePosition] | None = None    #: the coarse find's positions
    find_duration: float | None = None      #: the whole find, first command to azimuth, s
    #: the homing before the find (host.homing.Homing; its own duration, not in find_duration)
    homing: Homing | None = None
    summary: str                            #: what the find did, in one line
    true_azimuth: float | None = None       #: the twin's true azimuth of the zero, rad
    error_angle: float | None = None        #: azimuth - true_azimuth, rad in [-pi, pi)
    #: on a self-test board (host.selftest.verdict): the emulated azimuth, latitude and bias,
    #: the errors against them, the tolerance and ``passed``; None on any other board
    selftest: dict[str, Any] | None = None
    #: the board's accumulator checked against the host's sums, per fine position
    #: (host.gateware_check): position, status ("match", "mismatch", "not checked"), reason,
    #: samples (its N), m (its M), first_seq (its mark 0)
    gateware_check: list[dict[str, Any]] | None = None
    #: what differs, when a position's check is "mismatch" (a fault of the board)
    gateware_fault: str | None = None
    #: the link's counters (host.cleanup._link_summary): records, frames_ok, crc_errors,
    #: framing_errors, timeouts, corrupt_replies, retries, command_resends, records_missing
    link: dict[str, int] | None = None
    #: any other keys of the dict (after all of the above in the dict), as they are
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The result as the dict ``nf-host`` prints (``--json``, the report): SI values, the
        nested parts as dicts."""
        out = _fields_dict(self)
        out.pop("extra")
        out["headings"] = [h.to_dict() for h in self.headings]
        out["noise"] = self.noise.to_dict()
        if self.coarse_positions is not None:
            out["coarse_positions"] = [c.to_dict() for c in self.coarse_positions]
        if self.homing is not None:
            out["homing"] = self.homing.to_dict()
        if self.link is not None:
            out["link"] = dict(self.link)
        out.update(self.extra)
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> FindResult:
        """The FindResult of a find's result dict (:meth:`to_dict`'s inverse); keys that are not
        fields go to :attr:`extra`. TypeError if a field that every find has is missing."""
        names = {f.name for f in dataclasses.fields(cls)} - {"extra"}
        kw = {k: v for k, v in d.items() if k in names}
        for key, part in (("headings", Heading), ("coarse_positions", CoarsePosition)):
            if kw.get(key) is not None:
                kw[key] = [part(**dict(x)) for x in kw[key]]
        if kw.get("noise") is not None:
            kw["noise"] = NoiseSummary(**dict(kw["noise"]))
        if kw.get("homing") is not None:
            kw["homing"] = Homing.from_dict(dict(kw["homing"]))
        if kw.get("link") is not None:
            kw["link"] = dict(kw["link"])
        return cls(**kw, extra={k: v for k, v in d.items() if k not in names})

    # --- the read-only mapping of to_dict() ---------------------------------------------------

    def __getitem__(self, key: str) -> Any:
        return self.to_dict()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.to_dict())

    def __len__(self) -> int:
        return len(self.to_dict())

    def keys(self) -> KeysView[str]:
        return self.to_dict().keys()

    def items(self) -> ItemsView[str, Any]:
        return self.to_dict().items()

    def values(self) -> ValuesView[Any]:
        return self.to_dict().values()


@dataclass(frozen=True)
class FineFind:
    """What the east-west fine find (:func:`host.find.fine_find`) hands back: the two-position
    solution (azimuth, headings and their 1σ in rad, the gyro's bias in rad/s), the two
    positions' rate estimates (one noise model over both dwells), the platform angles measured
    there (rad), the two dwells as received, the live 1σ (``live.trace``: [(board time s,
    σ rad, position)]; ``live.at_cycles``: σ rad at each point a dwell could end), and the
    board's accumulator on each dwell: its check (``gateware_check``, the result's entries) and
    its registers (``accumulators``, :class:`host.board_values.AccResult`)."""
    solution: TwoPositionSolution
    estimates: list[RateEstimate]
    angles: list[float]
    dwells: list[Dwell]
    live: _LiveSigma
    gateware_check: list[dict[str, Any]] = field(default_factory=list)
    accumulators: list[Any] = field(default_factory=list)
