"""``multitrack``: pass calibration on the robot's base tags, 2-D location over passes, proximity.

Free space, spherical round-trip phases; the robot's base tags are the catalog's. Every sweep's
antenna positions are given in an odometry frame unrelated to the robot frame (as the reader
robot's are), so only the calibration can place the pass.
"""

import argparse
import io
import json
import math

import numpy as np
import pytest

from rfcompass.catalog.model import default_catalog
from rfcompass.core.errors import InputError
from rfcompass.core.frames import Rigid2
from rfcompass.proximity import batch, proximity_matrix
from rfcompass.proximity.methods.multitrack import MultiTrack, TrackPose, default_references, robot_references
from rfcompass.tag_sensing import Sweep, assemble_sweep
from rfcompass.world import Realism, World, scan_plan, track_at
from rfcompass.world.room import Room
from rfcompass.world.scene import Scene

C = 299_792_458.0
F = 920e6
ROBOT = default_catalog().robot("youbot")
REFS = robot_references(ROBOT)  # the 7 base tags, robot frame
HAND = [t.epc for t in ROBOT.tags if t.body == "hand"]
PART = ["E28011600011000000000001", "E28011600011000000000002"]
TAG_Z = 0.1
ODOM = Rigid2(3.0, -1.0, 0.7)  # robot frame → the reader robot's odometry frame of a pass


def pass_sweep(tags: dict, look: float, stand: float = 2.0, odom: Rigid2 = ODOM, n: int = 200,
               sweep_id: str = "p") -> tuple[Sweep, TrackPose]:
    """A free-space pass by :func:`track_at` round the robot origin at look angle ``look`` (robot frame).

    ``tags``: EPC → (x, y) in the robot frame. Antenna positions are returned in an odometry frame
    (``odom``: robot frame → odom), with the true track pose in the robot frame."""
    tr = track_at((0.0, 0.0), look, stand=stand)
    u = np.array([math.cos(tr.heading), math.sin(tr.heading)])
    s = np.linspace(0.0, tr.length, n)
    ant_r = np.asarray(tr.start)[None, :] + s[:, None] * u[None, :]
    offset = np.random.default_rng(len(tags)).uniform(0, 2 * np.pi, len(tags))  # unknown per-tag phase
    iq = []
    for xy, c in zip(tags.values(), offset, strict=True):
        d = np.sqrt(((ant_r - np.asarray(xy)[None, :]) ** 2).sum(axis=1) + (tr.height - TAG_Z) ** 2)
        iq.append(np.exp(-2j * (2 * np.pi * F / C) * d + 1j * c))
    ant_o = odom.apply(ant_r)
    ant = np.column_stack([ant_o, np.full(n, tr.height)])
    mid = np.asarray(tr.start) + 0.5 * tr.length * u
    return Sweep(tuple(tags), ant, np.vstack(iq), F, sweep_id=sweep_id), TrackPose(tr.heading, tuple(mid), 1.0, 0)


def angle_diff(a, b):
    return abs(math.remainder(a - b, 2 * math.pi))


@pytest.mark.parametrize("look", [0.4, 2.0, -2.5])
def test_calibration_recovers_the_track_pose(look):
    sw, truth = pass_sweep(REFS, look)
    pose = MultiTrack(tag_height=TAG_Z).calibrate(sw, REFS)
    assert angle_diff(pose.heading, truth.heading) < math.radians(1.0)
    assert np.linalg.norm(np.subtract(pose.origin, truth.origin)) < 0.03
    assert pose.score > 0.95 and pose.n_references == 7


def test_two_passes_locate_an_unknown_tag_and_give_euclidean_distances():
    part = {PART[0]: (1.1, 0.6), PART[1]: (-0.4, 1.3)}
    tags = {**REFS, **part}
    sweeps = [pass_sweep(tags, look, sweep_id=f"p{i}")[0] for i, look in enumerate((math.pi / 2, 0.0))]
    mt = MultiTrack(tag_height=TAG_Z)
    pos, poses = mt.locate(sweeps, PART, REFS)
    assert len(poses) == 2
    for e, xy in part.items():
        assert np.linalg.norm(pos[e] - xy) < 0.03, (e, pos[e], xy)
    robot = list(REFS)
    pm = proximity_matrix(sweeps, PART, robot, "multitrack", references=REFS, tag_height=TAG_Z)
    assert pm.method == "multitrack" and pm.n_sweeps == 2
    true = np.linalg.norm(np.array(list(part.values()))[:, None] - np.array([REFS[e] for e in robot])[None], axis=2)
    np.testing.assert_allclose(pm.distance, true, atol=0.04)


def test_hand_tags_without_the_arm_state_are_located_like_part_tags():
    hand2base = Rigid2(0.5, 0.1, 0.3)
    with_hand = robot_references(ROBOT, hand2base)
    assert set(with_hand) == set(REFS) | set(HAND)
    tags = {**with_hand, PART[0]: (0.6, 0.2)}
    sweeps = [pass_sweep(tags, look, sweep_id=f"p{i}")[0] for i, look in enumerate((-math.pi / 2, math.pi))]
    d = MultiTrack(references=REFS, tag_height=TAG_Z).joint(sweeps, [PART[0]], HAND + list(REFS))
    true = np.linalg.norm(np.array([0.6, 0.2])[None] - np.array([with_hand[e] for e in HAND + list(REFS)]), axis=1)
    np.testing.assert_allclose(d[0], true, atol=0.04)


