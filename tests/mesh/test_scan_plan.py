"""The world runner's scan plan and the proximity service with ``multitrack``, in process (no Zenoh)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from rfcompass.catalog.model import default_catalog
from rfcompass.core.errors import ConfigError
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
