"""The argument types of ``nf-host`` and their limits: each type converts one argument to SI and
raises ArgumentTypeError with a message for the user (``docs/cli.md``); the constants the parser
and the checks share (estimators, boards, the latitude limit, the longest plan run unasked).
"""

import argparse
import math

from .units import parse_angle, from_arcsec, from_arcmin, deg

PROG = "nf-host"
#: Estimators a find can use (the names of host.gateware_check.FIND_ESTIMATORS, kept here so
#: that the parser loads without numpy): the paper's ordinary and moving averages, the average
#: of the interpolated mark angles, the optimal (GLS) estimator (host.estimators.ESTIMATORS),
#: and the moving average as the board's accumulator computed it.
ESTIMATORS = ("ordinary", "moving", "interpolated", "optimal", "gateware")
DEFAULT_ESTIMATOR = "optimal"
#: Boards and bitstream variants of ``nf-host load`` (as in hdl.build).
LOAD_BOARDS = ("icehx8k-evn", "ulx3s-25f")
LOAD_VARIANTS = ("bringup", "instrument", "selftest")
#: Beyond this latitude (degrees) the horizontal Earth rate is too small to find north.
MAX_LATITUDE_DEG = 85.0
DEFAULT_SIM_PORT = 9400
#: The longest plan (s) a find, campaign or sweep runs without --yes.
LONGEST_UNASKED = 86400.0
#: The find's default time budget, s (host.coarse.FIND_TIME, kept here for the parser), and the
#: time it spends beside its fine dwells, about (the coarse find, the moves), s.
FIND_BUDGET_S = 200.0
FIND_OVERHEAD_S = 33.0
#: Default of --sweep-step: the paper's linearity test, arc-minutes.
DEFAULT_SWEEP_STEP_ARCMIN = 1.002


# --- argument types (each raises ArgumentTypeError with a message for the user) -------------

def _angle(text):
    """An angle within ±360° (beyond is a typo; and an angle of 1e38° puts both positions of a
    find at the same float, a bug's traceback)."""
    try:
        rad = parse_angle(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    if not math.isfinite(rad) or abs(deg(rad)) > 360 + 1e-9:
        raise argparse.ArgumentTypeError("give an angle within ±360°")
    return rad


def _latitude(text):
    try:                        # its own message beyond ±85°, not _angle's ±360°
        rad = parse_angle(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    if not math.isfinite(rad) or abs(deg(rad)) > MAX_LATITUDE_DEG:
        raise argparse.ArgumentTypeError(
            f"latitude {text} is beyond ±{MAX_LATITUDE_DEG:g}°: the horizontal Earth rate "
            "(cos latitude) is too small there to find north")
    return rad


def _float(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value


#: URL schemes of --device besides a serial device path (pyserial's own included).
DEVICE_SCHEMES = ("ftdi", "socket", "rfc2217", "loop", "spy")


def _device(text):
    """A --device URL, checked for what can be checked before opening it: a known scheme, and
    for ``socket://`` a host and a port in 1..65535."""
    from urllib.parse import urlsplit
    if "://" not in text and not text.startswith(("loop:", "spy:")):
        return text                                   # a serial device path
    scheme = text.split(":", 1)[0].lower()
    if scheme not in DEVICE_SCHEMES:
        raise argparse.ArgumentTypeError(
            f"{text}: unknown scheme {scheme!r}; give ftdi://ftdi:231x/1, socket://HOST:PORT "
            "or a serial device path such as /dev/ttyUSB0")
    if scheme in ("socket", "rfc2217"):
        try:
            u = urlsplit(text)
            host, port = u.hostname, u.port
        except ValueError:                  # e.g. socket://[::1 (an unclosed bracket)
            host, port = None, -1
        if not (host or "").strip() or port is None or not 1 <= port <= 65535:
            raise argparse.ArgumentTypeError(
                f"{text}: a {scheme} URL needs a host and a port in 1..65535, e.g. "
                f"{scheme}://127.0.0.1:{DEFAULT_SIM_PORT}")
    return text


def _seconds(text):
    """A time > 0 s and at most 1e9 s (32 years; longer ones overflow the plan's arithmetic)."""
    value = _float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a time > 0 s, not {text}")
    if value > 1e9:
        raise argparse.ArgumentTypeError("must be at most 1e9 s (32 years)")
    return value


def _count(text):
    """A whole number 1..1e9 (more overflows the plan's float arithmetic: a traceback)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, not {value}")
    if value > 10 ** 9:
        raise argparse.ArgumentTypeError("must be at most 1000000000")
    return value


def _seed(text):
    try:
        value = int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, not {value}")
    return value


def _sigma_arcsec(text):
    value = _float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0 arc-seconds, not {text}")
    return from_arcsec(value)


def _arw(text):
    """An angle random walk in (0, 100] °/√h: a gyro noisier than that finds no north (and
    1e300 overflows the noise model: a traceback)."""
    value = _float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0 °/√h, not {text}")
    if value > 100:
        raise argparse.ArgumentTypeError("must be at most 100 °/√h (a gyro that finds north has "
                                         "far less; an RLG 1e-4..1e-2)")
    return value * math.pi / 180 / 60          # rad/sqrt(s)


def _step_arcmin(text):
    """A sweep step, arc-minutes, not 0 and within ±21600′ (one turn; 1e300 puts both positions
    of a find at the same float: a traceback)."""
    value = _float(text)
    if value == 0:
        raise argparse.ArgumentTypeError("the sweep step must not be 0")
    if abs(value) > 21600:
        raise argparse.ArgumentTypeError(f"the sweep step must be within ±21600′ (one turn), "
                                         f"not {value:g}")
    return from_arcmin(value)


def _setting(text):
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, not {text!r}")
    if not all(part.isidentifier() for part in key.split(".")):
        raise argparse.ArgumentTypeError(f"bad key {key!r}: words of letters, digits and _, "
                                         "joined by dots")
    return key, _setting_value(raw.strip())


def _setting_value(raw):
    """``--set`` values: true/false/none, integers, floats, else the text itself."""
    low = raw.lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    if low in ("none", "null"):
        return None
    for conv in (lambda s: int(s, 0), float):
        try:
            return conv(raw)
        except ValueError:
            pass
    return raw


def _png(text):
    if not text.lower().endswith(".png"):
        raise argparse.ArgumentTypeError(f"the plot is written as PNG: give a FILE.png, not {text!r}")
    return text


def _port(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"port must be 0..65535, not {value}")
    return value


#: The fastest pace of ``sim-board --speed``: board seconds per wall-clock second.
MAX_SIM_SPEED = 1e6


def _speed(text):
    """A pace of ``sim-board``, > 0 and at most MAX_SIM_SPEED (beyond that, --fast)."""
    value = _float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a speed factor > 0, not {text}")
    if value > MAX_SIM_SPEED:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_SIM_SPEED:.0f}; for a board "
                                         "as fast as it computes use --fast")
    return value
