"""Results for people and for programs: the human report and the ``--json`` document.

Procedures return their results in SI (a dict, dataclass or named tuple; lists and nested results
allowed). A field's unit is known from its name (``docs/cli.md``), first rule that applies, the
name split at ``_`` into words, a word matching when it begins with one of the rule's:

========================================  =========  ======================  =========================
words                                     kind       human                   JSON keys (SI, user units)
========================================  =========  ======================  =========================
``count``, ``phase``, ``errors``, ``seq``  count      as is                   ``NAME``
``records``, ``samples``, ``cycles`` …
(whole words; also every field of a
result named so)
``rate``, ``adev``, ``mdev``, ``bias``,   rate       ``°/h``                 ``NAME_rad_s``, ``NAME_deg_h``
``drift``
``sigma``                                 sigma      arc-seconds             ``NAME_rad``, ``NAME_arcsec``
``latitude``                              latitude   degrees                 ``NAME_rad``, ``NAME_deg``
``azimuth``, ``heading``                  azimuth    D°M′S.S″ in [0°, 360°)  ``NAME_rad``, ``NAME_deg``, ``NAME_dms``
``angle``                                 angle      ±D°M′S.S″               ``NAME_rad``, ``NAME_deg``, ``NAME_dms``
``duration``, ``dwell``, ``tau``,         seconds    ``s``                   ``NAME`` (s)
``elapsed``
========================================  =========  ======================  =========================

Other fields pass through unchanged (numbers are already SI or dimensionless).
"""

import dataclasses
import enum
import json
import math
import numbers
import sys

from .units import format_dms, format_arcsec, deg, arcsec, deg_per_h, wrap_2pi

__all__ = ["field_kind", "as_mapping", "azimuth_text", "angle_text", "sigma_text", "to_json",
           "dumps", "format_result", "error_json"]

_RATE_WORDS = {"rate", "adev", "mdev", "bias", "drift"}
#: Words of counters and states: a field named with one is a count, whatever else its name
#: says (``bias_count``, ``bias_phase``), and so is every field of a result named with one
#: (``decoder_errors.bias``).
_COUNT_WORDS = {"count", "counts", "counter", "counters", "phase", "errors", "seq", "records",
                "frames", "samples", "cycles", "revolutions", "steps", "reversals", "turns"}


def field_kind(name):
    """The unit kind of a result field from its name: count, rate, sigma, latitude, azimuth,
    angle, seconds or None (see the module docstring). A word matches when it begins with the rule's word
    (``rates``, ``sigma2``, ``headings``)."""
    words = str(name).lower().split("_")

    def has(*stems):
        return any(w.startswith(stem) for w in words for stem in stems)

    if _COUNT_WORDS.intersection(words):
        return "count"
    if has(*_RATE_WORDS):
        return "rate"
    if has("sigma"):
        return "sigma"
    if has("latitude"):
        return "latitude"
    if has("azimuth", "heading"):
        return "azimuth"
    if has("angle"):
        return "angle"
    if has("duration", "dwell", "tau", "elapsed"):
        return "seconds"
    return None


def as_mapping(obj):
    """``obj`` as a dict of its fields if it is a result (dict, dataclass, named tuple, plain
    object), else None."""
    if isinstance(obj, dict):
        return obj
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple) and hasattr(obj, "_asdict"):
        return obj._asdict()
    if hasattr(obj, "__dict__") and not isinstance(obj, (type, enum.Enum, BaseException)) \
            and not callable(obj):
        return {k: v for k, v in vars(obj).items() if not k.startswith("_")}
    return None


def _plain(value):
    """numpy scalars and arrays, tuples -> Python numbers and lists."""
    np = sys.modules.get("numpy")       # not imported for --help: without it there are none
    if np is not None and isinstance(value, np.ndarray):
        return value.tolist()
    if np is not None and isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple) and not hasattr(value, "_asdict"):
        return list(value)
    return value


def _is_number(x):
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def _finite(x):
    return _is_number(x) and math.isfinite(x)


# --- human text ----------------------------------------------------------------------------

def azimuth_text(rad, *, decimals=1):
    """An azimuth (rad) as D°M′S.S″ in [0°, 360°); ``n/a`` if not finite."""
    return format_dms(float(rad), decimals=decimals, wrap=True) if _finite(rad) else "n/a"


def angle_text(rad, *, decimals=1):
    """A signed angle (rad) as ±D°M′S.S″; ``n/a`` if not finite."""
    return format_dms(float(rad), decimals=decimals) if _finite(rad) else "n/a"


def sigma_text(rad, *, decimals=1):
    """A 1σ (rad) in arc-seconds: ``10.3″``; ``n/a`` if not finite."""
    return format_arcsec(float(rad), decimals=decimals) if _finite(rad) else "n/a"


def _human(name, value):
    value = _plain(value)
    if value is None:
        return "-"
    if isinstance(value, list):
        return "[" + ", ".join(_human(name, v) for v in value) + "]"
    kind = field_kind(name)
    if _is_number(value):
        if kind == "azimuth":
            return azimuth_text(value)
        if kind == "angle":
            return angle_text(value)
        if kind == "sigma":
            return sigma_text(value)
        if not _finite(value):
            return "n/a"
        if kind == "latitude":
            return f"{deg(value):.4f}°"
        if kind == "rate":
            return f"{deg_per_h(value):.6g} °/h"
        if kind == "seconds":
            return f"{value:.6g} s"
        if isinstance(value, numbers.Integral):
            return str(int(value))
        return f"{value:.6g}"
    return str(value)


