"""The live 1σ of the azimuth during a fine find (:class:`_LiveSigma`): the 1σ the final weighted
solve will have, from the samples received so far, shown on the progress bar and kept as a trace;
with ``--target-sigma`` it says when a dwell may end.
"""

import math

import numpy as np

from .solvers import joint_sigma, horizontal_earth_rate
from .dwell import _apply
from .noise import MIN_STOP_DOF, residual_stats, upper_factor
from .cleanup import _step

_TWO_PI = 2 * math.pi
ARCSEC = math.pi / 180 / 3600


class _LiveSigma:
    """Live 1σ of the azimuth during the fine find: the 1σ of the final weighted solve
    (:func:`host.solvers.joint_sigma`) over the coarse positions (``extra``: their platform
    angles and rate σ) and the fine pair, with the estimator's σ under the noise model; while
    dwell 1 runs, an equal second dwell is assumed (its σ and the degrees of freedom it adds to
    the noise estimate); while dwell 2 runs, dwell 1's final σ is used. Without coarse positions this is eq. 6: ``sqrt(2)*s1/(2*Omega_h)``, then
    ``hypot(s1, s2)/(2*Omega_h)``. K is the first dwell's (nominal ACC_K before). Keeps the
    trace ``(board time s, σ rad, position)`` and says when the target is reached. ``extra``:
    ``[(platform angle, Samples)]`` of the coarse positions."""

    def __init__(self, session, *, estimator, m, target, progress, total, az0=0.0, p1=None,
                 extra=()):
        self.s = session
        self.estimator, self.m, self.target = estimator, m, target
        self.progress, self.total = progress, total
        self.omega_h = horizontal_earth_rate(session.latitude)
        self.position = 1
        self.sigma1 = None
        self.k = session.inst.rlg_cpr
        self.trace = []
        self.at_cycles = []
        self.pool = []
        self.az0 = az0
        self.p1 = (math.pi / 2 - az0) % _TWO_PI if p1 is None else p1
        self.extra = list(extra)
        self.upper = 1.0        # upper_factor of the last σ's noise estimate

    def first_done(self, e, samples):
        self.sigma1, self.k, self.position = e.sigma, e.k, 2
        self.samples1 = samples
        self.revs1 = int(np.count_nonzero(samples.s))

    def _at(self, samples, pool):
        return _apply(samples, self.s.inst, estimator=self.estimator, m=self.m,
                      clock_hz=self.s.clock_hz, k=self.k, pool=pool)

    def sigma(self, samples):
        try:
            if self.position == 1:
                e = self._at(samples, self.pool)
                other = e.sigma
            else:           # both dwells under one noise model, as the final solve has it
                e = self._at(samples, self.pool + [residual_stats(self.samples1)])
                other = self._at(self.samples1, self.pool + [residual_stats(samples)]).sigma
        except (ValueError, np.linalg.LinAlgError):
            return None
        if e.sigma is None or e.used < 2 or other is None:
            return None
        if e.noise is None or (e.noise.dof is None and not self.s.inst.arw):
            return None     # too few samples yet to measure the noise
        dof = e.noise.dof
        if dof is not None and dof >= MIN_STOP_DOF and self.position == 1:
            st = residual_stats(samples)    # as the final solve will have it, after an equal
            dof += st.dof if st is not None else 0      # second dwell
        self.upper = upper_factor(dof)
        if not self.extra:
            return math.hypot(e.sigma, other) / (2 * self.omega_h)
        # the coarse positions' σ under the same noise model as the fine dwells' (a coarse
        # dwell alone has too few revolutions to measure it)
        fine = [residual_stats(samples)] + (
            [residual_stats(self.samples1)] if self.position == 2 else [])
        try:
            cs = [self._at(c, [st for j, st in enumerate(self.pool) if j != i] + fine).sigma
                  for i, (_, c) in enumerate(self.extra)]
        except (ValueError, np.linalg.LinAlgError):
            return None
        p = [a for a, _ in self.extra] + [self.p1, self.p1 + math.pi]
        s = cs + [other, e.sigma]
        return joint_sigma(self.az0, p, s, latitude=self.s.latitude)

    def __call__(self, samples, still, at_end):
        sig = self.sigma(samples)
        if sig is not None:
            t = int(samples.records["t_mark"][-1]) / self.s.clock_hz
            self.trace.append((t, sig, self.position))
            if at_end:
                self.at_cycles.append(sig)
        label = f"fine find {self.position}/2" + (
            f" σ {sig / ARCSEC:.1f}″" if sig is not None else "")
        if self.target is not None:
            label += f" (target {self.target / ARCSEC:.1f}″)"
        _step(self.progress, still, self.total, label)
        if not (at_end and self.target is not None and sig is not None):
            return False
        if self.position == 2 and np.count_nonzero(samples.s) < MIN_SECOND_SHARE * self.revs1:
            return False
        return sig * self.upper <= self.target


#: ``--target-sigma``: dwell 2 ends no sooner than this share of dwell 1's full revolutions. The
#: two-position find is best with equal dwells, and dwell 2 ends sooner only when the noise
#: estimate has dropped; on the twin, a dwell 1 that ended on an estimate seven times too low
#: was followed by a dwell 2 of 3 revolutions (an error of 64″, 4.4σ).
MIN_SECOND_SHARE = 0.75
