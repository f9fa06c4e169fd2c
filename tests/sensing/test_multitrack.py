"""``multitrack``: pass calibration on the robot's base tags, 2-D location over passes, proximity.

The signals come from the simulated world (``rfcompass.world``), not from the method's own
model: one scan of the demo's chain in ``small_lab`` (walls, furniture, noise, quantisation, the
reader robot's odometry errors; tests/conftest.py), four passes 2 m long 1.2 m round the robot,
the part 0.65 m off. Antenna positions are in the reader robot's odometry frame, unrelated to
the robot frame, so only the calibration can place a pass; truth is the world's. The method's
geometric claims are tested on the ideal world (``scan``: every realism effect off); the same
claims on the world's realistic defaults (``real``: π ambiguity, hopping, tag pattern and phase,
collisions, placement error, the robot's metal body) with the bounds it meets there (tests named
``test_realistic_*``). Bounds are set from what the method achieves in each scene, with margin;
the measured values are beside them.
"""

import argparse
import io
import json
import math

import numpy as np
import pytest

from rfcompass.catalog.model import default_catalog
from rfcompass.core.errors import InputError
from rfcompass.proximity import batch, proximity_matrix
from rfcompass.proximity.methods.multitrack import MultiTrack, TrackPose, default_references, robot_references
from rfcompass.tag_sensing import Sweep
from rfcompass.world import Realism

ROBOT = default_catalog().robot("youbot")
REFS = robot_references(ROBOT)  # the 7 base tags, robot frame, as the catalog has them
HAND = [t.epc for t in ROBOT.tags if t.body == "hand"]


class Scan:
    """The shared scan seen from the robot frame: sweeps, true tag positions, true track poses."""

    def __init__(self, sweeps, world, tracks):
        self.sweeps = sweeps
        b2w = world.robot.base2world
        w2b = b2w.inverse()
        self.truth = {t.epc: w2b.apply(t.xyz[:2]) for t in world.tags()}
        self.part = [t.epc for t in world.tags() if t.body == "table_leg_3"]
        self.heading = [math.remainder(t.heading - b2w.yaw, 2 * math.pi) for t in tracks]  # of travel, robot frame
        self.mid = [w2b.apply(np.asarray(t.start) + 0.5 * t.length * np.array([math.cos(t.heading),
                                                                                math.sin(t.heading)]))
                    for t in tracks]

    def distances(self, epc, others):
        """True distances (metres) from tag ``epc`` to the tags ``others``."""
        return np.linalg.norm(self.truth[epc][None] - np.array([self.truth[e] for e in others]), axis=1)

    def along(self, i, epc, others):
        """True separation of ``epc`` from each of ``others`` along pass ``i``'s direction of travel."""
        u = np.array([math.cos(self.heading[i]), math.sin(self.heading[i])])
        return np.array([(self.truth[epc] - self.truth[e]) @ u for e in others])


@pytest.fixture(scope="module")
def scan(scan_factory):
    """The demo's scan on the ideal world (every realism effect off): the method's closed-form claims."""
    return Scan(*scan_factory(realism=Realism.ideal()))


@pytest.fixture(scope="module")
def located(scan):
    """``(method, positions, poses)``: a ``MultiTrack()`` after it located the part's tags over the four
    passes of ``scan`` with the base tags as references (read-only: several tests read it)."""
    mt = MultiTrack()
    pos, poses = mt.locate(scan.sweeps, scan.part, REFS)
    return mt, pos, poses


@pytest.fixture(scope="module")
def real(demo_scan):
    """The same scan on the world's realistic defaults (tests/conftest.py ``demo_scan``)."""
    return Scan(*demo_scan)


@pytest.fixture(scope="module")
def real_located(real, demo_scan):
    """``(method, positions, poses)`` as :func:`located`, on ``real`` with the base tags and the hand tags at
    the arm's pose as references, as the proximity service runs it (read-only)."""
    mt = MultiTrack()
    pos, poses = mt.locate(real.sweeps, real.part, robot_references(ROBOT, demo_scan[1].robot.hand2base))
    return mt, pos, poses


