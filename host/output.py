"""Results for people and for programs: the human report and the ``--json`` document.

Procedures return their results in SI (a dict or other mapping, dataclass or named tuple; lists
and nested results allowed). A field's unit is known from its name (``docs/cli.md``), first rule
that applies, the name split at ``_`` into words, a word matching when it begins with one of the
rule's:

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
from collections.abc import Mapping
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
    """``obj`` as a dict of its fields if it is a result (dict, read-only mapping such as
    :class:`host.results.FindResult`, dataclass, named tuple, plain object), else None."""
    if isinstance(obj, dict):
        return obj
    if isinstance(obj, Mapping):
        return dict(obj)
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


#: Lists longer than this show their first and last values in the human report.
_LONGEST_LIST = 16


def _human(name, value):
    value = _plain(value)
    if value is None:
        return "-"
    if isinstance(value, list):
        if len(value) > _LONGEST_LIST:      # the whole list is in --json
            return ("[" + ", ".join(_human(name, v) for v in value[:4]) + ", …, "
                    + ", ".join(_human(name, v) for v in value[-4:]) + f"] ({len(value)} values)")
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


def _find_lines(command, res):
    """The head of one find's report: the azimuth with its 1σ and where the 1σ comes from (a
    campaign: the mean of its finds, the 1σ of the mean); the summary in words."""
    noise = as_mapping(res.get("noise")) or {}
    if "runs" in res:
        n = len(res["runs"])
        head = (f"mean azimuth of the platform zero over {n} finds  "
                f"{azimuth_text(res.get('azimuth'))}  ±{sigma_text(res.get('azimuth_sigma'))} "
                f"(1σ of the mean, from the spread of the finds)")
    else:
        source = f"; noise {noise['source']}" if noise.get("source") else ""
        head = (f"azimuth of the platform zero  {azimuth_text(res.get('azimuth'))}"
                f"  ±{sigma_text(res.get('azimuth_sigma'))} (1σ{source})")
    lines = [head]
    if res.get("summary"):
        lines.append(str(res["summary"]))
    test = as_mapping(res.get("selftest"))
    if test:                # a self-test board (host.selftest): said first, and what it gave
        lines[:0] = [f"{test.get('note')}."]
        lines.append(f"self-test {'PASSED' if test.get('passed') else 'FAILED'}: emulated azimuth "
                     f"{azimuth_text(test.get('emulated_azimuth'))}, error "
                     f"{angle_text(test.get('error_angle'))} (tolerance "
                     f"±{sigma_text(test.get('tolerance_angle'))}: "
                     f"4σ + the rate table's {sigma_text(test.get('quantisation_angle'), decimals=2)})")
    return lines


def _homing_line(res):
    """The homing record's one line (:func:`host.homing.homing_text`), or None without one."""
    homing = as_mapping(res.get("homing"))
    if homing is None:
        return None
    from .homing import homing_text
    return homing_text(homing)


#: Per-position fields of a find and their column titles in the report's table of positions.
_POSITION_COLUMNS = {"rates": "rate", "rate_sigmas": "rate_sigma", "samples_used": "samples_used",
                     "samples_left_out": "samples_left_out", "left_out_reasons": "left_out",
                     "revolutions_per_position": "revolutions", "cycles_per_position": "cycles",
                     "position_duration": "duration"}


def _table(rows, columns, titles=None):
    """Lines of a table: ``rows`` of mappings, ``columns`` their keys (right-aligned, each cell
    in the unit of its key)."""
    titles = titles or {}
    cells = [[_human(k, r.get(k)) for k in columns] for r in rows]
    heads = [titles.get(k, k) for k in columns]
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(heads)]
    out = ["  " + "  ".join(h.rjust(w) for h, w in zip(heads, widths))]
    out += ["  " + "  ".join(c.rjust(w) for c, w in zip(row, widths)) for row in cells]
    return out


