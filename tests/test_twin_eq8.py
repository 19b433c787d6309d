"""The twin's east-west find against eq. 8 where eq. 8 applies: the ordinary average near east,
no bias residual, angle random walk plus count quantization only, the noise large enough to
dither the counts (eq. 8 takes the two end-point errors as independent and uniform; without
dither, near east, the RLG's fractional count hardly moves over a dwell and the two quantization
errors nearly cancel, which eq. 8 does not describe). The Monte-Carlo scatter of the azimuth over
seeded runs must match eqs. 6-7 (eq. 8 with the dwell's measured duration) within 10 %; with RUNS
runs the RMS has a statistical uncertainty of about 1/sqrt(2 RUNS) = 7 %."""

import math

import numpy as np

from host.procedures import open_session, fine_find
from host.solvers import sigma_gyro, sigma_azimuth_eq6

RUNS = 100
ARW_DEG_RTH = 5e-3          # deg/sqrt(h): 0.7 count of noise per 2-s sample
SETTINGS = {"rlg.arw": str(ARW_DEG_RTH)}


def test_ordinary_average_scatter_matches_eq8():
    errors, durations = [], []
    for seed in range(1000, 1000 + RUNS):
        s = open_session(sim=True, preset="ideal", seed=seed, settings=SETTINGS, command="eq8")
        try:
            b, inst = s.board, s.inst
            b.configure(bias_turns=inst.turns, bias_cpr=inst.bias_cpr, mark_pos=0)
            b.set_platform_profile(inst.profile())
            b.stream(True)
            b.bias_start()
            s.wait_records(3)
            truth = s.truth["true_azimuth"]
            sol, ests, _ = fine_find(s, az0=truth, estimator="ordinary", samples=16,
                                     p1=(math.pi / 2 - truth) % (2 * math.pi))
        finally:
            b.close()
        errors.append((sol.azimuth - truth + math.pi) % (2 * math.pi) - math.pi)
        durations += [e.duration / s.clock_hz for e in ests]
    t = float(np.mean(durations))                       # one position's dwell, s
    q = inst.q
    rw = ARW_DEG_RTH * math.pi / 180 / 60              # rad/sqrt(s)
    quant = q / math.sqrt(6)                           # two end marks, each uniform in one count
    sg = sigma_gyro(bias=0.0, random_walk=rw, quantization=quant, t=t)
    predicted = sigma_azimuth_eq6(sg, latitude=s.latitude)
    measured = float(np.sqrt(np.mean(np.square(errors))))
    assert abs(measured / predicted - 1) < 0.10, (measured, predicted)
