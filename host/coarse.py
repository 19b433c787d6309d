"""The find's plan: the bias cycles it runs at, the coarse find, and the fine dwell that fits the
find's time budget.

Time to north is the whole find, coarse included. The coarse find only has to choose where the
fine pair goes: the estimators and the final solve are at their limit at any heading, and within
a few degrees of east and west the pair loses nothing (``1/cos`` of the offset). So it is short:
two platform positions 90° apart, the first where the platform stands, each one bias cycle at
:data:`COARSE_TURNS` revolution each way (about 4 s on the paper's table), solved for the two
components of the Earth rate with the gyro's bias taken as 0 (two equations, two unknowns; a
bias ``B`` moves the result by about ``B/Omega_h`` rad: 0.3 °/h, 1.4°, on the twin). The fine
pair then goes to east and west, the nearer first. The coarse dwells are kept: they share the
fine dwells' bias and enter the final weighted solve over all positions
(:func:`host.solvers.joint_solve`), which fits that bias.

The fine dwells run at :data:`FINE_TURNS` revolutions each way. Each reversal costs a reversal
sample, about 70 ms that carries nothing of the rate (its lock-in step is in the noise model,
:mod:`host.noise`), and it breaks the chain of interpolated mark angles: each half cycle then
has two interpolated end points of its own. At one turn that costs 9 % of the 1σ against the
ARW limit, at four 2.3 %, at eight (the paper's cycle) 1.1 % (``docs/twin.md`` §4a). The optimal estimator fits the direction term K,
so its dwells end at any full revolution (the grain of the budget and of ``--target-sigma``
is a 2-s revolution, not a bias cycle); the paper's estimators need whole bias cycles and run
at the preset's.
"""

import math

import numpy as np

from .dwell import _dwell, _estimate, estimate_dwells
from .errors import FindFailed
from .samples import platform_angle
from .solvers import horizontal_earth_rate

__all__ = ["COARSE_TURNS", "FINE_TURNS", "FIND_TIME", "COARSE_ANGLES", "COARSE_CYCLES",
           "coarse_find", "fine_samples_for_budget", "nearer_of_east_west", "coarse_azimuth",
           "CoarseResult", "coarse_result", "find_turns"]

#: Bias-table revolutions each way during the coarse find (BIAS_TURNS) with the optimal
#: estimator: the shortest dwell that holds both directions.
COARSE_TURNS = 1
#: Bias-table revolutions each way during the fine dwells with the optimal estimator (``--turns``).
FINE_TURNS = 8
#: Default duration of a whole find, s, coarse included (the paper's 200-s find), used when
#: neither ``-N`` nor ``--dwell`` is given: the fine dwells take what the coarse find left.
FIND_TIME = 200.0
#: Coarse positions, rad, from the platform angle the find starts at (one 90° move).
COARSE_ANGLES = (0.0, math.pi / 2)
#: Bias cycles per coarse position.
COARSE_CYCLES = 1
#: A coarse dwell that cannot give a rate (a lost record, a decoder error: one bad sample in
#: four) is repeated, longer, this many times before the find fails.
COARSE_RETRIES = 2
#: Time allowed per fine position on top of its dwell, s: the platform's settling and the wait
#: for the first whole revolution after it.
_POSITION_OVERHEAD = 2.0


def find_turns(estimator, turns, preset_turns):
    """``(coarse, fine)`` bias-table revolutions each way for a find with ``estimator``:
    ``turns`` (``--turns``) or :data:`FINE_TURNS` for the fine dwells, :data:`COARSE_TURNS` for
    the coarse ones, with the optimal estimator; the preset's for both with the paper's."""
    if estimator != "optimal":
        t = int(turns or preset_turns)
        return t, t
    return COARSE_TURNS, int(turns or FINE_TURNS)


class CoarseResult:
    """The coarse find: its azimuth (rad, the gyro's bias taken as 0), and per position the
    dwell (:class:`host.dwell.Dwell`), rate estimate, samples and platform angle (kept for the final
    solve)."""

    def __init__(self, azimuth, dwells, estimates, samples, angles):
        self.azimuth = azimuth
        self.dwells = dwells            # [host.dwell.Dwell]
        self.estimates, self.samples, self.angles = estimates, samples, angles


