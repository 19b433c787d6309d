"""From parsed arguments to the subcommand's procedure: which function runs it
(``host.procedures.<name>``, ``host.device_commands.sim_board`` for ``sim-board``, imported only
when it runs)
and its keyword arguments in SI (``docs/cli.md``).
"""

import importlib
import os
import sys

from . import output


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


def _sim_pace(args):
    """``(realtime, speed)`` of ``sim-board``: --realtime or --fast as given, else realtime when
    --speed is given or stdout is a terminal (a person), fast otherwise (tests, the bench)."""
    from .errors import UsageError
    speed = getattr(args, "speed", None)
    pace = getattr(args, "pace", None)
    if pace == "fast" and speed is not None:
        raise UsageError("--speed paces the board; it means nothing with --fast",
                         hint="drop --fast (--speed implies --realtime), or drop --speed")
    if pace is None:
        pace = "realtime" if speed is not None or sys.stdout.isatty() else "fast"
    return pace == "realtime", 1.0 if speed is None else speed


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
        from .device_commands import serve_errors
        with serve_errors():
            args.host, args.port = parse_listen(args.listen)
    if c == "sim-board":
        realtime, speed = _sim_pace(args)
        pace = (f"at {speed:g}x a board's pace" if speed != 1 else "at a board's pace") \
            if realtime else "as fast as it computes"

        def ready(url):
            if args.json:
                print(output.dumps({"command": c, "ok": True, "url": url}), flush=True)
            else:
                print(f"serving the simulated board on {url}, {pace} (Ctrl-C to stop)", flush=True)
        return {"host": args.host, "port": args.port, "preset": args.preset, "seed": args.seed,
                "settings": dict(args.settings), "latitude": args.latitude, "heading": args.heading,
                "realtime": realtime, "speed": speed, "ready": ready, "progress": progress}
    raise AssertionError(c)


_TARGETS = {"find": ("host.procedures", "find"), "campaign": ("host.procedures", "campaign"),
            "sweep": ("host.procedures", "sweep"), "record": ("host.procedures", "record"),
            "replay": ("host.procedures", "replay"), "allan": ("host.procedures", "allan"),
            "status": ("host.procedures", "status"), "load": ("host.procedures", "load"),
            "sim-board": ("host.device_commands", "sim_board")}
