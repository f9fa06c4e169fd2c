"""The ``ranges`` estimator: a fit to distances in metres, started from the paper's comparisons."""

import math

import numpy as np
import pytest

from rfcompass.core.errors import ConfigError
from rfcompass.core.frames import angle_diff
from rfcompass.localization import LocalizeSettings, localize
from rfcompass.localization.problem import Bounds, Problem

RANGES = LocalizeSettings(estimator="ranges")


def _error(est, truth):
    return math.hypot(est.x - truth.x, est.y - truth.y)


def test_exact_distances_give_the_pose_the_comparisons_only_bound(trial_factory):
    for seed in range(6):
        trial = trial_factory(seed, moves=3, robot_tags=9, part_tags=2, measured_noise=0.0)
        order = localize(trial.problem)
        fit = localize(trial.problem, RANGES)
        assert fit.method == "ranges" and order.method == "epsilon"
        assert _error(fit, trial.part2last) < 1e-4
        assert abs(float(angle_diff(fit.yaw, trial.part2last.yaw))) < 1e-3
        assert _error(order, trial.part2last) > 10 * _error(fit, trial.part2last)
        # the covariance is the rigid fit's at range_sigma, not shrunk by the 54 distances
        assert math.sqrt(fit.cov[0, 0]) == pytest.approx(0.015 / math.sqrt(2), rel=1e-6)


def test_noisy_distances_are_fitted_better_than_ordered(trial_factory):
    order, fit = [], []
    for seed in range(16):
        trial = trial_factory(seed, moves=3, robot_tags=9, part_tags=2, measured_noise=0.03)
        order.append(_error(localize(trial.problem), trial.part2last))
        fit.append(_error(localize(trial.problem, RANGES), trial.part2last))
    assert np.median(fit) < np.median(order)


def test_one_part_tag_fits_the_centre_only(trial_factory):
    trial = trial_factory(3, moves=2, robot_tags=6, part_tags=1, measured_noise=0.0)
    est = localize(trial.problem, RANGES)
    assert est.method == "ranges" and est.yaw is None
    assert _error(est, trial.part2last) < 1e-4
    assert est.cov[2, 2] == 0.0


def test_bare_comparisons_and_a_fit_outside_the_bounds_keep_the_comparisons(trial_factory):
    bare = trial_factory(4, moves=2, robot_tags=6, part_tags=2)  # comparisons, no measure
    assert localize(bare.problem, RANGES).method == localize(bare.problem).method == "exact"
    trial = trial_factory(5, moves=1, robot_tags=9, part_tags=2, measured_noise=0.0)
    t = trial.part2last
    # a box that leaves the true centre out: the fit (which finds it) must not be taken
    box = Bounds((t.x + 0.03, t.x + 0.6), (t.y - 0.6, t.y + 0.6))
    p = Problem(trial.problem.robot_tags, trial.problem.object_tags, trial.problem.moves, box)
    est = localize(p, RANGES)
    assert est.method != "ranges" and box.x[0] - 1e-6 <= est.x <= box.x[1]


def test_settings_are_checked():
    with pytest.raises(ConfigError, match="estimator"):
        LocalizeSettings(estimator="lidar")
    with pytest.raises(ConfigError, match="range_sigma"):
        LocalizeSettings(range_sigma=0.0)
