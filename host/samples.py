"""Samples of one dwell, built from revolution records (:data:`contract.record.RECORD_DTYPE`).

Sample ``i`` spans records ``i`` and ``i + 1`` (two successive mark crossings). Per sample:

* ``d_rlg``: the RLG count difference ``rlg_mark[i+1] - rlg_mark[i]`` modulo 2**32, signed
  (counts);
* ``duration``: ``t_mark[i+1] - t_mark[i]`` modulo 2**64 (ticks);
* ``s``: the table's direction ``sign(bias_delta[i+1])``: +1 (a forward revolution, the table adds
  +K counts), -1 (backward, -K) or 0 (across a reversal, nothing);
* ``reasons``: why the sample is left out (:class:`Reason` bits; 0 = valid);
* ``d_interp``: the same difference between RLG angles interpolated below one count at the two
  marks (counts, float; NaN where not possible, see :func:`interpolated_mark_angle`).

The input-part increment of a sample is ``A_i = d_rlg_i - s_i * K`` with ``K`` the RLG counts per
table revolution: given (the gateware's ``ACC_K / 2**16``) or self-calibrated with
:func:`calibrate_k` from the forward and backward samples.

A dwell spans whole bias cycles (:func:`select_dwell`): with ``turns`` revolutions each way a cycle
is ``2 * (turns + 1)`` samples, ``turns`` forward, one reversal, ``turns`` backward, one reversal
(see :mod:`hdl.sequencer`), so forward and backward samples are equally many and the scale-factor
error, its asymmetry and any direction-dependent offset of the mark cancel. The optimal
estimator fits that direction term (K) instead, so its dwells may end at any full revolution
(``select_dwell(length=...)``).

Platform angles: ``plat_pos`` counts increase clockwise seen from above, like azimuth, so the
heading of the sensitive axis is the azimuth of the platform zero plus :func:`platform_angle`.
"""

import enum
from dataclasses import dataclass

import numpy as np

from contract.record import RECORD_DTYPE

__all__ = ["Reason", "Samples", "samples_from_records", "interpolated_mark_angle",
           "calibrate_k", "KCalibration", "still_runs", "select_dwell", "dwell_records",
           "cycle_length", "platform_angle", "k_from_fixed", "k_to_fixed", "FRAC_BITS"]

#: Fractional bits of the gateware's fixed-point K (``ACC_K``).
FRAC_BITS = 16
#: Platform angle of an encoder count c, in counts: the middle of [c, c + 1).
ENCODER_CENTRE = 0.5
#: Interpolation: longest extrapolation past t_ref1, in reference periods (t_ref1 - t_ref0).
MAX_EXTRAPOLATION = 2.0
#: Interpolation: how far (counts) the interpolated angle may lie outside [rlg_mark, rlg_mark + 1].
INTERP_TOLERANCE = 0.5


class Reason(enum.IntFlag):
    """Why a sample is left out (bits of :attr:`Samples.reasons`)."""
    SEQ_GAP = 1 << 0        #: the two records' sequence numbers are not consecutive (lost records)
    FIRST = 1 << 1          #: the closing record is the first mark after the index: no bias_delta
    LOST = 1 << 2           #: the closing record says records were lost (FIFO full) before it
    RLG_ERR = 1 << 3        #: illegal RLG transition during the sample
    BIAS_ERR = 1 << 4       #: illegal bias-encoder transition during the sample
    PLAT_ERR = 1 << 5       #: illegal platform-encoder transition during the sample
    RLG_STALE = 1 << 6      #: no RLG reference edge during the sample (RLG stopped or lost)
    PLAT_MOVING = 1 << 7    #: the platform was moving at either mark
    BIAS_DELTA = 1 << 8     #: bias_delta is not +/-counts per revolution nor 0
    EXCLUDED = 1 << 9       #: left out by the caller (see :meth:`Samples.exclude`)


