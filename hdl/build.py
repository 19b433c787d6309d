"""Bitstream build: ``python -m hdl.build BOARD [--out DIR]`` (also the ``nf-build`` script).

Builds :class:`hdl.top.AcquisitionTop` for one board with amaranth-boards and the YoWASP tools
from this Python environment, then writes ``DIR/report.json`` (default ``build/BOARD``) with the
figures nextpnr reported (achieved fmax of the system clock, utilisation) and prints them. Exits
with status 1 if timing is not met, 2 if the build fails.

This module holds the build plan (and its hash, the design's identity), the nextpnr seed sweep and
the command line. The rest is in :mod:`hdl.pins` (the boards and their pinout tables in
``constraints/BOARD.md``, the only copy of the pin map), :mod:`hdl.toolchain` (the YoWASP tools
and their options) and :mod:`hdl.build_report` (the report's figures); the names other code uses
are importable from here too.
"""

import argparse
import hashlib
import json
import os
import platform as host_platform
import re
import subprocess
import sys
import sysconfig
import time
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

from contract.builds import build_dir, bitstream_path
from .top import AcquisitionTop, VARIANTS, system_clock
# The boards, pinout tables, tool options and report helpers, also importable from here as they
# were before they moved out of this module (Board, SIGNALS, COLUMNS, CONSTRAINTS, PinRow,
# check_pinout, OTHER_TOOLS are not used here).
from .pins import (BOARDS, Board, SIGNALS, COLUMNS, CONSTRAINTS, PinRow, load_pinout,
                   check_pinout, pinout_resources)
from .toolchain import (YOWASP_TOOLS, OTHER_TOOLS, NEXTPNR_REPORT, NEXTPNR_OPTS, YOSYS_AFTER_READ,
                        tool_environment, tool_version, script_lines, run_lines)
from .build_report import (PACKAGES, git_source, device_name, fmax_of, pick_clock, utilization,
                           yosys_cells, netlist_evidence, format_report)

__all__ = ["BOARDS", "SIGNALS", "PinRow", "load_pinout", "check_pinout", "pinout_resources",
           "build", "main"]

ROOT = Path(__file__).resolve().parent.parent

#: Placement seeds by FPGA family, tried in this order on the same netlist until one reaches the
#: goal (the first is the plan's own, in :data:`NEXTPNR_OPTS`). Which seed places best is luck:
#: on the ECP5 instrument the same netlist spans about 115-122 MHz over seeds 1-4, and a
#: logic-neutral edit moves it as much; an ECP5 run takes 2-4 min, an iCE40 instrument run about
#: 5. The order is fixed, so a build is still a function of its plan; the report says which seed
#: won and what each one tried reached.
SEEDS = {"ecp5": (1, 2, 3, 4, 5, 6, 7, 8), "ice40": (1, 2, 3, 4)}
#: Wall-clock limit of one nextpnr run, s: a whole ECP5 instrument placement takes 2-5 min on a
#: 2-core machine, the iCE40 instrument's about 9 with the machine otherwise idle and more beside
#: another job; the limit only ends a router that loops (see :func:`_run_toolchain`).
PNR_TIMEOUT_S = 1000
#: The fmax the seed sweep aims for, as a multiple of the system clock, by variant and family: a
#: 20 % margin for the bring-up core (its test asks for 120 MHz on the ECP5); 10 % for the whole
#: instrument on the ECP5 (110 MHz at its 100 MHz clock, the target of issue 16; its default seed
#: places at about 120 MHz, and every further seed costs a 2-3 min run in every build); and 10 %
#: for the whole instrument on the iCE40 too (52.8 MHz at its 48 MHz clock: the sweep goes on
#: only when seed 1 falls short); for the self-test board (the instrument plus its emulator) its
#: clock on both, which is all a self-test needs. A build that reaches it on no seed keeps its
#: best seed.
FMAX_GOAL = {"bringup": {"ecp5": 1.2, "ice40": 1.2}, "instrument": {"ecp5": 1.1, "ice40": 1.1},
             "selftest": {"ecp5": 1.0, "ice40": 1.0}}


# ---------------------------------------------------------------------------------------------
# The build plan

def _relative_sources(plan):
    """Make the source locations in the netlist relative (``hdl/core.py:97``,
    ``amaranth/lib/fifo.py:...``), so that neither the netlist nor the build hash depends on
    where the checkout or the environment is."""
    dirs = [Path(sysconfig.get_path(key)) for key in ("purelib", "platlib")] + [ROOT]
    prefixes = sorted({str(p) + os.sep for d in dirs for p in (d, d.resolve())},
                      key=len, reverse=True)
    for name, content in plan.files.items():
        if isinstance(content, str):
            for prefix in prefixes:
                content = content.replace(prefix, "")
            plan.files[name] = content


def _constrained_pins(plan):
    """{port: ball} from the build plan's LPF or PCF (what the place-and-route really gets)."""
    pins = {}
    for name, content in plan.files.items():
        if name.endswith(".lpf"):
            pins.update(re.findall(r'LOCATE COMP "([^"]+)" SITE "([^"]+)"', content))
        elif name.endswith(".pcf"):
            pins.update(re.findall(r"^\s*set_io\s+(?:-\S+\s+)*(\S+)\s+(\S+)", content, re.M))
    return pins


