"""The engine's compiled kernels against their plain formulations (numpy, or the polygon module's).

Rows, proximity ratios and tag polygons must be the same floats as the plain formulation, so the
engine makes the same decisions (the same ε, the same rows); the region's summary is a sum over a
few slices and agrees to rounding.
"""

import math

import numpy as np
import pytest

from rfcompass.experiments.partition_sim import make_trial
from rfcompass.localization import LocalizeSettings, localize
from rfcompass.localization import polygon as pg
from rfcompass.localization import rows as rows_module
from rfcompass.localization._kernels import clip_tags, proximity_ratios, region_summary
from rfcompass.localization.engine import bounds_halfplanes
from rfcompass.localization.region import (
    MIN_TAG_AREA,
    MIN_VOLUME,
    _nodes,
    orientation_support,
    tag_bounds,
    tag_polygons,
)
from rfcompass.localization.rows import Layout, eq6_rows, eq12_fuse


def _problems(n, seed, **kw):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        tags = (6, 1) if k % 3 == 0 else (6, 2) if k % 3 == 1 else (9, 4)
        out.append(make_trial(rng, robot_tags=tags[0], part_tags=tags[1], moves=1 + k % 3, **kw).problem)
    return out


def _measured(n=30, seed=3, noise=0.08):
    return _problems(n, seed, motion="step", measured_noise=noise)


def test_fused_rows_are_eq6_and_eq12_to_the_bit():
    for p in _measured(12):
        layout = Layout.from_problem(p)
        A, b = layout._all_rows
        A_ref, b_ref = eq12_fuse(*eq6_rows(layout.pR[:, None, :, None, :], layout.pR[:, None, None, :, :],
                                           layout.pP[None, :, None, None, :]), layout.move2ref[:, None, None, None, :])
        assert np.array_equal(A, A_ref) and np.array_equal(b, b_ref)


def test_proximity_ratios_are_numpys_to_the_bit():
    rng = np.random.default_rng(0)
    m = rng.uniform(0.1, 2.0, (3, 4, 9))
    m[rng.random(m.shape) < 0.3] = np.nan
    m[0, 0, :2] = m[0, 0, 2]  # ties: neither is closer
    ratio, pairs = proximity_ratios(m)
    valid = np.isfinite(m)
    mi, mj = m[..., :, None], m[..., None, :]
    both = valid[..., :, None] & valid[..., None, :]
    with np.errstate(invalid="ignore"):
        ref = np.where(both & (mi < mj), mi / mj, np.inf)
    assert np.array_equal(ratio, ref)
    assert pairs == int(both.sum() - valid.sum()) // 2


def test_clip_tags_is_clip_many_per_tag():
    box_n = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    for p in _measured(12):
        layout = Layout.from_problem(p)
        rows = layout.rows(0.1)
        box_h = np.array([5.0, 5.0, 5.0, 5.0])
        start = tag_bounds(layout.pP, box_n, box_h)
        planes = np.column_stack([rows.A[:, :2], rows.b])
        got = clip_tags(start, planes, rows.tag.astype(np.int64), MIN_TAG_AREA)
        ref = [pg.clip_many(start[k], planes[rows.tag == k]) for k in range(len(start))]
        if any(not q or pg.area(q) <= MIN_TAG_AREA for q in ref):
            assert got is None
        else:
            assert [list(map(tuple, q)) for q in got] == [list(map(tuple, q)) for q in ref]


def test_clip_tags_says_empty():
    start = [pg.box(0, 1, 0, 1)]
    planes = np.array([[1.0, 0.0, 0.5], [-1.0, 0.0, -0.6]])  # x ≤ 0.5 and x ≥ 0.6
    assert clip_tags(start, planes, np.zeros(2, dtype=np.int64), MIN_TAG_AREA) is None
    half = clip_tags(start, planes[:1], np.zeros(1, dtype=np.int64), MIN_TAG_AREA)
    assert half == [pg.clip(start[0], 1.0, 0.0, 0.5)] and math.isclose(pg.area(half[0]), 0.5)


@pytest.mark.parametrize("noise", [0.05, 0.3])
def test_first_feasible_is_the_first_eps_with_tag_polygons(noise):
    """The ε the engine jumps to is the first at which ``tag_polygons`` of ``rows(ε)`` is not None."""
    settings = LocalizeSettings()
    eps = [round(n * 0.05, 10) for n in range(20)]
    jumped = 0
    for p in _measured(30, seed=7, noise=noise):
        window = p.window(settings.max_moves, settings.max_travel)
        layout = Layout.from_problem(window)
        box_n, box_h = bounds_halfplanes(window, settings)
        ref = next((n for n, e in enumerate(eps)
                    if tag_polygons(layout.rows(e), layout.pP, box_n, box_h) is not None), -1)
        start = tag_bounds(layout.pP, box_n, box_h)
        assert layout.first_feasible(eps, start, MIN_TAG_AREA) == ref
        if ref > 0:
            assert layout.first_feasible(eps[ref:], start, MIN_TAG_AREA) == 0
            jumped += 1
    assert jumped >= 5  # the noise made ε climb in enough problems to test the skip