def _find_lines(res):
    """The lines of one find's report (azimuth, its 1σ, headings at the fine positions)."""
    lines = [f"azimuth of the platform zero  {azimuth_text(res.get('azimuth'))}"
             f"  ±{sigma_text(res.get('azimuth_sigma'))} (1σ)"]
    for i, h in enumerate(res.get("headings") or ()):
        h = as_mapping(h) or {}
        pos = h.get("position", i + 1)
        at = f" (platform {azimuth_text(h['platform_angle'])})" if "platform_angle" in h else ""
        lines.append(f"heading at position {pos}{at}  {azimuth_text(h.get('heading'))}"
                     f"  ±{sigma_text(h.get('sigma'))}")
    return lines


def _is_column(value):
    value = _plain(value)
    return isinstance(value, list) and len(value) > 1 and all(_is_number(v) for v in value)


def format_result(command, result, *, counts=False):
    """The human report of ``command``'s result (several lines, no trailing newline);
    ``counts``: every field is a count (the result is a field named with a count word)."""
    res = as_mapping(result)
    if res is None:
        return "" if result is None else _human("", result)
    lines = []
    done = set()
    if "azimuth" in res:
        lines += _find_lines(res)
        done |= {"azimuth", "azimuth_sigma", "headings"}
    for key, value in res.items():
        items = _plain(value)
        if key in done or not isinstance(items, list) or not items or as_mapping(items[0]) is None:
            continue
        done.add(key)
        lines.append(f"{key}:")
        for i, item in enumerate(items, 1):
            sub = as_mapping(item) or {}
            if "azimuth" in sub:
                rest = ", ".join(f"{k} {_human(k, v)}" for k, v in sub.items()
                                 if k not in ("azimuth", "azimuth_sigma", "headings")
                                 and not isinstance(_plain(v), (list, dict)))
                lines.append(f"  {i:3d}  {azimuth_text(sub['azimuth'])}"
                             f"  ±{sigma_text(sub.get('azimuth_sigma'))}" + (f"  ({rest})" if rest else ""))
            else:
                lines.append(f"  {i:3d}  " + ", ".join(f"{k} {_human(k, v)}" for k, v in sub.items()))
    columns = [k for k, v in res.items() if k not in done and _is_column(v)]
    lengths = {len(_plain(res[k])) for k in columns}
    if len(columns) > 1 and len(lengths) == 1:
        done |= set(columns)
        cols = [[_human(k, v) for v in _plain(res[k])] for k in columns]
        widths = [max(len(k), *(len(c) for c in col)) for k, col in zip(columns, cols)]
        lines.append("  ".join(k.rjust(w) for k, w in zip(columns, widths)))
        for row in zip(*cols):
            lines.append("  ".join(c.rjust(w) for c, w in zip(row, widths)))
    rest = [(k, v) for k, v in res.items() if k not in done]
    if rest:
        width = max(len(k) for k, _ in rest)
        for key, value in rest:
            sub = as_mapping(value)
            if sub is not None and not isinstance(value, (list, tuple)):
                lines.append(f"{key}:")
                lines += ["  " + line for line in format_result(
                    command, sub, counts=counts or field_kind(key) == "count").splitlines()]
            else:
                lines.append(f"{key.ljust(width)}  {_human('count' if counts else key, value)}")
    return "\n".join(lines)


# --- JSON ----------------------------------------------------------------------------------

def _json_number(x):
    return x if _finite(x) else None


def _convert(kind, value, fn):
    if isinstance(value, list):
        return [_convert(kind, v, fn) for v in value]
    return fn(value) if _finite(value) else None


_SUFFIXES = {
    "azimuth": (("rad", lambda v: float(wrap_2pi(float(v)))), ("deg", lambda v: deg(float(wrap_2pi(float(v))))),
                ("dms", azimuth_text)),
    "angle": (("rad", float), ("deg", deg), ("dms", angle_text)),
    "sigma": (("rad", float), ("arcsec", arcsec)),
    "latitude": (("rad", float), ("deg", deg)),
    "rate": (("rad_s", float), ("deg_h", deg_per_h)),
}


def _json_value(value, counts=False):
    value = _plain(value)
    sub = as_mapping(value)
    if sub is not None:
        return _json_fields(sub, counts=counts)
    if isinstance(value, list):
        return [_json_value(v) for v in value]
    if _is_number(value):
        return _json_number(value)
    if value is None or isinstance(value, (bool, str)):
        return value
    return str(value)


def _json_fields(res, counts=False):
    out = {}
    for key, value in res.items():
        key = str(key)
        value = _plain(value)
        kind = "count" if counts else field_kind(key)
        numeric = _is_number(value) or value is None or (
            isinstance(value, list) and value and all(_is_number(v) or v is None for v in value))
        if kind in _SUFFIXES and numeric:
            for suffix, fn in _SUFFIXES[kind]:
                out[f"{key}_{suffix}"] = _convert(kind, value, fn)
        else:
            out[key] = _json_value(value, counts=kind == "count")
    return out


def to_json(command, result):
    """The ``--json`` document of ``command``'s result: ``{"command", "ok": true, ...fields}``
    with every field converted by the naming rules."""
    doc = {"command": command, "ok": True}
    res = as_mapping(result)
    if res is not None:
        doc.update(_json_fields(res))
    elif result is not None:
        doc["result"] = _json_value(result)
    return doc


def error_json(command, exc, exit_code):
    """The ``--json`` document of a failed command."""
    return {"command": command, "ok": False,
            "error": {"type": type(exc).__name__, "message": str(exc),
                      "hint": getattr(exc, "hint", "") or "", "exit_code": exit_code}}


def dumps(doc):
    """The JSON text of a document (strict JSON: no NaN)."""
    return json.dumps(doc, ensure_ascii=False, allow_nan=False, indent=2)
