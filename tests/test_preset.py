"""Preset loading: unit conversion, overrides, inheritance, errors, round trip."""

import json
import math
import re
import tomllib

import numpy as np
import pytest

from sim.preset import PRESET_DIR, Preset, PresetError, available_presets, load_preset

DEG = math.pi / 180.0
ARCSEC = DEG / 3600.0


def test_shipped_presets():
    assert {"paper", "ideal"} <= set(available_presets())


def test_paper_preset_is_design_section_5():
    p = load_preset("paper")
    assert p.name == "paper"
    assert p.site.latitude == pytest.approx(28.2 * DEG)
    assert p.rlg.pulse_equivalent == pytest.approx(0.6 * ARCSEC)
    # 1.5e-4 deg/sqrt(h) = 1.5e-4 * (pi/180) rad / 60 sqrt(s).
    assert p.rlg.arw == pytest.approx(1.5e-4 * DEG / 60.0)
    assert p.rlg.bias == pytest.approx(0.005 * DEG / 3600.0)
    assert p.rlg.bias_instability == pytest.approx(1e-4 * DEG / 3600.0)
    assert p.table.rate == pytest.approx(math.pi)
    assert p.table.turns == 8
    assert p.table.accel == pytest.approx(5000 * DEG)
    assert p.table.counts_per_rev == 16384
    assert p.platform.counts_per_rev == 2**19     # at most one count per step (emulator)
    assert p.board.clock_hz == 100_000_000
    assert p.procedure.samples_per_position == 48
    assert p.procedure.platform_move_time == 8.0
    assert p.site.earth_rate(0.0) / (DEG / 3600) == pytest.approx(13.256, abs=2e-3)


def test_ideal_preset_has_no_errors():
    p = load_preset("ideal")
    for name in ("scale_factor_error", "scale_factor_asymmetry", "bias", "arw",
                 "bias_instability", "rrw", "lock_in", "quad_skew"):
        assert getattr(p.rlg, name) == 0.0, name
    assert p.platform.graduation == () and p.platform.settle_amplitude == 0.0
    assert p.table.ripple_amplitude == 0.0
    assert p.site.platform_tilt == 0.0 and p.site.axis_elevation == 0.0


def test_to_dict_is_the_file_in_user_units():
    p = load_preset("paper")
    with (PRESET_DIR / "paper.toml").open("rb") as fh:
        raw = tomllib.load(fh)
    d = p.to_dict()
    for section, values in raw.items():
        if not isinstance(values, dict):
            continue
        for key, value in values.items():
            got, want = np.asarray(d[section][key], float), np.asarray(value, float)
            assert got == pytest.approx(want, rel=1e-12), f"{section}.{key}"
    assert d["description"] == raw["description"]
    json.dumps(d)  # plain data for the data files


def test_round_trip():
    p = load_preset("paper", {"rlg.lock_in": "0.1"})
    q = Preset.from_dict(json.loads(json.dumps(p.to_dict())))
    assert q.name == p.name and q.table == p.table and q.board == p.board
    assert np.array(q.platform.graduation) == pytest.approx(np.array(p.platform.graduation))
    assert q.rlg.arw == pytest.approx(p.rlg.arw, rel=1e-15)
    assert q.rlg.lock_in == pytest.approx(0.1 * DEG)


def test_overrides_strings_and_values():
    p = load_preset("paper", {"rlg.arw": "3e-4", "table.turns": "4", "site.latitude": 45,
                              "platform.graduation": "[[1, 2.0, 90.0]]"})
    assert p.rlg.arw == pytest.approx(3e-4 * DEG / 60.0)
    assert p.table.turns == 4 and isinstance(p.table.turns, int)
    assert p.site.latitude == pytest.approx(math.pi / 4)
    assert np.array(p.platform.graduation) == pytest.approx(
        np.array([[1, 2.0 * ARCSEC, math.pi / 2]]))
    # Everything else stays.
    assert p.rlg.bias == load_preset("paper").rlg.bias