def test_one_pass_gives_the_along_track_separation_with_the_range_floor():
    part = {PART[0]: (0.5, 0.4)}
    tags = {**REFS, **part}
    look = math.pi / 2  # track beside the robot's left side, travelling along -x
    sw, truth = pass_sweep(tags, look)
    robot = list(REFS)
    mt = MultiTrack(tag_height=TAG_Z, range_floor=0.1)
    d = proximity_matrix(sw, [PART[0]], robot, mt).distance[0]
    u = np.array([math.cos(truth.heading), math.sin(truth.heading)])
    along = np.array([(np.asarray(part[PART[0]]) - REFS[e]) @ u for e in robot])
    np.testing.assert_allclose(d, np.hypot(along, 0.1), atol=0.03)
    # the range component (here 0.4 - y of the reference) is not in it
    assert not np.allclose(d, np.linalg.norm(np.asarray(part[PART[0]]) - np.array([REFS[e] for e in robot]), axis=1),
                           atol=0.05)


def test_fewer_than_three_references_is_an_input_error_that_says_what_to_do():
    few = dict(list(REFS.items())[:2])
    sw, _ = pass_sweep({**few, PART[0]: (0.3, 0.1)}, 0.0)
    with pytest.raises(InputError, match=r"2 reference tag\(s\).*at least 3") as exc:
        MultiTrack(tag_height=TAG_Z).calibrate(sw, few)
    assert "references" in str(exc.value)
    with pytest.raises(InputError, match="at least 3"):
        proximity_matrix(sw, [PART[0]], list(few), "multitrack")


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


def test_batch_command_runs_the_method_with_the_catalog_references():
    # the batch command has no method options: multitrack uses the catalog's base tags, one sweep per line
    sw, _ = pass_sweep({**REFS, PART[0]: (0.1, 0.3)}, math.pi / 2, n=100)
    d = sw.to_dict()
    d.update(id="mt", object_tags=[PART[0]], robot_tags=list(REFS))
    parser = argparse.ArgumentParser()
    batch.configure(parser)
    out = io.StringIO()
    assert batch.run(parser.parse_args(["--method", "multitrack"]), stdin=io.StringIO(json.dumps(d) + "\n"),
                     stdout=out) == 0
    res = json.loads(out.getvalue())
    assert res["method"] == "multitrack", res
    dist = {p["robot_tag"]: p["distance"] for p in res["proximity"]}
    # the track runs along -x: one pass measures the separation in x, with the 10 cm range floor
    for e, xy in REFS.items():
        assert dist[e] == pytest.approx(math.hypot(0.1 - xy[0], 0.1), abs=0.03), e


def test_parallel_passes_keep_the_along_track_rule():
    part = {PART[0]: (0.5, 0.4)}
    tags = {**REFS, **part}
    # the robot's left and right sides: antiparallel track lines, no range information between them
    sweeps = [pass_sweep(tags, look, sweep_id=f"p{i}")[0] for i, look in enumerate((math.pi / 2, -math.pi / 2))]
    robot = list(REFS)
    d = MultiTrack(tag_height=TAG_Z).joint(sweeps, [PART[0]], robot)[0]
    along = np.array([0.5 - REFS[e][0] for e in robot])  # both tracks run along x
    np.testing.assert_allclose(d, np.hypot(along, 0.1), atol=0.03)


def test_scan_plan_passes_in_an_empty_room_calibrate_and_locate_the_part():
    # the whole chain without multipath: simulated reads and odometry, sweeps, scan_plan's side convention
    # (the ideal world: one channel, no π ambiguity, tags where the catalog puts them)
    base2world = Rigid2(4.0, 4.0, 0.6)
    part_w = (5.2, 4.9, 0.3)
    scene = Scene(room=Room(size=(8.0, 8.0, 3.0), max_order=0), body_scatterers=False,
                  base_pose=base2world.as_list(), parts={"table_leg_1": part_w},
                  tracks=tuple(scan_plan(base2world, (8.0, 8.0), 2)), seed=3, realism=Realism.ideal())
    world = World(scene)
    w2b = base2world.inverse()
    sweeps = [assemble_sweep(world.sar_pass(i)[0]) for i in range(2)]
    part = [t.epc for t in world.tags() if t.body == "table_leg_1"]
    pos, poses = MultiTrack(tag_height=TAG_Z).locate(sweeps, part, REFS)
    for tr, pose in zip(scene.tracks, poses, strict=True):
        u = np.array([math.cos(tr.heading), math.sin(tr.heading)])
        mid = w2b.apply(np.asarray(tr.start) + 0.5 * tr.length * u)
        assert angle_diff(pose.heading, tr.heading - base2world.yaw) < math.radians(1.0)
        # the odometry's scale error (1 % std) is not in the pose: it biases the range by ~2 % of it
        assert np.linalg.norm(np.subtract(pose.origin, mid)) < 0.08
    truth = {t.epc: w2b.apply(t.xyz[:2]) for t in world.tags()}
    for e in part:
        assert np.linalg.norm(pos[e] - truth[e]) < 0.05, (e, pos[e], truth[e])
    # the mirror hypothesis does not fit the plan's passes
    wrong = MultiTrack(tag_height=TAG_Z, side="right").calibrate(sweeps[0], REFS)
    assert angle_diff(wrong.heading, scene.tracks[0].heading - base2world.yaw) > math.radians(5) or \
        np.linalg.norm(np.subtract(wrong.origin, poses[0].origin)) > 0.5
