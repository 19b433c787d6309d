"""Twin presets: every physical parameter of a simulated instrument, loaded from TOML.

A preset file (``sim/presets/<name>.toml`` or any path) holds sections ``site``, ``rlg``,
``table``, ``platform``, ``board`` and ``procedure`` in user units (degrees, arc-seconds, deg/h,
deg/sqrt(h), ppm, ...; see docs/presets.md). Keys left out take the defaults of the dataclasses
(an instrument without errors); ``base = "name"`` starts from another preset. Values are converted
to SI on load; :meth:`Preset.to_dict` gives them back in the file's layout and units.
"""

import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from sim.physics.earth import earth_rate
from sim.physics.platform import PlatformParams
from sim.physics.rlg import RlgParams
from sim.physics.table import TableParams

__all__ = ["PresetError", "SiteParams", "BoardParams", "ProcedureParams", "Preset", "load_preset",
           "with_overrides", "available_presets", "UNITS", "PRESET_DIR"]

_DEG = math.pi / 180.0
_ARCSEC = _DEG / 3600.0

#: Factor from each user unit to SI (value_si = value_user * factor). "harmonics" is special.
UNITS = {
    "1": 1.0, "count": 1.0, "rad": 1.0, "s": 1.0, "Hz": 1.0, "ppm": 1e-6,
    "deg": _DEG, "arcsec": _ARCSEC, "deg/s": _DEG, "deg/s^2": _DEG, "deg/h": _DEG / 3600.0,
    "deg/sqrt(h)": _DEG / 60.0, "deg/h/sqrt(h)": _DEG / 3600.0 / 60.0,
}

#: Folder of the named presets.
PRESET_DIR = Path(__file__).resolve().parent / "presets"

_TOP_KEYS = ("name", "description", "base")


class PresetError(ValueError):
    """A preset that cannot be loaded: unknown name or key, or a bad value."""


def _f(default, unit):
    return field(default=default, metadata={"unit": unit})


@dataclass(frozen=True)
class SiteParams:
    """Where and how the instrument stands, SI."""
    #: Geodetic latitude, rad.
    latitude: float = _f(28.2 * _DEG, "deg")
    #: True azimuth of the platform's zero direction (clockwise from north), rad.
    zero_azimuth: float = _f(0.0, "deg")
    #: Elevation of the sensitive axis above the platform's plane, rad.
    axis_elevation: float = _f(0.0, "arcsec")
    #: Tilt of the platform's rotation axis from the vertical, rad.
    platform_tilt: float = _f(0.0, "arcsec")
    #: Azimuth towards which the platform's axis leans, rad.
    platform_tilt_azimuth: float = _f(0.0, "deg")

    def __post_init__(self):
        if not -math.pi / 2 <= self.latitude <= math.pi / 2:
            raise ValueError("latitude must be within [-90, 90] degrees")

    def earth_rate(self, heading):
        """Earth rate (rad/s) about the sensitive axis at platform-frame ``heading`` (rad)."""
        return earth_rate(latitude=self.latitude, heading=heading, elevation=self.axis_elevation,
                          tilt=self.platform_tilt, tilt_azimuth=self.platform_tilt_azimuth)


@dataclass(frozen=True)
class BoardParams:
    """Simulated board: clock and physics stepping."""
    #: System clock, Hz.
    clock_hz: int = _f(100_000_000, "Hz")
    #: Physics step near reversals and in the RTL bench, s.
    physics_step: float = _f(1e-3, "s")
    #: Longest physics step while the table turns at constant rate, s.
    coarse_step: float = _f(0.1, "s")
    #: Seed of the twin's random generator.
    seed: int = _f(1, "1")

    def __post_init__(self):
        if self.clock_hz <= 0 or not 0 < self.physics_step <= self.coarse_step:
            raise ValueError("need clock_hz > 0 and 0 < physics_step <= coarse_step")


