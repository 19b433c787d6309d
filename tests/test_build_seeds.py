"""The build's seed sweep (:func:`hdl.build._rerun_seeds`) without the toolchain: a fake nextpnr
(a shell script) writes a report whose fmax is looked up from its ``--seed``, and a fake packer
records which placement it packed. The sweep must stop at the first seed that meets the clock,
keep the best when none does (placing it again, so that the packed bitstream is that seed's),
and leave the first placement alone when it already meets timing."""

import json
import stat

import pytest

from hdl.build import NEXTPNR_REPORT, _rerun_seeds

CLOCK_MHZ = 100

FAKE_PNR = """#!/bin/sh
# fake nextpnr: fmax from the seed's entry in fmax.json; remembers the placement made last
seed=""
while [ $# -gt 0 ]; do
    if [ "$1" = "--seed" ]; then seed=$2; fi
    shift
done
fmax=$(python3 -c "import json,sys; print(json.load(open('fmax.json'))[sys.argv[1]])" "$seed")
echo "{\\"fmax\\": {\\"clk\\": {\\"achieved\\": $fmax, \\"constraint\\": 100.0}}}" > %s
echo "$seed" > placed
echo "$seed" >> runs
"""

FAKE_PACK = """#!/bin/sh
cp placed packed
"""


def _setup(tmp_path, fmax_by_seed):
    for name, text in (("pnr", FAKE_PNR % NEXTPNR_REPORT), ("pack", FAKE_PACK)):
        path = tmp_path / name
        path.write_text(text)
        path.chmod(path.stat().st_mode | stat.S_IEXEC)
    (tmp_path / "fmax.json").write_text(json.dumps({str(k): v for k, v in fmax_by_seed.items()}))
    (tmp_path / "build_top.sh").write_text(
        '#!/bin/sh\n"$YOSYS" -q top.ys\n'
        '"$NEXTPNR_ECP5" --quiet --timing-allow-fail --seed 1 --report x --json top.json\n'
        '"$ECPPACK" --input top.config --bit top.bit\n')
    env = {"NEXTPNR_ECP5": str(tmp_path / "pnr"), "ECPPACK": str(tmp_path / "pack")}
    # the plan's own run, seed 1, as build() has made it before the sweep
    import subprocess
    subprocess.run(["sh", "-c", '"$NEXTPNR_ECP5" --seed 1 && "$ECPPACK"'], cwd=tmp_path,
                   check=True, env={"PATH": "/usr/bin:/bin", **env})
    (tmp_path / "runs").write_text("")
    return env


def _runs(tmp_path):
    return [int(x) for x in (tmp_path / "runs").read_text().split()]


def test_first_seed_meets_timing(tmp_path):
    env = _setup(tmp_path, {1: 104.0, 2: 120.0, 3: 90.0, 4: 90.0})
    seed, attempts = _rerun_seeds(tmp_path, env, "ecp5", CLOCK_MHZ, seeds=(1, 2, 3, 4))
    assert seed == 1 and attempts == [{"seed": 1, "fmax_mhz": 104.0}]
    assert _runs(tmp_path) == []                      # nothing placed again
    assert (tmp_path / "packed").read_text().strip() == "1"


def test_stops_at_first_seed_that_meets(tmp_path):
    env = _setup(tmp_path, {1: 93.0, 2: 99.5, 3: 101.9, 4: 130.0})
    seed, attempts = _rerun_seeds(tmp_path, env, "ecp5", CLOCK_MHZ, seeds=(1, 2, 3, 4))
    assert seed == 3
    assert [a["seed"] for a in attempts] == [1, 2, 3]
    assert [a["fmax_mhz"] for a in attempts] == [93.0, 99.5, 101.9]
    assert _runs(tmp_path) == [2, 3]                  # seed 4 never tried
    assert (tmp_path / "packed").read_text().strip() == "3"
    report = json.loads((tmp_path / NEXTPNR_REPORT).read_text())
    assert report["fmax"]["clk"]["achieved"] == 101.9


def test_none_meets_keeps_the_best(tmp_path):
    env = _setup(tmp_path, {1: 93.0, 2: 97.0, 3: 95.0, 4: 94.0})
    seed, attempts = _rerun_seeds(tmp_path, env, "ecp5", CLOCK_MHZ, seeds=(1, 2, 3, 4))
    assert seed == 2 and len(attempts) == 4
    assert _runs(tmp_path) == [2, 3, 4, 2]            # the best placed again, last
    assert (tmp_path / "packed").read_text().strip() == "2"
    report = json.loads((tmp_path / NEXTPNR_REPORT).read_text())
    assert report["fmax"]["clk"]["achieved"] == 97.0


def test_goal_above_the_clock(tmp_path):
    """With a goal of 120 MHz a placement that meets the 100 MHz clock is not enough."""
    env = _setup(tmp_path, {1: 118.0, 2: 112.0, 3: 125.0, 4: 130.0})
    seed, attempts = _rerun_seeds(tmp_path, env, "ecp5", CLOCK_MHZ, seeds=(1, 2, 3, 4),
                                  goal_mhz=120.0)
    assert seed == 3 and [a["seed"] for a in attempts] == [1, 2, 3]
    assert (tmp_path / "packed").read_text().strip() == "3"


def test_script_without_the_seed_is_refused(tmp_path):
    env = _setup(tmp_path, {1: 90.0})
    script = tmp_path / "build_top.sh"
    script.write_text(script.read_text().replace("--seed 1 ", ""))
    with pytest.raises(ValueError, match="no '--seed 1'"):
        _rerun_seeds(tmp_path, env, "ecp5", CLOCK_MHZ, seeds=(1, 2))
