"""The world runner's scan plan and the proximity service with ``multitrack``, in process (no Zenoh)."""

from __future__ import annotations

import math
import pathlib
from types import SimpleNamespace

import numpy as np
import pytest

from rfcompass.catalog.model import default_catalog
from rfcompass.core.errors import ConfigError
from rfcompass.core.frames import Rigid2
from rfcompass.mesh import run as run_cmd
from rfcompass.mesh.codec import Message
from rfcompass.world.service import Settings as WorldSettings
from rfcompass.world.service import WorldNode
from rfcompass.world.tracks import plan_time, scan_plan

CAT = default_catalog()


class FakeService:
    """What a node needs of :class:`rfcompass.mesh.runtime.Service`: publishing, recorded."""

    def __init__(self):
        self.published: list[tuple[str, str, dict, str, int]] = []
        self.log = SimpleNamespace(warning=lambda *a, **k: None, info=lambda *a, **k: None)

    def publish(self, key, schema, body, *, frame="", stamp_ns=None):
        self.published.append((key, schema, body, frame, stamp_ns))

    def on(self, schema):
        return [p for p in self.published if p[1] == schema]


class FakeRequest:
    def __init__(self, body):
        self.msg = SimpleNamespace(body=body)
        self.replies: list[tuple[str, dict, int]] = []

    def reply(self, schema, body, *, frame="", stamp_ns=None):
        self.replies.append((schema, body, stamp_ns))


@pytest.mark.parametrize("override,match", [
    (["track_plan=loop"], "track_plan is one of"),
    (["tracks_per_scan=3"], "1 to 2 with track_plan 'follow'.*up to 4"),
    (["track_plan=scan", "tracks_per_scan=5"], "1 to 4 with track_plan 'scan'"),
    (["track_plan=scan", "tracks_per_scan=0"], "1 to 4"),
    (["track_plan=scan", "reader_placement=scene"], "fixed tracks"),
    (["track_plan=scan", "transit_speed=0"], "positive"),
])
def test_world_refuses_bad_scan_plans(override, match):
    with pytest.raises(ConfigError, match=match):
        run_cmd.load("world", None, override)


def test_world_default_plan_unchanged():
    _, s = run_cmd.load("world")
    assert (s.track_plan, s.tracks_per_scan) == ("follow", 2)


def _scan(node, n=1):
    req = FakeRequest({"scan_id": f"t{n}", "reader": node.s.reader})
    node.on_scan(req)
    return req.replies[0][1]


def test_world_scan_plan_drives_four_passes_round_the_robot_and_the_clock_follows():
    s = WorldSettings(seed=2, distance=2.0, track_plan="scan", tracks_per_scan=4, publish_truth=False)
    s.check()
    svc = FakeService()
    node = WorldNode(svc, s, CAT)
    base = node.world.robot.base2world
    expected = scan_plan(base, node.scene.room.size, 4, s.reader_stand, s.track_length)
    clock0 = node.now_ns()
    reply = _scan(node)
    # the same tracks as the library's plan round the manipulator, at four headings
    assert len(node.tracks) == 4
    for got, want in zip(node.tracks, expected, strict=True):
        assert got.start == pytest.approx(want.start) and got.heading == pytest.approx(want.heading)
    assert len({round(math.degrees(t.heading)) % 360 for t in node.tracks}) == 4
    # the manipulator on the antenna's left during every pass (multitrack's side="left")
    for t in node.tracks:
        u = np.array([math.cos(t.heading), math.sin(t.heading)])
        rel = np.array([base.x, base.y]) - np.array(t.start)
        assert u[0] * rel[1] - u[1] * rel[0] > 0
    # four passes of one group, each batch naming its place in it
    batches = svc.on("rfc.reads")
    assert {b[2]["group_index"] for b in batches} == {0, 1, 2, 3}
    assert {b[2]["group_size"] for b in batches} == {4}
    assert reply["state"] == "done" and reply["reads"] > 0
    # simulated time: at least the plan's measuring plus transit time went by
    measuring, transit = plan_time(node.tracks, s.transit_speed)
    assert transit > 1.0
    elapsed = (reply["t_end_ns"] - clock0) / 1e9
    assert elapsed >= measuring + transit - 1e-3
    # and no more than that plus the simulator's one second after each pass
    assert elapsed <= measuring + transit + 4 * 1.0 + 1.0


