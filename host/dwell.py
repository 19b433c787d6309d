"""One dwell of the find: receiving its records from the first still sample (in whole bias
cycles, or for the optimal estimator to any full revolution), filling lost records so the cycles
stay aligned, and the rate of a position from any estimator with the noise model that fits it
(whole counts or interpolated mark angles)."""

import dataclasses
from dataclasses import dataclass

import numpy as np

from . import estimators as est
from .errors import FindFailed
from .noise import residual_stats, pooled_noise
from .samples import samples_from_records, select_dwell, cycle_length, calibrate_k, Reason

__all__ = ["MIN_SAMPLES", "Dwell", "estimate_dwells", "whole_cycles_for", "dwell_start",
           "estimate_dwell"]

#: Fewest good samples a position's rate is computed from.
MIN_SAMPLES = 4


@dataclass(frozen=True)
class Dwell:
    """One still dwell as received: its records, the samples it spans from its start (the first
    still sample after the last irregular half cycle; None: as many whole bias cycles as the
    records hold) and the bias table's revolutions each way while it ran."""
    records: np.ndarray
    length: int | None
    turns: int

    @property
    def cycles(self):
        """Bias cycles the dwell spans (a fraction when it ended between cycles)."""
        if self.length is None:
            return None
        c = self.length / cycle_length(self.turns)
        return int(c) if c == int(c) else round(c, 2)


def whole_cycles_for(estimator):
    """Whether ``estimator``'s dwells must span whole bias cycles: all but the optimal one,
    which fits the direction term K and may end at any full revolution."""
    return estimator != "optimal"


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


def dwell_start(samples, turns):
    """Where a dwell may begin: the first still sample (:func:`_still_start`), or later, just
    after the last half cycle that does not hold ``turns`` revolutions (the bias sequencer's
    BIAS_TURNS was changed while it ran: the half cycle in progress keeps the old count). A half
    cycle with lost records in it (a sequence gap, a full FIFO) is short for that reason, not
    for the count: it does not move the start (else a lossy link would hold every dwell back)."""
    a = _still_start(samples)
    s = samples.s
    zero = np.nonzero(s == 0)[0]
    if len(zero) < 2:
        return a
    runs = np.diff(zero) - 1                     # revolutions between successive reversals
    lost = (samples.reasons & np.uint16(Reason.SEQ_GAP | Reason.LOST)) != 0
    lost_before = np.concatenate(([0], np.cumsum(lost)))
    lossy = lost_before[zero[1:] + 1] - lost_before[zero[:-1]] > 0
    odd = np.nonzero((runs != turns) & ~lossy & (zero[1:] >= a))[0]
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


def _select(dwell, inst, *, label):
    """The samples of one :class:`Dwell`: its ``length`` samples (or whole bias cycles) from
    where it may begin (:func:`dwell_start`)."""
    samples = None
    inst = dataclasses.replace(inst, turns=dwell.turns)
    try:
        samples = _samples(dwell.records, inst)
        return select_dwell(samples, turns=dwell.turns, start=dwell_start(samples, dwell.turns),
                            length=dwell.length)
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


def estimate_dwell(dwell, inst, *, estimator, m, clock_hz, k=None, label="dwell", pool=()):
    """The rate of one :class:`Dwell`; returns ``(RateEstimate, Samples)``. FindFailed when the
    dwell cannot give one."""
    samples = _select(dwell, inst, label=label)
    try:
        e = _apply(samples, inst, estimator=estimator, m=m, clock_hz=clock_hz, k=k, pool=pool)
    except ValueError as exc:
        raise _too_few(label, samples, exc) from exc
    return _checked(e, label), samples


_estimate = estimate_dwell     # the name the find's modules call it by


def estimate_dwells(dwells, inst, *, estimator, m, clock_hz, labels=None):
    """The rates of several :class:`Dwell` of one find with one noise model pooled over all of
    them (:mod:`host.noise`); returns ``[(RateEstimate, Samples)]`` in order."""
    labels = labels or [f"dwell {i + 1}" for i in range(len(dwells))]
    smps = [_select(d, inst, label=lb) for d, lb in zip(dwells, labels)]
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


def _ends_here(s, n, *, period, whole_cycles):
    """Whether a dwell may end after its first ``n`` samples (directions ``s``): at a whole
    bias cycle, or (``whole_cycles`` False) at any full revolution once it holds both ways."""
    if whole_cycles:
        return n % period == 0
    head = s[:n]
    return head[-1] != 0 and bool(np.any(head > 0)) and bool(np.any(head < 0))


#: A dwell that has received this many times its planned records (and two bias cycles) without
#: a still stretch that ends it fails instead of waiting for ever.
_MAX_DWELL_FACTOR = 3


def _chain(first, rest):
    if first is not None:
        yield first
    yield from rest


def _dwell(session, n_samples, label, *, live=None, whole_cycles=True, lead=False):
    """One still dwell of ``n_samples`` full revolutions (rounded to whole bias cycles when
    ``whole_cycles``) after the platform has settled; returns a :class:`Dwell`.

    ``live(samples, n, at_end)`` is called with the dwell's samples so far whenever a record
    arrives (``at_end``: the dwell may end there, see :func:`_ends_here`, its last point
    included); if it returns True at such a point, the dwell ends there (shorter). ``lead``: the
    dwell begins at the last record already received (the platform has not been commanded since:
    the first dwell of a find), not at the next one, a revolution sooner."""
    turns = session.inst.turns
    period = cycle_length(turns)
    revs = 2 * turns * _cycles(n_samples, session.inst) if whole_cycles else max(1, n_samples)
    before = next((p[-1:] for p in reversed(session.parts) if len(p)), None) if lead else None
    session.event("dwell_start", label=label, turns=turns, revolutions=revs,
                  lead=0 if before is None else 1)
    session.phase = f"dwell {label}"
    buf, have, used, seen = None, 0, None, 0
    for recs in _chain(before, session.iter_records()):
        if buf is None or have + len(recs) > len(buf):      # grow (concatenating structured
            grown = np.zeros(2 * (have + len(recs)) + 4 * period, dtype=recs.dtype)  # arrays
            if buf is not None:                                # is slow)
                grown[:have] = buf[:have]
            buf = grown
        buf[have:have + len(recs)] = recs
        have += len(recs)
        allr = buf[:have]
        smp = _samples(allr, session.inst)
        a = dwell_start(smp, turns)
        s = smp.s[a:]
        still = len(s)
        for n in range(seen + 1, still + 1):          # every sample of this batch, in order
            if not _ends_here(s, n, period=period, whole_cycles=whole_cycles):
                continue
            stop = live is not None and live(smp[a:a + n], n, True)
            if stop or np.count_nonzero(s[:n]) >= revs:
                used = n
                break
        if used is not None:
            break
        if live is not None and still > seen:
            live(smp[a:], still, False)
        seen = still
        if have > _MAX_DWELL_FACTOR * (revs + 2 * period):
            lost = int(np.count_nonzero(smp.reasons & np.uint16(Reason.SEQ_GAP | Reason.LOST)))
            raise FindFailed(f"{label}: no still stretch of {revs} revolutions in {have} records "
                             f"({lost} samples with lost records, the still part "
                             f"{still} samples long): the platform did not settle or the link "
                             "loses too much")
    d = Dwell(records=allr.copy(), length=used, turns=turns)
    session.event("dwell_end", label=label, records=have, samples=used, cycles=d.cycles,
                  turns=turns)
    return d
