"""``nf-host``: the command line of the north finder (``docs/cli.md``).

Parses and checks the arguments up front, converts them to SI and calls the procedure of the
subcommand (``host.procedures.<name>``, ``sim.server.serve`` for ``sim-board``), imported only when
that subcommand runs. Prints the result for people or as JSON (:mod:`host.output`). Exit status:
0 on success, ``NfError.exit_code`` for the host's errors, 2 for a bad command line, 130 after
Ctrl-C or SIGINT and 143 after SIGTERM, from a terminal, a script or a supervisor alike (once the
procedure has cleaned up and saved its data), 1 for anything else (a bug).
"""

import argparse
import importlib
import logging
import math
import os
import signal
import sys
import threading
import traceback

from . import interrupt, output
from .progress import Progress
from .units import parse_angle, from_arcsec, from_arcmin, deg

__all__ = ["main", "build_parser", "ESTIMATORS", "LOAD_BOARDS", "LOAD_VARIANTS", "MAX_LATITUDE_DEG",
           "EXIT_USAGE", "EXIT_INTERRUPTED", "DEFAULT_SIM_PORT"]

PROG = "nf-host"
#: Estimators a find can use (the names of host.estimators.ESTIMATORS, kept here so that the
#: parser loads without numpy): the paper's ordinary and moving averages, the average of the
#: interpolated mark angles, and the optimal (GLS) estimator.
ESTIMATORS = ("ordinary", "moving", "interpolated", "optimal")
DEFAULT_ESTIMATOR = "optimal"
#: Boards and bitstream variants of ``nf-host load`` (as in hdl.build).
LOAD_BOARDS = ("icehx8k-evn", "ulx3s-25f")
LOAD_VARIANTS = ("bringup", "instrument")
#: Beyond this latitude (degrees) the horizontal Earth rate is too small to find north.
MAX_LATITUDE_DEG = 85.0
EXIT_USAGE = 2
#: The reader of stdout went away (a pipe into head): 128 + SIGPIPE, as a shell reports it.
EXIT_BROKEN_PIPE = 141
EXIT_INTERRUPTED = 130
DEFAULT_SIM_PORT = 9400
#: The longest plan (s) a find, campaign or sweep runs without --yes.
LONGEST_UNASKED = 86400.0
#: The find's default time budget, s (host.coarse.FIND_TIME, kept here for the parser), and the
#: time it spends beside its fine dwells, about (the coarse find, the moves), s.
FIND_BUDGET_S = 200.0
FIND_OVERHEAD_S = 33.0
#: Default of --sweep-step: the paper's linearity test, arc-minutes.
DEFAULT_SWEEP_STEP_ARCMIN = 1.002

_log = logging.getLogger("host.cli")


# --- argument types (each raises ArgumentTypeError with a message for the user) -------------

