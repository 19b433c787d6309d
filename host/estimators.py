"""Rate estimators for one dwell: ordinary average (eq. 9), moving average (eqs. 10-11),
interpolated, optimal (GLS); the gateware accumulator's exact sums; the noise model.

All work on :class:`host.samples.Samples`. The input-part increment of sample ``i`` is
``A_i = y_i - s_i*K``, with ``y_i`` the RLG count difference (or the interpolated one) and ``K``
the counts per table revolution: given (``k=``, counts, e.g. ``k_from_fixed(ACC_K)``) or, with
``k=None``, self-calibrated from the same dwell (:func:`host.samples.calibrate_k`). Rates are in
RLG counts per tick; with ``q`` (rad per count) and ``clock_hz`` also in rad/s.

Noise model (:class:`NoiseModel`): the measured RLG angle at mark ``k`` is
``phi_k = phi(t_k) + e_k`` with ``e_k`` white (variance ``white_var``, counts^2: the count
quantization, 1/12 for uniform rounding, or the interpolation error), and ``phi`` the input angle
``w*t`` plus a random walk whose variance grows by ``rw_var`` counts^2 per tick. Every estimator
here but GLS is linear, ``w_hat = sum_i g_i*y_i`` with ``sum g_i d_i = 1`` and
``sum g_i s_i = 0``, so its variance is exact under the model::

    var = white_var * sum_k (g_{k-1} - g_k)^2 + rw_var * sum_i g_i^2 d_i
          + rev_var * sum_{i: s_i = 0} g_i^2

(mark ``k`` closes sample ``k-1`` and opens sample ``k``; ``g`` is 0 for samples left out).
When K is self-calibrated, the calibration's own weights are folded into ``g``. Every estimator
takes ``noise=`` (a :class:`NoiseModel`, e.g. from an Allan calibration of the gyro; best, since
one dwell hardly shows the random walk under the quantization); without it the model comes from
the dwell's own residuals (:func:`estimate_noise`, white part fixed at 1/12 for whole counts).
That fallback errs high for whole counts: at the paper's magnitudes the random walk is about 1 %
of the residual variance, less than the spread of the rounding's variance between dwells, so its
estimate is mostly that spread (up to 2-3 times the sigma).

Moving average's default M. With equal durations ``dT``, no samples left out and M <= L, the
moving average is ``(sum_{k=L..N} phi_k - sum_{k=0..M-1} phi_k) / (M*L*dT)``: 2M independent
mark errors, so its quantization error is ``sqrt(2M)*r / (M*L*dT)`` = ``sqrt(2)*r /
(sqrt(M)*(N+1-M)*dT)``. ``sqrt(M)*(N+1-M)`` is largest where ``(N+1-M)/(2*sqrt(M)) = sqrt(M)``,
i.e. ``M = (N+1)/3`` (and then L = 2M): :func:`default_m` takes the better of the two integers
around it. Against the ordinary average (``sqrt(2)*r/(N*dT)``) this divides the quantization
term by ``sqrt(M)*L/N``, about ``sqrt(4N/27)`` (2.7 for N = 48).
"""

import math
from dataclasses import dataclass, field

import numpy as np

from contract.accumulator import ACC_FLAG_NAMES, RECORD_FLAG_NAMES, N_MAX
from contract.record import RECORD_DTYPE
from .samples import calibrate_k, FRAC_BITS, _wrap32

__all__ = ["NoiseModel", "RateEstimate", "estimate_noise", "ordinary_average", "moving_average",
           "interpolated_average", "optimal", "default_m", "moving_average_weights",
           "quantization_term", "gateware_sums", "rate_from_gateware_sums", "weights_variance",
           "ESTIMATORS", "QUANTIZATION_VAR"]

#: Variance of uniform rounding to whole counts, counts^2.
QUANTIZATION_VAR = 1.0 / 12.0


