"""Task-long fusion: every scan carried by the odometry, drift discounting old ones, viewpoints, outliers."""

import dataclasses
import math

import numpy as np
import pytest

from rfcompass.core.errors import InfeasibleError, InputError
from rfcompass.core.frames import Rigid2, concat
from rfcompass.localization.fusion import (
    FusionSettings,
    Sighting,
    carried,
    fit_pose,
    fuse,
    trilaterate,
    viewpoints,
)
from rfcompass.odometry.model import Odometry

Z3 = np.zeros((3, 3))

LAYOUT = {"P1": (-0.19, 0.0), "P2": (0.19, 0.0)}
HAND = Rigid2(0.55, 0.0, 0.0)


def sighting(i, base2odom, part2odom, rng, sigma=0.02, cov=Z3, travel=0.0, hand=HAND, bias=None):
    """Fixes of the part's tags from ``base2odom``, each off by ``sigma`` (plus an optional common ``bias``)."""
    part2base = concat(part2odom, base2odom.inverse())
    fixes = {}
    for t, q in LAYOUT.items():
        p = part2base.apply(np.array(q)) + rng.normal(0.0, sigma, 2) + (0 if bias is None else bias)
        fixes[t] = (p, sigma**2 * np.eye(2))
    return Sighting(f"s{i}", i, base2odom, cov, travel, hand, fixes)


def path(n, step=0.4):
    """A robot driving towards the part in ``n`` scans, turning a little each time: odometry poses,
    covariances (the odometry's own model) and travel at each scan."""
    odo = Odometry()
    poses, covs, travel = [], [], []
    for i in range(n):
        poses.append(odo.pose)
        covs.append(odo.cov.copy())
        travel.append(odo.travel)
        odo.add(i + 1, (step, 0.05 * (-1) ** i, 0.1 * (-1) ** i))
    return poses, covs, travel


def test_fit_pose_recovers_an_exact_layout_and_one_tag_has_no_orientation():
    true = Rigid2(0.4, -0.1, 0.7)
    tags = {t: (true.apply(np.array(q)), 1e-4 * np.eye(2)) for t, q in LAYOUT.items()}
    z, cov = fit_pose(tags, LAYOUT)
    assert z == pytest.approx([0.4, -0.1, 0.7], abs=1e-9)
    # two tags 38 cm apart at 1 cm each: the orientation to about 1/0.19/sqrt(2) cm... in radians
    assert math.sqrt(cov[2, 2]) == pytest.approx(0.01 / 0.19 / math.sqrt(2), rel=1e-6)
    z1, cov1 = fit_pose({"P": (np.array([1.0, 2.0]), 1e-4 * np.eye(2))}, {"P": (0.0, 0.0)})
    assert z1[:2] == pytest.approx([1.0, 2.0]) and cov1[2, 2] == 0.0
    with pytest.raises(InfeasibleError):
        fit_pose({}, LAYOUT)


def test_one_tag_off_the_centre_leaves_the_centre_anywhere_on_its_lever_circle():
    """One tag 19 cm from the part's centre and no orientation: the true centre may lie anywhere on
    the circle of that radius round the tag, so the estimate is the tag's point and its σ covers the
    circle; the unturned offset put it up to 38 cm off with the tag's own σ."""
    z, cov = fit_pose({"P2": (np.array([0.7, -0.2]), 1e-4 * np.eye(2))}, LAYOUT)
    assert z[:2] == pytest.approx([0.7, -0.2]) and cov[2, 2] == 0.0
    assert cov[:2, :2] == pytest.approx((1e-4 + 0.19**2 / 2) * np.eye(2))
    for yaw in np.linspace(-math.pi, math.pi, 13):
        centre = np.array([0.7, -0.2]) - Rigid2(0.0, 0.0, float(yaw)).apply(np.array(LAYOUT["P2"]))
        d = centre - z[:2]
        assert float(d @ np.linalg.solve(cov[:2, :2], d)) < 2.0**2  # inside the 2σ ellipse


def test_a_share_common_to_every_tag_moves_the_position_not_the_orientation():
    # two tags at 1 cm each; half their variance common to both (one pass's calibration, the metal):
    # the common half does not average out over the tags, and it tells nothing of the orientation
    true = Rigid2(0.4, -0.1, 0.7)
    tags = {t: (true.apply(np.array(q)), 1e-4 * np.eye(2)) for t, q in LAYOUT.items()}
    _, free = fit_pose(tags, LAYOUT)
    z, cov = fit_pose(tags, LAYOUT, tag_share=0.5)
    assert z == pytest.approx([0.4, -0.1, 0.7], abs=1e-9)
    assert cov[:2, :2] == pytest.approx(1e-4 * (0.5 / 2 + 0.5) * np.eye(2), abs=1e-12)
    assert cov[0, 0] > free[0, 0]  # 0.75 against 0.5 of one tag's variance
    assert cov[2, 2] == pytest.approx(0.5 * free[2, 2], rel=1e-6)
    with pytest.raises(InputError, match="tag_share"):
        FusionSettings(tag_share=1.0)