def angle_diff(a, b):
    return abs(math.remainder(a - b, 2 * math.pi))


def _keep(sweep: Sweep, epcs) -> Sweep:
    rows = [i for i, e in enumerate(sweep.epcs) if e in epcs]
    return Sweep(tuple(sweep.epcs[i] for i in rows), sweep.antenna_xyz, sweep.iq[rows], sweep.frequency_hz,
                 sweep_id=sweep.sweep_id)


def test_calibration_recovers_the_track_pose_of_every_pass(scan):
    mt = MultiTrack()
    heading, origin, poses = [], [], []
    for i, sw in enumerate(scan.sweeps):
        pose = mt.calibrate(sw, REFS)
        poses.append(pose)
        # references that focus poorly at the pose found are left out of its refinement (reference_floor)
        assert pose.n_references >= 5 and pose.score > 0.6, pose
        heading.append(math.degrees(angle_diff(pose.heading, scan.heading[i])))
        origin.append(float(np.linalg.norm(np.subtract(pose.origin, scan.mid[i]))))
    # measured: 1.2°, 3.4°, 7.5°, 0.2° and 10, 10, 17, 7 cm (the reader's odometry errs by 1 % of
    # distance)
    assert np.median(heading) < 4.0 and max(heading) < 12.0, heading
    assert np.median(origin) < 0.15 and max(origin) < 0.3, origin
    # the mirror hypothesis (robot on the antenna's right) does not fit the plan's passes
    good = poses[0]
    wrong = MultiTrack(side="right").calibrate(scan.sweeps[0], REFS)
    assert wrong.score < good.score  # measured 0.69 against 0.82
    assert angle_diff(wrong.heading, good.heading) > math.radians(5) or \
        np.linalg.norm(np.subtract(wrong.origin, good.origin)) > 0.5  # measured 14° and 2.9 m


def test_the_four_passes_of_a_scan_locate_the_part_and_give_euclidean_distances(scan, located):
    _, pos, poses = located
    assert len(poses) == 4
    for e in scan.part:  # measured 1.4 and 2.6 cm
        assert np.linalg.norm(pos[e] - scan.truth[e]) < 0.05, (e, pos[e], scan.truth[e])
    robot = list(REFS)
    pm = proximity_matrix(scan.sweeps, scan.part, robot, "multitrack", references=REFS)
    assert pm.method == "multitrack" and pm.n_sweeps == 4
    true = np.array([scan.distances(e, robot) for e in scan.part])
    err = np.abs(pm.distance - true)
    assert np.median(err) < 0.03 and err.max() < 0.06, err  # measured 1.0 cm median, 2.1 cm max


@pytest.mark.slow
def test_two_perpendicular_passes_locate_the_part(scan):
    # each pair of neighbouring passes; a pass calibrated 7.5° off spoils the pairs it is in
    worst = []
    for pair in ((0, 1), (1, 2), (2, 3), (3, 0)):
        pos, _ = MultiTrack().locate([scan.sweeps[i] for i in pair], scan.part, REFS)
        worst.append(max(float(np.linalg.norm(pos[e] - scan.truth[e])) for e in scan.part))
    # measured 5.5, 22, 29, 2.2 cm
    assert min(worst) < 0.04 and np.median(worst) < 0.25, worst


def test_hand_tags_without_the_arm_state_are_located_like_part_tags(scan):
    # the hand tags are not references here: they are located like the part's, over the four passes
    p = scan.part[0]
    d = MultiTrack(references=REFS).joint(scan.sweeps, [p], HAND + list(REFS))[0]
    err = np.abs(d - scan.distances(p, HAND + list(REFS)))
    # measured: H1 9.5 cm, H2 0.6 cm, the base tags 0.1-1.4 cm
    assert np.median(err) < 0.03 and err.max() < 0.2, err


