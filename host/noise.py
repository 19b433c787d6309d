"""The gyro's noise model from the find's own data: angle random walk and the lock-in step at
each reversal, pooled over every dwell of the find.

A real gyro's ARW is not known in advance, and a preset's figure would make the reported 1σ a
promise rather than a measurement. The interpolated mark angles (:mod:`host.samples`) are nearly
free of quantization (their timestamp error, :func:`interpolation_var`, is ~1e-4 count² against
the ~4e-4 count² the ARW adds in one 2-s revolution), so their residuals show the gyro itself:

* **random walk**: the residuals ``r_i`` of the least squares ``y_i = s_i*K + w*d_i`` over a
  dwell's full revolutions (``s = ±1``) have ``E[sum r²] = (n - 2)*(2*white + rw*d)``; pooled
  over the dwells with ``dof`` degrees of freedom in all, the estimate is scaled by
  ``dof/(dof - 2)``, the predictive variance of Student's t;
* **reversal (lock-in) step**: a reversal sample (``s = 0``) passes the table's rate through the
  lock-in band; the Adler equation makes it gain or lose an angle that depends on the fringe phase
  at entry (about ±0.1 count for the paper's instrument, 0.05 °/s of lock-in at 5000 °/s²). Its
  residual ``y_i - w*d_i`` has ``E[r²] = 2*white + rw*d_i + rev_var``.

Both are pooled over the dwells given (each dwell has its own K and rate). With a calibration
(``arw``, rad/sqrt(s), e.g. from ``nf-host allan``) the random walk is taken from it instead.
"""

import math
from dataclasses import dataclass

import numpy as np

from .estimators import NoiseModel, QUANTIZATION_VAR

__all__ = ["ResidualStats", "residual_stats", "pooled_noise", "interpolation_var", "upper_factor"]

#: Fewest degrees of freedom (full revolutions less two per dwell, over all dwells) the random
#: walk is estimated from.
MIN_DOF = 4


def interpolation_var(samples):
    """Variance of an interpolated mark angle, counts^2: the three timestamps of
    ``4*(t_mark - t_ref1)/(t_ref1 - t_ref0)`` each rounded to a whole tick (1/12 tick^2), i.e.
    ``(4/P)^2 * (1 + (1 + x)^2 + x^2) / 12`` with P the reference period and x the mark's lag
    behind the last reference edge in periods, averaged over the dwell's marks."""
    r = samples.records
    p = (r["t_ref1"].astype(np.uint64) - r["t_ref0"].astype(np.uint64)).astype(np.float64)
    lag = (r["t_mark"].astype(np.uint64) - r["t_ref1"].astype(np.uint64)).astype(np.int64)
    ok = p > 0
    if not np.any(ok):
        return QUANTIZATION_VAR
    x = lag[ok] / p[ok]
    return float(np.mean((4.0 / p[ok]) ** 2 * (1 + (1 + x) ** 2 + x ** 2) / 12.0))


@dataclass(frozen=True)
class ResidualStats:
    """Sums of one dwell's interpolated residuals (counts, ticks)."""
    dof: int            #: full revolutions used minus the two fitted parameters
    ss: float           #: sum of their squared residuals, counts^2
    mean_d: float       #: their mean duration, ticks
    n_rev: int          #: reversal samples used
    ss_rev: float       #: sum of the reversal samples' squared residuals, counts^2
    sum_d_rev: float    #: their total duration, ticks
    white: float        #: the interpolated mark's variance, counts^2


def residual_stats(samples):
    """:class:`ResidualStats` of one dwell's interpolated samples, or None when the dwell has
    too few interpolated full revolutions in both directions."""
    use = samples.interp_ok
    s = samples.s.astype(np.float64)
    full = use & (s != 0)
    if not (np.any(full & (s > 0)) and np.any(full & (s < 0))) or np.count_nonzero(full) < 4:
        return None
    y = samples.d_interp
    d = samples.duration.astype(np.float64)
    scale = d[full].mean()
    x = np.column_stack([s[full], d[full] / scale])
    beta, *_ = np.linalg.lstsq(x, y[full], rcond=None)
    resid = y[full] - x @ beta
    rate = beta[1] / scale
    rev = use & (s == 0)
    r_rev = y[rev] - rate * d[rev]
    return ResidualStats(dof=int(np.count_nonzero(full)) - 2, ss=float(resid @ resid),
                         mean_d=float(scale), n_rev=int(np.count_nonzero(rev)),
                         ss_rev=float(r_rev @ r_rev), sum_d_rev=float(d[rev].sum()),
                         white=interpolation_var(samples))