#: Record flags that make the sample they close invalid, with their reason.
_FLAG_REASONS = (("first", Reason.FIRST), ("lost", Reason.LOST), ("rlg_err", Reason.RLG_ERR),
                 ("bias_err", Reason.BIAS_ERR), ("plat_err", Reason.PLAT_ERR),
                 ("rlg_stale", Reason.RLG_STALE))


def k_from_fixed(k_fixed):
    """The gateware's fixed-point ``ACC_K`` (counts * 2**16) -> counts per revolution."""
    return int(k_fixed) / (1 << FRAC_BITS)


def k_to_fixed(k):
    """Counts per revolution -> the gateware's fixed point (nearest integer of k * 2**16)."""
    return int(round(float(k) * (1 << FRAC_BITS)))


def _wrap32(x):
    x = np.asarray(x, dtype=np.int64)
    return ((x + (1 << 31)) & 0xFFFF_FFFF) - (1 << 31)


def _tick_diff(later, earlier):
    """(later - earlier) mod 2**64 as int64 (differences here are far below 2**63)."""
    return (np.asarray(later, dtype=np.uint64) - np.asarray(earlier, dtype=np.uint64)).astype(np.int64)


def interpolated_mark_angle(records):
    """Per record: the RLG angle at ``t_mark`` below one count, relative to ``rlg_ref``.

    The reference edges are one kind of quadrature edge, 4 counts apart; ``rlg_ref`` is the count
    on the (1,0) side of the edge at ``t_ref1`` in either direction, so that edge lies at angle
    ``rlg_ref`` exactly. With both edges in the same direction (``ref_dir0 == ref_dir1``) the
    previous one lies 4 counts behind, and the angle at the mark is extrapolated at that rate::

        rho_mark = rlg_ref + dir * 4 * (t_mark - t_ref1) / (t_ref1 - t_ref0)

    Returns ``(frac, ok)``: ``frac = rho_mark - rlg_ref`` (counts, float) and whether it is usable:
    edges in the same direction, a reference edge since the previous mark (not ``rlg_stale``),
    ``0 < t_ref1 - t_ref0``, ``t_mark`` no more than one period before ``t_ref1`` (the RLG's
    shorter input pipeline lets an edge a tick or two after the mark count as before it) and at
    most :data:`MAX_EXTRAPOLATION` periods after it, and
    ``rho_mark`` within :data:`INTERP_TOLERANCE` of the count interval of ``rlg_mark``.
    """
    r = np.asarray(records)
    dt_ref = _tick_diff(r["t_ref1"], r["t_ref0"]).astype(np.float64)
    dt_mark = _tick_diff(r["t_mark"], r["t_ref1"]).astype(np.float64)
    direction = np.where(r["ref_dir1"] != 0, 1.0, -1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = direction * 4.0 * dt_mark / dt_ref
    # t_ref1 may lie a tick or two after t_mark: the RLG's input pipeline is shorter than the
    # bias encoder's, and edges that reach the latch before the mark count as before it
    ok = ((r["ref_dir0"] == r["ref_dir1"]) & (r["rlg_stale"] == 0) & (dt_ref > 0)
          & (dt_mark >= -dt_ref) & (dt_mark <= MAX_EXTRAPOLATION * dt_ref))
    # rho_mark against the count at the mark: count c covers angles [c, c + 1)
    offset = _wrap32(r["rlg_ref"].astype(np.int64) - r["rlg_mark"].astype(np.int64)) + frac
    ok &= (offset >= -INTERP_TOLERANCE) & (offset <= 1 + INTERP_TOLERANCE)
    return np.where(ok, frac, np.nan), ok


@dataclass(frozen=True, eq=False)
class Samples:
    """The samples between successive records (see the module doc). Arrays have one entry per
    sample, ``records`` one more. Build with :func:`samples_from_records`."""
    records: np.ndarray     #: the records, RECORD_DTYPE, len(self) + 1
    d_rlg: np.ndarray       #: int64, RLG count differences, counts
    duration: np.ndarray    #: int64, durations, ticks
    s: np.ndarray           #: int8, table direction +1 / -1 / 0
    reasons: np.ndarray     #: uint16, Reason bits; 0 = valid
    d_interp: np.ndarray    #: float64, interpolated RLG angle differences, counts (NaN: none)
    bias_cpr: int           #: bias-encoder counts per revolution the check used

    def __len__(self):
        return len(self.d_rlg)

    @property
    def valid(self):
        """bool per sample: used by the estimators."""
        return self.reasons == 0

    @property
    def interp_ok(self):
        """bool per sample: valid and interpolated at both marks."""
        return self.valid & np.isfinite(self.d_interp)

    @property
    def t_start(self):
        """uint64 per sample: t_mark of its opening record, ticks."""
        return self.records["t_mark"][:-1]

    @property
    def seq(self):
        """uint32 per sample: sequence number of its closing record."""
        return self.records["seq"][1:]

    def __getitem__(self, index):
        """Samples ``a:b`` (a slice with step 1): the records ``a .. b`` come along."""
        if not isinstance(index, slice) or index.step not in (None, 1):
            raise TypeError("Samples take a slice with step 1")
        a, b, _ = index.indices(len(self))
        b = max(a, b)
        return Samples(self.records[a:b + 1], self.d_rlg[a:b], self.duration[a:b], self.s[a:b],
                       self.reasons[a:b], self.d_interp[a:b], self.bias_cpr)

    def exclude(self, mask):
        """A copy with the samples where ``mask`` is true left out (Reason.EXCLUDED)."""
        mask = np.asarray(mask, dtype=bool)
        reasons = self.reasons | np.where(mask, np.uint16(Reason.EXCLUDED), np.uint16(0))
        return Samples(self.records, self.d_rlg, self.duration, self.s, reasons.astype(np.uint16),
                       self.d_interp, self.bias_cpr)

    def reason_names(self, i):
        """The names of the reasons sample ``i`` is left out (empty if it is valid)."""
        return tuple(r.name.lower() for r in Reason if self.reasons[i] & r)

    def left_out(self, used=None):
        """``{reason name: samples}`` of the samples not used (``used``: bool mask, default
        :attr:`valid`); a sample counts once under each of its reasons. Samples left out without
        a reason of their own (valid but not interpolated) count under ``"no_interpolation"``."""
        used = self.valid if used is None else np.asarray(used, dtype=bool)
        out = {}
        for r in Reason:
            n = int(np.count_nonzero(~used & ((self.reasons & r) != 0)))
            if n:
                out[r.name.lower()] = n
        other = int(np.count_nonzero(~used & (self.reasons == 0)))
        if other:
            out["no_interpolation"] = other
        return out


def samples_from_records(records, *, bias_cpr):
    """The samples between successive records of a RECORD_DTYPE array (see :class:`Samples`).

    ``bias_cpr``: bias-encoder counts per revolution (the BIAS_CPR register); a sample whose
    bias_delta is not 0 or +/-bias_cpr is left out.
    """
    r = np.asarray(records)
    if r.dtype != RECORD_DTYPE:
        raise TypeError(f"records must be a RECORD_DTYPE array, not {r.dtype}")
    if r.ndim != 1 or len(r) < 1:
        raise ValueError("need a 1-d array of at least one record")
    prev, cur = r[:-1], r[1:]
    d_rlg = _wrap32(cur["rlg_mark"].astype(np.int64) - prev["rlg_mark"].astype(np.int64))
    duration = _tick_diff(cur["t_mark"], prev["t_mark"])
    bd = cur["bias_delta"].astype(np.int64)
    s = np.sign(bd).astype(np.int8)

    reasons = np.zeros(len(cur), dtype=np.uint16)

    def mark(cond, reason):
        reasons[np.asarray(cond, dtype=bool)] |= np.uint16(reason)

    seq_step = (cur["seq"].astype(np.int64) - prev["seq"].astype(np.int64)) & 0xFFFF_FFFF
    mark(seq_step != 1, Reason.SEQ_GAP)
    for name, reason in _FLAG_REASONS:
        mark(cur[name] != 0, reason)
    mark((cur["plat_moving"] != 0) | (prev["plat_moving"] != 0), Reason.PLAT_MOVING)
    mark((bd != 0) & (np.abs(bd) != int(bias_cpr)), Reason.BIAS_DELTA)

    frac, _ = interpolated_mark_angle(r)
    d_ref = _wrap32(cur["rlg_ref"].astype(np.int64) - prev["rlg_ref"].astype(np.int64))
    d_interp = d_ref + (frac[1:] - frac[:-1])       # NaN where either end is not interpolated
    return Samples(r, d_rlg, duration, s, reasons, d_interp, int(bias_cpr))


@dataclass(frozen=True)
class KCalibration:
    """RLG counts per table revolution from the least squares of ``d_rlg_i = s_i*K + w*d_i``."""
    k: float                #: counts per revolution
    sigma_k: float          #: its 1-sigma from the residual scatter, counts
    rate: float             #: w, counts per tick
    residual_rms: float     #: counts
    used: int               #: samples
    weights: np.ndarray     #: h, one per sample (0 where unused): K = sum(h * d_rlg)

    @property
    def k_fixed(self):
        """K in the gateware's fixed point (ACC_K)."""
        return k_to_fixed(self.k)


def calibrate_k(samples, *, interpolated=False):
    """Self-calibrate K from the dwell's valid samples (needs forward and backward ones).

    Ordinary least squares of ``y_i = s_i*K + w*d_i``, ``y`` the RLG count differences (or the
    interpolated ones). The result carries the linear weights ``h`` with ``K = h . y`` so that
    estimators can carry K's error into their sigma.
    """
    use = samples.interp_ok if interpolated else samples.valid
    y = samples.d_interp if interpolated else samples.d_rlg.astype(np.float64)
    s = samples.s[use].astype(np.float64)
    if not (np.any(s > 0) and np.any(s < 0)):
        raise ValueError("K needs forward and backward samples in the dwell")
    d = samples.duration[use].astype(np.float64)
    scale = d.mean()
    x = np.column_stack([s, d / scale])
    pinv = np.linalg.pinv(x)                        # (2, n)
    beta = pinv @ y[use]
    resid = y[use] - x @ beta
    n = int(np.count_nonzero(use))
    dof = max(n - 2, 1)
    rms = float(np.sqrt(resid @ resid / dof))
    sigma_k = rms * float(np.sqrt(pinv[0] @ pinv[0]))
    weights = np.zeros(len(samples))
    weights[use] = pinv[0]
    return KCalibration(k=float(beta[0]), sigma_k=sigma_k, rate=float(beta[1] / scale),
                        residual_rms=rms, used=n, weights=weights)


def still_runs(samples):
    """Slices of the runs of samples taken with the platform still (no PLAT_MOVING), in order."""
    still = (samples.reasons & np.uint16(Reason.PLAT_MOVING)) == 0
    edges = np.diff(np.concatenate([[0], still.astype(np.int8), [0]]))
    starts, stops = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    return [slice(int(a), int(b)) for a, b in zip(starts, stops)]


def cycle_length(turns):
    """Samples per bias cycle with ``turns`` revolutions each way: 2 * (turns + 1)."""
    if turns < 1:
        raise ValueError("turns must be at least 1")
    return 2 * (int(turns) + 1)


def select_dwell(samples, *, turns, start=0, stop=None, cycles=None, length=None, anchor="any"):
    """The longest (or ``cycles``-long) stretch of whole bias cycles in ``samples[start:stop]``,
    or, with ``length``, its first ``length`` samples (any number: the optimal estimator fits
    the direction term K, so it needs no balance, only both directions).

    The stretch begins at the first sample of ``start:stop`` (``anchor="any"``) or at the first
    forward sample after a reversal (``anchor="forward"``) and holds ``cycles`` cycles of
    :func:`cycle_length` samples (default: as many as fit). It is checked to be periodic (each
    sample's direction equals that one cycle later) and balanced (as many forward as backward
    samples), so it starts and ends at the same phase of the forward/backward sequence; a
    ValueError says why not otherwise. Samples inside it that are invalid stay in it (the
    estimators leave them out and report them).
    """
    period = cycle_length(turns)
    a, b, _ = slice(start, stop).indices(len(samples))
    s = samples.s
    if anchor == "forward":
        cand = [i for i in range(max(a, 1), b) if s[i] > 0 and s[i - 1] == 0]
        if not cand:
            raise ValueError("no forward sample after a reversal in the range")
        a = cand[0]
    elif anchor != "any":
        raise ValueError(f"anchor must be 'any' or 'forward', not {anchor!r}")
    if length is not None:
        return _stretch(samples, a, b, int(length), period)
    fit = (b - a) // period
    n = fit if cycles is None else int(cycles)
    if n < 1 or n > fit:
        raise ValueError(f"{b - a} samples hold {fit} whole cycles of {period}, "
                         f"not {cycles if cycles is not None else 'one'}")
    dwell = samples[a:a + n * period]
    ds = dwell.s
    if np.any(ds[period:] != ds[:-period]):
        raise ValueError("the table's direction sequence is not periodic over the dwell "
                         f"(expected cycles of {period} samples for {turns} turns)")
    if np.count_nonzero(ds > 0) != np.count_nonzero(ds < 0):
        raise ValueError("the dwell does not hold as many forward as backward samples")
    return dwell


def _stretch(samples, a, b, length, period):
    """``samples[a:a + length]`` (within ``b``), checked to be periodic and to hold full
    revolutions both ways."""
    if length < 1 or a + length > b:
        raise ValueError(f"{b - a} samples do not hold a dwell of {length}")
    dwell = samples[a:a + length]
    ds = dwell.s
    if np.any(ds[period:] != ds[:-period]):
        raise ValueError("the table's direction sequence is not periodic over the dwell "
                         f"(expected cycles of {period} samples)")
    if not (np.any(ds > 0) and np.any(ds < 0)):
        raise ValueError("the dwell does not hold full revolutions in both directions")
    return dwell


def dwell_records(records, *, first_seq, n):
    """The ``n + 1`` records from sequence number ``first_seq`` (mark 0 of an accumulator dwell,
    ACC_FIRST_SEQ), checked to be consecutive."""
    r = np.asarray(records)
    hits = np.nonzero(r["seq"] == np.uint32(first_seq & 0xFFFF_FFFF))[0]
    if not len(hits):
        raise ValueError(f"no record with sequence number {first_seq}")
    out = r[hits[0]:hits[0] + n + 1]
    if len(out) < n + 1:
        raise ValueError(f"only {len(out)} records from seq {first_seq}, need {n + 1}")
    steps = (np.diff(out["seq"].astype(np.int64)) & 0xFFFF_FFFF)
    if np.any(steps != 1):
        raise ValueError("records of the dwell are not consecutive (records lost)")
    return out


def platform_angle(samples_or_records, *, plat_cpr):
    """Mean platform angle over a dwell's records, rad in [0, 2*pi).

    ``plat_cpr``: platform-encoder counts per revolution. Counts increase clockwise (seen from
    above), as azimuth does. An x4 count ``c`` says the angle lies between the encoder's edges
    ``c`` and ``c + 1`` (edge 0 is the index): its best estimate is the middle,
    ``c + ENCODER_CENTRE`` (taking ``c`` itself biased every find by half a count, 1.24″ on
    the paper's 2^19-count encoder). The mean is taken about the first record's position, so it is right
    across the encoder's wrap.
    """
    r = samples_or_records.records if isinstance(samples_or_records, Samples) else \
        np.asarray(samples_or_records)
    pos = r["plat_pos"].astype(np.int64)
    rel = _wrap32(pos - pos[0])
    mean = pos[0] + rel.mean() + ENCODER_CENTRE
    return float(np.mod(mean / plat_cpr, 1.0) * 2 * np.pi)