def test_one_pass_gives_the_along_track_separation_with_the_range_floor(scan):
    robot = list(REFS)
    p = scan.part[0]
    mt = MultiTrack(range_floor=0.1)
    medians = []
    for i, sw in enumerate(scan.sweeps):
        d = proximity_matrix(sw, [p], robot, mt).distance[0]
        rule = np.hypot(scan.along(i, p, robot), 0.1)
        euclid = scan.distances(p, robot)
        # the range component is not in it: the one-pass rule fits better than the true distances
        # (measured rms 2.2 / 6.9 / 24 / 7.9 cm against 29 / 19 / 38 / 9.6 cm)
        assert np.sqrt(np.mean((d - rule) ** 2)) < np.sqrt(np.mean((d - euclid) ** 2)), i
        medians.append(float(np.median(np.abs(d - rule))))
    assert np.median(medians) < 0.12, medians  # measured 2.0, 6.9, 25, 8.0 cm


def test_parallel_passes_keep_the_along_track_rule(scan):
    robot = list(REFS)
    p = scan.part[0]
    # the robot's opposite sides: antiparallel track lines, no range information between them
    for pair in ((0, 2), (1, 3)):
        d = MultiTrack().joint([scan.sweeps[i] for i in pair], [p], robot)[0]
        rule = np.hypot(scan.along(pair[0], p, robot), 0.1)
        assert np.abs(d - rule).max() < 0.06, (pair, d - rule)  # measured 2.5 and 2.7 cm


def test_fewer_than_three_references_is_an_input_error_that_says_what_to_do(scan):
    few = dict(list(REFS.items())[:2])
    sw = _keep(scan.sweeps[0], {*few, scan.part[0]})
    with pytest.raises(InputError, match=r"2 reference tag\(s\).*at least 3") as exc:
        MultiTrack().calibrate(sw, few)
    assert "references" in str(exc.value)
    with pytest.raises(InputError, match="at least 3"):
        proximity_matrix(sw, [scan.part[0]], list(few), "multitrack")


def test_default_references_are_the_catalog_base_tags():
    refs = default_references()
    assert set(REFS) <= set(refs)
    for e, xy in REFS.items():
        assert refs[e] == pytest.approx(xy)


def test_bad_options_are_rejected():
    with pytest.raises(ValueError, match="side"):
        MultiTrack(side="up")
    with pytest.raises(ValueError, match="positive"):
        MultiTrack(step=0.0)


def test_batch_command_runs_the_method_with_the_catalog_references(scan):
    # the batch command has no method options: multitrack uses the catalog's base tags, one sweep per line
    sw = scan.sweeps[0]
    p = scan.part[0]
    d = sw.to_dict()
    d.update(id="mt", object_tags=[p], robot_tags=list(REFS))
    parser = argparse.ArgumentParser()
    batch.configure(parser)
    out = io.StringIO()
    assert batch.run(parser.parse_args(["--method", "multitrack"]), stdin=io.StringIO(json.dumps(d) + "\n"),
                     stdout=out) == 0
    res = json.loads(out.getvalue())
    assert res["method"] == "multitrack", res
    dist = {q["robot_tag"]: q["distance"] for q in res["proximity"]}
    # what the method gives in process on the same sweep with the catalog's references
    want = proximity_matrix(Sweep.from_dict(sw.to_dict()), [p], list(REFS), "multitrack",
                            references=default_references()).distance[0]
    assert [dist[e] for e in REFS] == pytest.approx(want.tolist(), abs=1e-9)
    # one pass: the separation along its track, with the 10 cm range floor (measured 2.0 cm median)
    assert np.median(np.abs(want - np.hypot(scan.along(0, p, list(REFS)), 0.1))) < 0.06


def test_realistic_calibration_places_every_pass(real):
    # the realistic world: the body's metal near the base tags and the dipoles' nulls garble some
    # references; measured 2.8°, 15°, 1.3°, 10° and 10, 45, 4, 22 cm (the ideal world: < 4° median)
    heading, origin = [], []
    for i, sw in enumerate(real.sweeps):
        pose = MultiTrack().calibrate(sw, REFS)
        heading.append(math.degrees(angle_diff(pose.heading, real.heading[i])))
        origin.append(float(np.linalg.norm(np.subtract(pose.origin, real.mid[i]))))
    assert np.median(heading) < 10.0 and max(heading) < 25.0, heading
    assert np.median(origin) < 0.25 and max(origin) < 0.7, origin


