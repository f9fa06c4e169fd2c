"""The resolution covariance of a focusing peak."""

import numpy as np
import pytest

from rfcompass.proximity.peak import peak_covariance


def test_a_gaussian_peak_gives_its_own_covariance():
    c = np.array([[0.03**2, 0.5 * 0.03 * 0.01], [0.5 * 0.03 * 0.01, 0.01**2]])
    ci = np.linalg.inv(c)
    centre = np.array([0.4, -0.2])

    def f(p):
        d = p - centre
        return 2.0 * np.exp(-0.5 * d @ ci @ d)

    cov, f0 = peak_covariance(f, centre, 1e-3)
    assert f0 == pytest.approx(2.0)
    assert cov == pytest.approx(c, rel=1e-2)  # F* H^-1 of a Gaussian is its covariance


def test_a_flat_direction_is_capped():
    cov, _ = peak_covariance(lambda p: 1.0 - (p[0] - 1.0) ** 2, np.array([1.0, 0.0]), 1e-3, cap=1.0)
    assert cov[1, 1] == pytest.approx(1.0) and cov[0, 0] == pytest.approx(0.5)