def _angle(text):
    """An angle within ±360° (beyond is a typo; and an angle of 1e38° puts both positions of a
    find at the same float, a bug's traceback)."""
    try:
        rad = parse_angle(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    if not math.isfinite(rad) or abs(deg(rad)) > 360 + 1e-9:
        raise argparse.ArgumentTypeError("give an angle within ±360°")
    return rad


def _latitude(text):
    try:                        # its own message beyond ±85°, not _angle's ±360°
        rad = parse_angle(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    if not math.isfinite(rad) or abs(deg(rad)) > MAX_LATITUDE_DEG:
        raise argparse.ArgumentTypeError(
            f"latitude {text} is beyond ±{MAX_LATITUDE_DEG:g}°: the horizontal Earth rate "
            "(cos latitude) is too small there to find north")
    return rad


def _float(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value


#: URL schemes of --device besides a serial device path (pyserial's own included).
DEVICE_SCHEMES = ("ftdi", "socket", "rfc2217", "loop", "spy")


def _device(text):
    """A --device URL, checked for what can be checked before opening it: a known scheme, and
    for ``socket://`` a host and a port in 1..65535."""
    from urllib.parse import urlsplit
    if "://" not in text and not text.startswith(("loop:", "spy:")):
        return text                                   # a serial device path
    scheme = text.split(":", 1)[0].lower()
    if scheme not in DEVICE_SCHEMES:
        raise argparse.ArgumentTypeError(
            f"{text}: unknown scheme {scheme!r}; give ftdi://ftdi:231x/1, socket://HOST:PORT "
            "or a serial device path such as /dev/ttyUSB0")
    if scheme in ("socket", "rfc2217"):
        try:
            u = urlsplit(text)
            host, port = u.hostname, u.port
        except ValueError:                  # e.g. socket://[::1 (an unclosed bracket)
            host, port = None, -1
        if not (host or "").strip() or port is None or not 1 <= port <= 65535:
            raise argparse.ArgumentTypeError(
                f"{text}: a {scheme} URL needs a host and a port in 1..65535, e.g. "
                f"{scheme}://127.0.0.1:{DEFAULT_SIM_PORT}")
    return text


def _seconds(text):
    """A time > 0 s and at most 1e9 s (32 years; longer ones overflow the plan's arithmetic)."""
    value = _float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a time > 0 s, not {text}")
    if value > 1e9:
        raise argparse.ArgumentTypeError("must be at most 1e9 s (32 years)")
    return value


def _count(text):
    """A whole number 1..1e9 (more overflows the plan's float arithmetic: a traceback)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, not {value}")
    if value > 10 ** 9:
        raise argparse.ArgumentTypeError("must be at most 1000000000")
    return value


def _seed(text):
    try:
        value = int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, not {value}")
    return value


def _sigma_arcsec(text):
    value = _float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0 arc-seconds, not {text}")
    return from_arcsec(value)


def _arw(text):
    """An angle random walk in (0, 100] °/√h: a gyro noisier than that finds no north (and
    1e300 overflows the noise model: a traceback)."""
    value = _float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0 °/√h, not {text}")
    if value > 100:
        raise argparse.ArgumentTypeError("must be at most 100 °/√h (a gyro that finds north has "
                                         "far less; an RLG 1e-4..1e-2)")
    return value * math.pi / 180 / 60          # rad/sqrt(s)


def _step_arcmin(text):
    """A sweep step, arc-minutes, not 0 and within ±21600′ (one turn; 1e300 puts both positions
    of a find at the same float: a traceback)."""
    value = _float(text)
    if value == 0:
        raise argparse.ArgumentTypeError("the sweep step must not be 0")
    if abs(value) > 21600:
        raise argparse.ArgumentTypeError(f"the sweep step must be within ±21600′ (one turn), "
                                         f"not {value:g}")
    return from_arcmin(value)


def _setting(text):
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, not {text!r}")
    if not all(part.isidentifier() for part in key.split(".")):
        raise argparse.ArgumentTypeError(f"bad key {key!r}: words of letters, digits and _, "
                                         "joined by dots")
    return key, _setting_value(raw.strip())


def _setting_value(raw):
    """``--set`` values: true/false/none, integers, floats, else the text itself."""
    low = raw.lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    if low in ("none", "null"):
        return None
    for conv in (lambda s: int(s, 0), float):
        try:
            return conv(raw)
        except ValueError:
            pass
    return raw


def _png(text):
    if not text.lower().endswith(".png"):
        raise argparse.ArgumentTypeError(f"the plot is written as PNG: give a FILE.png, not {text!r}")
    return text


def _port(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"port must be 0..65535, not {value}")
    return value


# --- the parser ----------------------------------------------------------------------------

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

examples:
  nf-host sim-board                              # serves socket://127.0.0.1:9400
  nf-host sim-board --listen 127.0.0.1:9401      # another loopback port
  nf-host sim-board --port 0 --preset paper --seed 3 --heading 123.4 --json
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
    return parser


def _version():
    from importlib import metadata
    try:
        return metadata.version("north-finder")
    except metadata.PackageNotFoundError:
        return "unknown"


def _plan(args):
    """``(text, seconds)``: what a find, campaign or sweep is going to do and about how long it
    takes (board time; revolutions of the preset's bias table, 360°/rate)."""
    from sim.preset import load_preset, PresetError
    try:
        table = load_preset(args.preset or "paper", dict(args.settings or ())).table
        rev_s, preset_turns = 2 * math.pi / table.rate, table.turns
    except PresetError:
        rev_s, preset_turns = 2.0, 8
    runs = {"campaign": getattr(args, "runs", 1), "sweep": getattr(args, "count", 1)}.get(
        args.command, 1)
    whole = args.estimator != "optimal"
    turns = (args.turns or preset_turns) if whole else 1     # of the coarse dwells
    coarse = "" if args.east is not None else "a coarse find (2 positions), "
    over = FIND_OVERHEAD_S - 20.0 + (0.0 if args.east is not None else 2 * 2 * turns * rev_s + 4)
    if args.samples is not None or args.dwell is not None:
        revs = args.samples if args.samples is not None else max(2, round(args.dwell / rev_s))
        if whole:                       # whole bias cycles of 2*turns revolutions
            revs = 2 * turns * max(1, round(revs / (2 * turns)))
        each = revs * rev_s
        unit = "revolutions" + (" in whole bias cycles" if whole else "")
        fine = f"2 fine dwells of {revs} {unit} (~{each:.0f} s each)"
        per = over + 2 * each
    elif args.east is None and not whole:
        fine, per = f"2 fine dwells of what is left of {FIND_BUDGET_S:.0f} s", FIND_BUDGET_S
    else:
        fine = "2 fine dwells of the preset's revolutions"
        per = over + 2 * 48 * rev_s
    stop = (f", ending once the 1σ reaches {args.target_sigma / math.pi * 180 * 3600:g}″"
            if args.target_sigma is not None else "")
    many = f"{runs} finds, each " if runs > 1 else ""
    total = runs * per
    return (f"{many}{coarse}{fine} at east and west{stop}: about {_duration(total)}"
            + (" at most" if stop else ""), total)


def _duration(seconds):
    if seconds < 600:
        return f"{seconds:.0f} s"
    if seconds < 3 * 3600:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def _validate(args):
    """Checks across arguments, before any twin is built or board opened (every preset value
    included); calls the subcommand parser's error() (exit 2) on the first."""
    error = args._parser.error
    cmd = args.command
    if getattr(args, "sim", False) and getattr(args, "device", None):
        error("--sim and --device exclude each other: the simulated board or a real one")
    if getattr(args, "seed", None) is not None and getattr(args, "device", None):
        error("--seed seeds the simulated board; it means nothing with --device")
    env = os.environ.get("NF_DEVICE")
    uses_env = (hasattr(args, "device") and args.device is None and not args.sim
                and not (cmd == "allan" and args.file is not None))
    if env and uses_env:                # the default --device, checked as --device is
        try:
            _device(env)
        except argparse.ArgumentTypeError as exc:
            error(f"$NF_DEVICE: {exc} (or unset NF_DEVICE)")
    if cmd == "replay" and args.east is not None:
        error("--east steers the coarse find on a board; a replay has no platform to move")
    n, m = getattr(args, "samples", None), getattr(args, "moving_points", None)
    if n is not None and getattr(args, "dwell", None) is not None:
        error("give the dwell as -N samples or as --dwell seconds, not both")
    if n is not None and m is not None and m > n:
        error(f"-M {m} is more than -N {n}: the moving average needs 1 <= M <= N")
    if m is not None and cmd in ("find", "campaign", "sweep") and args.estimator != "moving":
        error(f"-M is the moving average's; the {args.estimator} estimator has no start points: "
              "give --estimator moving with -M")
    turns = getattr(args, "turns", None)
    if turns is not None:               # else the board refuses the register write: exit 1
        from contract.registers import REGISTERS
        most = (1 << REGISTERS["BIAS_TURNS"].width) - 1
        if turns > most:
            error(f"--turns {turns}: the bias table turns at most {most} revolutions each way "
                  f"(BIAS_TURNS is {REGISTERS['BIAS_TURNS'].width} bits)")
    if cmd == "allan":
        if args.file is not None and (args.device or args.sim):
            error("give a FILE to analyse or a board to record from (--device/--sim), not both")
        if args.file is not None and (args.duration is not None or args.out or args.angle is not None):
            error("--duration, --angle and --out are for recording; FILE is already recorded")
        if args.file is None and args.duration is None:
            error("recording from the board needs --duration SECONDS (or give a FILE)")
    finds = cmd in ("find", "campaign", "sweep")
    settings, preset = getattr(args, "settings", None), getattr(args, "preset", None)
    the_preset = None
    if settings or preset is not None or finds:
        from sim.preset import load_preset, PresetError     # every value checked before a
        try:                                               # twin is built or a board opened
            the_preset = load_preset(preset or "paper", dict(settings or ()))
        except PresetError as exc:
            error(f"{exc} (see docs/presets.md)")
        except (ValueError, ArithmeticError, TypeError) as exc:     # a value the loader let by
            error(f"the preset cannot be loaded with these values: {exc} (check --preset and "
                  "--set; docs/presets.md)")
    if finds and args.sim and args.latitude is None \
            and abs(deg(the_preset.site.latitude)) > MAX_LATITUDE_DEG:
        error(f"the preset's site.latitude {deg(the_preset.site.latitude):g}° is beyond "
              f"±{MAX_LATITUDE_DEG:g}°: too near a pole to find north; give --set "
              "site.latitude=DEG within it")
    if finds and args.estimator == "optimal" and (n is not None or args.dwell is not None):
        from .dwell import MIN_SAMPLES          # its dwells are not rounded up to whole cycles
        rev_s = 2 * math.pi / the_preset.table.rate
        if n is not None and n < MIN_SAMPLES:
            error(f"-N {n} is too few: a position's rate needs at least {MIN_SAMPLES} "
                  f"revolutions; give -N {MIN_SAMPLES} or more")
        if args.dwell is not None and args.dwell < (MIN_SAMPLES - 0.5) * rev_s:
            error(f"--dwell {args.dwell:g} s is {args.dwell / rev_s:.1f} revolutions of the bias "
                  f"table ({rev_s:.3g} s each): a position's rate needs at least {MIN_SAMPLES}; "
                  f"give --dwell {MIN_SAMPLES * rev_s:.3g} or more")
    if finds:
        try:
            text, seconds = _plan(args)
        except (ArithmeticError, ValueError) as exc:        # e.g. an absurd table.rate
            error(f"cannot plan this {cmd} ({exc}): check -N, --dwell and the preset's table.rate")
        if seconds > LONGEST_UNASKED and not args.yes:
            error(f"{text}: longer than {LONGEST_UNASKED / 3600:g} h; give --yes to run it")
    for name in ("out", "plot"):
        path = getattr(args, name, None)
        if path is None:
            continue
        if not path.strip():
            error(f"--{name} {path!r}: give a file name")
        folder = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(folder):
            error(f"--{name} {path}: the folder {folder} does not exist")
        if name == "out" and os.path.exists(path):
            error(f"--out {path} exists; a data file is never overwritten")
    for name in ("file", "bitstream"):
        path = getattr(args, name, None)
        if path is None or os.path.isfile(path):
            continue
        if os.path.isdir(path):
            error(f"{path}: is a folder, not a file")
        error(f"{path}: not a regular file (a device or a pipe); give a file"
              if os.path.exists(path) else f"{path}: no such file")


# --- dispatch ------------------------------------------------------------------------------

def _target(module_name, func_name, command):
    """``module_name.func_name``, imported now; a clear NfError if this version lacks it."""
    from .errors import NfError
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name != module_name:
            raise
        raise NfError(f"'{command}' is not available: {module_name} is missing from this installation",
                      hint="reinstall north-finder (pip install -e .)") from None
    fn = getattr(module, func_name, None)
    if not callable(fn):
        raise NfError(f"'{command}' is not available: {module_name}.{func_name} is missing",
                      hint="update north-finder; this version lacks the subcommand") from None
    return fn


def _board_kwargs(args):
    device = args.device
    if device is None and not args.sim:
        device = os.environ.get("NF_DEVICE") or None
    return {"device": device, "sim": args.sim, "preset": args.preset, "seed": args.seed,
            "settings": dict(args.settings), "latitude": args.latitude}


def _find_kwargs(args):
    return {"estimator": args.estimator, "samples": args.samples, "moving_points": args.moving_points,
            "dwell": args.dwell, "target_sigma": args.target_sigma, "east_angle": args.east,
            "arw": args.arw, "turns": args.turns}


def _kwargs(args, progress):
    """The keyword arguments of the subcommand's procedure (SI units; docs/cli.md)."""
    c = args.command
    common = {"plot": getattr(args, "plot", None), "progress": progress}
    if c in ("find", "campaign", "sweep"):
        kw = {**_board_kwargs(args), **_find_kwargs(args), "out": args.out, **common}
        if c == "campaign":
            kw["runs"] = args.runs
        if c == "sweep":
            kw.update(step_angle=args.step, count=args.count)
        return kw
    if c == "record":
        return {**_board_kwargs(args), "duration": args.duration, "angle": args.angle, "out": args.out,
                **common}
    if c == "replay":
        return {"file": args.file, "recover": args.recover, "estimator": args.estimator,
                "moving_points": args.moving_points, "arw": args.arw,
                "latitude": args.latitude, "settings": dict(args.settings), **common}
    if c == "allan":
        board = _board_kwargs(args) if args.file is None else {}
        return {"file": args.file, "recover": args.recover, "duration": args.duration, "angle": args.angle,
                "out": args.out, **board, **common}
    if c == "status":
        return {**_board_kwargs(args), "registers": args.registers, **common}
    if c == "load":
        return {"bitstream": args.bitstream, "board": args.board, "variant": args.variant,
                "flash": args.flash, **common}
    if c == "sim-board" and args.listen is not None:
        from sim.server import parse_listen
        args.host, args.port = parse_listen(args.listen)
    if c == "sim-board":
        def ready(url):
            if args.json:
                print(output.dumps({"command": c, "ok": True, "url": url}), flush=True)
            else:
                print(f"serving the simulated board on {url} (Ctrl-C to stop)", flush=True)
        return {"host": args.host, "port": args.port, "preset": args.preset, "seed": args.seed,
                "settings": dict(args.settings), "latitude": args.latitude, "heading": args.heading,
                "ready": ready, "progress": progress}
    raise AssertionError(c)


_TARGETS = {"find": ("host.procedures", "find"), "campaign": ("host.procedures", "campaign"),
            "sweep": ("host.procedures", "sweep"), "record": ("host.procedures", "record"),
            "replay": ("host.procedures", "replay"), "allan": ("host.procedures", "allan"),
            "status": ("host.procedures", "status"), "load": ("host.procedures", "load"),
            "sim-board": ("sim.server", "serve")}


def _log_handler(verbosity):
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(f"{PROG}: %(levelname)s %(name)s: %(message)s"))
    level = logging.WARNING if verbosity <= 0 else logging.INFO if verbosity == 1 else logging.DEBUG
    handler.setLevel(level)
    root = logging.getLogger()
    old = root.level
    root.addHandler(handler)
    root.setLevel(min(level, old or logging.WARNING))
    return handler, old


def _stop_on_signals():
    """Handle SIGINT and SIGTERM by raising :class:`host.interrupt.Stopped`, also where they came in ignored
    (a shell starts background jobs with SIGINT ignored, and Python then never sees Ctrl-C);
    returns a function that restores the previous handlers. Only in the main thread."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def handler(signum, frame):
        interrupt.request(signum)
    old = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}

    def restore():
        for sig, h in old.items():
            signal.signal(sig, h)
    return restore


def _report_error(command, exc, code, as_json):
    hint = getattr(exc, "hint", "")
    print(f"{PROG}: error: {exc}", file=sys.stderr)
    if hint:
        print(f"hint: {hint}", file=sys.stderr)
    if as_json:
        print(output.dumps(output.error_json(command, exc, code)))


def main(argv=None):
    """Run ``nf-host`` with ``argv`` (default sys.argv[1:]); returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help(sys.stderr)
            return EXIT_USAGE
        _validate(args)
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else EXIT_USAGE)
    from .errors import NfError, EXIT_INTERNAL

    as_json = bool(getattr(args, "json", False))
    progress = Progress(enabled=False) if as_json else Progress()
    handler, old_level = _log_handler(args.verbose)
    restore_signals = _stop_on_signals()
    if args.command in ("find", "campaign", "sweep") and not as_json:
        print(f"{PROG}: plan: {_plan(args)[0]}", file=sys.stderr)
    try:
        try:
            fn = _target(*_TARGETS[args.command], args.command)
            from .session import COMMAND_LINE
            line = COMMAND_LINE.set([PROG, *(sys.argv[1:] if argv is None else argv)])
            try:
                result = fn(**_kwargs(args, progress))
            finally:
                COMMAND_LINE.reset(line)
        finally:
            progress.close()
        plot = getattr(args, "plot", None)
        if as_json:
            if args.command != "sim-board":
                doc = output.to_json(args.command, result)
                if plot:
                    doc["plot"] = os.path.abspath(plot)
                print(output.dumps(doc))
        else:
            text = output.format_result(args.command, result)
            if text:
                print(text)
            if plot:
                print(f"{PROG}: the plot is in {os.path.abspath(plot)}", file=sys.stderr)
        sys.stdout.flush()          # a closed pipe is reported here, not at exit
        return 0
    except KeyboardInterrupt as exc:
        restore_signals()
        interrupt.clear()
        signum = getattr(exc, "signum", signal.SIGINT)
        name = signal.Signals(signum).name
        code = 128 + signum
        where = getattr(args, "out", None)
        saved = f"; the data so far is in {where}" if where and os.path.exists(where) else ""
        print(f"{PROG}: interrupted ({name}){saved}", file=sys.stderr)
        if as_json:
            print(output.dumps({"command": args.command, "ok": False,
                                "error": {"type": "KeyboardInterrupt",
                                          "message": f"interrupted ({name})",
                                          "hint": "", "exit_code": code}}))
        return code
    except BrokenPipeError:         # the reader of stdout has gone (nf-host ... | head)
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error
        except (OSError, ValueError):                                        # at exit
            pass
        return EXIT_BROKEN_PIPE
    except NfError as exc:
        _report_error(args.command, exc, exc.exit_code, as_json)
        if args.verbose >= 2:
            traceback.print_exc(file=sys.stderr)
        return exc.exit_code
    except Exception as exc:        # a bug: show everything
        traceback.print_exc(file=sys.stderr)
        print(f"{PROG}: internal error (a bug, please report it with the output above)", file=sys.stderr)
        if as_json:
            print(output.dumps(output.error_json(args.command, exc, EXIT_INTERNAL)))
        return EXIT_INTERNAL
    finally:
        restore_signals()
        logging.getLogger().removeHandler(handler)
        logging.getLogger().setLevel(old_level)