def coarse_azimuth(w, p, *, latitude):
    """The azimuth of the platform zero, rad, from rates ``w`` (rad/s) at two platform angles
    ``p`` (rad) not 0° or 180° apart, the bias taken as 0: ``w_i = X*cos(p_i) - Y*sin(p_i)``,
    ``az0 = atan2(Y, X)``."""
    a = np.array([[math.cos(p[0]), -math.sin(p[0])], [math.cos(p[1]), -math.sin(p[1])]])
    x, y = np.linalg.solve(a, np.asarray(w, dtype=np.float64))
    horizontal_earth_rate(latitude)             # checks the latitude
    return math.atan2(y, x) % (2 * math.pi)


def coarse_find(session, *, estimator, step):
    """The coarse find (module doc); ``step(done, total, label)`` reports progress."""
    inst = session.inst
    start = session.platform_angle()
    dwells = []
    for i, a in enumerate(COARSE_ANGLES):
        step(i, len(COARSE_ANGLES), "coarse find")
        if i:
            session.move_to(start + a)
        for attempt in range(COARSE_RETRIES + 1):
            n = 2 * inst.turns * COARSE_CYCLES * (attempt + 1)
            label = f"coarse{i}" if not attempt else f"coarse{i}.{attempt}"
            d = _dwell(session, n, label, lead=i == 0)
            try:               # a lost or bad sample in so short a dwell: dwell again, longer
                _estimate(d, inst, estimator=estimator, m=None, clock_hz=session.clock_hz,
                          label=f"coarse position {i + 1}")
                break
            except FindFailed:
                if attempt == COARSE_RETRIES:
                    raise
                session.event("dwell_repeated", label=label)
        dwells.append(d)
    step(len(COARSE_ANGLES), len(COARSE_ANGLES), "coarse find")
    return coarse_result(dwells, inst, estimator=estimator, clock_hz=session.clock_hz,
                         latitude=session.latitude)


def coarse_result(dwells, inst, *, estimator, clock_hz, latitude):
    """The :class:`CoarseResult` of the coarse positions' :class:`host.dwell.Dwell` (live, or
    read back from a data file): one noise model pooled over them."""
    pairs = estimate_dwells(dwells, inst, estimator=estimator, m=None, clock_hz=clock_hz,
                            labels=[f"coarse position {i + 1}" for i in range(len(dwells))])
    ests = [e for e, _ in pairs]
    smps = [s for _, s in pairs]
    angles = [platform_angle(s, plat_cpr=inst.plat_cpr) for s in smps]
    az = coarse_azimuth([e.rate for e in ests], angles, latitude=latitude)
    return CoarseResult(az, list(dwells), ests, smps, angles)


def nearer_of_east_west(az0, here):
    """The platform angle, rad, that turns the sensitive axis to east or to west, whichever is
    nearer to the platform angle ``here`` (rad): the fine pair is the same either way round."""
    east = (math.pi / 2 - az0) % (2 * math.pi)
    west = (east + math.pi) % (2 * math.pi)
    dist = [abs((a - here + math.pi) % (2 * math.pi) - math.pi) for a in (east, west)]
    return east if dist[0] <= dist[1] else west


def fine_samples_for_budget(session, *, coarse, elapsed, move_to_east, turns,
                            budget=FIND_TIME):
    """Full revolutions per fine position at ``turns`` each way that fit what is left of
    ``budget`` (s) after ``elapsed`` s (the coarse find), the move to east (``move_to_east``,
    rad) and the 180° move, with the revolution and reversal times measured on the coarse dwells
    (at least one bias cycle's worth)."""
    inst = session.inst
    clock = session.clock_hz
    s = np.concatenate([x.s for x in coarse.samples])
    d = np.concatenate([x.duration for x in coarse.samples]).astype(np.float64) / clock
    rev_s = float(d[s != 0].mean())
    reversal_s = float(d[s == 0].mean()) if np.any(s == 0) else 0.0
    move_s = inst.move_time * (1 + abs(move_to_east) / math.pi)
    left = budget - elapsed - move_s - 2 * _POSITION_OVERHEAD
    n = int(left / 2 // (rev_s + reversal_s / turns))
    return max(2 * int(turns), n)