def test_all_scans_of_a_moving_robot_beat_the_last_three_on_the_same_evidence():
    rng = np.random.default_rng(5)
    part2odom = Rigid2(3.0, 0.3, 0.4)
    errs_all, errs_last3 = [], []
    for _ in range(60):
        poses, covs, travel = path(8)
        sights = [sighting(i, p, part2odom, rng, cov=c, travel=d) for i, (p, c, d) in
                  enumerate(zip(poses, covs, travel, strict=True))]
        now, cn, dn = poses[-1], covs[-1], travel[-1]
        true = concat(part2odom, now.inverse())  # the odometry is exact here (its covariance still counts)
        for sub, errs in ((sights, errs_all), (sights[-3:], errs_last3)):
            f = fuse(sub, LAYOUT, now, cn, dn)
            errs.append(math.hypot(f.x - true.x, f.y - true.y))
    assert np.mean(errs_all) < 0.75 * np.mean(errs_last3)
    # with independent fixes of 2 cm per tag, 8 viewpoints: the centre to about 2/sqrt(16) cm
    assert np.median(errs_all) < 0.012


def test_drift_discounts_old_evidence():
    s = FusionSettings()
    rng = np.random.default_rng(1)
    part2odom = Rigid2(2.0, 0.0, 0.0)
    odo = Odometry()
    old = sighting(0, odo.pose, part2odom, rng, cov=odo.cov.copy())
    near = carried(old, odo.pose, odo.cov, s)
    for i in range(12):  # 6 m driven and turned back and forth since
        odo.add(i + 1, (0.5, 0.0, 0.4 * (-1) ** i))
    far = carried(old, odo.pose, odo.cov, s)
    for t in LAYOUT:
        assert np.trace(far[t][1]) > 10 * np.trace(near[t][1])
    # an old sighting whose odometry has drifted (the robot is not where odometry says) is outweighed
    # by a recent one: the estimate stays near the recent one's truth
    now_odo = odo.pose
    now_true = concat(Rigid2(-0.08, 0.06, 0.05), now_odo)  # several cm and 3° of drift over 6 m
    recent = sighting(1, now_odo, concat(concat(part2odom, now_true.inverse()), now_odo), rng, sigma=0.01,
                      cov=odo.cov.copy(), travel=odo.travel)
    old_drifted = sighting(0, Rigid2(0.0, 0.0, 0.0), part2odom, rng, sigma=0.01)
    f = fuse([old_drifted, recent], LAYOUT, now_odo, odo.cov, odo.travel, s)
    true = concat(part2odom, now_true.inverse())
    ignore_drift = fuse([old_drifted, recent], LAYOUT, now_odo, odo.cov, odo.travel, FusionSettings(drift_scale=0.0))
    err = math.hypot(f.x - true.x, f.y - true.y)
    assert err < 0.02 and err < math.hypot(ignore_drift.x - true.x, ignore_drift.y - true.y)
    assert f.span_m == pytest.approx(odo.travel)


def test_repeating_a_scan_from_one_viewpoint_shrinks_only_its_noise():
    s = FusionSettings(bias_share=0.7)
    rng = np.random.default_rng(2)
    part2odom = Rigid2(0.6, 0.0, 0.0)
    base = Rigid2(0.0, 0.0, 0.0)
    one = fuse([sighting(0, base, part2odom, rng)], LAYOUT, base, Z3, 0.0, s)
    many = [sighting(i, base, part2odom, rng) for i in range(10)]
    assert viewpoints(many, s) == [0] * 10
    ten = fuse(many, LAYOUT, base, Z3, 0.0, s)
    ratio = ten.cov[0, 0] / one.cov[0, 0]
    assert ratio == pytest.approx(0.7 + 0.3 / 10, rel=1e-6)
    assert ten.viewpoints == 1 and ten.sightings == 10
    # the hand moved: another viewpoint
    moved = [*many, sighting(10, base, part2odom, rng, hand=Rigid2(0.5, 0.1, 0.0))]
    assert viewpoints(moved, s)[-1] == 1


def test_a_wild_fix_is_left_out():
    rng = np.random.default_rng(3)
    part2odom = Rigid2(0.7, 0.1, 0.2)
    poses, covs, travel = path(5, step=0.05)
    sights = [sighting(i, p, part2odom, rng, cov=c, travel=d) for i, (p, c, d) in
              enumerate(zip(poses, covs, travel, strict=True))]
    bad = sights[2]
    bad_fixes = dict(bad.fixes)
    bad_fixes["P1"] = (bad_fixes["P1"][0] + np.array([0.5, -0.4]), bad_fixes["P1"][1])
    sights[2] = Sighting(bad.sweep_id, bad.stamp_ns, bad.base2odom, bad.odom_cov, bad.travel, bad.hand2base, bad_fixes)
    f = fuse(sights, LAYOUT, poses[-1], covs[-1], travel[-1])
    true = concat(part2odom, poses[-1].inverse())
    assert f.dropped == 1 and math.hypot(f.x - true.x, f.y - true.y) < 0.04