@dataclass(frozen=True)
class NoiseModel:
    """White mark noise plus angle random walk plus a lock-in step at each reversal, in counts
    and ticks."""
    white_var: float    #: variance of each mark's angle error, counts^2
    rw_var: float       #: angle random walk: variance growth, counts^2 per tick
    #: variance of the angle a reversal sample (s = 0) gains or loses as the table's rate
    #: passes through the lock-in band, counts^2 (the Adler equation's crossing error: a step
    #: of the cumulative angle, so an increment noise of that sample alone)
    rev_var: float = 0.0
    #: degrees of freedom the random walk was measured with (None: given, e.g. calibrated)
    dof: int | None = None

    @classmethod
    def from_arw(cls, arw, *, q, clock_hz, white_var=QUANTIZATION_VAR, rev_var=0.0):
        """From an angle random walk coefficient ``arw`` (rad/sqrt(s), e.g. an Allan fit; 1 °/sqrt(h)
        is DEG / 60 rad/sqrt(s)) and the mark error (default: whole-count rounding)."""
        return cls(white_var=float(white_var), rw_var=float((arw / q) ** 2 / clock_hz),
                   rev_var=float(rev_var))

    def random_walk(self, *, q, clock_hz):
        """The angle random walk coefficient, rad/sqrt(s) (eq. 7's Rw)."""
        return math.sqrt(self.rw_var * clock_hz) * q

    def white_sd(self, *, q):
        """The mark error's standard deviation, rad."""
        return math.sqrt(self.white_var) * q


@dataclass(frozen=True)
class RateEstimate:
    """One estimator's rate for one dwell."""
    method: str
    counts_per_tick: float          #: the rate, RLG counts per tick
    sigma_counts_per_tick: float    #: its 1-sigma under ``noise``
    rate: float | None              #: rad/s (None without q and clock_hz)
    sigma: float | None             #: rad/s
    used: int                       #: samples used
    left_out: int                   #: samples left out
    left_out_reasons: dict          #: {reason: samples}, see Samples.left_out
    k: float                        #: counts per revolution used
    k_calibrated: bool              #: K was self-calibrated from this dwell
    duration: int                   #: ticks spanned by the samples used
    noise: NoiseModel
    details: dict = field(default_factory=dict)


def _y(samples, interpolated):
    if interpolated:
        return samples.interp_ok, np.nan_to_num(samples.d_interp)
    return samples.valid, samples.d_rlg.astype(np.float64)


def estimate_noise(samples, *, k=None, interpolated=False, white_var=None):
    """:class:`NoiseModel` from the dwell's own scatter (method of moments).

    The residuals ``r_i`` of the least squares ``y_i = s_i*K + w*d_i`` (K fitted, or fixed if
    ``k`` is given) have ``E[r_i^2] = 2*white + rw*d_i`` and, for consecutive samples sharing a
    mark, ``E[r_i*r_(i+1)] = -white``. ``white_var`` fixes the white part (e.g.
    :data:`QUANTIZATION_VAR`). Estimates below 0 are taken as 0.
    """
    use, y = _y(samples, interpolated)
    n = int(np.count_nonzero(use))
    if n < 3:
        raise ValueError(f"{n} usable samples are too few to estimate the noise")
    d = samples.duration.astype(np.float64)
    s = samples.s.astype(np.float64)
    scale = d[use].mean()
    if k is None:
        x = np.column_stack([s, d / scale])[use]
        p = 2
        resid_u = y[use] - x @ np.linalg.lstsq(x, y[use], rcond=None)[0]
    else:
        yk = (y - s * k)[use]
        x = (d / scale)[use]
        p = 1
        resid_u = yk - x * (x @ yk) / (x @ x)
    resid = np.zeros(len(samples))
    resid[use] = resid_u
    pairs = use[:-1] & use[1:]
    if white_var is None:
        if np.any(pairs):
            white_var = max(0.0, -float(np.mean(resid[:-1][pairs] * resid[1:][pairs])))
        else:
            white_var = 0.0 if interpolated else QUANTIZATION_VAR
    mean_sq = float(resid_u @ resid_u) / max(n - p, 1)
    rw_var = max(0.0, (mean_sq - 2.0 * white_var) / d[use].mean())
    return NoiseModel(white_var=float(white_var), rw_var=float(rw_var))


def _default_noise(samples, *, k, interpolated):
    """The estimators' noise model when none is given: for whole counts the white part is the
    rounding's 1/12 and only the random walk is estimated (the quantization errors of a steady
    rotation follow a rotation sequence, not white noise, and the moments mislead on one dwell);
    interpolated angles have both parts estimated."""
    return estimate_noise(samples, k=k, interpolated=interpolated,
                          white_var=None if interpolated else QUANTIZATION_VAR)


def weights_variance(g, durations, noise, s=None):
    """Variance of ``sum g_i*y_i`` under ``noise`` (see the module doc); ``g`` one per sample,
    ``s`` the table directions (their 0s take the reversal term; None: no reversal samples)."""
    g = np.asarray(g, dtype=np.float64)
    c = np.concatenate([[0.0], g]) - np.concatenate([g, [0.0]])
    rev = 0.0 if s is None else float(np.sum(g[np.asarray(s) == 0] ** 2))
    return float(noise.white_var * (c @ c)
                 + noise.rw_var * np.sum(g * g * np.asarray(durations, dtype=np.float64))
                 + noise.rev_var * rev)


