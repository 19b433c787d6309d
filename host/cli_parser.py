"""The argparse parser of ``nf-host``: its subcommands, their options (in groups shared between
subcommands), help texts and examples.
"""

import argparse

from .cli_args import (PROG, ESTIMATORS, DEFAULT_ESTIMATOR, LOAD_BOARDS, LOAD_VARIANTS,
                       MAX_LATITUDE_DEG, DEFAULT_SIM_PORT, LONGEST_UNASKED,
                       DEFAULT_SWEEP_STEP_ARCMIN, _angle, _latitude, _device, _seconds, _count,
                       _seed, _sigma_arcsec, _arw, _step_arcmin, _setting, _png, _port, _speed)
from .units import from_arcmin


def _output_parent(*, plot):
    parent = argparse.ArgumentParser(add_help=False)
    g = parent.add_argument_group("output")
    g.add_argument("--json", action="store_true", help="print the result as JSON on stdout (no progress bar)")
    if plot:
        g.add_argument("--plot", metavar="FILE.png", type=_png, help="also plot the result into FILE.png")
    g.add_argument("-v", "--verbose", action="count", default=argparse.SUPPRESS,
                   help="log more on stderr (-v info, -vv debug); also before the subcommand")
    return parent


def _parents():
    basic, out = _output_parent(plot=False), _output_parent(plot=True)

    board = argparse.ArgumentParser(add_help=False)
    g = board.add_argument_group("board and twin")
    g.add_argument("--device", metavar="URL", type=_device,
                   help="the board: ftdi://ftdi:231x/1, socket://HOST:PORT (nf-host sim-board) or a "
                        "serial device path; default $NF_DEVICE, else the first FTDI board found")
    g.add_argument("--sim", action="store_true", help="run against the simulated board, in-process")
    g.add_argument("--preset", metavar="NAME", help="configuration preset (e.g. paper)")
    g.add_argument("--seed", metavar="INT", type=_seed, help="random seed of the simulated board")
    g.add_argument("--set", metavar="KEY=VALUE", type=_setting, action="append", default=[],
                   dest="settings", help="override one setting of the preset (repeatable)")
    g.add_argument("--latitude", metavar="DEG", type=_latitude,
                   help=f"latitude of the site, degrees (or D°M′S″), within ±{MAX_LATITUDE_DEG:g}°")

    out_file = argparse.ArgumentParser(add_help=False)
    out_file.add_argument("--out", metavar="FILE",
                          help="save the raw records and metadata to FILE as they arrive (docs/datafile.md)")

    find = argparse.ArgumentParser(add_help=False)
    g = find.add_argument_group("find")
    g.add_argument("-N", "--samples", metavar="N", type=_count,
                   help="samples (bias-table revolutions) per position")
    g.add_argument("--dwell", metavar="SECONDS", type=_seconds,
                   help="time per position, s (instead of -N)")
    g.add_argument("--target-sigma", metavar="ARCSEC", type=_sigma_arcsec,
                   help="stop a position's dwell once the live 1σ of the azimuth reaches this")
    g.add_argument("--turns", metavar="N", type=_count,
                   help="bias-table revolutions each way during the fine dwells (BIAS_TURNS; "
                        "default 4 with optimal, whose coarse dwells run at 1; else the preset's, "
                        "8 for the paper's)")
    g.add_argument("--east", metavar="DEG", type=_angle,
                   help="platform angle at which the sensitive axis points roughly east: skips the "
                        "coarse find")
    g.add_argument("--yes", action="store_true",
                   help=f"run a plan that takes longer than {LONGEST_UNASKED / 3600:g} h")
    return basic, out, board, out_file, find


def _estimate_parent(*, replay):
    """The options of the estimate (find, campaign, sweep and replay); ``replay``: their
    defaults are the data file's (the live find's)."""
    estimate = argparse.ArgumentParser(add_help=False)
    g = estimate.add_argument_group("estimate")
    default = "the live find's, from the file" if replay else DEFAULT_ESTIMATOR
    g.add_argument("--estimator", choices=ESTIMATORS, default=None if replay else DEFAULT_ESTIMATOR,
                   help=f"rate estimator per position (default {default})")
    g.add_argument("-M", "--moving-points", metavar="M", type=_count,
                   help="start points of the moving average, 1..N"
                        + (" (default the live find's)" if replay else ""))
    g.add_argument("--arw", metavar="DEG/√h", type=_arw,
                   help="the gyro's angle random walk from a calibration (e.g. read off "
                        "nf-host allan's τ^-1/2 slope), °/√h; default: " + ("the live find's" if replay else
                                                   "measured on the find's own dwells"))
    return estimate


