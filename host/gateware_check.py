"""The gateware's moving-average accumulator in a find: checked on every fine dwell, and the
board's moving average as an estimator (``--estimator gateware``).

Each fine dwell of a find runs the board's accumulator (``hdl/accumulator.py``, ACC_*) over the
dwell's samples: :func:`arm` programs its N and M and starts it (``ACC_START``) right after the
platform move, before the dwell's first record, so its mark 0 (``ACC_FIRST_SEQ``) is the record
after the move, where :func:`host.dwell.dwell_start` begins the dwell. At the end of the dwell
:func:`check` reads the board's six sums, count and flags and compares them, exactly, with the
host's own sums of the same records from ``ACC_FIRST_SEQ``
(:func:`host.estimators.gateware_sums`). The outcome of each position is one entry of the
result's ``gateware_check``: ``match``, ``mismatch`` (a fault of the board: the result carries
``gateware_fault`` and ``nf-host`` exits with :class:`host.errors.AccumulatorMismatch`'s code),
or ``not checked`` with the reason (the dwell ended before the accumulator's N samples, e.g.
``--target-sigma``; records lost, so the host cannot reproduce the sums); never a false
mismatch.

N is the dwell's planned samples: whole bias cycles for the paper's estimators (the dwell's exact
length), the planned full revolutions for the optimal one (its dwell ends at the first full
revolution after them, so N is its first N samples). A dwell longer than
:data:`contract.accumulator.N_MAX` samples is checked over its first N_MAX; ``--estimator
gateware`` refuses such a dwell (:func:`host.find.fine_find`). M is the moving average's: ``-M``
for the moving and gateware estimators, else :func:`host.estimators.default_m` of N. ACC_K, the
RLG counts per bias revolution, is written before each fine dwell: K calibrated on the find's
dwells so far (:func:`best_k`: the coarse ones, and the first fine one for the second), else the
preset's. It matters: the moving average's windows are not whole bias cycles, so the table's
share does not cancel in them and the board's rate is off by ``(K_true - ACC_K) * sum_i w_i s_i
/ sum_i w_i d_i`` (with the paper preset's K, 5 ppm from the twin's, some arc-minutes of azimuth);
the software moving average calibrates K on each dwell itself.

``--estimator gateware`` (:data:`GATEWARE`): the fine positions' rates are the board's moving
average, from its sums (:func:`board_moving_rate`), taken at the K the software moving average
calibrates on the same dwell: the sums are linear in K (``A_i = x_i*2**16 - s_i*ACC_K``), so the
board's ``end_a - start_a`` at another K differs by ``(ACC_K - K*2**16) * sum_i s_i*w_i`` (``w_i``
the number of the M windows that hold sample i, ``s_i`` the table's direction from the records),
exactly; the rate at ACC_K itself is kept in the estimate's ``details``. Each rate has the σ of
the software moving average of the same dwell and M; everything else of the find (coarse
positions, live σ, noise model) is the software moving average's (:func:`software_estimator`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from contract.accumulator import ACC_FLAG_NAMES, FRAC_BITS, N_MAX, SUM_NAMES
from . import estimators as est
from .errors import AccumulatorMismatch, FindFailed, LinkTimeout
from .samples import calibrate_k, dwell_records, k_to_fixed

__all__ = ["GATEWARE", "FIND_ESTIMATORS", "software_estimator", "accumulator_plan", "Armed",
           "best_k", "arm", "check", "fault_text", "summary_line", "gateware_estimates"]

#: The estimator name of the board's moving average.
GATEWARE = "gateware"
#: The estimators a find may use: the software ones and the board's.
FIND_ESTIMATORS = (*est.ESTIMATORS, GATEWARE)
#: The checked values, in this order: the six sums (ACC_* order), the count and the flags.
CHECKED = (*SUM_NAMES, "count", "flags")


def software_estimator(estimator):
    """The software estimator that stands for ``estimator`` on samples (the gateware's: the
    moving average)."""
    return "moving" if estimator == GATEWARE else estimator


def accumulator_plan(total, *, estimator, moving_points):
    """``(N, M)`` of the accumulator for a dwell of ``total`` planned samples."""
    n = max(1, min(int(total), N_MAX))
    if estimator in ("moving", GATEWARE) and moving_points is not None:
        return n, max(1, min(int(moving_points), n))
    return n, est.default_m(n)


@dataclass(frozen=True)
class Armed:
    """An accumulator dwell started: its N, M and fixed-point K, and the dwell's planned
    samples (``total``: more than N when the dwell is longer than N_MAX)."""
    n: int
    m: int
    k_fixed: int
    total: int


def best_k(inst, samples):
    """K (counts per bias revolution) for ACC_K: the mean of :func:`host.samples.calibrate_k`
    over ``samples`` (the find's dwells so far) weighted by 1/σ_K², whole counts as the moving
    average's own; the preset's (``inst.rlg_cpr``) without any that can give it."""
    ks = []
    for smp in samples:
        try:
            cal = calibrate_k(smp)
        except ValueError:
            continue
        if cal.sigma_k > 0:
            ks.append((cal.k, cal.sigma_k ** -2))
    if not ks:
        return float(inst.rlg_cpr)
    return sum(k * w for k, w in ks) / sum(w for _, w in ks)


def arm(session, total, *, estimator, moving_points, k):
    """Program N, M and K (``k``, counts per bias revolution) and start the accumulator at the
    next mark; returns :class:`Armed`."""
    n, m = accumulator_plan(total, estimator=estimator, moving_points=moving_points)
    b = session.board
    b.configure(acc_n=n, acc_m=m, acc_k=k)
    b.acc_start()
    session.event("acc_start", n=n, m=m, k=k)
    return Armed(n=n, m=m, k_fixed=k_to_fixed(k), total=int(total))


def _flag_bits(flags):
    return sum(1 << i for i, name in enumerate(ACC_FLAG_NAMES) if flags.get(name))


def _board_values(acc):
    out = {name: getattr(acc, name) for name in (*SUM_NAMES, "count")}
    out["flags"] = _flag_bits(acc.flags)
    return out


def _entry(position, status, reason, armed, first_seq):
    return {"position": position, "status": status, "reason": reason, "samples": armed.n,
            "m": armed.m, "k": armed.k_fixed / (1 << FRAC_BITS), "first_seq": first_seq}


def check(session, armed, dwell, *, position, mark0_seq, length):
    """:func:`_check`, its entry noted in the data file (an ``acc_check`` event, which
    ``replay`` reports as the live find's check)."""
    entry, acc = _check(session, armed, dwell, position=position, mark0_seq=mark0_seq,
                        length=length)
    session.event("acc_check", **entry)
    return entry, acc


def recorded_checks(events):
    """The ``gateware_check`` of the last fine pair of a data file's ``events`` (its
    ``acc_check`` events after the last ``fine1`` dwell began), or None."""
    starts = [i for i, ev in enumerate(events) if ev.get("type") == "dwell_start"
              and ev.get("label") == "fine1"]
    if not starts:
        return None
    keys = ("position", "status", "reason", "samples", "m", "k", "first_seq")
    found = {}
    for ev in events[starts[-1]:]:
        if ev.get("type") == "acc_check" and ev.get("position") in (1, 2):
            found[ev["position"]] = {k: ev[k] for k in keys if k in ev}
    return [found[p] for p in (1, 2)] if len(found) == 2 else None


def _check(session, armed, dwell, *, position, mark0_seq, length):
    """Compare the board's accumulator with the host's sums of the same records at the end of
    one fine dwell. ``mark0_seq``: sequence number of the dwell's first sample point; ``length``:
    the dwell's samples from it. Returns ``(entry, AccResult)``: ``entry`` is the dwell's
    ``gateware_check`` entry (``first_seq``: the accumulator's mark 0, ``k``: its ACC_K)."""
    b = session.board
    acc = b.acc_read()
    first = acc.first_seq
    offset = (first - mark0_seq + (1 << 31)) % (1 << 32) - (1 << 31)
    have = length - offset                 # the dwell's samples from the accumulator's mark 0
    if have < armed.n:
        why = ("the dwell ended" if offset == 0 else
               f"the accumulator began {offset} marks after the dwell, which ended")
        return _entry(position, "not checked",
                      f"{why} after {have} of the accumulator's {armed.n} samples "
                      "(the accumulator is not done)", armed, first), acc
    try:
        recs = dwell_records(dwell.records, first_seq=first, n=armed.n)
    except ValueError as exc:
        return _entry(position, "not checked",
                      f"the host cannot reproduce the accumulator's sums: {exc}", armed, first), acc
    if not acc.done:            # the last record is in: done within a few cycles
        try:
            acc = b.acc_wait(timeout=2 * session.inst.revolution_time + 1.0)
        except LinkTimeout:
            acc = b.acc_read()  # not done: the count (and done) will differ
    host = est.gateware_sums(recs, n=armed.n, m=armed.m, k_fixed=armed.k_fixed,
                             bias_cpr=session.inst.bias_cpr)
    board = _board_values(acc)
    differ = [name for name in CHECKED if board[name] != host[name]]
    if not acc.done:
        differ.append("done")
    part = "" if armed.n == have else f" (the dwell's first {armed.n} of {have})"
    if differ:
        what = ", ".join(f"{name} board {board.get(name, acc.done)} host "
                         f"{host.get(name, host['done'])}" for name in differ)
        return _entry(position, "mismatch", f"the board's sums differ from the host's: {what}",
                      armed, first), acc
    aligned = "" if offset == 0 else f"; the accumulator began {offset} marks after the dwell"
    return _entry(position, "match", f"the board's six sums, count and flags of {armed.n} samples"
                  f"{part} equal the host's{aligned}", armed, first), acc


def fault_text(checks):
    """The result's ``gateware_fault``: which positions' sums differ (None: none)."""
    bad = [c for c in checks if c["status"] == "mismatch"]
    if not bad:
        return None
    where = " and ".join(f"position {c['position']}" for c in bad)
    return (f"the gateware accumulator's sums differ from the host's at fine {where}: the board "
            "is faulty (the azimuth is the host's, from the records)")


def summary_line(checks):
    """The report's line on the checks: ``gateware accumulator: both positions match the
    host's sums`` (or which do not, or were not checked, and why)."""
    checks = [dict(c) for c in checks]
    status = {c.get("status") for c in checks}
    if status == {"match"}:
        both = "both positions match" if len(checks) == 2 else "every position matches"
        return f"gateware accumulator: {both} the host's sums"
    parts = []
    for c in checks:
        text = f"position {c.get('position')} {c.get('status')}"
        if c.get("status") != "match" and c.get("reason"):
            text += f" ({c['reason']})"
        parts.append(text)
    head = "MISMATCH, " if "mismatch" in status else ""
    return "gateware accumulator: " + head + "; ".join(parts)


def board_moving_rate(acc, records, *, n, m, k_fixed, k=None):
    """The board's moving average (eq. 11), counts per tick, from its sums ``acc`` (an
    AccResult of N = ``n``, M = ``m``, ACC_K = ``k_fixed``), at ``k`` counts per revolution
    (None: at ACC_K): ``end_a - start_a`` moved by ``(k_fixed - k*2**16) * sum_i s_i*w_i`` with
    the directions ``s_i`` of the dwell's ``records`` (its n + 1 from mark 0); exact, rounded
    once (:func:`host.estimators.rate_from_gateware_sums`)."""
    sums = {name: getattr(acc, name) for name in SUM_NAMES}
    if k is not None:
        s = np.sign(np.asarray(records)["bias_delta"][1:n + 1].astype(np.int64))
        w = est.moving_average_weights(n, m)
        sums["end_a"] += (k_fixed - Fraction(float(k)) * (1 << FRAC_BITS)) * int(np.dot(s, w))
    return float(est.rate_from_gateware_sums(sums)["moving"])


def gateware_estimates(ests, samples, accs, checks, *, inst, clock_hz):
    """The fine positions' estimates of ``--estimator gateware``: the software moving averages
    ``ests`` (same dwells and M; ``samples``: their samples) with their rates replaced by the board's (``accs``, the
    AccResult of each dwell). FindFailed if a dwell of the board's is not usable (not done, a
    flag set, not over the dwell's samples); AccumulatorMismatch if its sums differ from the
    host's."""
    out = []
    for e, smp, acc, c in zip(ests, samples, accs, checks):
        label = f"fine position {c['position']}"
        if c["status"] == "mismatch":
            raise AccumulatorMismatch(f"{label}: {c['reason']}")
        if acc is None or not acc.done:
            raise FindFailed(f"{label}: the gateware accumulator's dwell is not done "
                             f"({c['reason']})", hint="run the find without --target-sigma, or "
                             "with --estimator moving (the same average from the records)")
        flags = [name for name, on in acc.flags.items() if on]
        if flags:
            raise FindFailed(f"{label}: the gateware accumulator's dwell is flagged "
                             f"({', '.join(flags)}): its sums are not the rate's",
                             hint="use --estimator moving, which leaves flagged samples out")
        if c["status"] != "match" or c["first_seq"] != int(smp.records["seq"][0]) \
                or len(smp) != acc.count or e.used != acc.count or e.details.get("m") != c["m"]:
            raise FindFailed(f"{label}: the gateware accumulator's samples are not the "
                             f"dwell's ({c['reason']}; {e.used} samples used)",
                             hint="find again, or use --estimator moving")
        kw = dict(n=c["samples"], m=c["m"], k_fixed=k_to_fixed(c["k"]))
        raw = board_moving_rate(acc, smp.records, **kw)
        cpt = board_moving_rate(acc, smp.records, k=e.k, **kw)
        out.append(dataclasses.replace(
            e, method=GATEWARE, counts_per_tick=cpt, rate=cpt * inst.q * clock_hz,
            details={**e.details, "acc_k": c["k"], "rate_at_acc_k": raw * inst.q * clock_hz}))
    return out
