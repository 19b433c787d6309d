"""`nf-host find` end to end against the twin: in-process (--sim) and over the loopback TCP server,
the result against the twin's truth, the raw data file and its replay."""

import json
import math
import subprocess
import sys

import pytest

from host.cli import main
from host.coarse import FINE_TURNS
from host.datafile import read_datafile

ARCSEC = math.pi / 180 / 3600


def _json(capsys, argv):
    code = main(argv)
    out = capsys.readouterr().out
    return code, json.loads(out)


def test_find_sim_json_against_truth_and_replay(tmp_path, capsys):
    raw = tmp_path / "find.nfr"
    code, doc = _json(capsys, ["find", "--sim", "--seed", "11", "--json", "--out", str(raw)])
    assert code == 0, doc
    err = (doc["azimuth_rad"] - doc["true_azimuth_rad"] + math.pi) % (2 * math.pi) - math.pi
    sigma = doc["azimuth_sigma_rad"]
    assert 3 * ARCSEC < sigma < 60 * ARCSEC
    assert abs(err) < 4 * sigma
    data = read_datafile(raw)
    assert data.complete and len(data.records) > 100
    assert {"dwell_start", "dwell_end", "platform_move"} <= {e["type"] for e in data.events}
    code, again = _json(capsys, ["replay", str(raw), "--json"])
    assert code == 0, again
    assert again["azimuth_rad"] == pytest.approx(doc["azimuth_rad"], abs=1e-12)
    # what the find did, in words, from its own figures
    revs, secs = doc["revolutions_per_position"], doc["position_duration"]
    assert doc["summary"].startswith("coarse find at 2 positions")
    assert f"{revs[0]} and {revs[1]} revolutions ({secs[0]:.0f} s and {secs[1]:.0f} s)" in doc["summary"]
    assert doc["summary"].endswith(f"; {doc['find_duration']:.0f} s in all")
    # the replay reproduces the live result, the live 1σ included (the link is the live run's)
    assert {k: v for k, v in again.items() if k not in ("command", "link")} == \
        {k: v for k, v in doc.items() if k not in ("command", "link")}
    config = data.header["config"]
    assert config["command_line"][:2] == ["nf-host", "find"]
    assert config["options"]["estimator"] == "optimal" and config["resolved"]["fine_turns"] == FINE_TURNS


def test_find_over_loopback_tcp(capsys):
    """``nf-host sim-board`` in its own process (as users run it), the find over socket://."""
    proc = subprocess.Popen([sys.executable, "-m", "host", "sim-board", "--port", "0", "--seed", "5",
                             "--json"], stdout=subprocess.PIPE, text=True)
    try:
        lines = [proc.stdout.readline()]
        while lines[-1].strip() not in ("}", ""):
            lines.append(proc.stdout.readline())
        url = json.loads("".join(lines))["url"]
        assert url.startswith("socket://127.0.0.1:")
        code, doc = _json(capsys, ["find", "--device", url, "--latitude", "28.2", "--json"])
    finally:
        proc.terminate()
        proc.wait(timeout=30)
        proc.stdout.close()
    assert code == 0, doc
    # Over TCP the served twin runs freely between the host's requests, so which records a dwell
    # holds depends on wall-clock timing: the check is statistical, against the find's own 1σ.
    sigma_deg = doc["azimuth_sigma_arcsec"] / 3600
    assert sigma_deg < 40 / 3600
    assert abs((doc["azimuth_deg"] - 47.25 + 180) % 360 - 180) < 5 * sigma_deg


def test_replay_by_default_as_the_live_find_and_one_layout(tmp_path, capsys):
    """A find with the paper's estimator: its file's header says so, the replay uses it by
    default (and says the same, in the same layout); another estimator is one option away."""
    raw = tmp_path / "moving.nfr"
    argv = ["find", "--sim", "--seed", "4", "--estimator", "moving", "-M", "3", "-N", "16",
            "--out", str(raw)]
    assert main(argv) == 0
    live = capsys.readouterr().out
    assert main(["replay", str(raw)]) == 0
    again = capsys.readouterr().out
    cut = lambda text: text.split("\nlink:")[0].rstrip()    # the link's counters: the live run's
    assert cut(again) == cut(live)
    assert any(line.split() == ["estimator", "moving"] for line in live.splitlines())
    assert read_datafile(raw).header["config"]["resolved"]["cycles_per_position"] == 1
    code, other = _json(capsys, ["replay", str(raw), "--estimator", "ordinary", "--json"])
    assert code == 0 and other["estimator"] == "ordinary"


def test_dwell_seconds_in_revolutions_of_the_presets_table(tmp_path, capsys):
    """``--dwell`` counts the bias table's revolutions at the preset's rate (here 90°/s: 4 s)."""
    raw = tmp_path / "slow.nfr"
    code, doc = _json(capsys, ["find", "--sim", "--seed", "2", "--set", "table.rate=90",
                               "--dwell", "40", "--json", "--out", str(raw)])
    assert code == 0, doc
    assert doc["revolutions_per_position"] == [10, 10]
    assert read_datafile(raw).header["config"]["resolved"]["revolutions_per_position"] == 10
