"""Coverage of σ ellipses: a synthetic estimator with known errors gives the Gaussian shares."""

import numpy as np
import pytest

from rfcompass.experiments.calibration import coverage, expected, mahalanobis2, table


def test_gaussian_shares():
    assert expected(1.0, 2) == pytest.approx(1 - np.exp(-0.5))
    assert expected(2.0, 2) == pytest.approx(1 - np.exp(-2.0))
    assert expected(1.0, 1) == pytest.approx(0.6827, abs=1e-4)


def test_an_estimator_whose_errors_follow_its_covariance_is_calibrated_and_one_that_halves_it_is_not():
    rng = np.random.default_rng(7)
    honest, overconfident = [], []
    for _ in range(4000):
        a, b = rng.uniform(0.005, 0.03, 2)
        rot = np.linalg.qr(rng.normal(size=(2, 2)))[0]
        cov = rot @ np.diag([a * a, b * b]) @ rot.T
        err = rng.multivariate_normal(np.zeros(2), cov)
        honest.append(mahalanobis2(err, cov))
        overconfident.append(mahalanobis2(err, cov / 4))  # claims half the σ it has
    c1, c2 = coverage(honest)
    assert c1 == pytest.approx(expected(1.0), abs=0.03) and c2 == pytest.approx(expected(2.0), abs=0.02)
    o1, o2 = coverage(overconfident)
    assert o1 < expected(1.0) - 0.2 and o2 < expected(2.0) - 0.2
    assert "| honest | 4000 |" in table({"honest": honest})


def test_degenerate_covariances_are_not_counted():
    assert mahalanobis2([0.1, 0.0], np.zeros((2, 2))) is None
    assert mahalanobis2([0.1, 0.0], np.full((2, 2), np.nan)) is None
    assert coverage([None, None]) != coverage([0.5])
