"""Bitstream builds of both boards (marked ``synthesis``), and a fast check of the pinout tables.

The synthesis tests build in-process with :func:`hdl.build.build` (about 30 s per board once the
YoWASP WebAssembly is cached), so an Amaranth deprecation raised while elaborating the top fails
them (warnings are errors). Every figure they check is read back from the build's report.json.
"""

import json

import pytest

from contract.record import RECORD_BYTES
from hdl.build import (BOARDS, SIGNALS, SEEDS, FMAX_GOAL, load_pinout, check_pinout, pinout_resources,
                       build)
from hdl.record_fifo import lane_count

#: Minimum fmax of the ECP5 build: 20 % margin over its 100 MHz system clock.
ECP5_FMAX_MIN_MHZ = 120.0


# --- fast: the tables, no toolchain ----------------------------------------------------------

@pytest.mark.parametrize("board", sorted(BOARDS))
def test_pinout_table_unique_and_complete(board):
    rows = load_pinout(BOARDS[board].pinout_path)
    signals = [row.signal for row in rows]
    balls = [row.ball for row in rows]
    headers = [row.header for row in rows]
    assert len(set(signals)) == len(signals), "duplicate signal"
    assert len(set(balls)) == len(balls), "duplicate pin"
    assert len(set(headers)) == len(headers), "duplicate header pin"
    assert set(signals) == set(SIGNALS)
    check_pinout(rows)


@pytest.mark.parametrize("board", sorted(BOARDS))
def test_pinout_matches_board(board):
    """Header names agree with amaranth-boards' connectors, and no ball is already taken."""
    spec = BOARDS[board]
    resources = pinout_resources(spec, spec.make_platform())
    assert {res.name for res in resources} == set(SIGNALS)


def test_pinout_duplicate_is_refused(tmp_path):
    path = tmp_path / "dup.md"
    path.write_text(
        "| signal | pin | direction | io standard / attrs | description |\n"
        "|---|---|---|---|---|\n"
        "| rlg_a | GP4 (A7) | in | IO_TYPE=LVCMOS33 | a |\n"
        "| rlg_b | GN4 (A7) | in | IO_TYPE=LVCMOS33 | b |\n"
        "| rlg_a | GP5 (C8) | in | IO_TYPE=LVCMOS33 | c |\n")
    with pytest.raises(ValueError) as exc:
        check_pinout(load_pinout(path))
    message = str(exc.value)
    assert "signal rlg_a already" in message
    assert "ball A7 already" in message
    assert "signal bias_a missing" in message


# --- slow: real builds -----------------------------------------------------------------------

@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    out = {}
    for board in sorted(BOARDS):  # sequential: one toolchain run at a time
        build_dir = tmp_path_factory.mktemp(board)
        build(board, build_dir, verbose=False)
        out[board] = json.loads((build_dir / "report.json").read_text())
    return out


def _core_survives(report):
    """The record FIFO's memory and the decoders, latch and time base are in the netlist."""
    assert "top.core.fifo.storage" in report["memories"], report["memories"]
    assert sum(report["ram_cells"].values()) > 0, report["ram_cells"]
    ffs = report["ffs_by_source"]
    # three decoders, each with a 32-bit count and a 16-bit error counter
    assert ffs.get("hdl/quadrature.py", 0) >= 3 * (32 + 16), ffs
    assert ffs.get("hdl/timebase.py", 0) >= 64, ffs
    assert ffs.get("hdl/latch.py", 0) > 0, ffs
    assert ffs.get("hdl/conditioning.py", 0) > 0, ffs
    assert ffs.get("hdl/uart.py", 0) > 0 and ffs.get("hdl/record_dump.py", 0) > 0, ffs


@pytest.mark.synthesis
def test_ecp5_timing(reports):
    report = reports["ulx3s-25f"]
    assert report["device"] == "LFE5U-25F-6BG381"
    assert report["clock_mhz"] == 100
    assert report["timing_met"], f"fmax {report['fmax_mhz']} MHz at 100 MHz"
    assert report["fmax_mhz"] >= ECP5_FMAX_MIN_MHZ


@pytest.mark.synthesis
def test_ice40_timing(reports):
    report = reports["icehx8k-evn"]
    assert report["device"] == "iCE40HX8K-CT256"
    assert report["timing_met"], f"fmax {report['fmax_mhz']} MHz at {report['clock_mhz']} MHz"
    assert report["fmax_mhz"] >= report["clock_mhz"]


@pytest.mark.synthesis
@pytest.mark.parametrize("board", sorted(BOARDS))
def test_core_in_design(reports, board):
    report = reports[board]
    _core_survives(report)
    if board == "icehx8k-evn":
        assert report["brams_used"] > 0
    else:
        # 16 records of 384 bits fit distributed RAM: Yosys picks LUT RAM, not DP16KD.
        assert (report["brams_used"] or 0) + (report["lutram_used"] or 0) > 0