def test_world_follow_plan_is_as_before():
    s = WorldSettings(seed=2, distance=2.0, publish_truth=False)
    node = WorldNode(FakeService(), s, CAT)
    from rfcompass.world.service import follow_tracks

    want = follow_tracks(node.world.robot.base2world, node.scene.room.size, 2, s.reader_stand, s.track_length)
    _scan(node)
    assert [t.start for t in node.tracks] == [t.start for t in want]


def _message(schema, body, frame="", stamp_ns=0):
    return Message(schema, 1, stamp_ns, frame, body)


# -- the proximity service with multitrack ---------------------------------------------------
def _scan_sweeps(seed=2, distance=2.0, n=4):
    """The sweeps of one ``scan`` plan of ``n`` passes round the robot, and the world (ideal: the
    closed-form world multitrack is built on)."""
    from rfcompass.tag_sensing import SweepConfig, assemble_sweep
    from rfcompass.world import Realism, World
    from rfcompass.world.service import fetch_scene

    scene = fetch_scene("small_lab", seed, "table_leg_3", distance, realism=Realism.ideal())
    world = World(scene, catalog=CAT.to_file_dict())
    tracks = scan_plan(world.robot.base2world, scene.room.size, n)
    return [assemble_sweep(world.sar_pass(t, pass_id=f"p{i}")[0], SweepConfig()) for i, t in enumerate(tracks)], world


def _keep(sweep, epcs):
    """``sweep`` with only the tags ``epcs`` (a pass that read fewer tags)."""
    from rfcompass.tag_sensing.sweep import Sweep

    rows = [i for i, e in enumerate(sweep.epcs) if e in epcs]
    return Sweep(tuple(sweep.epcs[i] for i in rows), sweep.antenna_xyz, sweep.iq[rows], sweep.frequency_hz,
                 sweep_id=sweep.sweep_id, frame=sweep.frame, t_start_us=sweep.t_start_us, t_end_us=sweep.t_end_us,
                 reads_per_tag=tuple(sweep.reads_per_tag[i] for i in rows) if sweep.reads_per_tag else None)


def _feed(node, sweeps, gid):
    from rfcompass.mesh.convert import Group, sweep_body

    for i, sw in enumerate(sweeps):
        node.on_sweep(_message("rfc.sweep", sweep_body(sw, "reader", Group(gid, len(sweeps), i)), "reader/odom",
                               1000 + i), "rfc/reader/sweep")


@pytest.fixture(scope="module")
def four_passes():
    return _scan_sweeps()


def _prox_node(**options):
    from rfcompass.proximity.service import ProximityNode
    from rfcompass.proximity.service import Settings as ProxSettings

    s = ProxSettings(method="multitrack", options=options)
    s.check()
    svc = FakeService()
    return ProximityNode(svc, s, CAT), svc


def test_proximity_multitrack_publishes_a_four_pass_scan_with_catalog_references(four_passes):
    from scipy.stats import spearmanr

    sweeps, world = four_passes
    node, svc = _prox_node()
    rob = CAT.robot("youbot")
    h = world.robot.hand2base
    node.on_arm(_message("rfc.arm", {"robot": "youbot", "hand": {"x": h.x, "y": h.y, "yaw": h.yaw}, "moving": False,
                                     "gripper": "open", "holding": None}), "rfc/youbot/arm")
    # the method gets the robot's base and hand tags at their catalog positions
    refs = node.method_for("youbot").references
    pos = rob.tag_positions(h)
    assert {t.id for t in rob.tags if t.epc in refs} == {t.id for t in rob.tags}
    for t in rob.tags:
        assert refs[t.epc] == pytest.approx(pos[t.id])
    _feed(node, sweeps, "g1")
    out = svc.on("rfc.proximity")
    assert len(out) == 1
    key, _, body, _, _ = out[0]
    assert key == "rfc/youbot/proximity/table_leg_3" and body["sweep_id"] == "g1"
    assert set(body["object_tags"]) == {"P1", "P2"} and set(body["robot_tags"]) == {t.id for t in rob.tags}
    d = body["distance"]
    assert d.shape == (2, len(body["robot_tags"])) and np.all(np.isfinite(d))
    # metres, and ordered as the true distances are (what the localization uses)
    truth = world.truth()["tags"]
    epc = {t.id: t.epc for t in (*rob.tags, *CAT.part("table_leg_3").tags)}
    true = np.array([[math.dist(truth[epc[o]][:2], truth[epc[r]][:2]) for r in body["robot_tags"]]
                     for o in body["object_tags"]])
    assert np.median(np.abs(d - true)) < 1.5
    assert spearmanr(d.ravel(), true.ravel()).statistic > 0.8
    assert node.uncalibrated == 0 and node.sweeps == 4