def _finish(method, samples, g, *, use, y, k, interpolated, noise, q, clock_hz, details):
    """Rate and sigma of the linear estimator with weights ``g`` on the increments A."""
    if not np.any(use):
        raise ValueError(f"{method}: no usable samples ({samples.left_out(use)})")
    s = samples.s.astype(np.float64)
    calibrated = k is None
    if calibrated:
        cal = calibrate_k(samples, interpolated=interpolated)
        k = cal.k
        g_eff = g - (g @ s) * cal.weights           # K = cal.weights . y
        details = {**details, "sigma_k": cal.sigma_k}
    else:
        g_eff = g
    a = np.where(use, y - s * k, 0.0)
    rate = float(g @ a)
    if noise is None:
        noise = _default_noise(samples, k=None if calibrated else k, interpolated=interpolated)
    sigma = math.sqrt(weights_variance(g_eff, samples.duration, noise, samples.s))
    have_units = q is not None and clock_hz is not None
    return RateEstimate(
        method=method, counts_per_tick=rate, sigma_counts_per_tick=sigma,
        rate=rate * q * clock_hz if have_units else None,
        sigma=sigma * q * clock_hz if have_units else None,
        used=int(np.count_nonzero(use)), left_out=int(np.count_nonzero(~use)),
        left_out_reasons=samples.left_out(use), k=float(k), k_calibrated=calibrated,
        duration=int(samples.duration[use].sum()), noise=noise, details=details)


def ordinary_average(samples, *, k=None, q=None, clock_hz=None, noise=None):
    """Eq. 9 with measured durations: ``sum A_i / sum d_i`` over the valid samples."""
    use, y = _y(samples, False)
    d = samples.duration.astype(np.float64)
    g = np.where(use, 1.0, 0.0) / max(d[use].sum(), 1.0)
    return _finish("ordinary", samples, g, use=use, y=y, k=k, interpolated=False, noise=noise,
                   q=q, clock_hz=clock_hz, details={})


def default_m(n):
    """The M (1..n) minimising the moving average's quantization term: nearest (n+1)/3."""
    if n < 1:
        raise ValueError("n must be at least 1")
    best = (n + 1) / 3
    cands = {min(max(int(math.floor(best)), 1), n), min(max(int(math.ceil(best)), 1), n)}
    return min(sorted(cands), key=lambda m: quantization_term(n, m))


def quantization_term(n, m=None):
    """Eq. 7's Q in units of the mark error's sd, for N samples of equal duration (``t = N dT``):
    the quantization part of the rate error is ``Q * r / t``. Ordinary average (``m=None``, or
    M = 1 or N): ``sqrt(2)``; moving average: ``sqrt(2*min(M, L)) * N / (M*L)``."""
    if m is None:
        return math.sqrt(2.0)
    if not 1 <= m <= n:
        raise ValueError(f"M = {m} is not in 1..{n}")
    big_l = n - m + 1
    return math.sqrt(2.0 * min(m, big_l)) * n / (m * big_l)


def moving_average_weights(n, m):
    """How many of eq. 10's M windows hold each of n consecutive samples (ints, length n)."""
    if not 1 <= m <= n:
        raise ValueError(f"M = {m} is not in 1..{n}")
    big_l = n - m + 1
    j = np.arange(1, n + 1)
    return np.minimum(m, j) - np.maximum(1, j - big_l + 1) + 1


def moving_average(samples, *, m=None, k=None, q=None, clock_hz=None, noise=None):
    """Eqs. 10-11 with measured durations over the valid samples, taken in order as if
    consecutive: ``sum_j sum_{window j} A / sum_j sum_{window j} d``. With equal durations this is
    eq. 11 exactly; with all samples valid it is ``(end_a - start_a) / (end_d - start_d)`` of the
    gateware accumulator. ``m``: windows M (default :func:`default_m` of the valid count)."""
    use, y = _y(samples, False)
    n = int(np.count_nonzero(use))
    if n < 1:
        raise ValueError(f"moving average: no usable samples ({samples.left_out(use)})")
    m = default_m(n) if m is None else int(m)
    counts = np.zeros(len(samples))
    counts[use] = moving_average_weights(n, m)
    d = samples.duration.astype(np.float64)
    g = counts / (counts @ d)
    return _finish("moving", samples, g, use=use, y=y, k=k, interpolated=False, noise=noise,
                   q=q, clock_hz=clock_hz, details={"m": m, "n": n, "l": n - m + 1})