def pooled_noise(stats, *, interpolated, arw=None, q=None, clock_hz=None):
    """The :class:`NoiseModel` of the dwells whose :class:`ResidualStats` are ``stats`` (None
    entries are skipped), for whole counts (white part 1/12 count^2) or interpolated marks.
    ``arw`` (rad/sqrt(s), with ``q`` and ``clock_hz``): a calibrated random walk, used instead
    of the data's. None when the data cannot give the random walk (and no ``arw``)."""
    stats = [x for x in stats if x is not None]
    white = (float(np.mean([x.white for x in stats])) if stats else None) if interpolated \
        else QUANTIZATION_VAR
    dof = None
    if arw:
        rw = float((arw / q) ** 2 / clock_hz)
    else:
        dof = sum(x.dof for x in stats)
        if dof < MIN_DOF:
            return None
        ss = sum(x.ss for x in stats)
        wv = float(np.mean([x.white for x in stats]))
        mean_d = sum(x.mean_d * x.dof for x in stats) / dof
        # the predictive variance of a rate whose noise is estimated with ``dof`` degrees of
        # freedom (Student's t): dof/(dof - 2) times the estimate; it keeps the 1σ honest on
        # short dwells and when --target-sigma stops a dwell on a low estimate
        rw = max(0.0, (ss / dof - 2.0 * wv) / mean_d) * dof / (dof - 2)
    if white is None:
        return None
    n_rev = sum(x.n_rev for x in stats)
    rev = 0.0
    if n_rev:
        wv = float(np.mean([x.white for x in stats]))
        expected = n_rev * 2.0 * wv + rw * sum(x.sum_d_rev for x in stats)
        rev = max(0.0, (sum(x.ss_rev for x in stats) - expected) / n_rev)
    return NoiseModel(white_var=float(white), rw_var=rw, rev_var=rev, dof=dof)


#: ``--target-sigma``'s confidence that the 1σ is not larger than it says: the normal
#: quantile of :func:`upper_factor` (0.2: one-sided 58 %). It trades time for margin. A dwell that
#: may end at any revolution ends more often on a noise estimate that came out low by chance
#: than on one that came out high, and the final 1σ shares that estimate: on the twin, 100
#: whole finds to 16″ each, z = 0 gave an rms of 17.1″ (1.09 times the reported 1σ) in a median
#: 117 s, z = 0.25 15.7″ (1.03 times) in 122 s.
TARGET_CONFIDENCE_Z = 0.2


#: Fewest degrees of freedom of a measured noise that may end a dwell under --target-sigma:
#: below it the estimate is too loose to stop on (on the twin, a dwell 1 ended after 3 cycles
#: on a low estimate could not be made up by dwell 2: 1σ 20-25″ for a 16″ target).
MIN_STOP_DOF = 16


def upper_factor(dof, z=None):
    """How much larger than its estimate a 1σ measured with ``dof`` degrees of freedom may be,
    at the confidence of ``z`` (default :data:`TARGET_CONFIDENCE_Z`): ``sqrt(dof / chi2_p(dof))``
    with p the normal tail beyond z (Wilson-Hilferty); 1 for a
    calibrated noise (``dof`` None); infinite below :data:`MIN_STOP_DOF`. ``--target-sigma``
    ends a dwell only when the 1σ times this
    is at the target, so that a dwell does not stop on a noise estimate that came out low by
    chance (a selection that makes the reported 1σ too small: on the twin, a 16″ target
    stopped after two cycles at a true 30″)."""
    if dof is None:
        return 1.0
    if dof < MIN_STOP_DOF:
        return math.inf
    z = TARGET_CONFIDENCE_Z if z is None else z
    h = 2.0 / (9.0 * dof)
    base = 1.0 - h - z * math.sqrt(h)
    q = dof * base ** 3 if base > 0 else 0.0
    return math.sqrt(dof / q) if q > 0 else math.inf
