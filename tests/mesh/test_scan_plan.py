"""The world runner's scan plan and the proximity service with ``multitrack``, in process (no Zenoh)."""

from __future__ import annotations

import dataclasses
import math
import pathlib
from types import SimpleNamespace

import numpy as np
import pytest

from rfcompass import run as run_cmd
from rfcompass.catalog.model import default_catalog
from rfcompass.core.errors import ConfigError
from rfcompass.core.frames import Rigid2, concat
from rfcompass.mesh.codec import Message
from rfcompass.world.clock import SimClock
from rfcompass.world.service import Settings as WorldSettings
from rfcompass.world.service import WorldNode
from rfcompass.world.tracks import _inside, drive_order, plan_time, scan_plan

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

    def defer(self):
        pass

    def finish(self):
        pass


@pytest.mark.parametrize("override,match", [
    (["track_plan=loop"], "track_plan is one of"),
    (["track_plan=follow", "tracks_per_scan=3"], "1 to 2 with track_plan 'follow'.*up to 4"),
    (["track_plan=scan", "tracks_per_scan=5"], "1 to 4 with track_plan 'scan'"),
    (["track_plan=scan", "tracks_per_scan=0"], "1 to 4"),
    (["track_plan=scan", "reader_placement=scene"], "fixed tracks"),
    (["pass_speed=0.8"], "top speed"),
    (["track_plan=scan", "transit_speed=0"], "positive"),
])
def test_world_refuses_bad_scan_plans(override, match):
    with pytest.raises(ConfigError, match=match):
        run_cmd.load("world", None, override)


def test_world_default_plan():
    _, s = run_cmd.load("world")
    assert (s.track_plan, s.tracks_per_scan) == ("scan", 4)


def _scan(node, n=1, plan=None):
    req = FakeRequest({"scan_id": f"t{n}", "reader": node.s.reader, **({"plan": plan} if plan else {})})
    node.on_scan(req)
    accepted, done = (r[1] for r in req.replies)
    assert accepted["state"] == "accepted" and accepted["pass_id"] == done["pass_id"]
    assert accepted["t_end_ns"] == done["t_end_ns"], "the scan took another time than it said"
    return done


# The world runner's plans on the ideal world: where the passes go, how they are grouped and what the
# clock says do not depend on the radio, which the ideal world simulates four times faster.
def test_world_scan_plan_drives_four_passes_round_the_robot_and_the_clock_follows():
    s = WorldSettings(seed=2, distance=2.0, track_plan="scan", tracks_per_scan=4, publish_truth=False, ideal=True)
    s.check()
    svc = FakeService()
    # a clock on a fixed wall: only the robots' actions move it, however slow the machine
    node = WorldNode(svc, s, CAT, background=False, clock=SimClock(wall=lambda: 0))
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
    # simulated time: the plan's measuring and transit time and the stop after each pass, no more,
    # however long the simulation took
    measuring, transit = plan_time(node.tracks, s.transit_speed)
    assert transit > 1.0
    elapsed = (reply["t_end_ns"] - clock0) / 1e9
    assert elapsed == pytest.approx(measuring + transit + 4 * s.pass_overhead, abs=0.05)
    assert reply["duration_s"] == pytest.approx(measuring + transit + 4 * s.pass_overhead)
    assert node.busy["passes"] == pytest.approx(measuring + 4 * s.pass_overhead)
    assert node.busy["transit"] == pytest.approx(transit)
    assert reply["reader_path_m"] == pytest.approx(sum(t.length for t in node.tracks) + transit * s.transit_speed)
    assert [p["index"] for p in reply["passes"]] == [0, 1, 2, 3]
    assert sum(p["reads"] for p in reply["passes"]) == reply["reads"]