def interpolated_average(samples, *, k=None, q=None, clock_hz=None, noise=None):
    """The ordinary average of the interpolated increments: the RLG angle at each mark is taken
    below one count from the reference edges (:func:`host.samples.interpolated_mark_angle`), so
    the quantization of the end points is gone; samples without interpolation at both ends are
    left out. With white mark noise this small the end points are the best linear estimator of
    a random-walk angle's drift."""
    use, y = _y(samples, True)
    d = samples.duration.astype(np.float64)
    g = np.where(use, 1.0, 0.0) / max(d[use].sum(), 1.0)
    return _finish("interpolated", samples, g, use=use, y=y, k=k, interpolated=True,
                   noise=noise, q=q, clock_hz=clock_hz, details={})


def _tridiag_solve(diag, off, rhs):
    """Solve T x = rhs, T symmetric tridiagonal (``diag`` n, ``off`` n-1), rhs (n, c): Thomas."""
    n = len(diag)
    cp = np.zeros(n)
    dp = np.zeros_like(rhs)
    denom = diag[0]
    cp[0] = off[0] / denom if n > 1 else 0.0
    dp[0] = rhs[0] / denom
    for i in range(1, n):
        denom = diag[i] - off[i - 1] * cp[i - 1]
        cp[i] = off[i] / denom if i < n - 1 else 0.0
        dp[i] = (rhs[i] - off[i - 1] * dp[i - 1]) / denom
    x = np.zeros_like(rhs)
    x[-1] = dp[-1]
    for i in range(n - 2, -1, -1):
        x[i] = dp[i] - cp[i] * x[i + 1]
    return x


def optimal(samples, *, k=None, q=None, clock_hz=None, noise=None, interpolated=False):
    """Generalised least squares of the cumulative angle under :class:`NoiseModel`.

    Written on the increments (the same estimator: they are differences of the cumulative angle,
    whose unknown start is differenced away): ``y_i = w*d_i (+ K*s_i) + u_i + e_i - e_(i-1)``, so
    the covariance is tridiagonal, ``rw_var*d_i + 2*white_var`` on the diagonal (plus
    ``rev_var`` for a reversal sample, s = 0) and ``-white_var`` between consecutive used samples
    (they share a mark), and is solved by the Thomas algorithm. A reversal sample spans a few
    tens of milliseconds and carries almost nothing of the rate; what it carries is the chain of
    mark angles across the reversal, which matters for whole counts (without it each half cycle
    has two rounded end points of its own) and hardly at all for interpolated marks. ``k=None`` fits K as a second regressor; ``noise=None`` estimates it from
    the dwell (:func:`estimate_noise`). ``interpolated`` uses the interpolated increments.
    """
    use, y = _y(samples, interpolated)
    n = int(np.count_nonzero(use))
    if n < (2 if k is None else 1):
        raise ValueError(f"optimal: too few usable samples ({samples.left_out(use)})")
    if noise is None:
        noise = _default_noise(samples, k=k, interpolated=interpolated)
    white, rw = noise.white_var, noise.rw_var
    if white <= 0 and rw <= 0:
        rw = 1.0                                    # no noise at all: any weighting is exact
    d = samples.duration.astype(np.float64)
    s = samples.s.astype(np.float64)
    scale = d[use].mean()
    idx = np.nonzero(use)[0]
    diag = rw * d[idx] + 2.0 * white + noise.rev_var * (s[idx] == 0)
    off = np.where(np.diff(idx) == 1, -white, 0.0)
    if k is None:
        x = np.column_stack([d[idx] / scale, s[idx]])
        target = y[idx]
    else:
        x = (d[idx] / scale)[:, None]
        target = y[idx] - s[idx] * k
    z = _tridiag_solve(diag, off, np.column_stack([x, target]))
    fisher = x.T @ z[:, :-1]
    cov = np.linalg.inv(fisher)
    beta = cov @ (x.T @ z[:, -1])
    rate = float(beta[0] / scale)
    sigma = float(math.sqrt(cov[0, 0]) / scale)
    details = {"interpolated": interpolated}
    if k is None:
        details["sigma_k"] = float(math.sqrt(cov[1, 1]))
        k_used = float(beta[1])
    else:
        k_used = float(k)
    have_units = q is not None and clock_hz is not None
    return RateEstimate(
        method="optimal", counts_per_tick=rate, sigma_counts_per_tick=sigma,
        rate=rate * q * clock_hz if have_units else None,
        sigma=sigma * q * clock_hz if have_units else None,
        used=n, left_out=len(samples) - n, left_out_reasons=samples.left_out(use), k=k_used,
        k_calibrated=k is None, duration=int(samples.duration[use].sum()), noise=noise,
        details=details)


