"""host.noise's stop-rule factor against an independent reference: the chi-square quantile from
samples drawn with numpy, not the Wilson-Hilferty formula the host uses."""

import math

import numpy as np
import pytest

from host.noise import upper_factor, MIN_STOP_DOF


@pytest.mark.parametrize("dof", [MIN_STOP_DOF, 30, 80, 200])
@pytest.mark.parametrize("z", [0.0, 0.5, 1.0])
def test_upper_factor_is_the_chi_square_quantile(dof, z):
    """``upper_factor(dof, z)**2 = dof / chi2_p(dof)``, p the normal tail beyond z: the factor
    a variance measured with ``dof`` degrees of freedom may be low by, at that confidence."""
    rng = np.random.default_rng(dof)
    chi2 = rng.chisquare(dof, 400_000)
    p = 0.5 * math.erfc(z / math.sqrt(2))          # the normal tail beyond z
    expected = math.sqrt(dof / np.quantile(chi2, p))
    assert upper_factor(dof, z) == pytest.approx(expected, rel=2e-3)


def test_upper_factor_refuses_too_few_dof_and_trusts_a_calibration():
    assert upper_factor(MIN_STOP_DOF - 1) == math.inf
    assert upper_factor(None) == 1.0
