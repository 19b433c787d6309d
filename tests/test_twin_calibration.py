"""Calibration of the twin's "paper" preset, end to end: board model records through the host's
estimators and the two-position solver, processed as the paper does (DESIGN §5): with the moving
average and 48 samples per position the finds scatter by 12-16" at 200 s and 7-10" at 400 s, and
the ordinary average is clearly worse.

The scatter is the RMS of the azimuth error against the twin's truth over a fixed set of seeds
(the twin is deterministic per seed); with 16 runs its own statistical uncertainty is about 18 %.
"""

import math

import numpy as np
import pytest

from host.procedures import compare_estimators
from twin_finds import east_fine_find, wrapped

#: Statistical studies over minutes: make test runs them, make test-fast does not.
pytestmark = pytest.mark.slow

RUNS = 16
ARCSEC = math.pi / 180 / 3600


def _scatter(samples, seeds):
    errors = {}
    for seed in seeds:
        with east_fine_find(preset="paper", seed=seed, samples=samples, estimator="moving",
                            command="calibration") as (s, truth, fine):
            az = compare_estimators(s, fine.dwells, fine.angles, az0=truth)
        for name, value in az.items():
            errors.setdefault(name, []).append(wrapped(value - truth) / ARCSEC)
    return {name: float(np.sqrt(np.mean(np.square(e)))) for name, e in errors.items()}


@pytest.fixture(scope="module")
def scatter_200():
    return _scatter(48, range(100, 100 + RUNS))


def test_paper_band_at_200_s(scatter_200):
    assert 12.0 <= scatter_200["moving"] <= 16.0, scatter_200


def test_ordinary_average_clearly_worse(scatter_200):
    assert scatter_200["ordinary"] > 1.5 * scatter_200["moving"], scatter_200


def test_paper_band_at_400_s():
    s400 = _scatter(96, range(200, 200 + RUNS))
    assert 7.0 <= s400["moving"] <= 10.0, s400
