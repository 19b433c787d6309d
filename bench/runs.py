"""Fine finds on the twin, every estimator on the same two dwells, and a pool to run many.

One run (:func:`fine_find_run`) opens a fresh twin of the "paper" preset for one seed, starts the
bias table, and does the host's east-west fine find (:func:`host.procedures.fine_find`) with the
sensitive axis first at east taken from the twin's truth, or at ``offset`` (rad) from it. The four
estimators' azimuths come from :func:`host.procedures.compare_estimators` on those dwells; each
estimator's 1-sigma comes twice: from the gyro's ARW (the procedure's noise model) and from the
dwells' own scatter (``noise=None``). Results are plain dicts in SI (rad, s), so they pickle
across processes and go into report.json.

:func:`sweep_run` is the linearity sweep (paper Fig. 5) on one twin: ``count`` fine finds with
position 1 stepped by ``step`` from ``start`` (rad, from east), in parts of a few tens of finds
per twin: the twin's platform keeps every motor step of its moves (about 70 MB per find), so
one twin for the whole sweep would hold gigabytes.
"""

import math
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from host import estimators as est
from host.dwell import estimate_dwell
from host.procedures import open_session, fine_find, compare_estimators
from host.solvers import two_position

__all__ = ["ESTIMATOR_NAMES", "fine_find_run", "sweep_run", "run_tasks", "find_time_of_samples",
           "samples_for_cycles"]

_TWO_PI = 2 * math.pi

#: The estimators compared, in the report's order.
ESTIMATOR_NAMES = tuple(est.ESTIMATORS)


def _wrap_pi(x):
    return (x + math.pi) % _TWO_PI - math.pi


def samples_for_cycles(cycles, *, turns):
    """Full-revolution samples per position for ``cycles`` bias cycles of ``turns`` each way
    (the value to pass as ``samples=``; the reversal samples come on top)."""
    return 2 * int(turns) * int(cycles)


def find_time_of_samples(samples, *, sample_time=2.0, move_time=8.0):
    """Nominal find time of a fine find, s: two dwells of ``samples`` revolutions of
    ``sample_time`` s and one platform move (the paper: 2 * 48 * 2 s + 8 s = 200 s)."""
    return 2 * samples * sample_time + move_time


def _start(session):
    b, inst = session.board, session.inst
    b.configure(bias_turns=inst.turns, bias_cpr=inst.bias_cpr, mark_pos=0, acc_k=inst.rlg_cpr)
    b.set_platform_profile(inst.profile())
    b.stream(True)
    b.bias_start()
    session.wait_records(3)


def _per_estimator(session, dwells, angles, *, truth):
    """Azimuth error, heading of position 1 and both sigmas of every estimator (rad)."""
    inst, clock = session.inst, session.clock_hz
    az = compare_estimators(session, dwells, angles, az0=truth)
    out, meta = {}, {}
    for name in ESTIMATOR_NAMES:
        pair = [estimate_dwell(r, inst, estimator=name, m=None, clock_hz=clock)
                for r in dwells]
        ests = [p[0] for p in pair]
        fn = est.ESTIMATORS[name]
        kw = {"interpolated": bool(ests[0].details.get("interpolated"))} \
            if name == "optimal" else {}
        data = [fn(smp, k=e.k, q=inst.q, clock_hz=clock, noise=None, **kw)
                for e, (_, smp) in zip(ests, pair)]
        sol = two_position(ests[0].rate, ests[1].rate, p1=angles[0], p2=angles[1],
                           latitude=session.latitude, sigma_w1=ests[0].sigma,
                           sigma_w2=ests[1].sigma, az0_hint=truth)
        sol_d = two_position(data[0].rate, data[1].rate, p1=angles[0], p2=angles[1],
                             latitude=session.latitude, sigma_w1=data[0].sigma,
                             sigma_w2=data[1].sigma, az0_hint=truth)
        out[name] = {"error": _wrap_pi(az[name] - truth),
                     "heading1": (az[name] + angles[0]) % _TWO_PI,
                     "sigma_model": sol.sigma_azimuth, "sigma_data": sol_d.sigma_azimuth,
                     "used": [e.used for e in ests], "details": dict(ests[0].details)}
        if name == "ordinary":
            clk = float(clock)
            first, last = pair[0][1].records["t_mark"][0], pair[1][1].records["t_mark"][-1]
            meta = {"dwell_time": [e.duration / clk for e in ests],
                    "find_time": int(np.uint64(last) - np.uint64(first)) / clk,
                    "noise": {"white_var": ests[0].noise.white_var,
                              "rw_var": ests[0].noise.rw_var}}
    return out, meta


