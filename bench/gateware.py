"""Gateware figures for the report: utilisation, Fmax and seed from the bitstream builds'
report.json (:func:`hdl.build.build`), building the bring-up variants first where no report
exists.

Each variant's build lives in ``contract.builds.build_dir`` (``build/BOARD`` for the bring-up,
``build/BOARD-VARIANT`` for the others) and is read from there if a report is there; with
``build_instrument=True`` the bench builds the instrument and self-test variants itself into
``build/bench/BOARD-VARIANT`` (so as not to race a build of someone else's) and reports the
outcome, failure included.
"""

import json
import subprocess
import sys
import time
from pathlib import Path

from contract.builds import build_dir

__all__ = ["BOARDS", "VARIANTS", "collect", "summarise"]

BOARDS = ("ulx3s-25f", "icehx8k-evn")
#: The variants the report shows; all but the first are built by ``build_instrument=True``.
VARIANTS = ("bringup", "instrument", "selftest")
_KEYS = ("board", "variant", "device", "clock_mhz", "fmax_mhz", "timing_met", "nextpnr_seed",
         "git_commit", "luts_used",
         "luts_total", "ffs_used", "ffs_total", "brams_used", "brams_total", "lutram_used",
         "lutram_total", "build_hash", "built_at", "toolchain_time_s", "toolchain_error")


def summarise(report, *, path=None):
    """The report's figures the bench shows, with the Fmax margin over the system clock."""
    out = {k: report.get(k) for k in _KEYS}
    if out["fmax_mhz"] and out["clock_mhz"]:
        out["fmax_margin"] = out["fmax_mhz"] / out["clock_mhz"] - 1
    out["report"] = str(path) if path is not None else None
    return out


def _build(board, variant, out_dir, log):
    cmd = [sys.executable, "-m", "hdl.build", board, "--variant", variant, "--out", str(out_dir)]
    t0 = time.monotonic()
    done = subprocess.run(cmd, capture_output=True, text=True)
    log.append({"board": board, "variant": variant, "command": " ".join(cmd[1:]),
                "returncode": done.returncode, "seconds": round(time.monotonic() - t0, 1),
                "tail": (done.stdout + done.stderr)[-600:]})
    return done.returncode


def _read(path):
    try:
        return summarise(json.loads(Path(path).read_text()), path=path)
    except (OSError, ValueError):
        return None


def collect(root=".", *, build_missing=True, build_instrument=False):
    """``{"builds": [summary...], "missing": [...], "log": [...]}`` for both boards and every
    variant of :data:`VARIANTS`.

    A bring-up build without a report is run (``python -m hdl.build``) if ``build_missing``;
    exit status 1 (timing not met) still leaves a report."""
    root = Path(root)
    builds, missing, log = [], [], []
    for board in BOARDS:
        path = root / build_dir(board, "bringup") / "report.json"
        if not path.exists() and build_missing:
            _build(board, "bringup", path.parent, log)
        rep = _read(path)
        (builds.append(rep) if rep else missing.append(f"{board} bringup: no report"))
        for variant in VARIANTS[1:]:
            if build_instrument:
                own = root / "build" / "bench" / f"{board}-{variant}"
                rc = _build(board, variant, own, log)
                rep = _read(own / "report.json")
                if rep:
                    rep["built_by_bench"] = True
                    builds.append(rep)
                else:
                    missing.append(f"{board} {variant}: the bench's build failed (exit {rc})")
            else:
                path = root / build_dir(board, variant) / "report.json"
                rep = _read(path)
                (builds.append(rep) if rep else
                 missing.append(f"{board} {variant}: no report in {path.parent}"))
    return {"builds": builds, "missing": missing, "log": log}