def test_bad_sightings_are_refused():
    with pytest.raises(InputError, match="finite"):
        Sighting("s", 0, Rigid2.identity(), Z3, 0, HAND, {"P1": (np.array([np.nan, 0.0]), np.eye(2))})
    with pytest.raises(InputError, match="positive"):
        Sighting("s", 0, Rigid2.identity(), Z3, 0, HAND, {"P1": (np.zeros(2), np.zeros((2, 2)))})
    with pytest.raises(InputError, match="bias_share"):
        FusionSettings(bias_share=2.0)
    with pytest.raises(InfeasibleError):
        fuse([], LAYOUT, Rigid2.identity(), Z3, 0)


def test_trilaterate_places_a_tag_from_its_distances():
    robot = np.array([[0.29, 0.19], [0.29, -0.19], [-0.29, 0.19], [-0.29, -0.19], [0.55, 0.04]])
    p = np.array([0.7, 0.12])
    d = np.linalg.norm(robot - p, axis=1)
    q, rms = trilaterate(d, robot)
    assert q == pytest.approx(p, abs=1e-9) and rms < 1e-9
    q, rms = trilaterate(d + np.array([0.01, -0.01, 0.0, 0.01, 0.0]), robot)
    assert np.linalg.norm(q - p) < 0.03 and 0 < rms < 0.02
    with pytest.raises(InputError, match="at least 3"):
        trilaterate(d[:2], robot[:2])
    with pytest.raises(InputError, match="one line"):
        trilaterate(np.array([1.0, 1.1, 1.2]), np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0]]))


def test_what_every_viewpoint_shares_does_not_average_out():
    # the same tag seen from four viewpoints (base moved between them), 2 cm each: independent
    # viewpoints would leave C / 4; with half of it common to all, C (0.5 + 0.5 / 4)
    from rfcompass.localization.fusion import fuse_tags

    # — fine scans (the part in reach: task_share) and scans to drive by (drive_share) alike
    c = 4e-4 * np.eye(2)
    now = Rigid2(1.5, 0.0, 0.0)
    for near, name in ((True, "task_share"), (False, "drive_share")):
        sightings = [Sighting(f"s{i}", i, Rigid2(0.5 * i, 0.0, 0.0), np.zeros((3, 3)), 0.5 * i,
                              Rigid2(0.5, 0.0, 0.0), {"P": (np.array([2.0 - 0.5 * i, 0.0]), c)}, near=near)
                     for i in range(4)]
        for share, want in ((0.0, 0.25), (0.5, 0.625), (1.0, 1.0)):
            other = "drive_share" if near else "task_share"
            s = FusionSettings(**{name: share, other: 0.3})
            tags, *_ = fuse_tags(sightings, now, np.zeros((3, 3)), s)
            assert tags["P"][0] == pytest.approx([0.5, 0.0], abs=1e-9)
            assert tags["P"][1] == pytest.approx(want * c, rel=1e-6), (name, share)


def test_a_poorer_viewpoint_never_raises_the_uncertainty():
    # one 1 cm viewpoint, then 0, 1, 3, 10 more at 20 cm: each added viewpoint may only lower it
    from rfcompass.localization.fusion import fuse_tags

    def sighting(i, sd):
        return Sighting(f"s{i}", i, Rigid2(0.5 * i, 0.0, 0.0), np.zeros((3, 3)), 0.5 * i, Rigid2(0.5, 0.0, 0.0),
                        {"P": (np.array([2.0 - 0.5 * i, 0.0]), sd * sd * np.eye(2))})

    prev = math.inf
    for extra in (0, 1, 3, 10):
        sg = [sighting(0, 0.01)] + [sighting(i + 1, 0.20) for i in range(extra)]
        tags, *_ = fuse_tags(sg, Rigid2(0.0, 0.0, 0.0), np.zeros((3, 3)), FusionSettings())
        sd = math.sqrt(tags["P"][1][0, 0])
        assert sd <= prev + 1e-12 and sd <= 0.01 + 1e-12, (extra, sd)
        prev = sd