def test_first_feasible_refuses_bare_comparisons():
    p = _problems(1, 2, flip=0.1)[0]
    layout = Layout.from_problem(p)
    with pytest.raises(ValueError, match="bare"):
        layout.first_feasible([0.0], [], MIN_TAG_AREA)


def test_skipping_eps_changes_no_estimate(monkeypatch):
    """The same estimates with every ε tried in turn (the skip turned off)."""
    problems = _measured(30, seed=11, noise=0.1)
    fast = [localize(p).to_json() for p in problems]
    monkeypatch.setattr(rows_module.Layout, "first_feasible", lambda self, epsilons, start, min_area: 0)
    slow = [localize(p).to_json() for p in problems]
    for a, b in zip(fast, slow, strict=True):
        a.pop("solve_ms"), b.pop("solve_ms")
        assert a == b


def _summary_reference(m, bb, weights, thetas, piece, single):
    """solve_region's summary in numpy, as it was written before it was compiled."""
    area = np.maximum(m[:, 0], 0.0)
    w, th = np.asarray(weights), np.asarray(thetas)
    mass = w * area
    total = float(mass.sum())
    if total <= (MIN_VOLUME if not single else MIN_TAG_AREA):
        return None
    piece = np.asarray(piece)
    best = int(np.argmax(np.bincount(piece, weights=mass)))
    own = piece == best
    area, mass = area * own, mass * own
    volume = float(mass.sum())
    live = area > 0
    first = m[:, 1:3] * live[:, None]
    centre = (w[:, None] * first).sum(axis=0) / volume
    sxx, syy, sxy = ((w[:, None] * m[:, 3:6] * live[:, None]).sum(axis=0) / volume).tolist()
    cov = np.zeros((3, 3))
    cov[:2, :2] = np.array([[sxx, sxy], [sxy, syy]]) - np.outer(centre, centre)
    extent = [(bb[live, 0].min(), bb[live, 1].max()), (bb[live, 2].min(), bb[live, 3].max()), None]
    yaw = None
    if not single:
        yaw = math.atan2((mass * np.sin(th)).sum(), (mass * np.cos(th)).sum())
        dth = (th - yaw + math.pi) % (2 * math.pi) - math.pi
        cxy = first / np.where(live, area, 1.0)[:, None]
        cov[2, 2] = (mass * dth**2).sum() / volume
        cov[:2, 2] = cov[2, :2] = (mass[:, None] * dth[:, None] * (cxy - centre)).sum(axis=0) / volume
        half = w[live].max() / 2
        extent[2] = (yaw + dth[live].min() - half, yaw + dth[live].max() + half)
    return centre, yaw, cov, extent, volume, total


def test_region_summary_agrees_with_numpy():
    from rfcompass.localization._kernels import slice_moments

    settings = LocalizeSettings()
    checked = pieces = 0
    for p in _measured(40, seed=5, noise=0.05):
        est = localize(p)
        window = p.window(settings.max_moves, settings.max_travel)
        layout = Layout.from_problem(window)
        box_n, box_h = bounds_halfplanes(window, settings)
        Q = tag_polygons(layout.rows(est.epsilon), layout.pP, box_n, box_h)
        if Q is None:
            continue
        support = orientation_support(Q, layout.pP)
        single = len(Q) == 1
        # wide supports (several ranges, the circle) as well as the engine's
        for sup in ([] if support in ([], None) else [support]) + [None, [(-3.0, -2.0), (0.5, 1.5), (2.0, 2.5)]]:
            thetas, weights, piece = _nodes(sup, 12)
            C = list(zip(box_n[:, 0].tolist(), box_n[:, 1].tolist(), box_h.tolist(), strict=True))
            m, bb = slice_moments(Q[0], [pg.edges(q) for q in Q[1:]], layout.pP.tolist(), C, thetas)
            ref = _summary_reference(m, bb, weights, thetas, piece, single)
            got = region_summary(m, bb, np.asarray(weights), np.asarray(thetas), np.asarray(piece, dtype=np.int64),
                                 single, MIN_TAG_AREA if single else MIN_VOLUME)
            assert (got is None) == (ref is None)
            if ref is None:
                continue
            pieces += len(set(piece)) > 1
            (c, yaw, cov, extent, volume, total), (c_r, yaw_r, cov_r, extent_r, volume_r, total_r) = got, ref
            assert (yaw is None) == (yaw_r is None) and (extent[2] is None) == (extent_r[2] is None)
            close = dict(rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(c, c_r, **close)
            np.testing.assert_allclose(cov, cov_r, rtol=1e-9, atol=1e-15)  # a difference of sums: cancellation
            np.testing.assert_allclose([v for e in extent if e for v in e], [v for e in extent_r if e for v in e],
                                       **close)
            np.testing.assert_allclose([volume, total, yaw or 0.0], [volume_r, total_r, yaw_r or 0.0], **close)
            checked += 1
    assert checked >= 40 and pieces >= 10