def test_world_scan_follows_the_request_plan_and_counts_the_reader_robot_s_transit():
    s = WorldSettings(seed=2, distance=2.0, track_plan="scan", tracks_per_scan=4, publish_truth=False, ideal=True)
    node = WorldNode(FakeService(), s, CAT, background=False)
    first = _scan(node, 1, plan={"looks": [math.pi / 2], "stand": 1.2, "length": 1.0, "speed": 0.4})
    assert len(node.tracks) == 1 and len(first["passes"]) == 1
    p = first["passes"][0]
    assert p["look"] == pytest.approx(math.pi / 2, abs=1e-6)
    assert (p["stand"], p["length"], p["speed"]) == pytest.approx((1.2, 1.0, 0.4))
    assert first["duration_s"] == pytest.approx(1.0 / 0.4 + s.pass_overhead)  # no transit before the first scan
    # the reader robot stands at the end of that pass: the next scan starts with its drive round the robot
    second = _scan(node, 2, plan={"looks": [-math.pi / 2], "stand": 1.2, "length": 1.0, "speed": 0.4})
    transit = second["duration_s"] - (1.0 / 0.4 + s.pass_overhead)
    assert transit == pytest.approx((second["reader_path_m"] - 1.0) / s.transit_speed)
    assert 2.4 / s.transit_speed * 0.9 < transit < 4.0 / s.transit_speed, "it drove round the robot"
    # faster than the reader robot goes: refused, nothing moves
    with pytest.raises(Exception, match="top speed"):
        _scan(node, 3, plan={"speed": 2.0})
    assert node.scanning is None


@pytest.mark.parametrize("passes", [2, 4])
def test_passes_round_the_midpoint_keep_the_manipulator_on_the_antennas_left(passes):
    """``reader_placement: between`` (the navigation experiment) puts the passes round the midpoint of
    the manipulator and a part 5 m away: the pass between them has the manipulator beyond it, on the
    antenna's right as laid out round the midpoint, and multitrack, which takes the manipulator on
    the left, calibrated that pass as its mirror image (far estimates came out behind the robot).
    Every pass is now driven so that the manipulator is on its left; the lines stay the same."""
    from rfcompass.world.tracks import scan_plan as plan

    s = WorldSettings(seed=3, distance=5.0, room="large_hall", track_plan="scan", reader_placement="between",
                      publish_truth=False, ideal=True)
    node = WorldNode(FakeService(), s, CAT, background=False)
    robot, part = node.world.robot.base2world, node.world.parts[s.part]
    mid = Rigid2((robot.x + part.x) / 2, (robot.y + part.y) / 2, robot.yaw)
    laid = plan(mid, node.scene.room.size, passes, s.reader_stand, s.track_length)

    def left(t, p):
        u = np.array([math.cos(t.heading), math.sin(t.heading)])
        r = np.array([p.x, p.y]) - np.asarray(t.start)
        return u[0] * r[1] - u[1] * r[0] > 0

    assert not all(left(t, robot) for t in laid), "the scene should have a pass with the robot beyond it"
    tracks = node.plan_scan({"passes": passes})
    assert len(tracks) == len(laid) and all(left(t, robot) for t in tracks)
    same_line = sorted(tuple(np.round(sorted([tuple(t.start), tuple(t.end)]), 6).ravel()) for t in tracks)
    assert same_line == sorted(tuple(np.round(sorted([tuple(t.start), tuple(t.end)]), 6).ravel()) for t in laid)


def test_world_follow_plan_is_as_before():
    s = WorldSettings(seed=2, distance=2.0, publish_truth=False, track_plan="follow", tracks_per_scan=2,
                      reader_stand=2.0, track_length=1.2, ideal=True)
    node = WorldNode(FakeService(), s, CAT, background=False)
    from rfcompass.world.service import follow_tracks

    want = follow_tracks(node.world.robot.base2world, node.scene.room.size, 2, s.reader_stand, s.track_length)
    _scan(node)
    # the same passes; the reader drives them in the order that is the shorter drive
    assert sorted(t.start for t in node.tracks) == sorted(t.start for t in want)
    assert plan_time(node.tracks)[1] <= plan_time(want)[1] + 1e-9
    # ... or as the plan lists them
    node = WorldNode(FakeService(), dataclasses.replace(s, pass_order="as_planned"), CAT, background=False)
    _scan(node)
    assert [t.start for t in node.tracks] == [t.start for t in want]


