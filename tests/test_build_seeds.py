"""The build's toolchain run and seed sweep (:func:`hdl.build._run_toolchain`) without the real
tools: a fake Yosys, a fake nextpnr (a shell script) that writes a report whose fmax is looked up
from its ``--seed`` (or hangs, or fails, as told), and a fake packer that records which placement
it packed. The sweep must stop at the first seed that reaches the goal, keep the best when none
does (placing it again, so that the packed bitstream is that seed's), skip a seed whose run
hangs past the time limit, and give up cleanly when every run hangs."""

import json
import stat
import subprocess

import pytest

import hdl.build
from hdl.build import NEXTPNR_REPORT, PlaceRouteTimeout, _run_toolchain

CLOCK_MHZ = 100
SEEDS = (1, 2, 3, 4)

FAKE_YOSYS = """#!/bin/sh
echo synthesised > top.json
"""

FAKE_PNR = """#!/bin/sh
# fake nextpnr: fmax from the seed's entry in fmax.json ("hang": never ends, "fail": exit 1);
# remembers the placement made last
seed=""
while [ $# -gt 0 ]; do
    if [ "$1" = "--seed" ]; then seed=$2; fi
    shift
done
echo "$seed" >> runs
fmax=$(python3 -c "import json,sys; print(json.load(open('fmax.json'))[sys.argv[1]])" "$seed")
if [ "$fmax" = "hang" ]; then exec sleep 60; fi
if [ "$fmax" = "fail" ]; then exit 1; fi
echo "{\\"fmax\\": {\\"clk\\": {\\"achieved\\": $fmax, \\"constraint\\": 100.0}}}" > %s
echo "$seed" > placed
"""

FAKE_PACK = """#!/bin/sh
cp placed packed
"""


@pytest.fixture
def tools(tmp_path, monkeypatch):
    """``setup(fmax_by_seed)`` -> the tool environment for a fake build in ``tmp_path``."""
    monkeypatch.setattr(hdl.build, "PNR_TIMEOUT_S", 2)

    def setup(fmax_by_seed):
        for name, text in (("yosys", FAKE_YOSYS), ("pnr", FAKE_PNR % NEXTPNR_REPORT),
                           ("pack", FAKE_PACK)):
            path = tmp_path / name
            path.write_text(text)
            path.chmod(path.stat().st_mode | stat.S_IEXEC)
        (tmp_path / "fmax.json").write_text(
            json.dumps({str(k): v for k, v in fmax_by_seed.items()}))
        (tmp_path / "build_top.sh").write_text(
            '#!/bin/sh\n"$YOSYS" -q top.ys\n'
            '"$NEXTPNR_ECP5" --quiet --timing-allow-fail --seed 1 --report x --json top.json\n'
            '"$ECPPACK" --input top.config --bit top.bit\n')
        return {"YOSYS": str(tmp_path / "yosys"), "NEXTPNR_ECP5": str(tmp_path / "pnr"),
                "ECPPACK": str(tmp_path / "pack")}
    return setup


def _runs(tmp_path):
    return [int(x) for x in (tmp_path / "runs").read_text().split()]


def _sweep(tmp_path, env, goal_mhz=CLOCK_MHZ):
    return _run_toolchain(tmp_path, env, "ecp5", CLOCK_MHZ, seeds=SEEDS, goal_mhz=goal_mhz)


def _achieved(tmp_path):
    return json.loads((tmp_path / NEXTPNR_REPORT).read_text())["fmax"]["clk"]["achieved"]


def test_first_seed_meets_timing(tmp_path, tools):
    env = tools({1: 104.0, 2: 120.0, 3: 90.0, 4: 90.0})
    seed, attempts, error = _sweep(tmp_path, env)
    assert error is None and seed == 1
    assert attempts == [{"seed": 1, "fmax_mhz": 104.0, "timed_out": False}]
    assert (tmp_path / "top.json").exists()           # Yosys ran first
    assert _runs(tmp_path) == [1]
    assert (tmp_path / "packed").read_text().strip() == "1"