@dataclass(frozen=True)
class ProcedureParams:
    """Defaults of the find procedures."""
    #: Samples (bias-table revolutions) per fine-find position.
    samples_per_position: int = _f(48, "1")
    #: Duration of the platform's 180-degree move, s.
    platform_move_time: float = _f(8.0, "s")

    def __post_init__(self):
        if self.samples_per_position < 2 or not self.platform_move_time > 0:
            raise ValueError("need samples_per_position >= 2 and platform_move_time > 0")


_SECTIONS = {"site": SiteParams, "rlg": RlgParams, "table": TableParams,
             "platform": PlatformParams, "board": BoardParams, "procedure": ProcedureParams}


@dataclass(frozen=True)
class Preset:
    """A complete twin configuration (SI values)."""
    name: str
    description: str = ""
    site: SiteParams = field(default_factory=SiteParams)
    rlg: RlgParams = field(default_factory=RlgParams)
    table: TableParams = field(default_factory=TableParams)
    platform: PlatformParams = field(default_factory=PlatformParams)
    board: BoardParams = field(default_factory=BoardParams)
    procedure: ProcedureParams = field(default_factory=ProcedureParams)

    def to_dict(self):
        """The preset in the TOML layout and user units (plain dict, JSON/TOML-safe)."""
        out = {"name": self.name, "description": self.description}
        for section in _SECTIONS:
            params = getattr(self, section)
            out[section] = {f.name: _to_user(getattr(params, f.name), f) for f in fields(params)}
        return out

    @classmethod
    def from_dict(cls, data, *, name=None):
        """Build a preset from a dict in the layout of :meth:`to_dict` (user units)."""
        data = dict(data)
        unknown = sorted(set(data) - set(_TOP_KEYS) - set(_SECTIONS) - {"base"})
        if unknown:
            raise PresetError(f"unknown preset key(s) {unknown}; expected sections "
                              f"{sorted(_SECTIONS)} and {list(_TOP_KEYS)}")
        if "base" in data:
            raise PresetError("'base' is resolved by load_preset, not by Preset.from_dict")
        kwargs = {}
        for section, cls_ in _SECTIONS.items():
            values = data.get(section, {})
            if not isinstance(values, dict):
                raise PresetError(f"[{section}] must be a table of keys")
            kwargs[section] = _build_section(section, cls_, values)
        preset = cls(name=str(name if name is not None else data.get("name", "custom")),
                     description=str(data.get("description", "")), **kwargs)
        _check_consistency(preset)
        return preset

    def replace(self, **sections):
        """A copy with whole sections replaced (dataclasses.replace)."""
        return replace(self, **sections)


#: The fastest platform step rate a stepper drive takes, steps/s (the paper's 180° move in 8 s
#: is 41 k steps/s).
MAX_STEP_RATE = 1e6


def _check_consistency(preset):
    """PresetError unless the sections fit each other and the board: the platform's 180° move
    within ``procedure.platform_move_time`` at no more than :data:`MAX_STEP_RATE` (and at most
    one step per four clock ticks)."""
    plat, board = preset.platform, preset.board
    cruise = preset.procedure.platform_move_time * 7 / 8          # s, 1/8 ramping
    rate = plat.steps_per_rev / 2 / cruise
    if rate > min(MAX_STEP_RATE, board.clock_hz / 4):
        raise PresetError(
            f"the platform's 180° move in {preset.procedure.platform_move_time:g} s needs "
            f"{rate:.3g} steps/s, more than a drive takes ({MAX_STEP_RATE:.0e}/s): fewer "
            "platform.motor_steps, microsteps or gear_ratio, or a longer "
            "procedure.platform_move_time")


def _section_fields(section):
    return {f.name: f for f in fields(_SECTIONS[section])}


def _to_user(value, f):
    unit = f.metadata["unit"]
    if unit == "harmonics":
        return [[int(h), a / _ARCSEC, p / _DEG] for h, a, p in value]
    if f.type is int:
        return int(value)
    return value / UNITS[unit]