def _positions(res):
    """Lines of the table of fine positions (platform angle, heading, rate and the dwell) and
    the keys shown in it."""
    headings = [as_mapping(h) or {} for h in res.get("headings") or ()]
    n = len(headings)
    keys = [k for k in _POSITION_COLUMNS if isinstance(_plain(res.get(k)), list)
            and len(_plain(res[k])) == n]
    rows = [{"position": h.get("position", i + 1), "platform_angle": h.get("platform_angle"),
             "heading": h.get("heading"), "heading_sigma": h.get("sigma"),
             **{k: _plain(res[k])[i] for k in keys}} for i, h in enumerate(headings)]
    own = any(h.get("sigma") != res.get("azimuth_sigma") for h in headings)   # else the same
    columns = ["position", "platform_angle", "heading", *(["heading_sigma"] if own else []), *keys]
    titles = {"platform_angle": "platform", **_POSITION_COLUMNS}
    return ["fine positions:"] + _table(rows, columns, titles), {"headings", *keys}


def _is_column(value):
    value = _plain(value)
    return isinstance(value, list) and len(value) > 1 and all(_is_number(v) for v in value)


def _is_table(items):
    """A list of results with the same keys and no nested values: shown as a table."""
    rows = [as_mapping(i) for i in items]
    return (all(r is not None for r in rows) and len({tuple(r) for r in rows}) == 1
            and not any(isinstance(_plain(v), (list, dict)) for r in rows for v in r.values()))


def format_result(command, result, *, counts=False):
    """The human report of ``command``'s result (several lines, no trailing newline);
    ``counts``: every field is a count (the result is a field named with a count word)."""
    res = as_mapping(result)
    if res is None:
        return "" if result is None else _human("", result)
    lines = []
    done = set()
    if "azimuth" in res:
        lines += _find_lines(command, res)
        done |= {"azimuth", "azimuth_sigma", "summary", "selftest"}
    homing = _homing_line(res)          # one line after the summary (host.homing)
    if homing is not None:
        lines.append(homing)
        done.add("homing")
    if "azimuth" in res and res.get("headings"):
        more, keys = _positions(res)
        lines += more
        done |= keys
    if res.get("gateware_check"):       # one line (host.gateware_check), the fault loudly
        from .gateware_check import summary_line
        lines.append(summary_line(res["gateware_check"]))
        if res.get("gateware_fault"):
            lines.append(f"WARNING: {res['gateware_fault']}")
        done |= {"gateware_check", "gateware_fault"}
    for key, value in res.items():
        items = _plain(value)
        if key in done or not isinstance(items, list) or not items or as_mapping(items[0]) is None:
            continue
        done.add(key)
        lines.append(f"{key.replace('_', ' ')}:" if key in _TABLE_TITLES else f"{key}:")
        if _is_table(items):
            lines += _table([as_mapping(i) for i in items], list(as_mapping(items[0])),
                            {"platform_angle": "platform"})
            continue
        for i, item in enumerate(items, 1):
            sub = as_mapping(item) or {}
            if "azimuth" in sub:
                rest = ", ".join(f"{k} {_human(k, sub[k])}" for k in _RUN_FIELDS if k in sub)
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
                note = f"  ({_NOTES[key]})" if key in _NOTES else ""
                lines.append(f"{key.ljust(width)}  {_human('count' if counts else key, value)}{note}")
    return "\n".join(lines)


#: What a campaign's report says of each of its finds (besides the azimuth and its 1σ; the
#: whole of each is in ``--json``).
_RUN_FIELDS = ("error_angle", "gyro_bias", "find_duration")
#: Lists of results shown under a title in words.
_TABLE_TITLES = {"coarse_positions"}
#: What a field of a result means, said after its value in the report.
_NOTES = {
    "live_sigma": "the live 1σ of the azimuth at each point a fine dwell could end; the last "
                  "is the final 1σ",
    "spread_sigma": "standard deviation of the finds' azimuths: the spread of one find",
    "rms_reported_sigma": "rms of the 1σ each find reported, to compare with the spread",
    "coarse_azimuth": "the coarse find's, the bias taken as 0",
}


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