@pytest.mark.synthesis
@pytest.mark.parametrize("board", sorted(BOARDS))
def test_report_fields(reports, board):
    report = reports[board]
    for key in ("board", "device", "clock_mhz", "fmax_mhz", "timing_met", "luts_used",
                "luts_total", "ffs_used", "brams_used", "brams_total", "tools", "build_time_s",
                "build_hash"):
        assert report[key] is not None, key
    assert 0 < report["luts_used"] < report["luts_total"]
    assert report["ffs_used"] > 0
    assert len(report["build_hash"]) == 64
    assert report["bitstream"] is not None
    assert abs(report["uart_baud"] - 3e6) / 3e6 < 0.02


@pytest.mark.synthesis
@pytest.mark.parametrize("board", sorted(BOARDS))
def test_every_signal_constrained(reports, board):
    """Every table signal reached the LPF / PCF on the ball of its table row."""
    rows = {row.signal: row for row in load_pinout(BOARDS[board].pinout_path)}
    pinout = reports[board]["pinout"]
    assert set(pinout) == set(SIGNALS)
    for signal, entry in pinout.items():
        assert entry["constrained"] == rows[signal].ball, signal


# --- slow: the instrument variant (the whole board) ------------------------------------------

def _check_seed_sweep(report, family, goal):
    """The seeds of hdl.build.SEEDS[family] are tried in order until one reaches ``goal`` (a run that
    timed out has no fmax); the seed kept is that one, or else the best, and the report's
    figures are its own."""
    attempts = report["seed_attempts"]
    seeds = SEEDS[family]
    placed = [a for a in attempts if not a["timed_out"]]
    assert [a["seed"] for a in attempts] == list(seeds[:len(attempts)])
    assert all(a["fmax_mhz"] is None for a in attempts if a["timed_out"])
    assert all(a["timed_out"] or a["fmax_mhz"] < goal for a in attempts[:-1])
    assert len(attempts) == len(seeds) or attempts[-1]["fmax_mhz"] >= goal
    kept = next((a for a in placed if a["fmax_mhz"] >= goal),
                max(placed, key=lambda a: a["fmax_mhz"]))
    assert kept["seed"] == report["nextpnr_seed"]
    assert kept["fmax_mhz"] == report["fmax_mhz"]


def _check_instrument(report, family, device, clock_mhz):
    """An instrument build's report: the device and clock, the clock met, a bitstream, the seed
    sweep, within the device, every block present in the netlist."""
    assert report["variant"] == "instrument"
    assert report["device"] == device
    assert report["clock_mhz"] == clock_mhz
    assert report["toolchain_error"] is None and report["bitstream"] is not None
    assert report["timing_met"], f"fmax {report['fmax_mhz']} MHz at {clock_mhz} MHz"
    assert report["fmax_mhz"] >= report["clock_mhz"]
    _check_seed_sweep(report, family, FMAX_GOAL["instrument"][family] * clock_mhz)
    assert 0 < report["luts_used"] <= report["luts_total"]
    assert report["brams_used"] <= report["brams_total"]
    memories = report["memories"]
    if family == "ecp5":
        expected = ["core.fifo.storage", "acc.storage", "link.rxbuf", "link.txbuf"]
    else:   # the small forms (hdl.top): the record FIFO in lanes, the link's two buffers in
        # one memory, the register file's rw copy
        expected = [f"core.fifo.lane{j}.storage" for j in range(lane_count(8 * RECORD_BYTES))]
        expected += ["acc.storage", "link.storage", "regs.storage"]
    for name in expected:
        assert f"top.instrument.{name}" in memories, memories
    assert len(memories) == len(expected), memories
    ffs = report["ffs_by_source"]
    for source in ("hdl/latch.py", "hdl/accumulator.py", "hdl/motion.py", "hdl/regfile.py",
                   "hdl/link.py", "hdl/sequencer.py"):
        assert ffs.get(source, 0) > 0, (source, ffs)


@pytest.fixture(scope="module")
def ecp5_instrument(tmp_path_factory):
    build_dir = tmp_path_factory.mktemp("ulx3s-25f-instrument")
    build("ulx3s-25f", build_dir, variant="instrument", verbose=False)
    return json.loads((build_dir / "report.json").read_text())


@pytest.mark.synthesis
def test_ecp5_instrument_fits_and_meets_timing(ecp5_instrument):
    """The whole board on the ULX3S: 100 MHz met, within the device, every block present."""
    _check_instrument(ecp5_instrument, "ecp5", "LFE5U-25F-6BG381", 100)
    assert 0 < ecp5_instrument["ffs_used"] < ecp5_instrument["ffs_total"]


@pytest.fixture(scope="module")
def ice40_instrument(tmp_path_factory):
    build_dir = tmp_path_factory.mktemp("icehx8k-evn-instrument")
    build("icehx8k-evn", build_dir, variant="instrument", verbose=False)
    return json.loads((build_dir / "report.json").read_text())


@pytest.mark.synthesis
def test_ice40_instrument_fits_and_meets_timing(ice40_instrument):
    """The whole board on the iCE40HX8K (the blocks' small forms, hdl.top): placed and routed
    within the device, its 48 MHz clock met, every block present."""
    _check_instrument(ice40_instrument, "ice40", "iCE40HX8K-CT256", 48)