_EPILOGS = {
    "find": """examples:
  nf-host find --sim --latitude 28.2
  nf-host find --sim --preset paper --seed 7 --estimator ordinary -N 48 --json
  nf-host find --device ftdi://ftdi:231x/1 --latitude 28.2 --dwell 100 --out run.nfr --plot run.png
  nf-host find --sim --set rlg.arw=2e-4 --target-sigma 10""",
    "campaign": """examples:
  nf-host campaign --sim --runs 10 --latitude 28.2
  nf-host campaign --device socket://localhost:9400 --runs 10 --out campaign.nfr --json""",
    "sweep": """examples:
  nf-host sweep --sim --count 120 --step 1.002
  nf-host sweep --sim --east 90 --count 20 --step -1 --plot linearity.png""",
    "record": """examples:
  nf-host record --sim --duration 600 --out raw.nfr
  nf-host record --device ftdi://ftdi:231x/1 --angle 90 --duration 3600 --out hour.nfr""",
    "replay": """examples:
  nf-host replay run.nfr                         # as the live find did it
  nf-host replay run.nfr --estimator moving -M 15 --json
  nf-host replay --recover crashed.nfr --arw 0.0015""",
    "allan": """examples:
  nf-host allan hour.nfr --plot allan.png
  nf-host allan --sim --duration 3600 --out hour.nfr --json""",
    "status": """examples:
  nf-host status --device ftdi://ftdi:231x/1
  nf-host status --sim --registers --json""",
    "load": """examples:
  nf-host load                                   # build/ulx3s-25f-instrument/top.bit into SRAM
  nf-host load --board icehx8k-evn --variant bringup
  nf-host load build/ulx3s-25f-instrument/top.bit --flash""",
    "sim-board": """one client at a time: while one is connected, another gets "the simulated board is
serving another client" at once (exit 3); each new client gets a freshly built board (the same
--preset, --seed, --set) in its power-on state.

pace: at a terminal the board runs at a board's pace (--realtime: records, moves and timeouts
take their real seconds; --speed 10 for ten times as fast); else, or with --fast, as fast as it
computes.

examples:
  nf-host sim-board                              # serves socket://127.0.0.1:9400
  nf-host sim-board --listen 127.0.0.1:9401      # another loopback port
  nf-host sim-board --port 0 --preset paper --seed 3 --heading 123.4 --json
  nf-host sim-board --speed 20                   # paced, 20 board seconds a second
  nf-host find --device socket://127.0.0.1:9400  # in another terminal""",
}


