"""nf-host's command line: help of every subcommand, argument checks and exit codes, dispatch in SI
to the procedures (replaced here by fakes), human and JSON output, the progress bar."""

import io
import json
import math
import subprocess
import sys
import types
from pathlib import Path

import pytest

from host import cli, errors, output
from host.cli import main
from host.datafile import DataWriter, read_datafile
from host.progress import Progress

ROOT = Path(__file__).resolve().parent.parent
SUBCOMMANDS = ("find", "campaign", "sweep", "record", "replay", "allan", "status", "load", "sim-board")
ARCSEC = math.radians(1 / 3600)


class Fake:
    """Stands in for host.procedures / sim.server: records the call, returns or raises."""

    def __init__(self, result=None, exc=None):
        self.result, self.exc, self.calls = result, exc, []

    def __call__(self, **kwargs):
        self.calls.append(kwargs)
        if self.exc is not None:
            raise self.exc
        return self.result


@pytest.fixture
def procs(monkeypatch):
    """A fake host.procedures module whose functions are Fake() objects."""
    module = types.ModuleType("host.procedures")
    for name in ("find", "campaign", "sweep", "record", "replay", "allan", "status", "load"):
        setattr(module, name, Fake())
    monkeypatch.setitem(sys.modules, "host.procedures", module)
    monkeypatch.delenv("NF_DEVICE", raising=False)
    return module


def find_result():
    return {"azimuth": math.radians(-0.5), "azimuth_sigma": 10 * ARCSEC,
            "headings": [{"position": 1, "heading": math.radians(90.25), "sigma": 10 * ARCSEC},
                         {"position": 2, "heading": math.radians(270.25), "sigma": 11 * ARCSEC}],
            "latitude": math.radians(28.2), "estimator": "moving", "duration": 200.0}


# --- help ----------------------------------------------------------------------------------