def _parse_text(key, text):
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        raise PresetError(f"{key}: cannot parse {text!r} as a number, boolean or array") from None


#: The range of every preset value, in the preset's units (inclusive): an instrument that can
#: exist and that the twin and the board's registers can hold. A value outside is refused
#: before anything is built (beyond it the twin overflows, runs out of memory or never ends).
LIMITS = {
    "site.latitude": (-90.0, 90.0), "site.zero_azimuth": (-360.0, 360.0),
    "site.axis_elevation": (-36000.0, 36000.0), "site.platform_tilt": (-36000.0, 36000.0),
    "site.platform_tilt_azimuth": (-360.0, 360.0),
    "rlg.pulse_equivalent": (0.01, 100.0), "rlg.scale_factor_error": (-1e4, 1e4),
    "rlg.scale_factor_asymmetry": (-1e3, 1e3), "rlg.bias": (-1000.0, 1000.0),
    "rlg.arw": (0.0, 1.0), "rlg.bias_instability": (0.0, 100.0), "rlg.bi_tau_min": (0.01, 1e6),
    "rlg.bi_tau_max": (0.01, 1e8), "rlg.bi_per_decade": (0.1, 10.0), "rlg.rrw": (0.0, 100.0),
    "rlg.lock_in": (0.0, 10.0), "rlg.adler_band": (2.0, 100.0), "rlg.adler_substep": (0.01, 1.0),
    "rlg.quad_skew": (-0.49, 0.49),
    "table.rate": (10.0, 3600.0), "table.turns": (1, 255), "table.accel": (100.0, 1e6),
    "table.encoder_lines": (16, 1 << 20), "table.index_pos": (0, (1 << 22) - 1),
    "table.ripple_amplitude": (0.0, 100.0), "table.ripple_harmonic": (1, 1024),
    "table.ripple_phase": (-360.0, 360.0), "table.ripple_sectors": (4, 4096),
    "platform.motor_steps": (1, 10000), "platform.microsteps": (1, 256),
    "platform.gear_ratio": (1.0, 10000.0), "platform.encoder_cpr_log2": (10, 24),
    "platform.index_pos": (0, (1 << 24) - 1), "platform.start_angle": (0.0, 360.0),
    "platform.settle_amplitude": (0.0, 3600.0),
    "platform.settle_time_constant": (0.001, 10.0), "platform.settle_frequency": (0.0, 1000.0),
    "board.clock_hz": (10_000_000, 400_000_000), "board.physics_step": (1e-5, 0.01),
    "board.coarse_step": (1e-4, 1.0), "board.seed": (0, (1 << 63) - 1),
    "procedure.samples_per_position": (2, 100000), "procedure.platform_move_time": (1.0, 600.0),
}
#: The range of a graduation entry [harmonic, amplitude (arcsec), phase (deg)].
GRADUATION_LIMITS = ((1, 1024), (0.0, 3600.0), (-360.0, 360.0))


def _in_range(key, value, limits, unit=""):
    lo, hi = limits
    if not lo <= value <= hi:
        unit = {"1": "", "count": " counts"}.get(unit, f" {unit}")
        text = lambda x: str(x) if isinstance(x, int) and abs(x) < 1e12 else f"{x:g}"  # noqa
        raise PresetError(f"{key}={text(value)} is outside its range "
                          f"[{text(lo)}, {text(hi)}]{unit}")


