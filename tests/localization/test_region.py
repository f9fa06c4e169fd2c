"""The exact θ-slice region: its centre of mass against Monte Carlo, and the truth inside it."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rfcompass.localization import LocalizeSettings
from rfcompass.localization.engine import bounds_halfplanes
from rfcompass.localization.region import orientation_support, solve_region, tag_polygons
from rfcompass.localization.rows import Layout


def _region(trial, nodes=64):
    p = trial.problem
    layout = Layout.from_problem(p)
    rows = layout.rows(None)
    box_n, box_h = bounds_halfplanes(p, LocalizeSettings())
    return layout, rows, solve_region(rows, layout.pP, box_n, box_h, nodes=nodes)


@pytest.mark.parametrize("seed,moves", [(5, 1), (6, 1), (5, 2)])
def test_centre_of_mass_matches_monte_carlo(trial_factory, seed, moves):
    trial = trial_factory(seed, moves=moves)
    layout, rows, region = _region(trial)
    rng = np.random.default_rng(seed)
    n = 1_000_000
    b = trial.problem.bounds
    c = np.stack([rng.uniform(*b.x, n), rng.uniform(*b.y, n)], axis=1)
    th = rng.uniform(-math.pi, math.pi, n)
    ok = np.ones(n, dtype=bool)
    for k, u in enumerate(layout.pP):
        pk = c + np.stack([np.cos(th) * u[0] - np.sin(th) * u[1], np.sin(th) * u[0] + np.cos(th) * u[1]], axis=1)
        sel = rows.tag == k
        ok &= (pk @ rows.A[sel, :2].T <= rows.b[sel]).all(axis=1)
    assert ok.sum() > 500
    mc_centre = c[ok].mean(axis=0)
    mc_std = c[ok].std(axis=0)
    mc_volume = ok.mean() * (b.x[1] - b.x[0]) * (b.y[1] - b.y[0]) * 2 * math.pi
    # Monte Carlo's own standard error is std/sqrt(n_ok); allow a few of them.
    tol = 5 * mc_std / math.sqrt(ok.sum()) + 1e-4
    assert np.all(np.abs(region.centre - mc_centre) <= tol)
    assert np.allclose(np.sqrt(np.diag(region.cov)[:2]), mc_std, rtol=0.05)
    assert math.isclose(region.volume, mc_volume, rel_tol=0.05)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), moves=st.integers(1, 3), robot_tags=st.sampled_from([6, 9]),
       part_tags=st.sampled_from([1, 2, 4]))
def test_noise_free_truth_lies_in_the_feasible_region(seed, moves, robot_tags, part_tags):
    from rfcompass.experiments.partition_sim import make_trial

    trial = make_trial(np.random.default_rng(seed), moves=moves, robot_tags=robot_tags, part_tags=part_tags)
    layout, rows, region = _region(trial, nodes=12)
    truth = trial.part2last
    tags = truth.apply(layout.pP)
    # Every row holds at the truth ...
    assert (np.einsum("rd,rd->r", rows.A[:, :2], tags[rows.tag]) - rows.b <= 1e-9).all()
    # ... every tag lies in its polygon, the truth's θ in the support, the centre in the extent.
    box_n, box_h = bounds_halfplanes(trial.problem, LocalizeSettings())
    Q = tag_polygons(rows, layout.pP, box_n, box_h)
    for q, p in zip(Q, tags, strict=True):
        q = np.array(q)
        d = np.roll(q, -1, axis=0) - q
        assert (d[:, 0] * (p[1] - q[:, 1]) - d[:, 1] * (p[0] - q[:, 0]) >= -1e-9).all()
    support = orientation_support(Q, layout.pP)
    if support is not None and part_tags > 1:
        turns = (-2 * math.pi, 0.0, 2 * math.pi)
        assert any(lo - 1e-9 <= truth.yaw + s <= hi + 1e-9 for lo, hi in support for s in turns)
    assert region is not None
    if region.share == 1.0:  # one piece: its extent holds the truth (else the truth may be in the other)
        # the extent is taken over the θ slices: between two of them the region may reach a
        # little further, by at most the part's radius times the slice step
        width = 2 * math.pi if support is None else sum(hi - lo for lo, hi in support)
        tol = 1e-9 + float(np.max(np.linalg.norm(layout.pP, axis=1))) * width / 12
        (xlo, xhi), (ylo, yhi), _ = region.extent
        assert xlo - tol <= truth.x <= xhi + tol and ylo - tol <= truth.y <= yhi + tol


def test_single_tag_has_no_orientation(trial_factory):
    trial = trial_factory(3, moves=2, part_tags=1)
    _, _, region = _region(trial)
    assert region.yaw is None
    assert region.cov[2, 2] == 0.0


def test_unbounded_cell_is_closed_by_the_bounds(trial_factory):
    """A part beyond the arm sits in a cell open to infinity; the estimate stays inside the bounds."""
    trial = trial_factory(11, moves=1, robot_tags=6, part_tags=1)
    from rfcompass.localization import localize
    from rfcompass.localization.problem import Bounds, Problem

    p = trial.problem
    for hi in (0.9, 3.0):
        b = Bounds(x=(0.3, hi), y=(-0.25, 0.25))
        est = localize(Problem(p.robot_tags, p.object_tags, p.moves, b))
        assert 0.3 <= est.x <= hi and -0.25 <= est.y <= 0.25
