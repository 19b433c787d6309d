"""One dwell of the find: receiving its records in whole bias cycles from the first still sample,
filling lost records so the cycles stay aligned, and the rate of a position from any estimator
with the noise model that fits it (whole counts or interpolated mark angles)."""

import dataclasses

import numpy as np

from . import estimators as est
from .errors import FindFailed
from .noise import residual_stats, pooled_noise
from .samples import samples_from_records, select_dwell, cycle_length, calibrate_k, Reason

__all__ = ["MIN_SAMPLES", "estimate_dwells"]

#: Fewest good samples a position's rate is computed from.
MIN_SAMPLES = 4


def _fill_gaps(records, *, period):
    """Records lost on the way (a sequence gap: a frame dropped by its CRC, a FIFO loss) replaced
    by placeholders, so that the samples stay aligned with the table's revolutions and a dwell
    still spans whole bias cycles. Returns ``(records, bad)``: ``bad`` marks, per sample, the two
    samples around each placeholder (left out as ``seq_gap``). The placeholder's table direction
    is the one a cycle (``period`` samples) earlier or later."""
    r = np.asarray(records)
    if len(r) < 2:
        return r, np.zeros(max(len(r) - 1, 0), dtype=bool)
    steps = np.diff(r["seq"].astype(np.int64)) % (1 << 32)
    if np.all(steps == 1) or np.any(steps == 0) or np.any(steps > 4 * period):
        return r, np.zeros(len(r) - 1, dtype=bool)     # no gap, or nothing to align to
    pos = np.concatenate([[0], np.cumsum(steps)])
    out = np.zeros(int(pos[-1]) + 1, dtype=r.dtype)
    out[pos] = r
    real = np.zeros(len(out), dtype=bool)
    real[pos] = True
    out["seq"] = (int(r["seq"][0]) + np.arange(len(out))) & 0xFFFF_FFFF
    bad = np.zeros(len(out) - 1, dtype=bool)
    for j in np.nonzero(~real)[0].tolist():
        a = int(pos[np.searchsorted(pos, j) - 1])
        b = int(pos[np.searchsorted(pos, j)])
        ta, tb = int(out["t_mark"][a]), int(out["t_mark"][b])
        span = (tb - ta) % (1 << 64)
        for name in ("rlg_mark", "rlg_ref", "plat_pos", "dir"):
            out[name][j] = out[name][a]
        out["t_mark"][j] = (ta + span * (j - a) // (b - a)) % (1 << 64)
        out["plat_moving"][j] = out["plat_moving"][a] | out["plat_moving"][b]
        if j - period >= 0:
            out["bias_delta"][j] = out["bias_delta"][j - period]
        elif j + period < len(out) and real[j + period]:
            out["bias_delta"][j] = out["bias_delta"][j + period]
        bad[j - 1] = True
        if j < len(bad):
            bad[j] = True
    return out, bad


def _samples(records, inst):
    """:class:`host.samples.Samples` of records, lost records filled in (:func:`_fill_gaps`)."""
    recs, bad = _fill_gaps(records, period=cycle_length(inst.turns))
    smp = samples_from_records(recs, bias_cpr=inst.bias_cpr)
    if np.any(bad):
        reasons = smp.reasons | np.where(bad, np.uint16(Reason.SEQ_GAP), np.uint16(0))
        smp = dataclasses.replace(smp, reasons=reasons.astype(np.uint16))
    return smp


def _still_start(samples):
    """Index of the first sample after which the platform is still (both ends not moving)."""
    moving = (samples.records["plat_moving"][:-1] | samples.records["plat_moving"][1:]) != 0
    bad = np.nonzero(moving | (samples.records["first"][1:] != 0))[0]
    return int(bad[-1]) + 1 if len(bad) else 0


def _dwell_start(samples, turns):
    """Where a dwell may begin: the first still sample (:func:`_still_start`), or later, just
    after the last half cycle that does not hold ``turns`` revolutions (the bias sequencer's
    BIAS_TURNS was changed while it ran: the half cycle in progress keeps the old count)."""
    a = _still_start(samples)
    s = samples.s
    zero = np.nonzero(s == 0)[0]
    if len(zero) < 2:
        return a
    runs = np.diff(zero) - 1                     # revolutions between successive reversals
    odd = np.nonzero((runs != turns) & (zero[1:] >= a))[0]
    return max(a, int(zero[odd[-1] + 1])) if len(odd) else a


def _uses_interpolation(estimator, samples):
    """The interpolated and optimal estimators run on the interpolated mark angles when most
    of the dwell's valid samples have them (else the optimal one falls back to whole counts)."""
    if estimator == "interpolated":
        return True
    if estimator != "optimal":
        return False
    valid = int(np.count_nonzero(samples.valid))
    return valid > 0 and np.count_nonzero(samples.interp_ok) >= 0.9 * valid


def _noise(inst, clock_hz, samples, *, interpolated, pool=()):
    """The estimators' noise model, measured (:mod:`host.noise`): the random walk and the
    reversals' lock-in step from the interpolated residuals of this dwell and of the find's
    other dwells (``pool``: their :class:`host.noise.ResidualStats`), or the random walk from a
    calibration (``inst.arw`` > 0); a white mark error of whole-count rounding (1/12 count^2)
    or of the interpolation's timestamps. None (the estimator's own fallback from this dwell's
    residuals) when the data cannot give it."""
    stats = list(pool) + [residual_stats(samples)]
    return pooled_noise(stats, interpolated=interpolated, arw=inst.arw or None, q=inst.q,
                        clock_hz=clock_hz)


def _apply(samples, inst, *, estimator, m, clock_hz, k, pool=()):
    """One estimator on prepared samples (K given, or self-calibrated from them); ``pool``: the
    residual statistics of the find's other dwells, for the noise model."""
    interp = _uses_interpolation(estimator, samples)
    if k is None:
        k = calibrate_k(samples, interpolated=interp).k
    kw = {"m": m} if estimator == "moving" else {}
    if estimator == "optimal":
        kw["interpolated"] = interp
    noise = _noise(inst, clock_hz, samples, interpolated=interp, pool=pool)
    return est.ESTIMATORS[estimator](samples, k=k, q=inst.q, clock_hz=clock_hz, noise=noise, **kw)


def _select(records, inst, *, cycles, label):
    """The samples of one dwell's records: whole bias cycles from the first still sample."""
    samples = None
    try:
        samples = _samples(records, inst)
        return select_dwell(samples, turns=inst.turns,
                            start=_dwell_start(samples, inst.turns), cycles=cycles)
    except ValueError as exc:
        raise _too_few(label, samples, exc) from exc


def _too_few(label, samples, exc):
    why = ""
    if samples is not None:
        left = samples.left_out()
        why = (f" ({int(np.count_nonzero(samples.valid))} of {len(samples)} samples good; "
               "left out: " + (", ".join(f"{k} {v}" for k, v in left.items()) or "none") + ")")
    return FindFailed(f"{label}: too few good samples for a rate{why}: {exc}")


def _checked(e, label):
    if e.used < MIN_SAMPLES:
        reasons = ", ".join(f"{k} {v}" for k, v in e.left_out_reasons.items()) or "none"
        raise FindFailed(f"{label}: too few good samples: {e.used} used, {e.left_out} left out "
                         f"({reasons}); at least {MIN_SAMPLES} are needed")
    return e


def _estimate(records, inst, *, estimator, m, clock_hz, k=None, cycles=None, label="dwell",
              pool=()):
    """The rate of one dwell's records (whole bias cycles from the first still sample); returns
    ``(RateEstimate, Samples)``. FindFailed when the dwell cannot give one."""
    samples = _select(records, inst, cycles=cycles, label=label)
    try:
        e = _apply(samples, inst, estimator=estimator, m=m, clock_hz=clock_hz, k=k, pool=pool)
    except ValueError as exc:
        raise _too_few(label, samples, exc) from exc
    return _checked(e, label), samples


def estimate_dwells(dwells, inst, *, estimator, m, clock_hz, labels=None):
    """The rates of several dwells of one find with one noise model pooled over all of them
    (:mod:`host.noise`): ``dwells`` ``[(records, cycles)]``; returns ``[(RateEstimate,
    Samples)]`` in order."""
    labels = labels or [f"dwell {i + 1}" for i in range(len(dwells))]
    smps = [_select(r, inst, cycles=c, label=lb) for (r, c), lb in zip(dwells, labels)]
    stats = [residual_stats(s) for s in smps]
    out = []
    for i, (smp, lb) in enumerate(zip(smps, labels)):
        try:
            e = _apply(smp, inst, estimator=estimator, m=m, clock_hz=clock_hz, k=None,
                       pool=stats[:i] + stats[i + 1:])
        except ValueError as exc:
            raise _too_few(lb, smp, exc) from exc
        out.append((_checked(e, lb), smp))
    return out


def _cycles(n_samples, inst):
    """Whole bias cycles for a dwell of ``n_samples`` revolutions (the reversal samples, a few
    tens of milliseconds each, come on top: the paper's 48 samples are 3 cycles of 8 + 8)."""
    return max(1, round(n_samples / (2 * inst.turns)))


def _dwell(session, n_samples, label, *, live=None):
    """Records of one still dwell of ``n_samples`` samples rounded to whole bias cycles, after the
    platform has settled; returns ``(records, cycles)``.

    ``live(samples, still)`` is called with the dwell's samples so far and how many of them are
    still (from the first still sample) whenever a record arrives; if it returns True at a
    whole bias cycle, the dwell ends there (fewer cycles)."""
    period = cycle_length(session.inst.turns)
    cycles = _cycles(n_samples, session.inst)
    session.event("dwell_start", label=label, cycles=cycles)
    session.phase = f"dwell {label}"
    buf, have, used, seen = None, 0, None, 0
    for recs in session.iter_records():
        if buf is None or have + len(recs) > len(buf):      # grow (concatenating structured
            grown = np.zeros(2 * (have + len(recs)) + 4 * period, dtype=recs.dtype)  # arrays
            if buf is not None:                                # is slow)
                grown[:have] = buf[:have]
            buf = grown
        buf[have:have + len(recs)] = recs
        have += len(recs)
        allr = buf[:have]
        smp = _samples(allr, session.inst)
        a = _dwell_start(smp, session.inst.turns)
        still = len(smp) - a
        for c in range(seen // period + 1, min(still, cycles * period) // period + 1):
            # every whole cycle reached by this batch, in order
            if c < cycles and live is not None and live(smp[a:a + c * period], c * period, True):
                used = c
                break
        if used is not None:
            break
        if still >= cycles * period:
            used = cycles
            break
        if live is not None and still > 0 and still % period:
            live(smp[a:], still, False)
        seen = still
    session.event("dwell_end", label=label, records=have, cycles=used)
    return allr.copy(), used