def test_the_reader_drives_a_scan_s_passes_in_the_shortest_order_from_where_it_stands():
    base = Rigid2(5.0, 5.0, 0.4)
    loop = scan_plan(base, (10.0, 10.0), 4, stand=1.2, length=2.0)
    assert plan_time(loop)[1] == pytest.approx(3 * 0.2828 / 0.3, abs=0.01)  # counter-clockwise, corner to corner
    scrambled = [loop[2], loop[0], loop[3], loop[1]]
    assert plan_time(scrambled)[1] > 4 * plan_time(loop)[1]
    # from nowhere in particular: the loop again (of its four equally short rotations, the first given)
    assert drive_order(scrambled, None) == [loop[2], loop[3], loop[0], loop[1]]
    # from the end of the second pass: the third comes first, the loop's order kept round
    end = np.asarray(loop[1].start) + loop[1].length * np.array([math.cos(loop[1].heading), math.sin(loop[1].heading)])
    assert drive_order(scrambled, end) == [loop[2], loop[3], loop[0], loop[1]]
    assert drive_order(loop, end) == [loop[2], loop[3], loop[0], loop[1]]
    assert drive_order(loop[:1], end) == loop[:1] and drive_order([], end) == []
    with pytest.raises(ValueError, match="at most 6"):
        drive_order(loop + loop, None)


@pytest.mark.parametrize("look", [0, 45, 90, 135, 180, 225, 270, 315])
def test_a_scan_to_drive_by_takes_the_l_nearest_the_reader(look):
    base = Rigid2(5.0, 5.0, 0.0)
    size = np.array([10.0, 10.0])
    reader = (5.0 + 1.56 * math.cos(math.radians(look)), 5.0 + 1.56 * math.sin(math.radians(look)))

    def drive(tracks):
        ordered = drive_order(tracks, reader)
        first = math.hypot(ordered[0].start[0] - reader[0], ordered[0].start[1] - reader[1])
        return first + plan_time(ordered)[1] * 0.3

    rule = scan_plan(base, size, 2, stand=1.2, length=2.0)
    near = scan_plan(base, size, 2, stand=1.2, length=2.0, near=reader)
    assert len(near) == 2 and drive(near) <= drive(rule) + 1e-9
    assert drive(near) < 1.4  # of the four L's round the robot, one is always at hand
    # one side and one front or back, whole, the manipulator on the antenna's left
    looks = sorted(round(math.degrees(math.remainder(t.heading - 0.5 * math.pi, 2 * math.pi))) % 180 for t in near)
    assert looks == [0, 90]
    assert all(t.length == 2.0 for t in near)
    # one pass: the side nearer the reader; without ``near`` the side with more room, as before
    side = scan_plan(base, size, 1, stand=1.2, length=2.0, near=reader)
    other = [t for t in scan_plan(base, size, 2, stand=1.2, length=2.0, looks=[0.5 * math.pi, -0.5 * math.pi])
             if t.heading != side[0].heading]
    assert len(side) == 1 and drive(side) <= drive(other) + 1e-9
    assert scan_plan(base, size, 1, stand=1.2, length=2.0)[0].heading == rule[0].heading
    # near a wall the L that fits the room whole is kept, wherever the reader stands
    by_wall = scan_plan(Rigid2(1.3, 5.0, 0.0), size, 2, stand=1.2, length=2.0, near=reader)
    assert all(t.length == 2.0 for t in by_wall) and all(_inside(t, size, 0.2) for t in by_wall)