def fine_find_run(seed, *, samples=48, settings=None, offset=0.0):
    """One fine find on a fresh twin (see the module doc): ``{"seed", "samples", "settings",
    "estimators": {name: {...}}, "dwell_time", "find_time", "board_seconds", "wall_seconds"}``."""
    w0 = time.perf_counter()
    s = open_session(sim=True, preset="paper", seed=seed, settings=settings, command="bench")
    try:
        _start(s)
        truth = s.truth["true_azimuth"]
        p1 = (math.pi / 2 - truth + offset) % _TWO_PI
        b0 = s.board.board_time()
        fine = fine_find(s, az0=truth, estimator="moving", samples=samples, p1=p1)
        board = s.board.board_time() - b0
        per, meta = _per_estimator(s, fine.dwells, fine.angles, truth=truth)
    finally:
        s.board.close()
    return {"seed": int(seed), "samples": int(samples), "settings": dict(settings or {}),
            "offset": float(offset), "estimators": per, **meta, "board_seconds": board,
            "wall_seconds": time.perf_counter() - w0}


def sweep_run(seed, *, count, step, start, first=0, samples=48, settings=None):
    """Part of the linearity sweep on one twin: find ``i`` (``first`` .. ``first+count-1``) has
    position 1 at ``start + i*step`` rad from east. Returns ``{"x": [...], "ideal": [...],
    "y": {name: [...]}, ...}``, ``y`` the measured heading of position 1 minus 90° (rad),
    ``ideal`` the commanded one, ``actual`` the one of the platform encoder's position."""
    w0 = time.perf_counter()
    s = open_session(sim=True, preset="paper", seed=seed, settings=settings, command="bench-sweep")
    ys = {name: [] for name in ESTIMATOR_NAMES}
    xs, ideal, actual = [], [], []
    try:
        _start(s)
        truth = s.truth["true_azimuth"]
        p_east = (math.pi / 2 - truth) % _TWO_PI
        b0 = s.board.board_time()
        for i in range(first, first + count):
            off = start + i * step
            fine = fine_find(s, az0=truth, estimator="moving", samples=samples,
                             p1=p_east + off)
            per, _ = _per_estimator(s, fine.dwells, fine.angles, truth=truth)
            xs.append(i)
            ideal.append(off)
            actual.append(_wrap_pi(truth + fine.angles[0] - math.pi / 2))
            for name in ESTIMATOR_NAMES:
                ys[name].append(_wrap_pi(per[name]["heading1"] - math.pi / 2))
        board = s.board.board_time() - b0
    finally:
        s.board.close()
    return {"seed": int(seed), "x": xs, "ideal": ideal, "actual": actual, "y": ys,
            "samples": int(samples), "step": float(step), "start": float(start),
            "board_seconds": board, "wall_seconds": time.perf_counter() - w0}


def _call(task):
    fn, kwargs = task
    return {"fine_find": fine_find_run, "sweep": sweep_run}[fn](**kwargs)


def run_tasks(tasks, *, jobs=None, progress=None):
    """Run ``[(kind, kwargs)]`` tasks (kind "fine_find" or "sweep") on ``jobs`` processes
    (default: the CPUs, at most 2); results in the tasks' order. ``progress(done, total)``."""
    jobs = jobs or min(2, os.cpu_count() or 1)
    results = [None] * len(tasks)
    if jobs <= 1:
        for i, t in enumerate(tasks):
            results[i] = _call(t)
            if progress:
                progress(i + 1, len(tasks))
        return results
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(_call, t): i for i, t in enumerate(tasks)}
        done = 0
        from concurrent.futures import as_completed
        for f in as_completed(futures):
            results[futures[f]] = f.result()
            done += 1
            if progress:
                progress(done, len(tasks))
    return results