def test_realistic_scan_locates_the_part_with_the_hand_tags_as_references(real, demo_scan, real_located):
    # as the proximity service runs it: base tags and the hand tags at the arm's reported pose
    refs = robot_references(ROBOT, demo_scan[1].robot.hand2base)
    _, pos, _ = real_located
    err = [float(np.linalg.norm(pos[e] - real.truth[e])) for e in real.part]
    assert np.median(err) < 0.12 and max(err) < 0.25, err  # measured 3.8 and 15.8 cm
    robot = list(refs)
    pm = proximity_matrix(real.sweeps, real.part, robot, "multitrack", references=refs)
    derr = np.abs(pm.distance - np.array([real.distances(e, robot) for e in real.part]))
    assert np.median(derr) < 0.06 and derr.max() < 0.25, derr  # measured 3.4 cm median, 12.9 cm max


def test_a_tag_missing_from_a_pass_is_located_over_the_others(scan, located):
    p = scan.part[0]
    _, full, _ = located  # every pass read it
    sweeps = [_keep(sw, set(REFS)) if i == 1 else sw for i, sw in enumerate(scan.sweeps)]  # pass 1 did not read it
    pos, poses = MultiTrack().locate(sweeps, [p], REFS)
    assert len(poses) == 4 and all(pz is not None for pz in poses)
    assert np.linalg.norm(pos[p] - scan.truth[p]) < 0.05, pos[p]  # three crossing passes: measured < 2 cm
    assert np.linalg.norm(pos[p] - full[p]) < 0.05
    # proximity_matrix takes it (multitrack.partial_sweeps): every tag needs one sweep only
    pm = proximity_matrix(sweeps, [p], list(REFS), "multitrack", references=REFS)
    assert pm.distance.shape == (1, len(REFS))


def test_a_tag_read_by_one_pass_of_a_crossing_scan_is_placed_with_its_range_unknown(scan):
    """Placed for a direction: its covariance across the pass (the range) is ``one_sided`` x the
    lever arm, along it as a crossed fix's; with ``one_sided`` None it is left out, saying why."""
    p, q = scan.part
    sweeps = [sw if i == 0 else _keep(sw, {*REFS, q}) for i, sw in enumerate(scan.sweeps)]  # p in pass 0 only
    # from one pass alone, which side of its line the tag is on is not measured either: left out
    mt = MultiTrack()
    pos, _ = mt.locate(sweeps, [p, q], REFS)
    assert p not in pos and q in pos and "do not cross" in mt.left_out[p] and "ghost" not in mt.left_out[p]
    # the part lies 25 cm from the robot's tags: from one side that near, a fix is taken for a ghost
    mt = MultiTrack(one_sided_passes=1)
    pos, _ = mt.locate(sweeps, [p, q], REFS)
    assert p not in pos and "ghost" in mt.left_out[p]
    mt = MultiTrack(ghost_lever=0.2, one_sided_passes=1)
    pos, poses = mt.locate(sweeps, [p, q], REFS)
    assert p in pos and q in pos and "range is not measured" in mt.from_one_side[p] and p not in mt.left_out
    w, v = np.linalg.eigh(mt.spread[p])
    lever = min(np.hypot(*(pos[p] - np.asarray(r))) for r in REFS.values())
    across = max(mt.one_sided * lever, mt.one_sided_floor)
    assert math.isclose(w[1], across ** 2 + mt.spread_two_passes ** 2, rel_tol=1e-6)
    along = mt.one_sided_along * mt.spread_range * lever
    assert math.isclose(w[0], along ** 2 + mt.spread_two_passes ** 2, rel_tol=1e-6)
    # the long axis is across the pass's track line
    track = np.array([math.cos(poses[0].heading), math.sin(poses[0].heading)])
    assert abs(track @ v[:, 1]) < 0.1
    pm = proximity_matrix(sweeps, [p, q], list(REFS), "multitrack", references=REFS, ghost_lever=0.2,
                          one_sided_passes=1)
    assert pm.object_tags == (p, q) and np.allclose(pm.covariance[0], mt.spread[p])
    mt = MultiTrack(one_sided=None)
    pos, _ = mt.locate(sweeps, [p, q], REFS)
    assert p not in pos and q in pos  # its range is not measured: no position rather than a wrong one
    assert "range is not measured" in mt.left_out[p]
    pm = proximity_matrix(sweeps, [p, q], list(REFS), "multitrack", references=REFS, one_sided=None)
    assert pm.object_tags == (q,) and "range is not measured" in pm.left_out[p]
    with pytest.raises(ValueError, match="one_sided"):
        MultiTrack(one_sided=-1.0)
    with pytest.raises(ValueError, match="one_sided_passes"):
        MultiTrack(one_sided_passes=0)
    with pytest.raises(InputError, match="in no calibrated sweep"):
        mt.locate([_keep(sw, set(REFS)) for sw in scan.sweeps], [p], REFS)