@pytest.mark.parametrize("seed", [0, 1])
def test_world_grasp_succeeds_over_the_part_and_misses_beside_it(seed, stepped_world):
    """The world decides a grasp from where the part truly is, not from what the command says."""
    import time

    part = CAT.part("table_leg_3")

    def grasp(offset_across):
        svc, node = stepped_world(seed=seed, layout="reach", part="table_leg_3", publish_truth=False)
        rob = node.world.robot
        p2b = concat(node.world.parts["table_leg_3"], rob.base2world.inverse())
        # the hand over the true centre, fingers across the bar, shifted along the closing axis
        target = concat(Rigid2(0.0, offset_across, 0.0), p2b)
        cmd = {"cmd_id": "g", "robot": "youbot", "action": "grasp", "part": part.name, "task_id": "t", "seq": 1,
               "target": {"x": target.x, "y": target.y, "yaw": target.yaw}}
        node.on_cmd(Message("rfc.cmd", 2, time.time_ns(), "youbot/base", cmd), "rfc/youbot/cmd")
        while svc.pump():
            pass
        return svc.states()[-1], svc.last("rfc.arm")

    state, arm = grasp(0.0)
    assert state["state"] == "done" and state["grasped"] is True, state
    assert arm["holding"] == "table_leg_3" and arm["gripper"] == "closed"
    # 4 cm across: the fingers of the 7.5 cm gripper land on a 5 cm bar (1.25 cm of slack)
    for off in (0.04, -0.04):
        state, arm = grasp(off)
        assert state["state"] == "done" and state["grasped"] is False, state
        assert arm["holding"] is None


def _message(schema, body, frame="", stamp_ns=0):
    return Message(schema, 1, stamp_ns, frame, body)


# -- the proximity service with multitrack ---------------------------------------------------
def _feed(node, sweeps, gid):
    from rfcompass.tag_sensing.convert import Group, sweep_body

    for i, sw in enumerate(sweeps):
        node.on_sweep(_message("rfc.sweep", sweep_body(sw, "reader", Group(gid, len(sweeps), i)), "reader/odom",
                               1000 + i), "rfc/reader/sweep")


@pytest.fixture(scope="module")
def four_passes(demo_scan):
    """The demo's scan (tests/conftest.py): four passes round the robot, the part 0.65 m off."""
    sweeps, world, _ = demo_scan
    return sweeps, world


def _proximity_of_scan(sweeps, world):
    """The proximity service's message for one scan (arm state first), and the true distances."""
    node, svc = _prox_node()
    h = world.robot.hand2base
    node.on_arm(_message("rfc.arm", {"robot": "youbot", "hand": {"x": h.x, "y": h.y, "yaw": h.yaw}, "moving": False,
                                     "gripper": "open", "holding": None}), "rfc/youbot/arm")
    _feed(node, sweeps, "g1")
    out = svc.on("rfc.proximity")
    assert len(out) == 1 and node.uncalibrated == 0 and node.sweeps == len(sweeps)
    body = out[0][2]
    # multitrack locates the part's tags: each comes with its covariance (rfc.proximity v2 and later)
    cov = body["covariance"]
    assert cov.shape == (len(body["object_tags"]), 2, 2) and all(np.linalg.eigvalsh(c).min() > 0 for c in cov)
    from rfcompass.mesh import codec

    back = codec.decode(codec.encode("rfc.proximity", body, frame=out[0][3]))  # valid on the wire, v3
    assert back.version == 4 and back["status"] == "ok" and np.array_equal(back.body["covariance"], cov)
    return node, body, _true_distances(world, body)


