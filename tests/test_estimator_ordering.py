"""Monte-Carlo ordering of the four estimators on the twin's "paper" preset (issue 5, done-when):
over 50 seeded fine finds (48 samples per position, the paper's 200-s find), every estimator run
on the same two dwells (:func:`host.procedures.compare_estimators`), the RMS azimuth error
against the twin's truth orders as

    sigma(optimal) <= sigma(interpolated) <= sigma(moving) < sigma(ordinary)

within the Monte-Carlo error. The standard error of an RMS over n independent runs is about
sigma/sqrt(2n) (10 % for n = 50); a "<=" may be violated by at most the combined standard
error of the two RMS values, sqrt(se_a^2 + se_b^2), and the strict "<" must hold by more than it.
The reference is the twin's true azimuth, not the host's own numbers.
"""

import math

import numpy as np
import pytest

from host.procedures import compare_estimators
from twin_finds import east_fine_find, wrapped

#: Statistical studies over minutes: make test runs them, make test-fast does not.
pytestmark = pytest.mark.slow

RUNS = 50
SAMPLES = 48
ARCSEC = math.pi / 180 / 3600


def _errors():
    errors = {}
    for seed in range(3000, 3000 + RUNS):
        with east_fine_find(preset="paper", seed=seed, samples=SAMPLES, estimator="moving",
                            command="ordering") as (s, truth, fine):
            az = compare_estimators(s, fine.dwells, fine.angles, az0=truth)
        for name, value in az.items():
            errors.setdefault(name, []).append(wrapped(value - truth) / ARCSEC)
    return {name: np.array(e) for name, e in errors.items()}


@pytest.fixture(scope="module")
def rms():
    errors = _errors()
    assert all(len(e) == RUNS for e in errors.values())
    return {name: float(np.sqrt(np.mean(e * e))) for name, e in errors.items()}


def _tolerance(a, b):
    """Combined standard error of two RMS values over RUNS runs, arc-seconds."""
    return math.hypot(a, b) / math.sqrt(2 * RUNS)


def test_optimal_not_worse_than_interpolated(rms):
    assert rms["optimal"] <= rms["interpolated"] + _tolerance(rms["optimal"], rms["interpolated"]), rms


def test_interpolated_not_worse_than_moving(rms):
    assert rms["interpolated"] <= rms["moving"] + _tolerance(rms["interpolated"], rms["moving"]), rms


def test_moving_better_than_ordinary(rms):
    assert rms["moving"] + _tolerance(rms["moving"], rms["ordinary"]) < rms["ordinary"], rms


def test_scatter_in_the_design_band(rms):
    """DESIGN §5 at 200 s: moving average 12-16", quantization-free limit about 10" (the
    interpolated and optimal estimators), ordinary about 30"; here with the Monte-Carlo error."""
    assert 12.0 * 0.8 <= rms["moving"] <= 16.0 * 1.2, rms
    assert 7.0 <= rms["optimal"] <= 13.0, rms
    assert rms["ordinary"] > 1.5 * rms["moving"], rms