def test_stops_at_first_seed_that_meets(tmp_path, tools):
    env = tools({1: 93.0, 2: 99.5, 3: 101.9, 4: 130.0})
    seed, attempts, error = _sweep(tmp_path, env)
    assert error is None and seed == 3
    assert [(a["seed"], a["fmax_mhz"]) for a in attempts] == [(1, 93.0), (2, 99.5), (3, 101.9)]
    assert _runs(tmp_path) == [1, 2, 3]               # seed 4 never tried
    assert (tmp_path / "packed").read_text().strip() == "3"
    assert _achieved(tmp_path) == 101.9


def test_none_meets_keeps_the_best(tmp_path, tools):
    env = tools({1: 93.0, 2: 97.0, 3: 95.0, 4: 94.0})
    seed, attempts, error = _sweep(tmp_path, env)
    assert error is None and seed == 2 and len(attempts) == 4
    assert _runs(tmp_path) == [1, 2, 3, 4, 2]         # the best placed again, last
    assert (tmp_path / "packed").read_text().strip() == "2"
    assert _achieved(tmp_path) == 97.0


def test_goal_above_the_clock(tmp_path, tools):
    """With a goal of 120 MHz a placement that meets the 100 MHz clock is not enough."""
    env = tools({1: 118.0, 2: 112.0, 3: 125.0, 4: 130.0})
    seed, attempts, error = _sweep(tmp_path, env, goal_mhz=120.0)
    assert error is None and seed == 3 and [a["seed"] for a in attempts] == [1, 2, 3]
    assert (tmp_path / "packed").read_text().strip() == "3"


def test_a_hanging_seed_is_skipped(tmp_path, tools):
    """A run past the time limit (nextpnr's router looping) counts as an attempt without fmax;
    the sweep goes on and the report on disk is the kept seed's, not a stale one."""
    env = tools({1: "hang", 2: 97.0, 3: "hang", 4: 95.0})
    seed, attempts, error = _sweep(tmp_path, env)
    assert error is None and seed == 2
    assert [(a["seed"], a["fmax_mhz"], a["timed_out"]) for a in attempts] == [
        (1, None, True), (2, 97.0, False), (3, None, True), (4, 95.0, False)]
    assert _runs(tmp_path) == [1, 2, 3, 4, 2]
    assert (tmp_path / "packed").read_text().strip() == "2"
    assert _achieved(tmp_path) == 97.0


def test_every_seed_hanging_is_an_error(tmp_path, tools):
    env = tools({seed: "hang" for seed in SEEDS})
    with pytest.raises(PlaceRouteTimeout, match="every|seeds"):
        _sweep(tmp_path, env)
    assert _runs(tmp_path) == list(SEEDS)
    assert not (tmp_path / "packed").exists()


def test_a_failing_nextpnr_stops_the_sweep(tmp_path, tools):
    """A tool that fails (e.g. the design does not fit) is reported, not retried."""
    env = tools({1: "fail", 2: 120.0})
    seed, attempts, error = _sweep(tmp_path, env)
    assert isinstance(error, subprocess.CalledProcessError)
    assert seed == 1 and attempts is None
    assert _runs(tmp_path) == [1]


def test_script_without_the_seed_is_refused(tmp_path, tools):
    env = tools({1: 90.0})
    script = tmp_path / "build_top.sh"
    script.write_text(script.read_text().replace("--seed 1 ", ""))
    with pytest.raises(ValueError, match="no '--seed 1'"):
        _sweep(tmp_path, env)


def test_nf_build_reports_a_timeout_without_a_traceback(monkeypatch, capsys):
    """``nf-build`` after every seed ran past the limit: exit 2 and one line that says what to
    do, not a traceback."""
    def timed_out(*args, **kwargs):
        raise PlaceRouteTimeout("nextpnr ran past 720 s on every seed, [1, 2, 3, 4]")
    monkeypatch.setattr(hdl.build, "build", timed_out)
    assert hdl.build.main(["icehx8k-evn", "--variant", "instrument"]) == 2
    err = capsys.readouterr().err
    assert "every seed" in err and "nothing else running" in err and "Traceback" not in err