#: The estimators by name (for the CLI and the procedures).
ESTIMATORS = {"ordinary": ordinary_average, "moving": moving_average,
              "interpolated": interpolated_average, "optimal": optimal}


def gateware_sums(records, *, n, m, k_fixed, bias_cpr):
    """The accumulator's outputs (:class:`hdl.accumulator.MovingAverageAccumulator`), exactly.

    ``records``: RECORD_DTYPE, mark 0 of the dwell first (records after mark N are ignored; with
    fewer than N + 1 the dwell is still busy). Returns the output ports as Python ints:
    ``busy``, ``done``, ``count``, ``sum_a``, ``sum_d``, ``start_a``, ``end_a``, ``start_d``,
    ``end_d``, ``flags`` (bits of :data:`contract.accumulator.ACC_FLAG_NAMES`). Computed as weighted
    sums of the increments, not cumulatively: with ``c`` samples in,
    ``sum_{k=0..min(M-1,c)} C_k = sum_i A_i * max(0, min(M-1, c) - i + 1)`` and
    ``sum_{k=L..c} C_k = sum_i A_i * max(0, c + 1 - max(i, L))``.
    """
    bit = {name: 1 << i for i, name in enumerate(ACC_FLAG_NAMES)}
    zero = dict(count=0, sum_a=0, sum_d=0, start_a=0, end_a=0, start_d=0, end_d=0)
    if not (1 <= m <= n <= N_MAX):
        return dict(busy=False, done=True, **zero, flags=bit["params"])
    r = np.asarray(records)
    if r.dtype != RECORD_DTYPE:
        raise TypeError(f"records must be a RECORD_DTYPE array, not {r.dtype}")
    r = r[:n + 1]
    c = max(len(r) - 1, 0)
    if c == 0:
        return dict(busy=True, done=False, **zero, flags=0)
    prev, cur = r[:-1], r[1:]
    diff = _wrap32(cur["rlg_mark"].astype(np.int64) - prev["rlg_mark"].astype(np.int64))
    sgn = np.sign(cur["bias_delta"].astype(np.int64))
    a = [int(x) * (1 << FRAC_BITS) - int(sg) * int(k_fixed) for x, sg in zip(diff, sgn)]
    d = [int(x) for x in (cur["t_mark"] - prev["t_mark"])]     # uint64 arithmetic wraps
    i = np.arange(1, c + 1)
    big_l = n - m + 1
    w_start = [int(x) for x in np.maximum(0, min(m - 1, c) - i + 1)]
    w_end = [int(x) for x in np.maximum(0, c + 1 - np.maximum(i, big_l))]
    flags = 0
    for name in RECORD_FLAG_NAMES:
        if np.any(cur[name] != 0):
            flags |= bit[name]
    if np.any(prev["plat_moving"] != 0):
        flags |= bit["plat_moving"]
    bd = cur["bias_delta"].astype(np.int64)
    if np.any((bd != 0) & (bd != bias_cpr) & (bd != -bias_cpr)):
        flags |= bit["bias_delta"]
    return dict(busy=c < n, done=c == n, count=c, sum_a=sum(a), sum_d=sum(d),
                start_a=sum(x * w for x, w in zip(a, w_start)),
                end_a=sum(x * w for x, w in zip(a, w_end)),
                start_d=sum(x * w for x, w in zip(d, w_start)),
                end_d=sum(x * w for x, w in zip(d, w_end)), flags=flags)


def rate_from_gateware_sums(sums, *, q=None, clock_hz=None):
    """The two rates of the accumulator's sums, counts per tick (and rad/s with q, clock_hz):
    ``{"ordinary": sum_a / 2**16 / sum_d, "moving": (end_a - start_a) / 2**16 / (end_d - start_d)}``
    (divided exactly, then rounded once to float)."""
    one = 1 << FRAC_BITS
    out = {"ordinary": sums["sum_a"] / (one * sums["sum_d"]),
           "moving": (sums["end_a"] - sums["start_a"]) / (one * (sums["end_d"] - sums["start_d"]))}
    if q is not None and clock_hz is not None:
        out.update({f"{key}_rad_s": value * q * clock_hz for key, value in list(out.items())})
    return out
