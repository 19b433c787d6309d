"""The subcommands on raw records at one platform angle: ``record`` (raw records for a time into a
data file) and ``allan`` (the Allan deviation of the input rate, from a file or a new recording).
"""

import dataclasses
import math
import os

import numpy as np

from .errors import UsageError, FindFailed
from .samples import calibrate_k
from .session import Instrument, open_session
from .dwell import _samples
from .cleanup import _step, finished
from .replay import _clock_of
from .homing import home_session

_TWO_PI = 2 * math.pi


def record(*, duration, angle=None, out, device=None, sim=False, preset=None, seed=None,
           settings=None, latitude=None, plot=None, progress=None):
    """Raw records for ``duration`` s (bias running, platform at ``angle`` if given, homed to
    its index first: :func:`host.homing.home_session`) to ``out``; ``plot``: the input rate of
    each sample against time."""
    if out is None:
        raise UsageError("record needs --out FILE")
    s = open_session(device=device, sim=sim, preset=preset, seed=seed, settings=settings,
                     latitude=latitude if latitude is not None else 0.0, out=out, command="record",
                     config=lambda inst: {"options": {"duration": duration, "angle": angle}})
    with finished(s):
        b = s.board
        b.configure(bias_turns=s.inst.turns, bias_cpr=s.inst.bias_cpr, mark_pos=0)
        b.set_platform_profile(s.inst.profile())
        homing = home_session(s) if angle is not None else None   # before the move
        b.stream(True)
        b.bias_start()
        if angle is not None:
            s.move_to(angle)
        n = max(1, math.ceil(duration / (_TWO_PI / (math.pi))))       # 2-s revolutions
        done = 0
        for recs in s.iter_records():
            done += len(recs)
            _step(progress, min(done, n), n, "recording")
            if done >= n:
                break
        b.bias_stop()
        res = {"records": int(sum(len(p) for p in s.parts)), "file": os.fspath(out),
               "duration": float(duration)}
        if homing is not None:
            res["homing"] = homing.to_dict()
    if plot is not None:
        from .plots import plot_record
        plot_record(plot, _input_rate(s.records(), s.inst, s.clock_hz))
    return res


def _check_one_angle(file, records):
    """DataFileError unless the platform stood at one angle over the records (the input rate
    of a file that spans several positions, a find's, changes with the heading)."""
    from .errors import DataFileError
    pos = np.asarray(records["plat_pos"]).astype(np.int64)
    moving = np.count_nonzero(np.asarray(records["plat_moving"]))
    if len(pos) and (moving or pos.max() - pos.min() > 4):
        raise DataFileError(f"{file}: the platform moved during it ({moving} records while "
                            f"moving, positions {pos.min()}..{pos.max()} counts): an Allan "
                            "deviation needs one platform angle",
                            hint="record one: nf-host record --duration SECONDS --out FILE")


def _input_rate(records, inst, clock_hz):
    """``(t s, rate rad/s)`` of each valid full-revolution sample (K self-calibrated)."""
    smp = _samples(records, inst)
    k = calibrate_k(smp).k
    use = (smp.reasons == 0) & (smp.s != 0)
    a = (smp.d_rlg - smp.s * k)[use] * inst.q
    d = smp.duration[use] / clock_hz
    t = (smp.t_start[use] - smp.t_start[0]).astype(np.float64) / clock_hz
    return t, a / d


def allan(*, file=None, recover=False, duration=None, angle=None, out=None, device=None, sim=False,
          preset=None, seed=None, settings=None, latitude=None, plot=None, progress=None):
    """Allan deviation (allantools) of the input rate, per sample, from a file or a new
    recording (saved to ``out``, else to ``allan-YYYYmmdd-HHMMSS.nfr`` here; the result's
    ``recording`` says where)."""
    import allantools
    from sim.preset import Preset
    from .datafile import read_datafile
    recording = None
    if file is None:            # the raw data is saved first: --out, else a new file here
        import time
        recording = out or time.strftime("allan-%Y%m%d-%H%M%S.nfr")
        record(duration=duration, angle=angle, out=recording, device=device, sim=sim,
               preset=preset, seed=seed, settings=settings, latitude=latitude, progress=progress)
        file = recording
    data = read_datafile(file, recover=recover)
    preset = Preset.from_dict(data.header["preset"])
    inst = Instrument.from_preset(preset)
    clock = _clock_of(data.header, preset)
    turns = [ev.get("turns") for ev in data.events if ev.get("type") == "bias_turns"]
    if turns and turns[-1]:
        inst = dataclasses.replace(inst, turns=int(turns[-1]))
    _check_one_angle(file, data.records)
    try:
        t, rate = _input_rate(data.records, inst, clock)
    except ValueError as exc:           # no K: the table never ran both ways
        period = 4.0 * inst.turns       # s: 2*turns revolutions of about 2 s
        raise FindFailed(f"{file}: the Allan deviation needs the bias table's both directions: "
                         f"{exc}", hint=f"record at least one bias cycle, about {period:.0f} s "
                         f"({inst.turns} turns each way), e.g. nf-host record --duration "
                         f"{10 * period:.0f}") from None
    dt = float(np.mean(np.diff(t))) if len(t) > 1 else 2.0
    if len(rate) < 3:
        raise FindFailed(f"{file}: {len(rate)} good samples are too few for an Allan deviation")
    taus, adev, err, ns = allantools.oadev(rate, rate=1.0 / dt, data_type="freq", taus="octave")
    res = {"tau": taus.tolist(), "adev": adev.tolist(), "adev_error": err.tolist(),
           "samples": int(len(rate))}
    if recording is not None:
        res["recording"] = os.fspath(recording)
    if plot is not None:
        from .plots import plot_allan
        plot_allan(plot, res)
    return res
