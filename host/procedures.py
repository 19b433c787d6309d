"""The north-finding procedures behind ``nf-host``: find, campaign, sweep, record, replay, status,
allan, load; ``nf-host`` calls them here (``host.procedures.<name>``), and so do the tests and the
bench. This module only gathers them; each lives with what it needs:

- :mod:`host.find`: the find algorithm (bias table, coarse find, the east-west fine find, the final
  weighted solve), :mod:`host.live_sigma` (its live 1σ), :mod:`host.find_result` (its result) and
  :mod:`host.results` (the result's types: :class:`FindResult`, :class:`FineFind`);
- :mod:`host.find_commands`: ``find``, ``campaign``, ``sweep``;
- :mod:`host.replay`: ``replay`` (a find recomputed from its data file);
- :mod:`host.recording`: ``record``, ``allan``;
- :mod:`host.device_commands`: ``status``, ``load``;
- :mod:`host.cleanup`: what every procedure does around its session (progress, clean-up on an
  error or Ctrl-C, the link's counters).

Every procedure talks to a board through :class:`host.board.Board`, the same code for the real
board (``--device URL`` or discovery) and for the twin (``--sim``: the board model in-process).
Records are written to the data file (``--out``) as they arrive, before anything is computed from
them. Results are dicts in SI (``host.output`` formats them); a find's is a
:class:`host.results.FindResult`, its typed fields and a read-only mapping of the same dict.
Scripts use :mod:`host.api` (open a twin or a board, run a find on it).

A find: the bias table runs throughout, at a short bias cycle (:mod:`host.coarse`); a coarse find
over two platform positions, then the east-west fine find: the sensitive axis turned to east,
one dwell, a 180° turn, a second dwell; the exact two-position solution with
the two measured platform angles (:func:`host.solvers.two_position`), refined by one weighted
solve over every position, coarse ones included (:func:`host.solvers.joint_solve`).
"""

# The names below are this module's as they always were (imported, and patched, from here).
from .session import Instrument, Session, open_session, _check_latitude  # noqa: F401
from .dwell import (MIN_SAMPLES, Dwell, _samples, _apply, _estimate, _cycles,  # noqa: F401
                    _dwell, estimate_dwells, whole_cycles_for, _ends_here)
from .cleanup import _step, _finish, _link_summary, _safe_stop  # noqa: F401
from .live_sigma import ARCSEC, MIN_SECOND_SHARE, _LiveSigma  # noqa: F401
from .find_result import _result, _summary, _noise_summary  # noqa: F401
from .results import FindResult, FineFind  # noqa: F401
from .find import (fine_find, compare_estimators, _final_solve, _run_find,  # noqa: F401
                   _find_and_fine, _samples_of, _find_config, _check_estimator)
from .find_commands import find, campaign, sweep, _find_on  # noqa: F401
from .replay import (replay, _last_find, _replay_live, _clock_of,  # noqa: F401
                     _dwells_from_events)
from .recording import record, allan, _check_one_angle, _input_rate  # noqa: F401
from .device_commands import status, load, _loader  # noqa: F401

__all__ = ["Instrument", "find", "campaign", "sweep", "record", "replay", "status", "allan", "load",
           "Session", "open_session", "FindResult", "FineFind"]
