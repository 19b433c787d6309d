"""A self-test board (``VARIANT=selftest``, ``BoardFlag.SELFTEST``): the instrument is emulated on
the board itself (``contract/selftest.py``), so a find on it checks the board, the link and the
host end to end and must give back the emulated azimuth. What the host takes from it: the
emulated instrument (instead of a preset), the truth, and the verdict in the find's result.
"""

from __future__ import annotations

import math
from typing import Any

from contract import selftest as _st

from .session import Instrument

__all__ = ["instrument", "truth", "latitude", "verdict", "TOLERANCE_SIGMAS", "NOTE"]

#: The self-test passes when the find's error is within this many of its reported 1σ plus the
#: rate table's quantisation (``contract.selftest.azimuth_quantisation``).
TOLERANCE_SIGMAS = 4.0
#: What the report says of a find on a self-test board.
NOTE = ("SELF-TEST board: the gyro, table and platform are emulated on the board itself "
        "(contract/selftest.py); this was a check of the board and the host, not a north find")


def instrument(spec: _st.SelftestInstrument = _st.INSTRUMENT, *, arw: float | None = None
               ) -> Instrument:
    """What the host knows of the emulated instrument ``spec`` (``arw``: a calibrated angle
    random walk, rad/sqrt(s); None: measured on the data, as on any board)."""
    return Instrument(q=spec.q, rlg_cpr=float(spec.rlg_cpr), bias_cpr=1 << spec.bias_cpr_log2,
                      turns=spec.turns, plat_cpr=spec.plat_cpr, steps_per_count=1.0,
                      move_time=spec.move_time, samples=spec.samples, arw=float(arw or 0.0),
                      revolution_time=spec.revolution_time)


def truth() -> dict[str, Any]:
    """The session's truth on a self-test board (rad, rad/s), marked as a self-test."""
    return {"true_azimuth": _st.TRUE_AZIMUTH, "true_latitude": _st.LATITUDE,
            "true_bias": _st.BIAS, "selftest": True}


def latitude(given: float | None) -> float:
    """The latitude of a find on a self-test board: the emulated one. ``given`` (rad, from
    ``--latitude``) must be it (within 1e-6 rad) or None; ValueError otherwise."""
    if given is not None and abs(given - _st.LATITUDE) > 1e-6:
        raise ValueError(f"a self-test board emulates latitude {math.degrees(_st.LATITUDE):.4f}°, "
                         f"not {math.degrees(given):.4f}°")
    return _st.LATITUDE


def verdict(*, azimuth: float, sigma: float, bias: float, clock_hz: int | None,
            spec: _st.SelftestInstrument = _st.INSTRUMENT) -> dict[str, Any]:
    """The self-test part of a find's result: the emulated values, the find's errors against
    them, the tolerance (``TOLERANCE_SIGMAS`` × the find's 1σ plus the table's quantisation at
    ``clock_hz``) and whether the error is within it (``passed``)."""
    err = (azimuth - _st.TRUE_AZIMUTH + math.pi) % (2 * math.pi) - math.pi
    quant = _st.azimuth_quantisation(spec, clock_hz) if clock_hz else 0.0
    tol = TOLERANCE_SIGMAS * sigma + quant if math.isfinite(sigma) else math.inf
    return {"emulated_azimuth": _st.TRUE_AZIMUTH, "emulated_latitude": _st.LATITUDE,
            "emulated_bias": _st.BIAS, "error_angle": err, "bias_error": bias - _st.BIAS,
            "quantisation_angle": quant, "tolerance_angle": tol, "passed": bool(abs(err) <= tol),
            "note": NOTE}