@pytest.mark.parametrize("command", SUBCOMMANDS)
def test_help_of_every_subcommand(command, capsys):
    assert main([command, "--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: nf-host {command}")
    assert "examples:" in out and f"nf-host {command}" in out.split("examples:")[1]


def test_top_level_help_version_and_no_subcommand(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for command in SUBCOMMANDS:
        assert command in out
    for code, name, _ in errors.exit_codes():
        assert f"{code:3d}  {name}" in out
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("nf-host ")
    assert main([]) == cli.EXIT_USAGE


def test_help_imports_no_numerics():
    """``nf-host --help`` loads only the parser (0.14 s on the 2-core machine against 0.43 s
    with numpy): nothing numeric is imported for it."""
    code = ("import sys, contextlib, io\n"
            "from host.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    assert main(['--help']) == 0 and main(['find', '--help']) == 0\n"
            "print(sorted(m for m in ('numpy', 'scipy', 'matplotlib', 'sim', 'hdl') if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_python_m_host():
    proc = subprocess.run([sys.executable, "-m", "host", "find", "--help"], cwd=ROOT,
                          capture_output=True, text=True)
    assert proc.returncode == 0 and "usage: nf-host find" in proc.stdout


# --- argument checks -----------------------------------------------------------------------

@pytest.mark.parametrize("argv, message", [
    (["find", "--sim", "--latitude", "85.01"], "beyond ±85°"),
    (["find", "--sim", "--latitude", "-86"], "beyond ±85°"),
    (["find", "--sim", "--latitude", "north"], "not an angle"),
    (["find", "--sim", "--dwell", "0"], "must be a time > 0 s"),
    (["find", "--sim", "--dwell", "-3"], "must be a time > 0 s"),
    (["campaign", "--sim", "--dwell", "nan"], "not a finite number"),
    (["find", "--sim", "--estimator", "median"], "invalid choice: 'median'"),
    (["find", "--sim", "-N", "10", "-M", "11"], "-M 11 is more than -N 10"),
    (["find", "--sim", "-M", "5"], "-M is the moving average's; the optimal estimator"),
    (["sweep", "--sim", "-N", "0"], "at least 1"),
    (["find", "--sim", "--device", "socket://localhost:9400"], "--sim and --device exclude each other"),
    (["find", "--device", "socket://localhost:9400", "--seed", "3"], "--seed seeds the simulated board"),
    (["find", "--sim", "-N", "48", "--dwell", "96"], "not both"),
    (["find", "--sim", "--target-sigma", "0"], "> 0 arc-seconds"),
    (["find", "--sim", "--plot", "result.jpg"], "FILE.png"),
    (["find", "--sim", "--set", "novalue"], "KEY=VALUE"),
    (["find", "--sim", "--set", "bad key=1"], "bad key"),
    (["sweep", "--sim", "--step", "0"], "must not be 0"),
    (["record", "--sim"], "--duration"),
    (["replay", "/no/such/file.nfr"], "no such file"),
    (["allan"], "needs --duration"),
    (["sim-board", "--port", "70000"], "0..65535"),
    (["load", "--board", "arty"], "invalid choice"),
    (["status", "--sim", "--device", "x"], "exclude each other"),
    (["frobnicate"], "invalid choice"),
    (["status", "--device", "socket://127.0.0.1"], "needs a host and a port in 1..65535"),
    (["status", "--device", "socket://127.0.0.1:99999"], "needs a host and a port in 1..65535"),
    (["status", "--device", "socket://:5"], "needs a host and a port"),
    (["find", "--latitude", "28", "--device", "socket://h:abc"], "needs a host and a port"),
    (["status", "--device", "foo://bar"], "unknown scheme 'foo'"),
    (["find", "--sim", "-N", "1000000000"], "longer than 24 h; give --yes"),
    (["campaign", "--sim", "--runs", "1000", "--dwell", "100"], "give --yes"),
    (["status", "--sim", "--plot", "st.png"], "unrecognized arguments: --plot"),
])
def test_bad_arguments(argv, message, procs, capsys):
    assert main(argv) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert message in err and "usage: nf-host" in err
    assert not any(getattr(procs, name).calls for name in ("find", "campaign", "sweep", "record"))


def test_file_arguments(procs, tmp_path, capsys):
    existing = tmp_path / "old.nfr"
    existing.write_bytes(b"x")
    assert main(["find", "--sim", "--out", str(existing)]) == 2
    assert "never overwritten" in capsys.readouterr().err
    assert main(["find", "--sim", "--out", str(tmp_path / "no" / "run.nfr")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["allan", str(existing), "--sim"]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(["allan", str(existing), "--duration", "10"]) == 2
    assert main(["replay", str(existing), "--east", "90"]) == 2
    assert not procs.allan.calls and not procs.find.calls


@pytest.mark.parametrize("text, degrees", [("85", 85.0), ("-85", -85.0), ("28.2", 28.2),
                                           ("28°12′", 28.2), ("-33d52m", -(33 + 52 / 60))])
def test_latitude_accepted(text, degrees, procs):
    assert main(["find", "--sim", f"--latitude={text}"]) == 0
    assert procs.find.calls[0]["latitude"] == pytest.approx(math.radians(degrees), abs=1e-15)


# --- dispatch ------------------------------------------------------------------------------

def test_find_gets_si_keywords(procs, tmp_path):
    procs.find.result = find_result()
    out, plot = tmp_path / "run.nfr", tmp_path / "run.png"
    argv = ["find", "--sim", "--latitude", "28.2", "--seed", "5", "--preset", "paper",
            "--set", "rlg.arw=2e-4", "--set", "table.turns=8", "--set", "site.zero_azimuth=12.5",
            "--set", "board.seed=3", "-N", "48", "-M", "15", "--target-sigma", "10",
            "--east", "90°30′", "--estimator", "moving", "--arw", "1.5e-4", "--turns", "2",
            "--out", str(out), "--plot", str(plot)]
    assert main(argv) == 0
    (kw,) = procs.find.calls
    progress = kw.pop("progress")
    assert hasattr(progress, "step") and not progress.enabled      # stdout is not a terminal
    assert kw == {
        "device": None, "sim": True, "preset": "paper", "seed": 5,
        "settings": {"rlg.arw": 2e-4, "table.turns": 8, "site.zero_azimuth": 12.5, "board.seed": 3},
        "latitude": pytest.approx(math.radians(28.2), abs=1e-15),
        "estimator": "moving", "samples": 48, "moving_points": 15, "dwell": None,
        "target_sigma": pytest.approx(10 * ARCSEC, rel=1e-12),
        "east_angle": pytest.approx(math.radians(90.5), abs=1e-15),
        "arw": pytest.approx(1.5e-4 * math.pi / 180 / 60, rel=1e-12), "turns": 2,
        "out": str(out), "plot": str(plot)}


def test_other_subcommands_dispatch(procs, tmp_path, monkeypatch):
    data = tmp_path / "d.nfr"
    DataWriter(data).close()
    monkeypatch.setenv("NF_DEVICE", "socket://127.0.0.1:9400")
    assert main(["campaign", "--runs", "3", "--dwell", "100"]) == 0
    kw = procs.campaign.calls[0]
    assert kw["runs"] == 3 and kw["dwell"] == 100.0 and kw["device"] == "socket://127.0.0.1:9400"
    assert kw["estimator"] == "optimal" and kw["samples"] is None
    assert main(["sweep", "--sim"]) == 0
    kw = procs.sweep.calls[0]
    assert kw["step_angle"] == pytest.approx(math.radians(1.002 / 60), rel=1e-12) and kw["count"] == 10
    assert kw["device"] is None and kw["sim"] is True
    assert main(["sweep", "--sim", "--step", "-2.5", "--count", "4"]) == 0
    assert procs.sweep.calls[1]["step_angle"] == pytest.approx(-math.radians(2.5 / 60), rel=1e-12)
    assert main(["record", "--sim", "--duration", "60", "--angle", "180"]) == 0
    kw = procs.record.calls[0]
    assert kw["duration"] == 60.0 and kw["angle"] == pytest.approx(math.pi)
    assert main(["replay", str(data), "--recover", "--latitude", "45", "-M", "3"]) == 0
    kw = procs.replay.calls[0]
    assert kw["file"] == str(data) and kw["recover"] is True and kw["moving_points"] == 3
    assert kw["latitude"] == pytest.approx(math.pi / 4) and "device" not in kw and "east_angle" not in kw
    assert main(["allan", str(data)]) == 0
    assert procs.allan.calls[0]["file"] == str(data) and "device" not in procs.allan.calls[0]
    assert main(["allan", "--sim", "--duration", "3600"]) == 0
    assert procs.allan.calls[1]["duration"] == 3600.0 and procs.allan.calls[1]["sim"] is True
    assert main(["status", "--sim", "--registers"]) == 0
    assert procs.status.calls[0]["registers"] is True
    assert main(["load", "--board", "icehx8k-evn", "--flash"]) == 0
    kw = procs.load.calls[0]
    assert (kw["bitstream"], kw["board"], kw["variant"], kw["flash"]) == (None, "icehx8k-evn", "instrument", True)


def test_sim_board(monkeypatch, capsys):
    def serve(**kwargs):
        calls.append(kwargs)
        kwargs["ready"]("socket://127.0.0.1:4321")
    calls = []
    import sim.server
    monkeypatch.setattr(sim.server, "serve", serve)
    assert main(["sim-board", "--seed", "3", "--latitude", "28.2", "--heading", "47.25",
                 "--set", "rlg.bias=0.01"]) == 0
    kw = calls[0]
    assert (kw["host"], kw["port"], kw["seed"]) == ("127.0.0.1", cli.DEFAULT_SIM_PORT, 3)
    assert kw["heading"] == pytest.approx(math.radians(47.25)) and kw["settings"] == {"rlg.bias": 0.01}
    assert "socket://127.0.0.1:4321" in capsys.readouterr().out
    assert main(["sim-board", "--port", "0", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == {"command": "sim-board", "ok": True,
                                                   "url": "socket://127.0.0.1:4321"}


def test_choices_match_the_modules():
    from hdl.build import BOARDS, VARIANTS
    from host.estimators import ESTIMATORS
    from host.gateware_check import FIND_ESTIMATORS, GATEWARE
    assert cli.LOAD_BOARDS == tuple(sorted(BOARDS)) and cli.LOAD_VARIANTS == tuple(VARIANTS)
    assert cli.ESTIMATORS == FIND_ESTIMATORS == (*ESTIMATORS, GATEWARE)


# --- exit codes ----------------------------------------------------------------------------

@pytest.mark.parametrize("exc, code", [
    (errors.DataFileError("bad file"), 9), (errors.FindFailed("too few samples"), 10),
    (errors.NoBoard("nothing on USB"), 3), (errors.EStop("e-stop"), 8),
    (errors.GatewareMismatch("hash"), 6), (errors.UsageError("bad"), 2),
])
def test_nf_errors_give_their_exit_codes(exc, code, procs, capsys):
    procs.find.exc = exc
    assert main(["find", "--sim"]) == code
    err = capsys.readouterr().err
    assert f"error: {exc}" in err and f"hint: {exc.hint}" in err
    assert main(["find", "--sim", "--json"]) == code
    doc = json.loads(capsys.readouterr().out)
    assert doc["ok"] is False and doc["error"]["exit_code"] == code
    assert doc["error"]["type"] == type(exc).__name__ and doc["error"]["hint"] == exc.hint


def test_ctrl_c_returns_130_after_the_procedure_saved_its_data(procs, tmp_path, capsys):
    def find(**kwargs):
        with DataWriter(kwargs["out"]) as out:
            out.write_records(bytes(48))
            raise KeyboardInterrupt
    procs.find = find
    path = tmp_path / "cut.nfr"
    assert main(["find", "--sim", "--out", str(path)]) == cli.EXIT_INTERRUPTED
    assert "interrupted" in capsys.readouterr().err
    df = read_datafile(path)
    assert len(df.records) == 1 and df.events[-1]["reason"] == "interrupted"


@pytest.mark.parametrize("argv", [["-v", "find"], ["find", "-v"]])
def test_verbose_logs_the_find_anywhere_on_the_line(argv, capsys):
    """-v before or after the subcommand: the find's steps on stderr (and nothing without)."""
    rest = ["--sim", "--east", "42.75", "-N", "4"]
    assert main(argv + rest) == 0
    err = capsys.readouterr().err
    assert "INFO host.session: dwell_start label=fine1" in err and "platform_move" in err
    assert main(["find"] + rest) == 0
    assert "INFO" not in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["find", "--sim", "--set", "nosuch.key=1"], "unknown override 'nosuch.key'"),
    (["find", "--sim", "--set", "rlg.nosuch=1"], "unknown preset key 'rlg.nosuch'"),
    (["find", "--sim", "--set", "rlg.arw=abc"], "rlg.arw: cannot parse 'abc'"),
    (["find", "--sim", "--set", "rlg.arw=-1"], "rlg.arw=-1 is outside its range [0, 1]"),
    (["find", "--sim", "--set", "board.seed=1.5"], "board.seed: expected an integer"),
    (["find", "--sim", "--set", "table.rate=true"], "table.rate: expected a number"),
    (["find", "--sim", "--set", "site.latitude=95"], "site.latitude=95 is outside its range"),
    (["find", "--sim", "--preset", "nonexistent"], "unknown preset 'nonexistent'"),
    (["sim-board", "--preset", "nonexistent"], "unknown preset 'nonexistent'"),
    (["replay", "x.nfr", "--set", "a.b=1"], "unknown override 'a.b'"),
])
def test_bad_preset_settings(argv, message, procs, capsys):
    """A preset value that is unknown, of the wrong type or out of range: exit 2 with one line
    naming it, before any twin is built (the procedures are never called)."""
    assert main(argv) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not procs.find.calls


def test_preset_the_twin_cannot_be_built_from(capsys):
    """Values each valid alone that the twin cannot be built from: exit 2, no traceback."""
    argv = ["find", "--sim", "--east", "10", "-N", "4", "--set", "table.encoder_lines=1000"]
    assert main(argv) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert "the twin cannot be built from this preset" in err and "power of two" in err
    assert "Traceback" not in err


def test_the_plan_is_said_before_the_find(procs, capsys):
    """One line on stderr before anything runs: the dwells in full revolutions (in whole bias
    cycles for the paper's estimators) and the time; a plan of more than a day runs only with
    --yes; --json prints none."""
    procs.find.result = find_result()
    assert main(["find", "--sim", "-N", "10"]) == 0
    err = capsys.readouterr().err
    assert "plan: a coarse find (2 positions), 2 fine dwells of 10 revolutions (~20 s each)" in err
    assert main(["find", "--sim", "--dwell", "10", "--estimator", "moving"]) == 0
    assert "16 revolutions in whole bias cycles" in capsys.readouterr().err
    assert main(["find", "--sim", "-N", "1000000000", "--yes"]) == 0
    assert len(procs.find.calls) == 3 and "about 1111111.1 h" in capsys.readouterr().err
    assert main(["find", "--sim", "--json"]) == 0
    assert "plan" not in capsys.readouterr().err


def test_bug_gives_1_with_traceback(procs, capsys):
    procs.find.exc = ZeroDivisionError("oops")
    assert main(["find", "--sim"]) == errors.EXIT_INTERNAL
    err = capsys.readouterr().err
    assert "Traceback" in err and "ZeroDivisionError: oops" in err and "internal error" in err


def test_missing_procedure_is_a_clear_error(monkeypatch, capsys):
    module = types.ModuleType("host.procedures")
    monkeypatch.setitem(sys.modules, "host.procedures", module)
    assert main(["find", "--sim"]) == errors.NfError.exit_code
    assert "'find' is not available: host.procedures.find is missing" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "host.procedures", None)        # the module itself is missing
    assert main(["status", "--sim"]) == errors.NfError.exit_code
    assert "'status' is not available" in capsys.readouterr().err


# --- output --------------------------------------------------------------------------------

def test_human_output(procs, capsys):
    procs.find.result = find_result()
    assert main(["find", "--sim"]) == 0
    out = capsys.readouterr().out
    assert "azimuth of the platform zero  359°30′00.0″  ±10.0″ (1σ)" in out
    lines = out.splitlines()
    at = lines.index("fine positions:")
    assert lines[at + 1].split() == ["position", "platform", "heading", "heading_sigma"]
    assert lines[at + 2].split() == ["1", "-", "90°15′00.0″", "10.0″"]
    assert lines[at + 3].split() == ["2", "-", "270°15′00.0″", "11.0″"]
    assert "28.2000°" in out and "200 s" in out


def test_json_output(procs, capsys):
    procs.find.result = find_result()
    assert main(["find", "--sim", "--json"]) == 0
    (kw,) = procs.find.calls
    assert kw["progress"].enabled is False
    doc = json.loads(capsys.readouterr().out)
    assert doc["command"] == "find" and doc["ok"] is True
    assert doc["azimuth_deg"] == pytest.approx(359.5)
    assert doc["azimuth_rad"] == pytest.approx(math.radians(359.5))
    assert doc["azimuth_dms"] == "359°30′00.0″"
    assert doc["azimuth_sigma_arcsec"] == pytest.approx(10.0)
    assert doc["azimuth_sigma_rad"] == pytest.approx(10 * ARCSEC)
    assert [h["heading_deg"] for h in doc["headings"]] == pytest.approx([90.25, 270.25])
    assert [h["sigma_arcsec"] for h in doc["headings"]] == pytest.approx([10.0, 11.0])
    assert doc["latitude_deg"] == pytest.approx(28.2) and doc["duration"] == 200.0


@pytest.mark.parametrize("degrees, text", [
    (359.99999, "0°00′00.0″"),            # 359°59′59.964″ rounds up to 360°, which is 0°
    (359.9999, "359°59′59.6″"),
    (0.0, "0°00′00.0″"),
    (-1e-15, "0°00′00.0″"),
    (-0.5, "359°30′00.0″"),
    (-720.25, "359°45′00.0″"),
    (765.5, "45°30′00.0″"),
    (12 + 34 / 60 + 59.96 / 3600, "12°35′00.0″"),   # seconds carry into the minutes
    (90 + 12.34 / 3600, "90°00′12.3″"),
    (89 + 59 / 60 + 59.95001 / 3600, "90°00′00.0″"),
])
def test_azimuth_text(degrees, text):
    assert output.azimuth_text(math.radians(degrees)) == text


def test_other_angle_texts():
    assert output.angle_text(-math.radians(1 / 60 + 5 / 3600)) == "-0°01′05.0″"
    assert output.sigma_text(10.26 * ARCSEC) == "10.3″"
    assert output.sigma_text(0.04 * ARCSEC) == "0.0″"
    for bad in (float("nan"), float("inf"), None):
        assert output.azimuth_text(bad) == "n/a" and output.sigma_text(bad) == "n/a"


def test_json_conversions():
    import numpy as np
    doc = output.to_json("campaign", {
        "finds": [find_result(), find_result()],
        "azimuth_spread_sigma": np.float64(2 * ARCSEC), "bias_rate": 1e-7, "count": np.int64(2),
        "tau": np.array([1.0, 2.0]), "adev": np.array([1e-7, float("nan")]),
        "platform_angles": [0.0, math.pi], "note": None})
    text = output.dumps(doc)                 # strict JSON: NaN became null
    doc = json.loads(text)
    assert [f["azimuth_deg"] for f in doc["finds"]] == pytest.approx([359.5, 359.5])
    assert doc["azimuth_spread_sigma_arcsec"] == pytest.approx(2.0)
    assert doc["bias_rate_deg_h"] == pytest.approx(1e-7 * 180 / math.pi * 3600)
    assert doc["bias_rate_rad_s"] == 1e-7 and doc["count"] == 2 and doc["tau"] == [1.0, 2.0]
    assert doc["adev_deg_h"][0] == pytest.approx(1e-7 * 180 / math.pi * 3600) and doc["adev_deg_h"][1] is None
    assert doc["platform_angles_deg"] == pytest.approx([0.0, 180.0])
    assert doc["platform_angles_dms"] == ["0°00′00.0″", "180°00′00.0″"]
    assert doc["note"] is None


def test_field_kinds():
    kinds = {"azimuth": "azimuth", "headings": "azimuth", "azimuth_sigma": "sigma", "sigma": "sigma",
             "rate_sigma": "rate", "rates": "rate", "adev": "rate", "latitude": "latitude",
             "platform_angle": "angle", "duration": "seconds", "tau": "seconds",
             "samples": "count", "bias_count": "count", "bias_phase": "count",
             "decoder_errors": "count", "error_angle": "angle", "bias": "rate"}
    assert {k: output.field_kind(k) for k in kinds} == kinds


def test_status_shows_counters_as_counts(capsys):
    """A board's counters are counts in the text and in JSON, not rates (``bias_count`` and
    ``decoder_errors.bias`` have "bias" in their names)."""
    status = {"core": {"bias_count": 5_843_690_000, "bias_phase": 1234,
                       "decoder_errors": {"bias": 3, "rlg": 0}},
              "gyro_bias": 1e-7}
    text = output.format_result("status", status)
    assert "°/h" not in "".join(line for line in text.splitlines() if "gyro_bias" not in line)
    assert "bias_count      5843690000" in text and "bias  3" in text
    doc = output.to_json("status", status)
    assert doc["core"]["bias_count"] == 5_843_690_000 and doc["core"]["bias_phase"] == 1234
    assert doc["core"]["decoder_errors"] == {"bias": 3, "rlg": 0}
    assert doc["gyro_bias_deg_h"] == pytest.approx(1e-7 * 180 / math.pi * 3600)


def test_human_tables():
    text = output.format_result("allan", {"tau": [1.0, 10.0], "adev": [1e-7, 3e-8], "samples": 100})
    lines = text.splitlines()
    assert lines[0].split() == ["tau", "adev"]
    assert lines[1].split() == ["1", "s", "0.0206265", "°/h"]
    assert lines[-1].split() == ["samples", "100"]
    text = output.format_result("campaign", {"finds": [find_result()], "mean_azimuth": 0.0})
    assert "1  359°30′00.0″  ±10.0″" in text and "mean_azimuth  0°00′00.0″" in text


# --- progress ------------------------------------------------------------------------------

def test_progress_bar():
    stream = io.StringIO()
    bar = Progress(stream=stream, enabled=True, width=10, min_interval=0.0)
    assert bar.render(12, 48, "position 1") == "position 1 [##........] 12/48  25%"
    assert bar.render(3.5, None, "settling") == "settling 3.5"
    bar.step(1, 4, "x")
    bar.message("moved")
    bar.step(4, 4, "x")
    bar.close()
    text = stream.getvalue()
    assert "\rx [##........] 1/4  25%" in text and "moved\n" in text
    assert text.endswith("x [##########] 4/4 100%\n")


def test_progress_silent():
    stream = io.StringIO()                 # not a terminal
    bar = Progress(stream=stream)
    assert not bar.enabled
    bar.step(1, 2, "x"); bar.message("m"); bar.close()
    assert stream.getvalue() == ""
    throttled = Progress(stream=stream, enabled=True, min_interval=3600)
    throttled.step(1, 10); throttled.step(2, 10); throttled.step(10, 10)
    assert "1/10" in stream.getvalue() and "2/10" not in stream.getvalue() and "10/10" in stream.getvalue()


def test_a_closed_pipe_is_no_bug():
    """``nf-host status --sim --registers | head -1``: the reader leaves early; nf-host stops
    quietly with 141 (128 + SIGPIPE, as a shell says it), no traceback."""
    proc = subprocess.Popen([sys.executable, "-m", "host", "status", "--sim", "--registers"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()                     # nobody reads
    with proc.stderr:
        err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141, err
    assert "Traceback" not in err and "internal error" not in err
