"""``nf-host``: the command line of the north finder (``docs/cli.md``).

Parses and checks the arguments up front (:mod:`host.cli_args`, :mod:`host.cli_parser`,
:mod:`host.cli_validate`), converts them to SI and calls the procedure of the subcommand
(``host.procedures.<name>``, ``host.device_commands.sim_board`` for ``sim-board``;
:mod:`host.cli_dispatch`),
imported only when that subcommand runs. Prints the result for people or as JSON
(:mod:`host.output`). Exit status:
0 on success, ``NfError.exit_code`` for the host's errors (also 11,
:class:`host.errors.AccumulatorMismatch`, after a find whose result is printed but whose board's
accumulator disagreed with the host's sums), 2 for a bad command line, 130 after
Ctrl-C or SIGINT and 143 after SIGTERM, from a terminal, a script or a supervisor alike (once the
procedure has cleaned up and saved its data), 1 for anything else (a bug).
"""

import logging
import os
import signal
import sys
import threading
import traceback

from . import interrupt, output
from .progress import Progress
# The names below are this module's as they always were (imported from here by the tests).
from .cli_args import (PROG, ESTIMATORS, DEFAULT_ESTIMATOR, LOAD_BOARDS,  # noqa: F401
                       LOAD_VARIANTS, MAX_LATITUDE_DEG, DEFAULT_SIM_PORT, LONGEST_UNASKED,
                       FIND_BUDGET_S, FIND_OVERHEAD_S, DEFAULT_SWEEP_STEP_ARCMIN, DEVICE_SCHEMES,
                       _angle, _latitude, _float, _device, _seconds, _count, _seed,
                       _sigma_arcsec, _arw, _step_arcmin, _setting, _setting_value, _png, _port)
from .cli_parser import (build_parser, _output_parent, _parents,  # noqa: F401
                         _estimate_parent, _EPILOGS, _version)
from .cli_validate import _plan, _duration, _validate  # noqa: F401
from .cli_dispatch import (_target, _board_kwargs, _find_kwargs, _kwargs,  # noqa: F401
                           _TARGETS)

__all__ = ["main", "build_parser", "ESTIMATORS", "LOAD_BOARDS", "LOAD_VARIANTS", "MAX_LATITUDE_DEG",
           "EXIT_USAGE", "EXIT_INTERRUPTED", "DEFAULT_SIM_PORT"]

EXIT_USAGE = 2
#: The reader of stdout went away (a pipe into head): 128 + SIGPIPE, as a shell reports it.
EXIT_BROKEN_PIPE = 141
EXIT_INTERRUPTED = 130

_log = logging.getLogger("host.cli")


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


def _result_fault(result):
    """The gateware fault a find's result reports (``gateware_fault``; a campaign's: of any of
    its runs), or None."""
    res = output.as_mapping(result) or {}
    runs = res.get("runs") if isinstance(res.get("runs"), list) else []
    faults = [r.get("gateware_fault") for r in [res, *[output.as_mapping(x) or {} for x in runs]]]
    faults = [f for f in faults if f]
    return "; ".join(dict.fromkeys(faults)) or None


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
        fault = _result_fault(result)
        if fault:                   # the result is printed (the host's azimuth), the exit says it
            from .errors import AccumulatorMismatch
            print(f"{PROG}: warning: {fault}", file=sys.stderr)
            print(f"hint: {AccumulatorMismatch.hint}", file=sys.stderr)
            return AccumulatorMismatch.exit_code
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
