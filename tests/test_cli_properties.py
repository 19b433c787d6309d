"""Property tests of nf-host's command line (hypothesis, derandomized): generated argument lists and
preset overrides end in a documented exit status with at most one error line, never in a traceback,
an "internal error" or exit 1 (issue 17)."""

import argparse
import json
import math
import re

import pytest
from hypothesis import HealthCheck, assume, given, settings, strategies as st

import host.procedures
import sim.server
from host import cli
from host.cli import main
from sim.preset import PresetError, load_preset

ERROR_LINE = re.compile(r"^nf-host(?: [\w-]+)?: error: ")
PROCEDURES = ("find", "campaign", "sweep", "record", "replay", "allan", "status", "load")
#: Exit statuses of docs/cli.md "Exit status" (1 is a bug; 130/143 need a signal).
BOARD_ERRORS = set(range(3, 12))


def _subcommands():
    """``{name: parser}`` of nf-host's subcommands, from the real parser."""
    action = next(a for a in cli.build_parser()._actions
                  if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _options(parser):
    """``[(option string, takes a value)]`` of a subcommand's parser (help left out)."""
    return sorted((o, a.nargs != 0) for a in parser._actions for o in a.option_strings
                  if o not in ("-h", "--help"))


SUBCOMMANDS = _subcommands()
OPTIONS = {name: _options(p) for name, p in SUBCOMMANDS.items()}


def _preset_keys():
    """``{section.key: value}`` of the paper preset, in its user units."""
    doc = load_preset("paper").to_dict()
    return {f"{s}.{k}": v for s, keys in doc.items() if isinstance(keys, dict)
            for k, v in keys.items()}


PRESET_KEYS = _preset_keys()

# --- values: valid, boundary and garbage ----------------------------------------------------

BOUNDARY = ["0", "1", "-1", "2", "3", "4", "8", "48", "255", "256", "2.5", "85", "85.01", "-90",
            "360", "361", "21600", "1e-9", "1e-300", "1e9", "1e10", "1e300", "-1e300", "1e400",
            "nan", "-nan", "inf", "-inf", "0x10", "0b11", "1_000", "1000000000",
            "99999999999999999999999", "1" + "0" * 400]
GARBAGE = ["", " ", "abc", "-", "--", "=", "==", "°", "28°12′", "28d12m61s", "12°30′15″",
           "１２", "٣", "\u200b", "é", "💥", "\x00", "None", "true", "off", "[1,2]", "[[1,2,3]]",
           "{a=1}", "'x'", "socket://", "socket://127.0.0.1", "socket://127.0.0.1:0",
           "socket://127.0.0.1:1", "socket://[::1", "socket://:5", "rfc2217://h:70000",
           "foo://x", "loop://", "spy:", "ftdi://ftdi:231x/1", "ftdi://nonsense", "/dev/ttyUSB9",
           "paper", "ideal", "nonexistent", "optimal", "moving", "median", "ulx3s-25f",
           "instrument", "127.0.0.1:0", "0.0.0.0:9400", "[::1]:x", "localhost"]
PATHS = ["{tmp}/run.nfr", "{tmp}/record.nfr", "{tmp}/empty.nfr", "{tmp}/missing.nfr",
         "{tmp}/folder", "{tmp}/no/run.nfr", "{tmp}/run.png", "{tmp}/no/run.png", "run.jpg",
         "{tmp}/bad.toml", "{tmp}/preset.toml", "{tmp}/top.bit", "/dev/null", "."]

values = st.one_of(
    st.sampled_from(BOUNDARY), st.sampled_from(GARBAGE), st.sampled_from(PATHS),
    st.integers(-10 ** 12, 10 ** 12).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.text(max_size=8))


#: Values each option takes, to get past the parser to the checks behind it.
VALID = {
    "--latitude": ["28.2", "-33d52m", "0", "85", "-85"], "--preset": ["paper", "ideal", "{tmp}/preset.toml"],
    "--device": ["socket://127.0.0.1:9400", "/dev/ttyUSB0", "ftdi://ftdi:231x/1", "loop://"],
    "--seed": ["0", "7", "0x10"], "--out": ["{tmp}/run.nfr"], "--plot": ["{tmp}/run.png"],
    "--estimator": list(cli.ESTIMATORS), "-N": ["4", "10", "48"], "--samples": ["4", "48"],
    "--dwell": ["8", "10", "100"], "-M": ["1", "3", "16"], "--moving-points": ["3"],
    "--target-sigma": ["10", "0.5"], "--arw": ["1.5e-4", "0.01"], "--turns": ["1", "4", "8"],
    "--east": ["90", "42.75", "-0°00′05″"], "--runs": ["2", "10"], "--step": ["1.002", "-1"],
    "--count": ["3", "10"], "--duration": ["10", "60"], "--angle": ["90", "180"],
    "--board": list(cli.LOAD_BOARDS), "--variant": list(cli.LOAD_VARIANTS),
    "--listen": ["127.0.0.1:0", "9401", "[::1]:0"], "--host": ["127.0.0.1", "::1", "localhost"],
    "--port": ["0", "9400"], "--heading": ["47.25", "359.9"],
}
#: FILE and BITSTREAM words.
POSITIONAL = {"replay": ["{tmp}/record.nfr", "{tmp}/empty.nfr"], "allan": ["{tmp}/record.nfr"],
              "load": ["{tmp}/top.bit"]}


def _setting_text(value):
    """A preset value as --set takes it (TOML-ish: lists as [[1, 0.5, 20.0]])."""
    return json.dumps(value) if isinstance(value, list) else str(value)


@st.composite
def setting_values(draw, key):
    """A value for ``key``: its own, scaled by a boundary factor, or any text."""
    own = PRESET_KEYS.get(key)
    kind = draw(st.integers(0, 3))
    if kind == 0 and own is not None:
        return _setting_text(own)
    if kind == 1 and isinstance(own, (int, float)) and not isinstance(own, bool):
        factor = draw(st.sampled_from([0, -1, 0.5, 2, 1e-9, 1e9, 1e300, -1e300]))
        scaled = own * factor
        return str(int(scaled)) if isinstance(own, int) and abs(scaled) < 1e18 else repr(float(scaled))
    return draw(values)


@st.composite
def settings_pairs(draw):
    """``KEY=VALUE`` of --set: a real preset key (mostly) or a bad one, and a value."""
    key = draw(st.sampled_from(sorted(PRESET_KEYS)) if draw(st.integers(0, 7)) else st.sampled_from(
        ["nosuch.key", "rlg", "rlg.", ".arw", "rlg.arw.x", "RLG.arw", "rlg.nosuch", "bad key"]))
    return f"{key}={draw(setting_values(key))}"


@st.composite
def command_lines(draw):
    """``nf-host`` argv: a subcommand, then options of that subcommand (with a value where they
    take one, sometimes without), --set pairs and stray words, in any order."""
    name = draw(st.sampled_from(sorted(SUBCOMMANDS)))
    argv = [name]
    if name in POSITIONAL and draw(st.booleans()):
        argv.append(draw(st.sampled_from(POSITIONAL[name])))
    elif name == "find" and draw(st.booleans()):
        argv.append("--sim")                              # the usual start of a find
    for _ in range(draw(st.integers(0, 5))):
        kind = draw(st.integers(0, 11))
        if kind <= 7 and OPTIONS[name]:
            option, takes = draw(st.sampled_from(OPTIONS[name]))
            argv.append(option)
            if not takes or not draw(st.integers(0, 15)):   # a value, except now and then
                continue
            if option == "--set":
                argv.append(draw(settings_pairs()))
                continue
            good = VALID.get(option)
            argv.append(draw(st.sampled_from(good) if good and draw(st.booleans()) else values))
        elif kind <= 10 and any(o == "--set" for o, _ in OPTIONS[name]):
            argv += ["--set", draw(settings_pairs())]
        else:
            argv.append(draw(values))                     # a stray word (or a FILE)
    return argv


# --- the checks -----------------------------------------------------------------------------

@pytest.fixture
def scratch(tmp_path, monkeypatch):
    """The files the generated paths name, in the working folder; no $NF_DEVICE."""
    (tmp_path / "record.nfr").write_bytes(b"x")
    (tmp_path / "empty.nfr").write_bytes(b"")
    (tmp_path / "top.bit").write_bytes(b"x")
    (tmp_path / "bad.toml").write_text("[rlg\n")
    (tmp_path / "preset.toml").write_text('base = "paper"\n[rlg]\narw = 2e-4\n')
    (tmp_path / "folder").mkdir()
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("NF_DEVICE", raising=False)
    return tmp_path


def _run(argv, tmp, capsys):
    """``main(argv)`` with ``{tmp}`` resolved: (status, stdout, stderr)."""
    code = main([a.replace("{tmp}", str(tmp)) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _check(code, out, err, allowed, argv):
    said = out + err
    assert "Traceback" not in said and "internal error" not in said, (argv, said)
    assert code in allowed, (argv, code, err)
    if code != 0:                           # one line says what is wrong
        errors = [line for line in err.splitlines() if ERROR_LINE.match(line)]
        assert len(errors) == 1, (argv, err)


@pytest.mark.slow
def test_generated_command_lines(scratch, monkeypatch, capsys):
    """Any argument list: exit 0 or 2 (the procedures are stubs that return at once, so this is
    the parser, the checks across arguments and the preset's validation), never a traceback."""
    calls = []

    def stub(**kwargs):
        calls.append(kwargs)
    for name in PROCEDURES:
        monkeypatch.setattr(host.procedures, name, stub)
    monkeypatch.setattr(sim.server, "serve", stub)

    @settings(max_examples=400, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(argv=command_lines())
    def check(argv):
        code, out, err = _run(argv, scratch, capsys)
        _check(code, out, err, {0, 2}, argv)
    check()
    assert calls                            # some generated lines got through to a procedure


def _known_bug(preset):
    """Preset values the preset accepts but the twin cannot be built from, with an exit 1 or a
    memory blow-up (docs/cli.md "Bad inputs", † rows): skipped until sim/ checks them."""
    r = preset.rlg
    if round(2 * math.pi / r.pulse_equivalent) < 1:          # ZeroDivisionError in build_setup
        return True
    if r.bias_instability and (r.bi_tau_min < 1e-3 or        # flicker terms: MemoryError
                               r.bi_per_decade * math.log10(r.bi_tau_max / r.bi_tau_min) > 1e4):
        return True
    return False


def test_status_of_the_twin_with_generated_settings(scratch, capsys):
    """``status --sim`` with generated --set overrides builds the real twin: exit 0, 2 or a board
    error 3..10, never a traceback; an override the preset refuses is exit 2 before the build."""
    @settings(max_examples=80, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
    @given(pairs=st.lists(settings_pairs(), min_size=1, max_size=3),
           preset=st.sampled_from([None, "paper", "ideal"]),
           seed=st.one_of(st.none(), st.integers(0, 2 ** 64)))
    def check(pairs, preset, seed):
        try:                                # as nf-host parses and loads them
            loaded = load_preset(preset or "paper", dict(cli._setting(p) for p in pairs))
        except (argparse.ArgumentTypeError, PresetError, ValueError, ArithmeticError, TypeError):
            loaded = None                   # refused up front: exit 2 expected
        assume(loaded is None or not _known_bug(loaded))
        argv = ["status", "--sim"] + (["--preset", preset] if preset else []) + (
            ["--seed", str(seed)] if seed is not None else [])
        for p in pairs:
            argv += ["--set", p]
        code, out, err = _run(argv, scratch, capsys)
        _check(code, out, err, {0, 2} | BOARD_ERRORS, argv)
        if loaded is None:
            assert code == 2, (argv, err)
    check()