def test_each_located_tag_carries_a_covariance_that_grows_with_the_worlds_harm(scan, real, located, real_located):
    # the jackknife over passes follows the error's scale from the ideal world to the realistic one
    ideal_mt, real_mt = located[0], real_located[0]
    for mt, parts in ((ideal_mt, scan.part), (real_mt, real.part)):
        assert set(mt.spread) == set(parts)
        for c in mt.spread.values():
            assert c.shape == (2, 2) and np.allclose(c, c.T) and np.linalg.eigvalsh(c).min() > 0
            assert np.linalg.eigvalsh(c).min() >= mt.spread_floor ** 2 * 0.999
    sd = {name: np.median([math.sqrt(np.trace(c)) for c in mt.spread.values()])
          for name, mt in (("ideal", ideal_mt), ("real", real_mt))}
    # measured 0.5-0.7 cm ideal, 6-15 cm realistic (errors 0.8-2.0 and 3.8-15.8 cm)
    assert sd["real"] > 2.0 * sd["ideal"], sd
    # proximity_matrix hands it on, one (2, 2) per object tag, in the rows' order
    pm = proximity_matrix(scan.sweeps, scan.part, list(REFS), "multitrack", references=REFS)
    assert pm.covariance.shape == (len(scan.part), 2, 2)
    assert np.allclose(pm.covariance[0], ideal_mt.spread[scan.part[0]])


def test_a_pass_that_disagrees_widens_the_covariance(scan, located):
    # the same passes with one pass's calibrated pose turned 6 degrees: its bearings cross the others'
    # elsewhere, the leave-one-out locations disagree and the covariance says so
    _, _, poses = located
    turned = dict(zip([sw.sweep_id for sw in scan.sweeps], poses, strict=True))
    p1 = turned[scan.sweeps[1].sweep_id]
    turned[scan.sweeps[1].sweep_id] = TrackPose(p1.heading + math.radians(6.0), p1.origin, p1.score, p1.n_references)
    # the jackknife alone (spread_range 0: the lever arm's share is the same for both)
    base, mt = MultiTrack(spread_range=0.0), MultiTrack(spread_range=0.0)
    found = dict(zip([sw.sweep_id for sw in scan.sweeps], poses, strict=True))
    base._calibrate = lambda ps, refs: found[ps.sweep.sweep_id]
    mt._calibrate = lambda ps, refs: turned[ps.sweep.sweep_id]
    base.locate(scan.sweeps, scan.part, REFS)
    mt.locate(scan.sweeps, scan.part, REFS)
    for e in scan.part:
        assert np.trace(mt.spread[e]) > 4.0 * np.trace(base.spread[e]), (mt.spread[e], base.spread[e])


def test_a_tag_far_from_the_references_is_placed_with_the_lever_arms_uncertainty(scan, located):
    # the same passes and poses: spread_range adds (spread_range * distance to the nearest reference)**2 per axis
    mt0, pos, poses = located
    mt = MultiTrack(spread_range=0.3)
    found = dict(zip([sw.sweep_id for sw in scan.sweeps], poses, strict=True))
    mt._calibrate = lambda ps, refs: found[ps.sweep.sweep_id]
    mt.locate(scan.sweeps, scan.part, REFS)
    ref = np.array(list(REFS.values()))
    for e in scan.part:
        lever = np.linalg.norm(ref - pos[e], axis=1).min()
        assert lever > 0.1
        extra = mt.spread[e] - mt0.spread[e]
        want = (0.3 ** 2 - mt0.spread_range ** 2) * lever ** 2 * np.eye(2)
        assert np.allclose(extra, want, atol=1e-5), (extra, lever)


