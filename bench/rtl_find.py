"""The real gateware in the loop: the host's own find procedure (coarse find, then the east-west
two-position fine find) driving the acquisition board plus the instrument emulator in Verilator
(cocotb), scaled scenario ``tests/hdl/find_rtl_params.py``; its azimuth against the truth and
its records against the board model's replay of the same logged inputs.

The machinery is the test's (``tests/hdl/tb_find_rtl.py``, ``find_rtl_check.py``), built
into its own folder (``build/sim/find_rtl_bench``) so that a concurrent test run is not
disturbed. One run: a Verilator build (about 1-2 min the first time) and about 2 min of
simulation on a loaded 2-core machine.
"""

import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

__all__ = ["run"]

#: The test's machinery, run as a script (its folder is then the script's import path).
_CHECK = Path(__file__).resolve().parent.parent / "tests" / "hdl" / "find_rtl_check.py"


def run(*, coarse=True, estimator="moving"):
    """One gateware-in-the-loop find, in a process of its own. Returns (SI: rad, s)::

        {"ok", "failure", "azimuth", "truth", "error", "sigma", "sigma_host",
         "coarse", "coarse_azimuth", "records_compared", "records_host", "mismatches",
         "sim_s", "wall_s", "sim_s_per_wall_s", "cycles_per_wall_s", "build_s", "model_s",
         "find_duration", "estimator"}

    ``sigma`` is the reference 1-sigma of eqs. 6-7 (``find_rtl_check.reference_sigma``),
    ``sigma_host`` the host's own; ``ok`` is True when the host's find finished, the error is
    within 4 sigma and every record matched the model's; ``error`` is the azimuth's error
    (wrapped to +-pi); ``failure`` is the host's traceback when its find failed (the figures
    are then None)."""
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "rtl_find.json"
        argv = [sys.executable, str(_CHECK), "--out", str(out), "--estimator", estimator]
        proc = subprocess.run(argv + ([] if coarse else ["--no-coarse"]),
                              capture_output=True, text=True)
        if proc.returncode != 0 or not out.exists():
            raise RuntimeError(f"the gateware-in-the-loop find did not run (exit "
                               f"{proc.returncode}):\n{proc.stderr[-4000:]}")
        return json.loads(out.read_text())


if __name__ == "__main__":
    r = run()
    arcsec = 180 / math.pi * 3600
    print(r["failure"] if r["failure"] else
          f"azimuth {math.degrees(r['azimuth']):.5f}° (truth {math.degrees(r['truth']):.5f}°), "
          f"error {r['error'] * arcsec:.1f}″, σ {r['sigma'] * arcsec:.1f}″ "
          f"(host {r['sigma_host'] * arcsec:.1f}″); {r['records_compared']} records compared, "
          f"{r['mismatches']} mismatches; {r['sim_s']:.2f} s simulated in {r['wall_s']:.0f} s "
          f"wall = {r['sim_s_per_wall_s']:.4f} sim s per wall s")