@pytest.mark.parametrize("overrides, match", [
    ({"rlg.arww": "1"}, "unknown preset key 'rlg.arww'"),
    ({"rgl.arw": "1"}, "unknown override"),
    ({"arw": "1"}, "unknown override"),
    ({"rlg.arw": "abc"}, "cannot parse"),
    ({"rlg.arw": "true"}, "expected a number"),
    ({"rlg.arw": "-1"}, r"rlg.arw=-1 is outside its range \[0, 1\] deg/sqrt\(h\)"),
    ({"table.turns": "256"}, r"table.turns=256 is outside its range \[1, 255\]"),
    ({"board.clock_hz": "1e30"}, r"board.clock_hz=1e\+30 is outside"),
    ({"platform.graduation": "[[1, nan, 0]]"}, "finite numbers"),
    ({"platform.graduation": "[[1, 4000, 0]]"}, "amplitude=4000 is outside"),
    ({"platform.motor_steps": 10000, "platform.gear_ratio": 10000}, "more than a drive takes"),
    ({"table.turns": "2.5"}, "expected an integer"),
    ({"site.latitude": "100"}, "latitude"),
    ({"rlg.arw": "inf"}, "finite"),
    ({"platform.graduation": "[1, 2]"}, "harmonic"),
])
def test_bad_overrides(overrides, match):
    with pytest.raises(PresetError, match=match):
        load_preset("paper", overrides)


def test_unknown_preset_and_file():
    with pytest.raises(PresetError, match="available"):
        load_preset("no-such-preset")
    with pytest.raises(PresetError, match="no preset file"):
        load_preset("/nonexistent/x.toml")


def test_file_with_base_and_errors(tmp_path):
    child = tmp_path / "child.toml"
    child.write_text('base = "paper"\n[rlg]\narw = 2e-4\n')
    p = load_preset(child)
    assert p.name == "child"
    assert p.rlg.arw == pytest.approx(2e-4 * DEG / 60.0)
    assert p.rlg.bias == load_preset("paper").rlg.bias
    # Keys left out take the error-free defaults.
    partial = tmp_path / "partial.toml"
    partial.write_text("[site]\nlatitude = 10.0\n")
    q = load_preset(partial)
    assert q.site.latitude == pytest.approx(10 * DEG) and q.rlg.arw == 0.0
    bad = tmp_path / "bad.toml"
    bad.write_text("[rlg]\nnoise = 1.0\n")
    with pytest.raises(PresetError, match="unknown preset key 'rlg.noise'"):
        load_preset(bad)
    section = tmp_path / "section.toml"
    section.write_text("[gyro]\narw = 1.0\n")
    with pytest.raises(PresetError, match="unknown preset key"):
        load_preset(section)
    loop = tmp_path / "loop.toml"
    loop.write_text('base = "loop"\n')
    with pytest.raises(PresetError, match="loops"):
        load_preset(loop)
    broken = tmp_path / "broken.toml"
    broken.write_text("[rlg\n")
    with pytest.raises(PresetError, match="not valid TOML"):
        load_preset(broken)


def test_every_value_has_a_range_and_the_shipped_presets_are_within():
    """:data:`sim.preset.LIMITS` covers every numeric key (the graduation has its own), and
    the presets shipped load; a value just beyond either end of a range is refused."""
    from sim.preset import LIMITS, available_presets, _SECTIONS, _section_fields
    keys = {f"{s}.{k}" for s in _SECTIONS for k in _section_fields(s)}
    assert keys - set(LIMITS) == {"platform.graduation"} and set(LIMITS) <= keys
    for name in available_presets():
        load_preset(name)
    for key, (lo, hi) in LIMITS.items():
        if key == "board.seed":
            continue
        step = 1 if isinstance(lo, int) and isinstance(hi, int) else max(abs(hi), 1.0) * 1e-3
        with pytest.raises(PresetError, match=re.escape(key)):
            load_preset("paper", {key: hi + step})
        with pytest.raises(PresetError, match=re.escape(key)):
            load_preset("paper", {key: lo - max(step, abs(lo) * 1e-3)})