def test_no_tag_is_placed_in_the_keep_out_region(scan, located):
    # a rectangle round where the first part tag truly is: the method must place it outside, or not at all
    _, pos, _ = located
    e = scan.part[0]
    x, y = scan.truth[e]
    box = (x - 0.15, x + 0.15, y - 0.15, y + 0.15)
    mt = MultiTrack(keep_out=box)
    got, _ = mt.locate(scan.sweeps, scan.part, REFS)
    if e in got:
        px, py = got[e]
        assert not (box[0] < px < box[1] and box[2] < py < box[3]), got[e]
    assert np.linalg.norm(got[scan.part[1]] - pos[scan.part[1]]) < 0.01  # the other tag is where it was
    with pytest.raises(ValueError, match="keep_out"):
        MultiTrack(keep_out=(1.0, 0.0, 0.0, 1.0))


def test_a_tag_that_answers_like_a_far_one_next_to_the_robot_is_looked_for_beyond(scan, located):
    # the ideal scan: no ghost by default (its tags answer as strongly as where they are placed)
    mt0, pos0, _ = located
    assert mt0.ghosts == {}
    # every tag within 2 m of a reference "answers too weakly" at +40 dB: each is a ghost, located again
    # beyond 2 m of the references (or not at all)
    mt = MultiTrack(ghost_db=40.0, ghost_lever=2.0)
    pos, _ = mt.locate(scan.sweeps, scan.part, REFS)
    ref = np.array(list(REFS.values()))
    assert set(mt.ghosts) == set(scan.part)
    for e in scan.part:
        assert np.linalg.norm(mt.ghosts[e] - pos0[e]) < 0.05  # where it was first focused (before pass_floor)
        if e in pos:
            assert np.linalg.norm(ref - pos[e], axis=1).min() >= 2.0 - 1e-9
    # next to the hand's tags the test is not made: a part tag under the gripper is weak and there
    near = MultiTrack(ghost_db=40.0, ghost_lever=2.0, ghost_hand=5.0, hand_tags=tuple(REFS))
    near.locate(scan.sweeps, scan.part, REFS)
    assert near.ghosts == {}
    off = MultiTrack(ghost_db=None)
    off.locate(scan.sweeps, scan.part, REFS)
    assert off.ghosts == {}


def test_one_pass_gives_no_covariance(scan):
    pm = proximity_matrix(scan.sweeps[0], scan.part, list(REFS), "multitrack", references=REFS)
    assert pm.covariance is None  # the along-track rule: no location to put a covariance on


def test_as_the_service_runs_it_a_scan_whose_passes_do_not_cross_places_no_tag_from_one_pass(scan):
    """``parallel="one_sided"`` (the proximity service): the task fusion takes distances for metres, so
    one pass's along-track rule (no covariance, taken as good to 2 cm) is no place to drive to; one
    pass alone leaves every part tag out, saying why."""
    mt = MultiTrack(parallel="one_sided")
    with pytest.raises(InputError, match="could place none"):
        proximity_matrix(scan.sweeps[0], scan.part, list(REFS), mt)
    assert set(mt.left_out) == set(scan.part)
    assert all("do not cross" in why and "from 1 good pass" in why for why in mt.left_out.values()), mt.left_out