def _from_user(key, value, f):
    """Check a user value for field ``f`` (its type and :data:`LIMITS`) and convert it to SI."""
    unit = f.metadata["unit"]
    if unit == "harmonics":
        if not isinstance(value, (list, tuple)) or not all(
                isinstance(h, (list, tuple)) and len(h) == 3
                and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in h)
                for h in value):
            raise PresetError(f"{key}: expected a list of [harmonic, amplitude_arcsec, phase_deg]")
        for h in value:
            if not all(math.isfinite(x) for x in h) or int(h[0]) != h[0]:
                raise PresetError(f"{key}: {list(h)} needs a whole harmonic and finite numbers")
            for x, limits, what in zip(h, GRADUATION_LIMITS, ("harmonic", "amplitude", "phase")):
                _in_range(f"{key} {what}", x, limits)
        return tuple((int(h), a * _ARCSEC, p * _DEG) for h, a, p in value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PresetError(f"{key}: expected a number, got {value!r}")
    if f.type is int:
        if isinstance(value, float):
            if not value.is_integer():
                raise PresetError(f"{key}: expected an integer, got {value!r}")
            value = int(value)
        if key in LIMITS:
            _in_range(key, value, LIMITS[key], unit)
        return value
    value = float(value)
    if not math.isfinite(value):
        raise PresetError(f"{key}: expected a finite number, got {value!r}")
    if key in LIMITS:
        _in_range(key, value, LIMITS[key], unit)
    return value * UNITS[unit]


def _build_section(section, cls_, values):
    known = _section_fields(section)
    kwargs = {}
    for key, value in values.items():
        if key not in known:
            raise PresetError(f"unknown preset key '{section}.{key}'; [{section}] has "
                              f"{sorted(known)}")
        kwargs[key] = _from_user(f"{section}.{key}", value, known[key])
    try:
        return cls_(**kwargs)
    except ValueError as exc:
        raise PresetError(f"[{section}]: {exc}") from None


def available_presets():
    """Names of the presets shipped in :data:`PRESET_DIR`."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))


def _resolve(name_or_path):
    text = str(name_or_path)
    if isinstance(name_or_path, Path) or text.endswith(".toml") or "/" in text or "\\" in text:
        path = Path(name_or_path)
        if not path.is_file():
            raise PresetError(f"no preset file {str(path)!r}")
        return path
    path = PRESET_DIR / f"{text}.toml"
    if not path.is_file():
        raise PresetError(f"unknown preset {text!r}; available: {available_presets()}")
    return path


def _load_user(name_or_path, chain=()):
    path = _resolve(name_or_path)
    if path.resolve() in chain:
        raise PresetError(f"preset 'base' chain loops at {str(path)!r}")
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise PresetError(f"{str(path)!r} is not valid TOML: {exc}") from None
    data.setdefault("name", path.stem)
    base = data.pop("base", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise PresetError(f"{str(path)!r}: 'base' must be a preset name or path")
    if "/" not in base and not base.endswith(".toml") and (path.parent / f"{base}.toml").is_file():
        base = path.parent / f"{base}.toml"
    merged = _load_user(base, chain + (path.resolve(),))
    for key, value in data.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    return merged


def load_preset(name_or_path, overrides=None):
    """Load a preset by name (``"paper"``, ``"ideal"``) or TOML path, with optional overrides.

    ``overrides`` maps ``"section.key"`` to a value in the preset's user units, either typed or
    a string (parsed as a TOML value: ``"1.5e-4"``, ``"8"``, ``"[[1, 0.5, 30]]"``). Unknown
    names, keys or bad values raise :class:`PresetError`.
    """
    return with_overrides(_load_user(name_or_path), overrides)


def with_overrides(data, overrides):
    """The preset of ``data`` (the layout of :meth:`Preset.to_dict`, e.g. a data file's header)
    with ``overrides`` (as :func:`load_preset`'s) applied; :class:`PresetError` on a bad one."""
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in dict(data).items()}
    for dotted, value in (overrides or {}).items():
        section, _, key = str(dotted).partition(".")
        if section not in _SECTIONS or not key:
            raise PresetError(f"unknown override {dotted!r}; use 'section.key' with a section "
                              f"of {sorted(_SECTIONS)}")
        if key not in _section_fields(section):
            raise PresetError(f"unknown preset key '{dotted}'; [{section}] has "
                              f"{sorted(_section_fields(section))}")
        if isinstance(value, str):
            value = _parse_text(dotted, value)
        data.setdefault(section, {})
        data[section] = {**data[section], key: value}
    return Preset.from_dict(data)