def test_once_the_part_is_in_reach_the_scans_to_drive_by_are_left_out():
    """A coarse sighting 60 cm off that claims 2 cm (as the scans to drive by do) pulls the fused
    estimate while it is counted — beside the first fine sighting the gate cannot tell which of
    the two is wrong —; once a sighting was made with the part in reach (``near``) only those
    count (``near_only``, the default) while the newest is one of them; before any, the coarse
    one is what there is."""

    rng = np.random.default_rng(5)
    part2odom = Rigid2(0.7, 0.1, 0.2)
    poses, covs, travel = path(4, step=0.05)
    sights = [sighting(i, p, part2odom, rng, sigma=0.01, cov=c, travel=d) for i, (p, c, d) in
              enumerate(zip(poses, covs, travel, strict=True))]
    far = sighting(0, poses[0], Rigid2(1.3, 0.1, 0.2), rng, sigma=0.02, cov=covs[0], travel=travel[0])
    near = [dataclasses.replace(sg, near=True) for sg in sights[1:]]
    true = concat(part2odom, poses[-1].inverse())

    def err(sg, **kw):
        f = fuse(sg, LAYOUT, poses[-1], covs[-1], travel[-1], FusionSettings(**kw))
        return math.hypot(f.x - true.x, f.y - true.y), f.sightings

    kept, n_kept = err([far, near[0]], near_only=False)
    left, n_left = err([far, near[0]])
    assert n_left == 1 and n_kept == 2 and left < 0.02 and kept > 0.05
    assert err([far, *near])[1] == 3
    alone, n = err([far])  # nothing near yet: the coarse sighting is the estimate
    assert n == 1 and alone > 0.5
    # driving again (the newest scan not near): every sighting counts, the near ones with the rest
    again = dataclasses.replace(sighting(4, poses[-1], part2odom, rng, sigma=0.01, cov=covs[-1], travel=travel[-1]))
    assert err([far, *near, again])[1] >= 4


def test_tags_that_disagree_with_the_layout_widen_the_uncertainty():
    # two tags fixed at 1 cm each, but 10 cm further apart than the part's layout: at least one of
    # them is centimetres off, and the pose's covariance says so; fixes that agree leave it alone
    true = Rigid2(0.4, -0.1, 0.7)
    good = {t: (true.apply(np.array(q)), 1e-4 * np.eye(2)) for t, q in LAYOUT.items()}
    stretched = {t: (true.apply(np.array(q) * (0.48 / 0.38)), 1e-4 * np.eye(2)) for t, q in LAYOUT.items()}
    _, off = fit_pose(good, LAYOUT, tag_share=0.5, fit_scale="off")
    _, agree = fit_pose(good, LAYOUT, tag_share=0.5, fit_scale="all")
    assert agree == pytest.approx(off, abs=1e-15)  # never shrunk below what the fixes claim
    z, fit = fit_pose(stretched, LAYOUT, tag_share=0.5, fit_scale="fit")
    _, full = fit_pose(stretched, LAYOUT, tag_share=0.5, fit_scale="all")
    assert z[:2] == pytest.approx([0.4, -0.1], abs=1e-9)  # the centre stays where both agree
    # residuals of 5 cm per tag along the layout, at 1 cm (half of it free): chi-square 2 * 25 / 0.5 = 100, 1 dof
    assert full[0, 0] == pytest.approx(100 * off[0, 0], rel=1e-6)
    assert off[0, 0] < fit[0, 0] < full[0, 0]
    assert math.sqrt(full[0, 0]) > 0.05 / 2  # the 5 cm disagreement lies within 2 σ
    with pytest.raises(InputError, match="fit_scale"):
        FusionSettings(fit_scale="yes")


def test_near_scales_only_the_estimates_made_with_the_part_in_reach():
    # the same stretched fixes: fit_scale "near" widens the covariance of a fusion of near
    # sightings as "all" does, and leaves one with a scan to drive by as "off" does
    true = Rigid2(0.4, -0.1, 0.7)
    fixes = {t: (true.apply(np.array(q) * (0.48 / 0.38)), 1e-4 * np.eye(2)) for t, q in LAYOUT.items()}
    base = Sighting("s0", 0, Rigid2.identity(), 1e-6 * np.eye(3), 0.0, HAND, fixes)

    def cov(near, fit_scale, near_only=False):
        sg = [dataclasses.replace(base, near=near), dataclasses.replace(base, sweep_id="s1", near=True)]
        s = FusionSettings(fit_scale=fit_scale, near_only=near_only)
        return fuse(sg, LAYOUT, Rigid2.identity(), 1e-6 * np.eye(3), 0.0, s).cov

    assert cov(True, "near") == pytest.approx(cov(True, "all"), rel=1e-12)
    assert cov(False, "near") == pytest.approx(cov(False, "off"), rel=1e-12)
    assert cov(True, "near")[0, 0] > 10 * cov(True, "off")[0, 0]
    # near_only leaves the scan to drive by out: what is fused is near, and scaled
    assert cov(False, "near", near_only=True) == pytest.approx(cov(True, "all", near_only=True), rel=1e-12)