def _plan_hash(plan):
    """sha256 over the build plan's files (sorted by name) and its script name."""
    hasher = hashlib.sha256()
    for name in sorted(plan.files):
        content = plan.files[name]
        if isinstance(content, str):
            content = content.encode("utf-8")
        hasher.update(name.encode("utf-8") + b"\0")
        hasher.update(hashlib.sha256(content).digest())
    hasher.update(plan.script.encode("utf-8"))
    hasher.update(repr((SEEDS, FMAX_GOAL)).encode("utf-8"))
    return hasher.hexdigest()


# ---------------------------------------------------------------------------------------------
# The seed sweep

class PlaceRouteTimeout(RuntimeError):
    """nextpnr ran past :data:`PNR_TIMEOUT_S` on every seed."""


def _run_toolchain(out_dir, env, family, clock_mhz, seeds=None, *, goal_mhz):
    """Run the extracted plan's build script: Yosys, then nextpnr seed by seed while fmax is
    below ``goal_mhz``, keeping the first seed that reaches it (or else the best), then the
    packer on the one kept.

    Each nextpnr run has :data:`PNR_TIMEOUT_S`: its router can loop forever on some seeds
    (nextpnr issues #179 and #1341, seen here on the iCE40 instrument); such a seed counts as
    an attempt without fmax and the next one is tried. Returns ``(seed, attempts, error)``:
    attempts as ``[{"seed", "fmax_mhz", "timed_out"}]``, error the ``CalledProcessError`` of a
    tool that failed (no further seed is tried then; None if none did).
    """
    seeds = SEEDS[family] if seeds is None else seeds
    pnr_var = "NEXTPNR_ECP5" if family == "ecp5" else "NEXTPNR_ICE40"
    pack_var = "ECPPACK" if family == "ecp5" else "ICEPACK"
    pnr_line, = script_lines(out_dir, pnr_var)
    first = f"--seed {seeds[0]}"
    if first not in pnr_line:
        raise ValueError(f"the build script's nextpnr line has no '{first}': {pnr_line}")
    report_path = out_dir / NEXTPNR_REPORT
    tried = seeds[0]

    def place(seed):
        """One nextpnr run; its fmax (None if it timed out)."""
        nonlocal tried
        tried = seed
        report_path.unlink(missing_ok=True)
        try:
            run_lines(out_dir, env, [pnr_line.replace(first, f"--seed {seed}")], PNR_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            return None
        return fmax_of(out_dir, clock_mhz)["achieved"]

    try:
        run_lines(out_dir, env, script_lines(out_dir, "YOSYS"))
        attempts, best = [], None
        for seed in seeds:
            fmax = place(seed)
            attempts.append({"seed": seed, "fmax_mhz": None if fmax is None else round(fmax, 2),
                             "timed_out": fmax is None})
            if fmax is not None and (best is None or attempts[-1]["fmax_mhz"] > best["fmax_mhz"]):
                best = attempts[-1]
            if best is not None and best["fmax_mhz"] >= goal_mhz:
                break
        if best is None:
            raise PlaceRouteTimeout(f"nextpnr ran past {PNR_TIMEOUT_S} s on every seed, {list(seeds)}")
        if best is not attempts[-1] and place(best["seed"]) is None:   # the same result again
            raise PlaceRouteTimeout(f"nextpnr seed {best['seed']} timed out on its second run")
        run_lines(out_dir, env, script_lines(out_dir, pack_var))
    except subprocess.CalledProcessError as exc:
        return tried, None, exc
    return best["seed"], attempts, None


# ---------------------------------------------------------------------------------------------
# Build

def build(board_name, out_dir=None, *, variant="bringup", verbose=True):
    """Build ``board_name`` into ``out_dir`` (default ``build/BOARD``); returns the report dict.

    Raises ``subprocess.CalledProcessError`` if the toolchain fails without leaving a nextpnr
    report. A timing failure is not an exception: ``report["timing_met"]`` is False.
    """
    board = BOARDS[board_name]
    source = git_source(Path(__file__).resolve().parent.parent)   # the tree elaborated below
    out_dir = Path(out_dir if out_dir is not None else build_dir(board_name, variant))
    out_dir.mkdir(parents=True, exist_ok=True)
    for stale in (out_dir / NEXTPNR_REPORT, out_dir / "report.json", out_dir / "top.bit",
                  out_dir / "top.bin"):
        if stale.exists():
            stale.unlink()

    env = tool_environment()

    t0 = time.monotonic()
    rows = load_pinout(board.pinout_path)

    def make_platform():
        platform = board.make_platform()
        platform.add_resources(pinout_resources(board, platform, rows))
        return platform

    # The design's identity is the hash of its build plan with BUILD_HASH = 0; the bitstream
    # carries the first 64 bits of it in BUILD_HASH, which the host checks after loading.
    plan = make_platform().prepare(AcquisitionTop(variant=variant), name="top",
                                   nextpnr_opts=NEXTPNR_OPTS,
                                   script_after_read=YOSYS_AFTER_READ)
    _relative_sources(plan)
    build_hash = _plan_hash(plan)
    platform = make_platform()
    clock = system_clock(platform, variant=variant)
    top = AcquisitionTop(variant=variant, build_hash=int(build_hash[:16], 16))
    plan = platform.build(top, name="top", build_dir=str(out_dir), do_build=False,
                          nextpnr_opts=NEXTPNR_OPTS, script_after_read=YOSYS_AFTER_READ)
    _relative_sources(plan)
    constrained = _constrained_pins(plan)
    t1 = time.monotonic()
    plan.extract(str(out_dir))
    family = "ecp5" if clock.family == "ecp5" else "ice40"
    seed, attempts, error = _run_toolchain(out_dir, env, family, clock.mhz,
                                           goal_mhz=FMAX_GOAL[variant][family] * clock.mhz)
    nextpnr_path = out_dir / NEXTPNR_REPORT
    if not nextpnr_path.exists():
        if error is not None:
            raise error
        raise FileNotFoundError(f"nextpnr wrote no report at {nextpnr_path}")
    t2 = time.monotonic()
    nextpnr = json.loads(nextpnr_path.read_text())
    clock_net, fmax = pick_clock(nextpnr.get("fmax", {}), clock.mhz)
    util = utilization(nextpnr, family)
    synth_cells = yosys_cells(out_dir / "top.rpt")
    if util["ffs_used"] is None:
        # nextpnr-ice40 reports logic cells only; take the flip-flops from Yosys' statistics.
        util["ffs_used"] = sum(n for name, n in synth_cells.items() if name.startswith("SB_DFF"))
        util["ffs_source"] = "yosys stat (SB_DFF*)"
    else:
        util["ffs_source"] = "nextpnr utilization"

    bitstream = bitstream_path(board_name, variant, out_dir)
    timing_met = bool(fmax["achieved"] >= fmax["constraint"]) and error is None
    report = {
        "board": board_name,
        "variant": variant,
        "platform": board.platform,
        "device": device_name(platform),
        "clock_mhz": clock.mhz,
        "clock_net": clock_net,
        "fmax_mhz": round(fmax["achieved"], 2),
        "timing_met": timing_met,
        "nextpnr_seed": seed,
        "seed_attempts": attempts,
        **util,
        "uart_baud": clock.f_out_hz / top.divisor,
        "uart_divisor": top.divisor,
        "pll": {"primitive": clock.primitive, "f_in_mhz": clock.f_in_hz / 1e6,
                "f_out_mhz": clock.mhz, "params": clock.params, "tool": clock.tool},
        "pinout": {row.signal: {"pin": f"{row.header} ({row.ball})",
                                "constrained": constrained.get(f"{row.signal}_0__io")}
                   for row in rows},
        "nextpnr_utilization": nextpnr.get("utilization", {}),
        "nextpnr_fmax": nextpnr.get("fmax", {}),
        "synth_cells": synth_cells,
        **netlist_evidence(out_dir),
        "bitstream": bitstream.name if bitstream.exists() else None,
        "bitstream_sha256": (hashlib.sha256(bitstream.read_bytes()).hexdigest()
                             if bitstream.exists() else None),
        "build_hash": build_hash,
        "git_commit": source,
        "toolchain_error": None if error is None else f"exit status {error.returncode}",
        "build_time_s": round(t2 - t0, 1),
        "toolchain_time_s": round(t2 - t1, 1),
        "built_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "tools": {
            "yosys": tool_version([env["YOSYS"], "-V"]),
            "nextpnr": tool_version([env["NEXTPNR_ECP5" if family == "ecp5"
                                         else "NEXTPNR_ICE40"], "--version"]),
            "paths": {var: env[var] for var in YOWASP_TOOLS},
        },
        "packages": {name: metadata.version(name) for name in PACKAGES},
        "python": host_platform.python_version(),
    }
    (out_dir / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    if verbose:
        print(format_report(report))
    return report


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="nf-build", description="Build the acquisition bitstream for one board and write "
        "its report.json (exit 1: timing not met, 2: build failed).")
    parser.add_argument("board", choices=sorted(BOARDS))
    parser.add_argument("--variant", choices=VARIANTS, default="bringup",
                        help="bringup: the acquisition core with a raw record dump (default); "
                             "instrument: the whole board")
    parser.add_argument("--out", type=Path, default=None,
                        help="build directory (default: build/BOARD)")
    args = parser.parse_args(argv)
    try:
        report = build(args.board, args.out, variant=args.variant)
    except (subprocess.CalledProcessError, FileNotFoundError, ValueError) as exc:
        print(f"nf-build: {args.board}: build failed: {exc}", file=sys.stderr)
        return 2
    except PlaceRouteTimeout as exc:
        print(f"nf-build: {args.board}: build failed: {exc} (a loaded machine slows nextpnr: "
              f"build again with nothing else running)", file=sys.stderr)
        return 2
    if not report["timing_met"]:
        print(f"nf-build: {args.board}: timing not met ({report['fmax_mhz']} MHz < "
              f"{report['clock_mhz']} MHz)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