def build_parser():
    """The argparse parser of ``nf-host`` with its subcommands."""
    from .errors import exit_codes
    codes = "\n".join(f"  {code:3d}  {name:18s} {doc.split('. ')[0].rstrip('.')}"
                      for code, name, doc in exit_codes())
    parser = argparse.ArgumentParser(
        prog=PROG, formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Drive the rate-biased RLG north finder (or its digital twin) and find true north.",
        epilog=f"""examples:
  nf-host find --sim --latitude 28.2     # a whole find on the simulated board
  nf-host status --device ftdi://ftdi:231x/1
  nf-host SUBCOMMAND --help              # options and examples of one subcommand

exit status:
{codes}
  130  -                  interrupted (Ctrl-C, SIGINT), after the data so far was saved
  141  -                  the reader of stdout went away (nf-host ... | head)
  143  -                  stopped by SIGTERM, likewise""")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="log more on stderr (-v info: what the procedure does, -vv debug: "
                             "register accesses, and the traceback of an error)")
    basic, common, board, out_file, find = _parents()
    estimate, replayed = _estimate_parent(replay=False), _estimate_parent(replay=True)
    sub = parser.add_subparsers(dest="command", metavar="SUBCOMMAND")

    def add(name, help, parents):
        p = sub.add_parser(name, help=help, description=help + ".", parents=parents,
                           epilog=_EPILOGS[name], formatter_class=argparse.RawDescriptionHelpFormatter)
        p.set_defaults(_parser=p)
        return p

    add("find", "coarse find, then the two-position fine find: azimuth of the platform zero",
        [common, board, out_file, estimate, find])
    p = add("campaign", "repeat the find to measure its spread",
            [common, board, out_file, estimate, find])
    p.add_argument("--runs", type=_count, default=10, help="number of finds (default 10)")
    p = add("sweep", "finds at platform angles stepped across east (linearity)",
            [common, board, out_file, estimate, find])
    p.add_argument("--step", metavar="ARCMIN", type=_step_arcmin, default=from_arcmin(DEFAULT_SWEEP_STEP_ARCMIN),
                   help=f"platform step between finds, arc-minutes (default {DEFAULT_SWEEP_STEP_ARCMIN})")
    p.add_argument("--count", type=_count, default=10, help="number of finds (default 10)")
    p = add("record", "record raw revolution records at one platform angle", [common, board, out_file])
    p.add_argument("--duration", metavar="SECONDS", type=_seconds, required=True, help="how long, s")
    p.add_argument("--angle", metavar="DEG", type=_angle,
                   help="move the platform to this angle first (default: stay)")
    p = add("replay", "recompute a find from a data file: as the live find did by default, or "
                      "with another estimator, M or ARW calibration", [common, replayed])
    # what shapes a live find's dwells has no meaning for recorded ones
    p.set_defaults(samples=None, dwell=None, target_sigma=None, east=None, turns=None, yes=False)
    p.add_argument("file", metavar="FILE", help="data file written with --out")
    p.add_argument("--recover", action="store_true",
                   help="use the records before a truncation or damage instead of failing")
    p.add_argument("--latitude", metavar="DEG", type=_latitude, help="override the file's latitude")
    p.add_argument("--set", metavar="KEY=VALUE", type=_setting, action="append", default=[],
                   dest="settings", help="override one setting (repeatable)")
    p = add("allan", "Allan deviation of the input rate, from a data file or a new recording",
            [common, board, out_file])
    p.add_argument("file", metavar="FILE", nargs="?", help="data file to analyse (else record from the board)")
    p.add_argument("--duration", metavar="SECONDS", type=_seconds, help="recording time without FILE, s")
    p.add_argument("--angle", metavar="DEG", type=_angle, help="platform angle of the recording")
    p.add_argument("--recover", action="store_true", help="use the records before a damaged part of FILE")
    p = add("status", "identify the board and show its status", [basic, board])   # draws nothing
    p.add_argument("--registers", action="store_true", help="also dump every register")
    p = add("load", "load a bitstream into the FPGA (openFPGALoader)", [basic])
    p.add_argument("bitstream", metavar="BITSTREAM", nargs="?",
                   help="file to load (default build/BOARD-VARIANT/top.bit or top.bin)")
    p.add_argument("--board", choices=LOAD_BOARDS, default="ulx3s-25f", help="FPGA board (default ulx3s-25f)")
    p.add_argument("--variant", choices=LOAD_VARIANTS, default="instrument",
                   help="bitstream variant when no BITSTREAM is given (default instrument)")
    p.add_argument("--flash", action="store_true", help="write the configuration flash, not SRAM")
    p = add("sim-board", "serve the simulated board on TCP for --device socket://...", [basic])
    p.add_argument("--listen", metavar="HOST:PORT", default=None,
                   help="address and port to listen on, loopback only (e.g. 127.0.0.1:9400)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=_port, default=DEFAULT_SIM_PORT,
                   help=f"TCP port (default {DEFAULT_SIM_PORT}; 0 picks a free one)")
    p.add_argument("--preset", metavar="NAME", help="twin preset (e.g. paper)")
    p.add_argument("--seed", metavar="INT", type=_seed, help="random seed")
    p.add_argument("--set", metavar="KEY=VALUE", type=_setting, action="append", default=[],
                   dest="settings", help="override one setting of the preset (repeatable)")
    p.add_argument("--latitude", metavar="DEG", type=_latitude, help="simulated latitude, degrees")
    p.add_argument("--heading", metavar="DEG", type=_angle,
                   help="true azimuth of the simulated platform zero, degrees (default: the preset's)")
    g = p.add_argument_group("pace")
    pace = g.add_mutually_exclusive_group()
    pace.add_argument("--realtime", dest="pace", action="store_const", const="realtime",
                      help="board time follows the wall clock, as on a board (the default when "
                           "stdout is a terminal)")
    pace.add_argument("--fast", dest="pace", action="store_const", const="fast",
                      help="run the board as fast as it computes (the default otherwise: tests, "
                           "the bench)")
    g.add_argument("--speed", metavar="FACTOR", type=_speed,
                   help="with --realtime: board seconds per wall-clock second (default 1; "
                        "implies --realtime)")
    return parser


def _version():
    from importlib import metadata
    try:
        return metadata.version("north-finder")
    except metadata.PackageNotFoundError:
        return "unknown"
