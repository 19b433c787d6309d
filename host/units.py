"""Unit conversions and angle formatting, for the edges of the host (CLI, reports).

Inside the code everything is SI: angles in rad, rates in rad/s, times in s. RLG angles are also
handled in counts (one count = the pulse equivalent ``q``, rad) and times in ticks of the board's
clock (``clock_hz``); :func:`counts_per_tick_to_rad_s` joins the two.
"""

import math
import re

from contract.params import OMEGA_E

__all__ = ["OMEGA_E", "DEG", "ARCMIN", "ARCSEC", "DEG_PER_H", "deg", "from_deg", "arcsec",
           "from_arcsec", "arcmin", "from_arcmin", "deg_per_h", "from_deg_per_h", "wrap_2pi",
           "wrap_pi", "counts_per_tick_to_rad_s", "format_dms", "format_arcsec", "parse_angle"]

#: One degree, rad.
DEG = math.pi / 180.0
#: One arc-minute, rad.
ARCMIN = DEG / 60.0
#: One arc-second, rad.
ARCSEC = DEG / 3600.0
#: One degree per hour, rad/s.
DEG_PER_H = DEG / 3600.0


def deg(rad):
    """rad -> degrees."""
    return rad / DEG


def from_deg(degrees):
    """degrees -> rad."""
    return degrees * DEG


def arcsec(rad):
    """rad -> arc-seconds."""
    return rad / ARCSEC


def from_arcsec(seconds):
    """arc-seconds -> rad."""
    return seconds * ARCSEC


def arcmin(rad):
    """rad -> arc-minutes."""
    return rad / ARCMIN


def from_arcmin(minutes):
    """arc-minutes -> rad."""
    return minutes * ARCMIN


def deg_per_h(rad_s):
    """rad/s -> degrees per hour."""
    return rad_s / DEG_PER_H


def from_deg_per_h(dph):
    """degrees per hour -> rad/s."""
    return dph * DEG_PER_H


def wrap_2pi(angle):
    """An angle (rad, scalar or array) in [0, 2*pi)."""
    out = angle % (2 * math.pi)
    # float rounding can give exactly 2*pi for a tiny negative angle
    if isinstance(out, float):
        return 0.0 if out >= 2 * math.pi else out
    out[out >= 2 * math.pi] = 0.0
    return out


def wrap_pi(angle):
    """An angle (rad, scalar or array) in [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def counts_per_tick_to_rad_s(rate, *, q, clock_hz):
    """RLG counts per clock tick -> rad/s, with ``q`` rad per count and ``clock_hz`` ticks/s."""
    return rate * q * clock_hz


def format_dms(rad, *, decimals=1, wrap=False):
    """``rad`` as degrees, arc-minutes and arc-seconds: ``-12°03′04.5″``.

    ``decimals`` digits of the seconds; ``wrap`` puts the angle in [0°, 360°) first (azimuths).
    Rounding carries into the minutes and degrees (59.96″ at one decimal is 1′00.0″).
    """
    if wrap:
        rad = wrap_2pi(float(rad))
    scale = 10 ** decimals
    total = round(abs(rad) / ARCSEC * scale)          # integer units of 10**-decimals arcsec
    if wrap and total >= 360 * 3600 * scale:
        total -= 360 * 3600 * scale
    d, rest = divmod(total, 3600 * scale)
    m, s = divmod(rest, 60 * scale)
    sign = "-" if rad < 0 and total else ""
    sec_int, sec_frac = divmod(s, scale)
    sec = f"{sec_int:02d}" + (f".{sec_frac:0{decimals}d}" if decimals > 0 else "")
    return f"{sign}{d}°{m:02d}′{sec}″"


def format_arcsec(rad, *, decimals=1):
    """``rad`` in arc-seconds: ``12.3″``."""
    return f"{arcsec(rad):.{decimals}f}″"


_DMS = re.compile(r"""^\s*(?P<sign>[-+])?\s*
    (?P<d>\d+(?:\.\d*)?)\s*(?:°|d|deg)?\s*
    (?:(?P<m>\d+(?:\.\d*)?)\s*(?:′|'|m)\s*)?
    (?:(?P<s>\d+(?:\.\d*)?)\s*(?:″|"|s)\s*)?$""", re.VERBOSE)


def parse_angle(text):
    """Parse ``12.5``, ``12°30′``, ``12d30m15.2s``, ``-0°00′05″`` (degrees if no unit) -> rad."""
    match = _DMS.match(text)
    if not match or (match["m"] is not None or match["s"] is not None) and "." in match["d"]:
        raise ValueError(f"not an angle: {text!r} (e.g. 12.5, 12°30′15″, 12d30m15s)")
    value = float(match["d"]) + float(match["m"] or 0) / 60 + float(match["s"] or 0) / 3600
    for part in ("m", "s"):
        if match[part] is not None and float(match[part]) >= 60:
            raise ValueError(f"{text!r}: minutes and seconds must be below 60")
    return from_deg(-value if match["sign"] == "-" else value)