def _true_distances(world, body):
    """(object tag, robot tag) true distances in the plane, metres, in the message's order."""
    truth = world.truth()["tags"]
    epc = {t.id: t.epc for t in (*CAT.robot("youbot").tags, *CAT.part("table_leg_3").tags)}
    return np.array([[math.dist(truth[epc[o]][:2], truth[epc[r]][:2]) for r in body["robot_tags"]]
                     for o in body["object_tags"]])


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
    h = world.robot.hand_commanded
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
    assert node.uncalibrated == 0 and node.sweeps == 4
    # metres, next to the part where the planner positions the hand (what the ranges fit uses):
    # measured 1.4 cm median (seeds 1, 3, 4: 0.3-0.7 cm), the robot's tags 0.2-1.1 m away
    true = _true_distances(world, body)
    assert np.median(np.abs(d - true)) <= 0.05
    assert spearmanr(d.ravel(), true.ravel()).statistic > 0.9  # measured 1.0


@pytest.mark.slow
def test_proximity_multitrack_orders_the_distances_of_a_part_two_metres_off(scan_factory):
    """During navigation (the part 2 m away, the demo's passes) the order is what counts."""
    from scipy.stats import spearmanr

    sweeps, world, _ = scan_factory(distance=2.0)
    _, body, true = _proximity_of_scan(sweeps, world)
    d = body["distance"]
    # measured: Spearman 0.92; the metres are 0.58 m off (median), which the order does not need
    assert spearmanr(d.ravel(), true.ravel()).statistic > 0.8


def test_proximity_settings_refuse_references_for_multitrack():
    with pytest.raises(ConfigError, match="from the catalog"):
        run_cmd.load("proximity", None, ["method=multitrack", 'options={"references": {}}'])


def test_defaults_are_the_best_chain_and_the_paper_is_a_profile():
    _, w = run_cmd.load("world")
    _, p = run_cmd.load("proximity")
    _, loc = run_cmd.load("localization")
    assert (w.track_plan, w.tracks_per_scan, p.method) == ("scan", 4, "multitrack")
    assert (w.reader_stand, w.track_length, loc.engine_settings().estimator) == (1.2, 2.0, "ranges")
    _, w = run_cmd.load("world", profile="paper")
    _, p = run_cmd.load("proximity", profile="paper")
    _, loc = run_cmd.load("localization", profile="paper")
    _, plan = run_cmd.load("planner", profile="paper")
    assert (w.track_plan, w.reader_stand, w.track_length, p.method) == ("follow", 2.0, 1.2, "sar_dtw")
    # the baseline's reader drives its passes as planned; the default's in the shortest order
    assert w.pass_order == "as_planned" and run_cmd.load("world")[1].pass_order == "shortest"
    assert (loc.max_moves, loc.max_travel, loc.engine_settings().estimator) == (3, 2.0, "comparisons")
    assert plan.fetch_settings().standoff == 0.0 and plan.fetch_settings().reposition_after == 0
    # the paper's baseline gives up after 10 grasp attempts; the default after 20 (closes are cheap)
    assert plan.fetch_settings().max_attempts == 10
    assert run_cmd.load("planner")[1].fetch_settings().max_attempts == 20
    # a table on the command line refines the profile's, key by key
    _, loc = run_cmd.load("localization", None, ['engine={"solver": "analytic"}'], profile="paper")
    assert (loc.engine_settings().estimator, loc.engine_settings().solver) == ("comparisons", "analytic")
    with pytest.raises(ConfigError, match="unknown profile"):
        run_cmd.load("world", profile="nonsense")
    # the profile for parts in sight: the default chain, closing again without scans after misses
    _, plan = run_cmd.load("planner", profile="open")
    assert plan.fetch_settings().max_attempts == 40 and plan.fetch_settings().policy == "informed"
    assert (plan.informed_settings().search_p, plan.informed_settings().max_search) == (0.02, 10)
    assert run_cmd.load("world", profile="open")[1] == run_cmd.load("world")[1]
    _, plan = run_cmd.load("planner", None, ['informed={"max_search": 4}'], profile="open")
    assert (plan.informed_settings().search_p, plan.informed_settings().max_search) == (0.02, 4)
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
