"""The twin's east-west find against eq. 8 where eq. 8 applies: the ordinary average near east,
no bias residual, angle random walk plus count quantization only, the noise large enough to
dither the counts (eq. 8 takes the two end-point errors as independent and uniform; without
dither, near east, the RLG's fractional count hardly moves over a dwell and the two quantization
errors nearly cancel, which eq. 8 does not describe). The Monte-Carlo scatter of the azimuth over
seeded runs must match eqs. 6-7 (eq. 8 with the dwell's measured duration) within 10 %; with RUNS
runs the RMS has a statistical uncertainty of about 1/sqrt(2 RUNS) = 7 %."""

import math

import numpy as np
import pytest

from twin_finds import east_fine_find, wrapped
from host.solvers import sigma_gyro, sigma_azimuth_eq6

RUNS = 100
ARW_DEG_RTH = 5e-3          # deg/sqrt(h): 0.7 count of noise per 2-s sample
SETTINGS = {"rlg.arw": str(ARW_DEG_RTH)}


@pytest.mark.slow
def test_ordinary_average_scatter_matches_eq8():
    errors, durations = [], []
    for seed in range(1000, 1000 + RUNS):
        with east_fine_find(preset="ideal", seed=seed, samples=16, estimator="ordinary",
                            settings=SETTINGS, command="eq8") as (s, truth, fine):
            inst = s.inst
        errors.append(wrapped(fine.solution.azimuth - truth))
        durations += [e.duration / s.clock_hz for e in fine.estimates]
    t = float(np.mean(durations))                       # one position's dwell, s
    q = inst.q
    rw = ARW_DEG_RTH * math.pi / 180 / 60              # rad/sqrt(s)
    quant = q / math.sqrt(6)                           # two end marks, each uniform in one count
    sg = sigma_gyro(bias=0.0, random_walk=rw, quantization=quant, t=t)
    predicted = sigma_azimuth_eq6(sg, latitude=s.latitude)
    measured = float(np.sqrt(np.mean(np.square(errors))))
    assert abs(measured / predicted - 1) < 0.10, (measured, predicted)
