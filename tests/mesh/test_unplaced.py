"""The scan flow in process (no Zenoh). A valid scan the proximity stage cannot place the part from:
the proximity says so on the wire (``rfc.proximity`` v3, ``status: unplaced``), the localization
answers with an ``invalid`` estimate and the planner measures again at once, without waiting for its
timeout. A scan whose sweeps come slowly (the sensing behind the reader): computed once with all of
them, and the planner waits for its estimate while they come."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from rfcompass.catalog.model import default_catalog
from rfcompass.core.errors import ConfigError, InputError
from rfcompass.mesh import codec
from rfcompass.mesh.runtime import Reply
from rfcompass.tag_sensing.convert import Group, sweep_body

CAT = default_catalog()
ROBOT, PART = CAT.robot("youbot"), CAT.part("table_leg_3")


class WireService:
    """What the nodes need of a Service: every publication encoded (so it validates) and kept as the
    message its subscribers would decode; requests kept; timers kept, and run only when asked."""

    def __init__(self):
        self.published: list[tuple[str, codec.Message]] = []
        self.requests: list[tuple[str, dict, object]] = []
        self.timers: list[SimpleNamespace] = []
        self.log = SimpleNamespace(warning=lambda *a, **k: None, info=lambda *a, **k: None)
        self.state = ""

    def publish(self, key, schema, body, *, frame="", stamp_ns=None):
        self.published.append((key, codec.decode(codec.encode(schema, body, frame=frame, stamp_ns=stamp_ns))))

    def request(self, selector, on_reply, *, schema=None, body=None, **kw):
        self.requests.append((selector, body, on_reply))

    def call_later(self, delay, fn):
        t = SimpleNamespace(delay=delay, fn=fn, cancelled=False)
        t.cancel = lambda: setattr(t, "cancelled", True)
        self.timers.append(t)
        return t

    def set_state(self, state):
        self.state = state

    def _guard(self, where, fn, *args):
        return fn(*args)  # the runtime's guard logs a refusal; here it should not happen

    def of(self, schema):
        return [(k, m) for k, m in self.published if m.schema == schema]


def _sweep_messages(sweeps, gid):
    return [codec.decode(codec.encode("rfc.sweep", sweep_body(sw, "reader", Group(gid, len(sweeps), i)),
                                      frame="reader/odom", stamp_ns=1000 + i)) for i, sw in enumerate(sweeps)]


def _keep(sweep, epcs):
    """``sweep`` with only the tags ``epcs`` (passes that read fewer of the robot's tags)."""
    from rfcompass.tag_sensing.sweep import Sweep

    rows = [i for i, e in enumerate(sweep.epcs) if e in epcs]
    return Sweep(tuple(sweep.epcs[i] for i in rows), sweep.antenna_xyz, sweep.iq[rows], sweep.frequency_hz,
                 sweep_id=sweep.sweep_id, frame=sweep.frame, t_start_us=sweep.t_start_us, t_end_us=sweep.t_end_us,
                 reads_per_tag=tuple(sweep.reads_per_tag[i] for i in rows) if sweep.reads_per_tag else None)


def _proximity_node(**settings):
    from rfcompass.proximity.service import ProximityNode
    from rfcompass.proximity.service import Settings as ProxSettings

    s = ProxSettings(method="multitrack", **settings)
    s.check()
    svc = WireService()
    return ProximityNode(svc, s, CAT), svc


@pytest.fixture(scope="module")
def uncalibrated(demo_scan):
    """The demo's scan with only two of the robot's base tags read (and the part's): valid sweeps, but
    multitrack, without the hand's pose, has two references per pass and needs three."""
    sweeps, _, _ = demo_scan
    few = set(sorted(t.epc for t in ROBOT.tags if t.body == "base")[:2]) | {t.epc for t in PART.tags}
    return [_keep(sw, few) for sw in sweeps]


def test_a_scan_that_places_no_part_tag_is_published_as_unplaced_and_the_next_scan_as_usual(demo_scan, uncalibrated):
    node, svc = _proximity_node()
    for m in _sweep_messages(uncalibrated, "bad"):
        node.on_sweep(m, "rfc/reader/sweep")  # no Refused: the sweeps were valid
    (key, msg), = svc.of("rfc.proximity")
    assert key == "rfc/youbot/proximity/table_leg_3" and msg.version == 4
    assert (msg["sweep_id"], msg["status"]) == ("bad", "unplaced")
    assert "at least 3" in msg["message"] and "distance" not in msg.body
    assert node.uncalibrated == 1 and node.unplaced_count == 1 and "robot youbot" in node.last_uncalibrated
    for m in _sweep_messages(demo_scan[0], "good"):
        node.on_sweep(m, "rfc/reader/sweep")
    _, good = svc.of("rfc.proximity")[-1]
    assert (good["sweep_id"], good["status"]) == ("good", "ok") and good["distance"].shape[0] == 2


def test_a_stray_robot_tag_is_no_robot_in_view_unless_the_service_computes_for_that_robot(demo_scan):
    from rfcompass.mesh.runtime import Refused

    one = {ROBOT.tags[0].epc} | {t.epc for t in PART.tags}
    sweeps = [_keep(sw, one) for sw in demo_scan[0]]
    node, svc = _proximity_node()
    with pytest.raises(Refused) as exc:
        for m in _sweep_messages(sweeps, "stray"):
            node.on_sweep(m, "rfc/reader/sweep")
    assert exc.value.code == "unknown_tag" and svc.of("rfc.proximity") == []
    node, svc = _proximity_node(robots=["youbot"])
    for m in _sweep_messages(sweeps, "mine"):
        node.on_sweep(m, "rfc/reader/sweep")
    (_, msg), = svc.of("rfc.proximity")
    assert msg["status"] == "unplaced" and "1 of the robot's tags" in msg["message"]


def test_a_part_the_method_leaves_out_beside_one_it_places_is_unplaced_alone(demo_scan):
    """Two parts in one scan, the method places the tags of one only: each part gets its message."""
    from rfcompass.tag_sensing.sweep import Sweep

    other = CAT.part("table_leg_1")
    p2 = next(t.epc for t in PART.tags if t.id == "P2")
    # the second tag read as the other part's tag (the same channel, another EPC)
    rename = {p2: other.tags[0].epc}
    sweeps = [Sweep(tuple(rename.get(e, e) for e in sw.epcs), sw.antenna_xyz, sw.iq, sw.frequency_hz,
                    sweep_id=sw.sweep_id, frame=sw.frame, t_start_us=sw.t_start_us, t_end_us=sw.t_end_us,
                    reads_per_tag=sw.reads_per_tag) for sw in demo_scan[0]]

    class PlacesOnePart:
        """Distances for the first part's tag, a left-out row (NaN, with its reason) for the other's."""

        name = "stub"
        partial_sweeps = True

        def joint(self, sweeps, object_tags, robot_tags):
            self.left_out = {e: "its passes do not cross" for e in object_tags if e == other.tags[0].epc}
            return np.array([[np.nan if e in self.left_out else 0.5] * len(robot_tags) for e in object_tags])

    node, svc = _proximity_node()
    node.method_for = lambda robot: PlacesOnePart()
    for m in _sweep_messages(sweeps, "two"):
        node.on_sweep(m, "rfc/reader/sweep")
    out = {k: m for k, m in svc.of("rfc.proximity")}
    assert out["rfc/youbot/proximity/table_leg_3"]["status"] == "ok"
    lost = out["rfc/youbot/proximity/table_leg_1"]
    assert lost["status"] == "unplaced" and "do not cross" in lost["message"] and lost["sweep_id"] == "two"


def test_a_robot_tag_the_method_cannot_place_is_dropped_and_the_part_still_placed(demo_scan):
    """The hand's tags are no references while the hand's pose is unknown (no ``rfc.arm`` yet): one
    whose passes do not cross is left out of the distances, not the whole scan."""
    h1 = next(t.epc for t in CAT.robot("youbot").tags if t.id == "H1")

    class LosesTheHand:
        name = "stub"
        partial_sweeps = True

        def joint(self, sweeps, object_tags, robot_tags):
            self.left_out = {h1: "its passes do not cross"}
            return np.array([[np.nan if e == h1 else 0.5 for e in robot_tags] for _ in object_tags])

    node, svc = _proximity_node()
    node.method_for = lambda robot: LosesTheHand()
    for m in _sweep_messages(demo_scan[0], "hand"):
        node.on_sweep(m, "rfc/reader/sweep")
    (_, out), = svc.of("rfc.proximity")
    assert out["status"] == "ok" and "H1" not in out["robot_tags"] and len(out["robot_tags"]) >= 2
    assert np.asarray(out["distance"]).shape == (len(out["object_tags"]), len(out["robot_tags"]))
    assert np.all(np.asarray(out["distance"]) == 0.5)


def test_multitrack_drops_an_unplaced_robot_tag_but_needs_two():
    """``multitrack``'s joint: a NaN column for a robot tag it could not place, an error below two."""
    from rfcompass.proximity import proximity_matrix
    from rfcompass.proximity.methods.multitrack import MultiTrack

    class Located(MultiTrack):
        def locate(self, sweeps, epcs, references=None):
            self.left_out = {"H": "its passes do not cross"}
            self.spread, self.from_one_side = {}, {}
            return {"P": np.array([1.0, 0.0]), "A": np.array([0.0, 0.0]), "B": np.array([0.0, 1.0])}, []

        def distances(self, positions, poses, object_tags, robot_tags):
            return np.array([[np.linalg.norm(positions[o] - positions[r]) for r in robot_tags] for o in object_tags])

    sw = SimpleNamespace(epcs=("P", "A", "B", "H"))
    pm = proximity_matrix([sw], ["P"], ["A", "B", "H"], Located(references={"A": (0, 0), "B": (0, 1)}))
    assert pm.robot_tags == ("A", "B") and pm.robot_left_out == {"H": "its passes do not cross"}
    assert np.allclose(pm.distance, [[1.0, math.sqrt(2.0)]])
    with pytest.raises(InputError, match="could not be placed"):
        Located(references={"A": (0, 0)}).joint([sw], ["P"], ["A", "H"])


def test_the_hand_tags_spare_a_weak_tag_from_the_ghost_test_only_while_the_hand_is_placed():
    """At rest the hand is over no part: a weak tag beside it is tested as a ghost like any other;
    placed away from rest (over a part), its tags are the method's ``hand_tags``."""
    node, _ = _proximity_node()
    rob = CAT.robot("youbot")
    hand_epcs = {t.epc for t in rob.tags if t.body == "hand"}

    def arm(x, y):
        body = {"robot": "youbot", "hand": {"x": x, "y": y, "yaw": 0.0}, "moving": False}
        node.on_arm(SimpleNamespace(body=body), "rfc/youbot/arm")

    assert node.method_for("youbot").hand_tags == ()  # no arm state yet
    arm(rob.default_hand.x, rob.default_hand.y)
    mt = node.method_for("youbot")
    assert mt.hand_tags == () and hand_epcs <= set(mt._references(None))
    arm(rob.default_hand.x + 0.02, rob.default_hand.y - 0.25)
    assert set(node.method_for("youbot").hand_tags) == hand_epcs


def test_the_service_places_the_tags_of_a_scan_whose_passes_do_not_cross_as_from_one_side():
    """The task fusion takes the distances for metres: the service's multitrack places a parallel
    scan's tags as read from one side (or leaves them out), never by the along-track rule."""
    node, _ = _proximity_node()
    rob = CAT.robot("youbot")

    def arm(x, y):
        body = {"robot": "youbot", "hand": {"x": x, "y": y, "yaw": 0.0}, "moving": False}
        node.on_arm(SimpleNamespace(body=body), "rfc/youbot/arm")

    mt = node.method_for("youbot")
    assert mt.parallel == "one_sided" and mt.one_pass_bearing is None  # bearings off by default
    node, _ = _proximity_node(one_pass_bearing_deg=30.0)
    # on, with the hand at rest: a scan placing nothing else gives its one-pass fixes for a bearing
    assert node.method_for("youbot").one_pass_bearing == pytest.approx(math.radians(30.0))
    arm(rob.default_hand.x + 0.02, rob.default_hand.y - 0.25)  # placed over a part: no bearings
    assert node.method_for("youbot").one_pass_bearing is None
    with pytest.raises(ConfigError, match="one_pass_bearing_deg"):
        _proximity_node(one_pass_bearing_deg=95.0)


def _planner():
    from rfcompass.planner.service import PlannerNode
    from rfcompass.planner.service import Settings as PlannerSettings

    svc = WireService()
    node = PlannerNode(svc, PlannerSettings(), CAT)
    node.alive = set(node.s.requires)
    node.on_task(SimpleNamespace(msg=SimpleNamespace(body={"task_id": "t1", "action": "fetch", "part": PART.name}),
                                 reply=lambda *a, **k: None))
    return node, svc


def _scan_reply(scan_id, pass_id, state):
    body = {"scan_id": scan_id, "pass_id": pass_id, "reader": "reader", "state": state, "reads": 1000,
            "t_start_ns": 1, "t_end_ns": 2}
    return Reply("rfc/reader/scan", msg=codec.decode(codec.encode("rfc.scan.reply", body, frame="reader/odom")))


@pytest.mark.parametrize("fusion", ["task", "window"])
def test_an_unplaced_scan_makes_the_planner_measure_again_without_waiting_for_its_timeout(uncalibrated, fusion):
    from rfcompass.localization.service import LocalizationNode
    from rfcompass.localization.service import Settings as LocSettings

    prox, prox_svc = _proximity_node()
    loc_svc = WireService()
    loc = LocalizationNode(loc_svc, LocSettings(fusion=fusion), CAT)
    planner, plan_svc = _planner()
    (selector, first, _), = plan_svc.requests
    assert selector == "rfc/reader/scan" and first["plan"]["passes"] == 2  # the informed policy's coarse scan
    planner.on_scan_reply(_scan_reply(first["scan_id"], "bad", "accepted"))
    sweeps = _sweep_messages(uncalibrated, "bad")
    for m in sweeps:
        planner.on_sweep(m, "rfc/reader/sweep")  # the part's tags are in them: not a scan without the part
        prox.on_sweep(m, "rfc/reader/sweep")
    planner.on_scan_reply(_scan_reply(first["scan_id"], "bad", "done"))
    waiting = plan_svc.timers[-1]
    assert waiting.delay == planner.s.estimate_timeout and not waiting.cancelled
    # proximity → localization and planner; the estimate → the planner
    (pkey, pmsg), = prox_svc.of("rfc.proximity")
    loc.on_proximity(pmsg, pkey)
    planner.on_proximity(pmsg, pkey)
    assert len(plan_svc.requests) == 1  # the proximity alone does not decide: a camera system may still see it
    (ekey, est), = loc_svc.of("rfc.estimate")
    assert ekey == "rfc/youbot/estimate/table_leg_3" and est["sweep_id"] == "bad"
    assert est["status"] == "invalid" and "at least 3" in est["message"] and loc.unplaced == 1
    planner.on_estimate(est, ekey)
    # the next scan is asked for at once: the estimate timeout was cancelled, never run
    assert len(plan_svc.requests) == 2 and waiting.cancelled
    _, again, _ = plan_svc.requests[-1]
    assert again["plan"]["passes"] == 4  # the coarse scan after one that placed no part tag: all four sides
    retry = [m.body for _, m in plan_svc.of("rfc.task.state") if m["event"] == "retry"]
    assert retry and "invalid" in retry[-1]["message"] and "at least 3" in retry[-1]["message"]
    assert planner.task.lost == 1 and planner.retries == 0


def test_where_one_pass_alone_read_the_part_goes_with_the_unplaced_scan_to_the_planner(demo_scan):
    """multitrack leaves out a tag focused by one pass alone but keeps its focus: the proximity sends
    it as the unplaced scan's ``one_pass`` (v4), the localization passes it on with the invalid
    estimate (v2) and keeps it out of the fusion, the planner gets it with the observation."""
    from rfcompass.localization.service import LocalizationNode
    from rfcompass.localization.service import Settings as LocSettings

    p1, p2 = (next(t.epc for t in PART.tags if t.id == i) for i in ("P1", "P2"))

    class OnePass:
        name = "stub"
        partial_sweeps = True

        def __init__(self, focus):
            self.focus = focus

        def joint(self, sweeps, object_tags, robot_tags):
            self.left_out = {e: "focused in 1 of the 2 passes that read it" for e in object_tags}
            self.one_pass_focus = dict(self.focus)
            return np.full((len(object_tags), len(robot_tags)), np.nan)

    node, svc = _proximity_node(one_pass_sigma_deg=20.0)
    node.method_for = lambda robot: OnePass({p1: (2.0, 1.0), p2: (2.2, 1.4), "not-a-part-tag": (9.0, 9.0)})
    for m in _sweep_messages(demo_scan[0], "far"):
        node.on_sweep(m, "rfc/reader/sweep")
    (pkey, pmsg), = svc.of("rfc.proximity")
    assert pmsg.version == 4 and pmsg["status"] == "unplaced" and "1 of the 2 passes" in pmsg["message"]
    assert pmsg["one_pass"] == pytest.approx({"x": 2.1, "y": 1.2, "bearing_sigma": math.radians(20.0), "tags": 2})
    assert node.one_pass_sent == 1
    loc_svc = WireService()
    loc = LocalizationNode(loc_svc, LocSettings(), CAT)
    loc.on_proximity(pmsg, pkey)
    (ekey, est), = loc_svc.of("rfc.estimate")
    assert est.version == 2 and est["status"] == "invalid" and est["one_pass"] == pmsg["one_pass"]
    assert not loc.sightings.get(("youbot", PART.name))  # not a fix: nothing fused
    planner, plan_svc = _planner()
    (_, first, _), = plan_svc.requests
    planner.on_scan_reply(_scan_reply(first["scan_id"], "far", "accepted"))
    seen = []
    planner.task.on_observation = lambda obs, f=planner.task.on_observation: (seen.append(obs), f(obs))[1]
    planner.on_proximity(pmsg, pkey)
    planner.on_estimate(est, ekey)
    assert seen and seen[0].estimate is None and seen[0].one_pass == pytest.approx((2.1, 1.2))
    # without a focus the unplaced message carries none
    node, svc = _proximity_node()
    node.method_for = lambda robot: OnePass({})
    for m in _sweep_messages(demo_scan[0], "none"):
        node.on_sweep(m, "rfc/reader/sweep")
    (_, pmsg), = svc.of("rfc.proximity")
    assert pmsg["status"] == "unplaced" and "one_pass" not in pmsg.body
    with pytest.raises(ConfigError, match="one_pass_sigma_deg"):
        _proximity_node(one_pass_sigma_deg=0.0)


def test_multitrack_keeps_the_focus_of_a_tag_one_pass_alone_read(demo_scan):
    """The demo's scan with one pass only: its part tags are left out (the passes do not cross) and
    their one-pass focuses kept, beside the robot's tags' reach."""
    from rfcompass.proximity import proximity_matrix

    sweeps, _, _ = demo_scan
    node, _ = _proximity_node()
    mt = node.method_for("youbot")
    part = [t.epc for t in PART.tags]
    base = [t.epc for t in ROBOT.tags if t.body == "base"]
    with pytest.raises(InputError, match="none of the object tags"):
        proximity_matrix(sweeps[:1], part, base, method=mt)
    assert mt.one_pass_focus and set(mt.one_pass_focus) <= set(part)
    assert all(np.hypot(*p) > 0.5 for p in mt.one_pass_focus.values())


# -- scans whose sweeps come slowly -----------------------------------------------------------------
class Placed:
    """A stand-in method: every tag placed, 0.5 m from every robot tag (what is computed does not matter here)."""

    name = "stub"
    partial_sweeps = True

    def __init__(self):
        self.left_out: dict = {}
        self.calls: list[int] = []  # sweeps per computation

    def joint(self, sweeps, object_tags, robot_tags):
        self.calls.append(len(sweeps))
        return np.full((len(object_tags), len(robot_tags)), 0.5)


def test_a_scan_whose_sweeps_come_slowly_is_computed_once_with_all_of_them(demo_scan, monkeypatch):
    """The group timeout runs from the latest sweep: sweeps 15 s apart (20 s timeout) make one scan;
    a sweep of a scan that was computed without it is dropped and counted, not computed alone."""
    from rfcompass.proximity import service

    clock = [0.0]
    monkeypatch.setattr(service.time, "monotonic", lambda: clock[0])
    node, svc = _proximity_node()
    stub = Placed()
    node.method_for = lambda robot: stub
    slow = _sweep_messages(demo_scan[0], "slow")
    for i, m in enumerate(slow):
        clock[0] = 15.0 * i
        node.flush()
        node.on_sweep(m, "rfc/reader/sweep")
    assert stub.calls == [4] and [m["sweep_id"] for _, m in svc.of("rfc.proximity")] == ["slow"]
    # three sweeps, then a gap longer than the timeout: computed from three; the fourth comes late
    gap = _sweep_messages(demo_scan[0], "gap")
    for m in gap[:3]:
        node.on_sweep(m, "rfc/reader/sweep")
    clock[0] += 21.0
    node.flush()
    node.on_sweep(gap[3], "rfc/reader/sweep")
    clock[0] += 60.0
    node.flush()
    assert stub.calls == [4, 3] and [m["sweep_id"] for _, m in svc.of("rfc.proximity")] == ["slow", "gap"]
    assert node.late_sweeps == 1


def test_the_planner_waits_for_the_estimate_while_the_scans_sweeps_still_come(demo_scan):
    planner, svc = _planner()
    (_, first, _), = svc.requests
    planner.on_scan_reply(_scan_reply(first["scan_id"], "late", "accepted"))
    planner.on_scan_reply(_scan_reply(first["scan_id"], "late", "done"))
    sweeps = _sweep_messages(demo_scan[0], "late")
    timers = []
    for m in sweeps:
        planner.on_sweep(m, "rfc/reader/sweep")  # each one after the reader said "done"
        timers.append(svc.timers[-1])
    # each sweep restarted the estimate's wait; only the latest runs
    assert len({id(t) for t in timers}) == len(sweeps) and all(t.cancelled for t in timers[:-1])
    assert timers[-1].delay == planner.s.estimate_timeout and not timers[-1].cancelled
    # a sweep of another scan does not
    other = _sweep_messages(demo_scan[0][:1], "other")[0]
    planner.on_sweep(other, "rfc/reader/sweep")
    assert svc.timers[-1] is timers[-1] and not timers[-1].cancelled


def test_a_scan_whose_other_passes_never_come_and_that_read_none_of_the_part_is_acted_on_not_retried(demo_scan):
    """The sensing drops a pass that read no tag often enough (no sweep), so a scan far from the part
    may bring 3 of its 4 sweeps, none with the part's tags, and no stage will place the part from
    them: when the estimate's wait runs out, the task is told the scan read none of the part (as
    when all the sweeps come without it: the informed policy explores from there), not a timeout to
    scan the same again — four of those in a row ended navigation runs ("no estimate after 4 scans
    in a row timed out")."""
    planner, svc = _planner()
    (_, first, _), = svc.requests
    planner.on_scan_reply(_scan_reply(first["scan_id"], "far", "accepted"))
    planner.on_scan_reply(_scan_reply(first["scan_id"], "far", "done"))
    robot_epcs = {t.epc for t in ROBOT.tags}
    sweeps = [_keep(sw, robot_epcs) for sw in demo_scan[0]]
    assert len(sweeps) == 4
    for m in _sweep_messages(sweeps, "far")[:3]:  # the fourth pass read nothing often enough
        planner.on_sweep(m, "rfc/reader/sweep")
    timer = svc.timers[-1]
    assert timer.delay == planner.s.estimate_timeout and not timer.cancelled
    before = len(svc.requests)
    timer.fn()
    states = [m for _, m in svc.of("rfc.task.state")]
    said = states[-1]["message"]
    assert "did not see the part's tags (3 of its 4 passes came" in said, said
    assert planner.retries == 0 and planner.missing_sweeps == 1
    assert len(svc.requests) == before + 1  # the task's next scan, asked at once
    # a scan of which no sweep came at all is still a timeout, counted
    (_, nxt, _) = svc.requests[-1]
    planner.on_scan_reply(_scan_reply(nxt["scan_id"], "none", "done"))
    svc.timers[-1].fn()
    assert planner.retries == 1 and planner.missing_sweeps == 1


def _empty(sweep):
    """What tag_sensing publishes for a pass that kept no tag: no rows, the track's antenna positions."""
    from rfcompass.tag_sensing.sweep import Sweep

    return Sweep((), sweep.antenna_xyz, np.zeros((0, sweep.n_positions), complex), sweep.frequency_hz,
                 sweep_id=sweep.sweep_id, frame=sweep.frame, t_start_us=sweep.t_start_us, t_end_us=sweep.t_end_us,
                 dropped={t.epc: "12 reads < min_reads 40" for t in ROBOT.tags[:2]})


def test_an_empty_sweep_completes_its_scan_at_once_for_the_proximity_and_the_planner(demo_scan, monkeypatch):
    """A pass that kept no tag comes as an empty sweep (tag_sensing): the proximity stage computes the
    scan from the other three at once, not after its group timeout, and leaves the empty one out; the
    planner, the scan's other sweeps far from the part, tells the task the scan read none of it at once,
    not after its 30 s estimate timeout (a four-sided scan far from the part used to cost that)."""
    from rfcompass.proximity import service

    clock = [0.0]
    monkeypatch.setattr(service.time, "monotonic", lambda: clock[0])
    node, svc = _proximity_node()
    stub = Placed()
    node.method_for = lambda robot: stub
    msgs = _sweep_messages([*demo_scan[0][:3], _empty(demo_scan[0][3])], "e")
    assert list(msgs[3]["epcs"]) == [] and msgs[3]["dropped"]  # valid rfc.sweep v2 on the wire
    for m in msgs:
        node.on_sweep(m, "rfc/reader/sweep")
    assert stub.calls == [3] and [m["sweep_id"] for _, m in svc.of("rfc.proximity")] == ["e"]
    # the planner: three sweeps with only the robot's tags, and the empty one
    planner, psvc = _planner()
    (_, first, _), = psvc.requests
    planner.on_scan_reply(_scan_reply(first["scan_id"], "far", "accepted"))
    planner.on_scan_reply(_scan_reply(first["scan_id"], "far", "done"))
    robot_epcs = {t.epc for t in ROBOT.tags}
    far = [_keep(sw, robot_epcs) for sw in demo_scan[0][:3]] + [_empty(demo_scan[0][3])]
    before = len(psvc.requests)
    for m in _sweep_messages(far, "far"):
        planner.on_sweep(m, "rfc/reader/sweep")
    said = [m for _, m in psvc.of("rfc.task.state")][-1]["message"]
    assert "did not see the part's tags (1 of its 4 passes read no tag often enough)" in said, said
    assert len(psvc.requests) == before + 1  # the next scan, asked without waiting for a timer
    assert planner.retries == 0 and planner.missing_sweeps == 0