def test_proximity_multitrack_refuses_a_scan_it_cannot_calibrate_and_goes_on(four_passes):
    from rfcompass.mesh.runtime import Refused

    sweeps, _ = four_passes
    node, svc = _prox_node()
    rob, part = CAT.robot("youbot"), CAT.part("table_leg_3")
    # no arm state: only base tags are references; two of them in view are not enough to calibrate
    few = {t.epc for t in rob.tags if t.body == "base"}
    few = set(sorted(few)[:2]) | {t.epc for t in part.tags}
    with pytest.raises(Refused, match="at least 3") as exc:
        _feed(node, [_keep(sw, few) for sw in sweeps], "bad")
    assert exc.value.code == "geometry"
    assert node.uncalibrated == 1 and "robot youbot" in node.last_uncalibrated
    assert svc.on("rfc.proximity") == []
    # the next scan is computed as usual
    _feed(node, sweeps, "good")
    assert [p[2]["sweep_id"] for p in svc.on("rfc.proximity")] == ["good"]
    assert node.uncalibrated == 1


def test_proximity_settings_refuse_references_for_multitrack():
    with pytest.raises(ConfigError, match="from the catalog"):
        run_cmd.load("proximity", None, ["method=multitrack", 'options={"references": {}}'])


def test_demo_chain_and_deploy_profiles_are_valid_settings():
    from rfcompass.mesh.demo import DEMO_CHAIN

    _, w = run_cmd.load("world", None, DEMO_CHAIN["world"])
    _, p = run_cmd.load("proximity", None, DEMO_CHAIN["proximity"])
    _, loc = run_cmd.load("localization", None, DEMO_CHAIN["localization"])
    assert (w.track_plan, w.tracks_per_scan, p.method) == ("scan", 4, "multitrack")
    assert (w.reader_stand, w.track_length, loc.engine_settings().estimator) == (1.2, 2.0, "ranges")
    root = pathlib.Path(__file__).resolve().parents[2] / "deploy" / "profiles"
    _, w = run_cmd.load("world", str(root / "robot.toml"))
    _, p = run_cmd.load("proximity", str(root / "workstation.toml"))
    _, loc = run_cmd.load("localization", str(root / "workstation.toml"))
    assert (w.track_plan, w.tracks_per_scan, p.method) == ("scan", 4, "multitrack")
    assert (w.reader_stand, w.track_length, loc.engine_settings().estimator) == (1.2, 2.0, "ranges")


def test_scan_plan_comes_nearer_before_it_drops_a_pass_by_a_wall():
    from rfcompass.world.tracks import _inside, scan_plan

    tracks = scan_plan(Rigid2(1.3, 1.3, 0.0), (6.0, 5.0), 4, stand=1.2, length=2.0)
    assert len(tracks) == 4  # the two passes towards the walls come in to 1 m instead of dropping out
    assert all(_inside(t, np.array([6.0, 5.0]), 0.2) for t in tracks)


def test_scan_plan_takes_a_stand_off_under_one_metre_as_given():
    from rfcompass.world.tracks import scan_plan

    tracks = scan_plan(Rigid2(5.0, 5.0, 0.0), (10.0, 10.0), 4, stand=0.8, length=1.2)
    assert len(tracks) == 4
    for t in tracks:  # each track's middle 0.8 m from the manipulator
        u = np.array([math.cos(t.heading), math.sin(t.heading)])
        mid = np.asarray(t.start) + 0.5 * t.length * u
        assert math.hypot(mid[0] - 5.0, mid[1] - 5.0) == pytest.approx(0.8)