def test_as_the_service_runs_it_two_parallel_passes_place_a_tag_for_a_direction(scan):
    """Two passes on opposite sides (parallel track lines): each part tag placed with the one-sided
    covariance (range σ at least ``one_sided_floor``), the distances Euclidean from that place."""
    opposite = [i for i in range(1, 4) if abs(math.sin(scan.heading[i] - scan.heading[0])) < 0.1]
    assert opposite, scan.heading
    sweeps = [scan.sweeps[0], scan.sweeps[opposite[0]]]
    mt = MultiTrack(parallel="one_sided")
    pm = proximity_matrix(sweeps, scan.part, list(REFS), mt)
    # measured on this scan: the part's first tag placed, the second left out (why: in left_out)
    assert mt.from_one_side and set(mt.from_one_side) == set(pm.object_tags) and pm.covariance is not None
    assert set(mt.from_one_side) | set(mt.left_out) == set(scan.part), mt.left_out
    u = np.array([math.cos(scan.heading[0]), math.sin(scan.heading[0])])
    n = np.array([-u[1], u[0]])
    for k, e in enumerate(pm.object_tags):
        c = pm.covariance[k]
        assert n @ c @ n >= mt.one_sided_floor**2 > u @ c @ u, c  # the range is what is not known
        refs = np.array([REFS[r] for r in pm.robot_tags])
        p = mt.locate(sweeps, scan.part, REFS)[0][e]
        assert pm.distance[k] == pytest.approx(np.linalg.norm(refs - p[None, :], axis=1)), e
    # the default keeps the along-track rule (the CLI's proximities for comparisons): no covariance
    assert proximity_matrix(sweeps, scan.part, list(REFS), MultiTrack()).covariance is None
    with pytest.raises(ValueError, match="parallel"):
        MultiTrack(parallel="sideways")


def test_a_scan_that_places_nothing_else_gives_its_one_pass_fixes_for_a_bearing(scan):
    """``one_pass_bearing`` (the proximity service's ``one_pass_bearing_deg``): one pass alone places
    the part's tags where it focuses them, with a covariance wide across the bearing (``r tan(b)``)
    and the one-sided range σ along it — a direction to drive in; off (None), they stay out."""
    b = math.radians(30.0)
    # the part lies within ghost_lever (0.5 m) of the robot's tags here, where a one-side fix is taken
    # for a ghost: left out; with the ghost test's lever off, the bearings
    with pytest.raises(InputError, match="could place none"):
        proximity_matrix(scan.sweeps[0], scan.part, list(REFS), MultiTrack(parallel="one_sided", one_pass_bearing=b))
    mt = MultiTrack(parallel="one_sided", one_pass_bearing=b, ghost_lever=0.0)
    pm = proximity_matrix(scan.sweeps[0], scan.part, list(REFS), mt)
    assert set(pm.object_tags) == set(mt.from_one_side) and pm.covariance is not None and not mt.left_out
    for k, e in enumerate(pm.object_tags):
        p = mt.one_pass[e][0]
        r = float(np.linalg.norm(p))
        u, n = p / r, np.array([-p[1], p[0]]) / r
        c = pm.covariance[k]
        assert n @ c @ n == pytest.approx((r * math.tan(b)) ** 2) and u @ c @ u >= mt.one_sided_floor ** 2 - 1e-9
        bearing_error = abs(math.remainder(math.atan2(*p[::-1]) - math.atan2(*scan.truth[e][::-1]), 2 * math.pi))
        assert bearing_error < b, (e, math.degrees(bearing_error))  # measured: within a few degrees
    with pytest.raises(InputError, match="could place none"):
        proximity_matrix(scan.sweeps[0], scan.part, list(REFS), MultiTrack(parallel="one_sided", ghost_lever=0.0))
    with pytest.raises(ValueError, match="one_pass_bearing"):
        MultiTrack(one_pass_bearing=2.0)


def test_the_compiled_focus_is_the_numpy_one(real):
    from rfcompass.proximity.methods.multitrack import _Pass

    rng = np.random.default_rng(4)
    for sweep in real.sweeps:
        ps = _Pass(sweep, 0.1)
        rows = rng.permutation(len(sweep.epcs))[: min(7, len(sweep.epcs))]
        pts = rng.uniform(-3, 3, (len(rows), 2))
        ant = np.column_stack([ps.s, rng.normal(0, 0.01, len(ps.s))])
        np.testing.assert_allclose(ps.coherence_at(ant, pts, rows), ps.coherence_at_reference(ant, pts, rows),
                                   rtol=1e-10, atol=1e-14)


