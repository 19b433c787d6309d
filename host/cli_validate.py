"""The checks of ``nf-host`` across arguments, made before any twin is built or board opened
(every preset value included; exit 2 on the first), and the plan of a find, campaign or sweep:
what it is going to do and about how long it takes.
"""

import argparse
import math
import os

from .cli_args import (MAX_LATITUDE_DEG, LONGEST_UNASKED, FIND_BUDGET_S, FIND_OVERHEAD_S,
                       _device)
from .units import deg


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
    if m is not None and cmd in ("find", "campaign", "sweep") \
            and args.estimator not in ("moving", "gateware"):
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
    if finds and args.estimator == "gateware" and (n is not None or args.dwell is not None):
        _check_gateware_dwell(args, the_preset, n, error)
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


def _check_gateware_dwell(args, preset, n, error):
    """``--estimator gateware``: the fine dwell (whole bias cycles) must fit the board's
    accumulator (at most N_MAX samples, :mod:`contract.accumulator`)."""
    from contract.accumulator import N_MAX
    turns = args.turns or preset.table.turns
    revs = n if n is not None else max(2, round(args.dwell / (2 * math.pi / preset.table.rate)))
    cycles = max(1, round(revs / (2 * turns)))
    total = 2 * (turns + 1) * cycles
    if total > N_MAX:
        error(f"--estimator gateware: a fine dwell of {cycles} bias cycles is {total} samples, "
              f"more than the gateware accumulator's {N_MAX}; give a shorter -N or --dwell, or "
              "--estimator moving")