def test_the_compiled_calibration_is_scipys_and_numpys(real):
    """The calibration's compiled pieces against their plain formulations: the pose objective
    against the antenna array built in numpy, the Nelder–Mead searches (the pose, a tag's position)
    against scipy's on the same problems, the image against numpy's, and the heading search's best
    shifts against numpy's summed slices."""
    from rfcompass.proximity import _focus
    from rfcompass.proximity.methods.multitrack import _Pass

    rng = np.random.default_rng(5)
    mt = MultiTrack()
    for sweep in real.sweeps:
        ps = _Pass(sweep, 0.1)
        rows = rng.permutation(len(sweep.epcs))[: min(6, len(sweep.epcs))]
        q = rng.uniform(-0.4, 0.4, (len(rows), 2))
        x = np.array([rng.uniform(-math.pi, math.pi), *rng.uniform(-1.5, 1.5, 2)])
        ant = TrackPose(x[0], (x[1], x[2]), 0.0, 0).antenna_xy(ps.s)
        np.testing.assert_allclose(ps.pose_coherence(x, q, rows), ps.coherence_at_reference(ant, q, rows),
                                   rtol=1e-10, atol=1e-14)
        ours = mt._refine_pose(ps, rows, q, x)
        theirs = mt._refine_pose(ps, rows, q, x, reference=True)
        assert ours.score == pytest.approx(theirs.score, abs=1e-12)
        np.testing.assert_allclose([ours.heading, *ours.origin], [theirs.heading, *theirs.origin], atol=1e-9)
        # a tag's position over two passes (the second as seen from another pose)
        other = TrackPose(x[0] + 1.2, (x[1] - 0.3, x[2] + 0.8), 0.0, 0).antenna_xy(ps.s)
        mine = [(ps, ant, rows[:1], 0.0), (ps, other, rows[1:2], 0.0)]
        p0 = rng.uniform(-1, 1, 2)
        np.testing.assert_allclose(mt._focus(mine, p0, np.zeros(2)), mt._focus(mine, p0, np.zeros(2), reference=True),
                                   atol=1e-9)
        assert ps.coarse is not None  # the demo's passes: 200 samples over 2 m
        grid = rng.uniform(-3, 3, (300, 2))
        np.testing.assert_allclose(ps.coarse.coherence(ant[::2], grid, rows),
                                   ps.coarse.coherence_reference(ant[::2], grid, rows), atol=2e-6)
    img = rng.random((5, 40, 30)).astype(np.float32)
    a, b = rng.integers(-3, 4, (7, 5)), rng.integers(-3, 4, (7, 5))
    best, top = np.empty(7, np.int64), np.empty(7, np.float32)
    _focus.best_shifts(img, a, b, 4, 30, 20, best, top)
    for h in range(7):
        score = sum(img[j, 4 + a[h, j]: 4 + a[h, j] + 30, 4 + b[h, j]: 4 + b[h, j] + 20] for j in range(5))
        assert best[h] == int(np.argmax(score)) and top[h] == score.flat[best[h]]
    with pytest.raises(ValueError, match="leaves the padded image"):
        _focus.best_shifts(img, a + 5, b, 4, 30, 20, best, top)


def test_passes_calibrated_side_by_side_give_the_same_answer(real, demo_scan, monkeypatch):
    """``rfcompass.core.parallel.THREADS``: the passes calibrated and focused over threads or one
    after another, the same positions and poses to the bit (each pass is its own work; the images
    are summed in the passes' order)."""
    from rfcompass.core import parallel

    refs = robot_references(ROBOT, demo_scan[1].robot.hand2base)
    got = []
    for threads in (1, 3):
        monkeypatch.setattr(parallel, "THREADS", threads)
        parallel.pool.cache_clear()
        got.append(MultiTrack().locate(real.sweeps, real.part, refs))
    parallel.pool().shutdown()
    parallel.pool.cache_clear()
    (pos1, poses1), (pos3, poses3) = got
    assert pos1.keys() == pos3.keys() and all(np.array_equal(pos1[e], pos3[e]) for e in pos1)
    assert poses1 == poses3
