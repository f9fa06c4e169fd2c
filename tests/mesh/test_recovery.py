"""State after a restart, in process (no mesh): the router's keeper, the planner taking its task up,
the odometry continuing from its kept pose."""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest

from rfcompass.catalog.model import default_catalog
from rfcompass.core.frames import Rigid2
from rfcompass.mesh import codec, keys
from rfcompass.mesh.keeper import Keeper
from rfcompass.odometry.service import OdometryNode
from rfcompass.odometry.service import Settings as OdometrySettings
from rfcompass.planner.fetch import Finish, MoveHand, Scan
from rfcompass.planner.service import PlannerNode
from rfcompass.planner.service import Settings as PlannerSettings

pytest.importorskip("zenoh")

CAT = default_catalog()


class FakeService:
    """What the planner needs of a Service: publications and requests recorded, timers kept."""

    def __init__(self):
        self.published: list[tuple[str, str, dict]] = []
        self.requests: list[tuple[str, dict]] = []
        self.log = SimpleNamespace(warning=lambda *a, **k: None, info=lambda *a, **k: None)
        self.state = ""

    def publish(self, key, schema, body, *, frame="", stamp_ns=None):
        codec.encode(schema, body, frame=frame, stamp_ns=stamp_ns)  # what goes out validates
        self.published.append((key, schema, body))

    def request(self, selector, on_reply, *, schema=None, body=None, **kw):
        self.requests.append((selector, body))

    def call_later(self, delay, fn):
        return SimpleNamespace(cancel=lambda: None)

    def set_state(self, state):
        self.state = state

    def states(self):
        return [b for _, s, b in self.published if s == "rfc.task.state"]


ARM = {"moving": False, "gripper": "open", "holding": None}


def msg(schema, body, frame="", stamp_ns=None):
    return codec.decode(codec.encode(schema, body, frame=frame, stamp_ns=stamp_ns))


def planner(**settings):
    svc = FakeService()
    node = PlannerNode(svc, PlannerSettings(**settings), CAT)
    node.alive = set(node.s.requires)
    return svc, node


def running_state(svc, node) -> codec.Message:
    """A task that sent three commands: its latest kept state."""
    node.on_task(SimpleNamespace(msg=SimpleNamespace(body={"task_id": "t1", "action": "fetch", "part": "table_leg_3"}),
                                 reply=lambda *a, **k: None))
    node.task.phase = "positioning"
    node.task.step, node.task.scans = 4, 5
    node.cmd_seq = 3
    node.publish_state("command", "hand to ...")
    return msg("rfc.task.state", svc.states()[-1], frame="youbot/base")


def test_keeper_keeps_the_latest_per_key_and_answers_wildcards():
    k = Keeper(keys.KEPT)
    arm = {"robot": "youbot", "hand": {"x": 0.4, "y": 0.0, "yaw": 0.0}, **ARM}
    k.on_msg(msg("rfc.arm", arm, "youbot/base", 20), "rfc/youbot/arm")
    k.on_msg(msg("rfc.arm", {**arm, "hand": {"x": 0.1, "y": 0.0, "yaw": 0.0}}, "youbot/base", 10), "rfc/youbot/arm")
    k.on_msg(msg("rfc.arm", arm, "r2/base", 5), "rfc/r2/arm")
    assert k.latest["rfc/youbot/arm"]["hand"]["x"] == 0.4  # the older stamp came late: ignored
    assert [key for key, _ in k.matching("rfc/*/arm")] == ["rfc/r2/arm", "rfc/youbot/arm"]
    assert [key for key, _ in k.matching("rfc/youbot/arm")] == ["rfc/youbot/arm"]
    assert k.matching("rfc/youbot/odom") == []
    assert {s.name for s in keys.KEPT} == {"task_state", "odom", "arm", "estop"}


def test_keeper_takes_the_state_of_a_publisher_whose_clock_started_over_but_not_a_late_stop():
    # a simulated world restarted in the same cell: its clock starts behind the last world's, which ran
    # ahead of the wall clock while it acted; a kept state must not hold the old world for minutes
    k = Keeper(keys.KEPT)
    arm = {"robot": "youbot", "hand": {"x": 0.4, "y": 0.0, "yaw": 0.0}, **ARM}
    minute, now = 60_000_000_000, time.time_ns()
    ahead = now + 10 * minute  # the last world's clock, minutes ahead of ours when it stopped
    k.on_msg(msg("rfc.arm", arm, "youbot/base", ahead), "rfc/youbot/arm")
    k.on_msg(msg("rfc.arm", {**arm, "hand": {"x": 0.2, "y": 0.0, "yaw": 0.0}}, "youbot/base", ahead - 10**9),
             "rfc/youbot/arm")
    assert k.latest["rfc/youbot/arm"]["hand"]["x"] == 0.4  # a second older: came late
    k.on_msg(msg("rfc.arm", {**arm, "hand": {"x": 0.1, "y": 0.0, "yaw": 0.0}}, "youbot/base", now),
             "rfc/youbot/arm")
    assert k.latest["rfc/youbot/arm"]["hand"]["x"] == 0.1  # minutes older: the world started over
    # a message recovered minutes late, while the kept one is not in the future: still ignored
    k.on_msg(msg("rfc.arm", {**arm, "hand": {"x": 0.7, "y": 0.0, "yaw": 0.0}}, "youbot/base", now - 3 * minute),
             "rfc/youbot/arm")
    assert k.latest["rfc/youbot/arm"]["hand"]["x"] == 0.1
    release = {"robot": "youbot", "estop_id": "e1", "action": "release", "reason": "test"}
    k.on_msg(msg("rfc.estop", release, "", ahead), "rfc/youbot/estop")
    k.on_msg(msg("rfc.estop", {**release, "action": "stop"}, "", now), "rfc/youbot/estop")
    assert k.latest["rfc/youbot/estop"]["action"] == "release"  # a late stop never undoes a release


def test_restarted_planner_takes_the_task_up_and_continues_the_guards_sequence():
    svc, old = planner()
    kept = running_state(svc, old)
    svc2, new = planner()
    arm = msg("rfc.arm", {"robot": "youbot", "hand": {"x": 0.45, "y": 0.05, "yaw": 0.2}, **ARM},
              "youbot/base")
    assert new.recover(None, arm, kept, guard={"task_id": "t1", "last_seq": 2})
    assert (new.task_id, new.task.phase, new.task.step, new.cmd_seq) == ("t1", "positioning", 4, 3)
    assert new.hand.x == pytest.approx(0.45)
    assert isinstance(new.action, Scan) and new.action.plan and "fine" in new.action.why  # measures first
    assert [b["event"] for b in svc2.states()] == ["recovered"]
    assert svc2.requests and svc2.requests[0][0] == "rfc/reader/scan"
    assert not svc2.requests[0][1]["scan_id"].startswith("t1-scan")  # ids of its own, not the old planner's
    # a guard further on (the command went, its state did not come back): continue above it
    _, n2 = planner()
    n2.recover(None, None, kept, guard={"task_id": "t1", "last_seq": 7})
    assert n2.cmd_seq == 7
    # the guard holds none of this task's commands: start the sequence again (a new task's seq 1)
    _, n3 = planner()
    n3.recover(None, None, kept, guard={"task_id": None, "last_seq": 0})
    assert n3.cmd_seq == 0


def test_restarted_planner_leaves_ended_old_or_foreign_tasks_and_keeps_the_estop():
    svc, old = planner()
    kept = running_state(svc, old)
    old.finish(Finish(True, "grasped"))
    finished = msg("rfc.task.state", svc.states()[-1], frame="youbot/base")
    _, n = planner()
    assert not n.recover(None, None, finished) and n.task is None
    _, n = planner(resume_within=1.0)
    stale = msg("rfc.task.state", kept.body, frame="youbot/base", stamp_ns=time.time_ns() - int(5e9))
    assert not n.recover(None, None, stale)
    stop = msg("rfc.estop", {"robot": "youbot", "estop_id": "e1", "action": "stop", "reason": "test"})
    svc4, n = planner()
    assert n.recover(stop, None, kept)
    assert n.estopped and n.wait == ("deferred",) and not svc4.requests  # nothing sent while it holds


def test_odometry_continues_from_the_kept_pose():
    svc = FakeService()
    node = OdometryNode(svc, OdometrySettings())
    kept = msg("rfc.odom", {"robot": "youbot", "seq": 41, "pose": {"x": 1.5, "y": -0.2, "yaw": 0.3},
                            "covariance": np.diag([1e-3, 1e-3, 1e-4]), "travel": 2.0, "moving": False},
               "youbot/odom", 1_000)
    assert node.take_up(kept)
    node.on_wheel(msg("rfc.wheel", {"robot": "youbot", "seq": 1, "t_ns": np.array([2_000]),
                                    "delta": np.array([[0.1, 0.0, 0.0]])}, "youbot/base"), "rfc/youbot/wheel")
    _, _, b = svc.published[-1]
    assert b["seq"] == 42 and b["travel"] == pytest.approx(2.1) and b["pose"]["x"] > 1.5
    other = OdometryNode(FakeService(), OdometrySettings(robot="r2"))
    assert not other.take_up(kept)  # another robot's pose is not its own


def test_odometry_starts_over_when_the_robots_clock_did():
    # the kept pose is a previous world's, whose clock ran minutes ahead: the new world's wheel samples
    # are older; refusing them froze the odometry for the whole next fetch
    svc = FakeService()
    node = OdometryNode(svc, OdometrySettings())
    minute, now = 60_000_000_000, time.time_ns()
    kept = msg("rfc.odom", {"robot": "youbot", "seq": 41, "pose": {"x": 1.5, "y": -0.2, "yaw": 0.3},
                            "covariance": np.diag([1e-3, 1e-3, 1e-4]), "travel": 2.0, "moving": False},
               "youbot/odom", now + 10 * minute)

    def wheel(t_ns, dx):
        return msg("rfc.wheel", {"robot": "youbot", "seq": 0, "t_ns": np.array([t_ns]),
                                 "delta": np.array([[dx, 0.0, 0.0]])}, "youbot/base")

    assert node.take_up(kept)
    from rfcompass.mesh.runtime import Refused
    with pytest.raises(Refused, match="back in time"):
        node.on_wheel(wheel(now + 10 * minute - 10**9, 0.1), "rfc/youbot/wheel")  # a second older: came late
    node.on_wheel(wheel(now, 0.1), "rfc/youbot/wheel")
    _, _, b = svc.published[-1]
    assert b["pose"] == {"x": pytest.approx(0.1), "y": 0.0, "yaw": 0.0} and b["travel"] == pytest.approx(0.1)
    assert b["seq"] == 42 and node.restarted == 1  # its own sequence goes on
    with pytest.raises(Refused, match="back in time"):  # the pose is not in the future: a late sample
        node.on_wheel(wheel(now - 3 * minute, 0.1), "rfc/youbot/wheel")


def test_a_command_whose_outcome_was_lost_in_a_pause_is_followed_by_a_measurement():
    svc, node = planner()
    running_state(svc, node)
    node.action = MoveHand(Rigid2(0.5, 0.0, 0.0))
    node.wait = ("cmd", "t1-cmd3", node.action)
    node.on_token("rfc/svc/world/main", False)  # the router went: every token with it
    node.on_token("rfc/svc/world/main", True)
    assert node.cmd_interrupted and node.wait[0] == "cmd"
    n = len(svc.requests)
    node.on_cmd_timeout()  # no cmd/state came: not a failed task, a measurement
    assert node.task is not None and node.wait[0] == "scan" and len(svc.requests) == n + 1
    assert svc.states()[-1]["event"] == "retry" and "no outcome of t1-cmd3" in svc.states()[-1]["message"]


def test_a_planner_with_a_cell_counts_only_its_cells_services():
    _, node = planner(cell="cell2")
    node.alive = set()
    for service in node.s.requires:
        node.on_token(f"rfc/svc/{service}/main", True)  # another robot's cell
    assert node.missing() == set(node.s.requires)
    for service in node.s.requires:
        node.on_token(f"rfc/svc/{service}/cell2", True)
    assert node.missing() == set()
    _, anyone = planner()
    anyone.alive = set()
    anyone.on_token("rfc/svc/world/cell7", True)  # without a cell: any instance (one robot)
    assert "world" in anyone.alive


def test_a_task_whose_first_command_was_lost_starts_its_sequence_again_once():
    svc, node = planner()
    running_state(svc, node)
    node.cmd_seq = 4
    node.command(MoveHand(Rigid2(0.5, 0.0, 0.0)))
    cmd = [b for _, s, b in svc.published if s == "rfc.cmd"][-1]
    assert cmd["seq"] == 5

    def refuse(c, code="not_active_task"):
        node.on_cmd_state(msg("rfc.cmd.state", {
            "cmd_id": c["cmd_id"], "robot": "youbot", "action": c["action"], "state": "rejected",
            "message": "the active task is None", "hand": {"x": 0.5, "y": 0.0, "yaw": 0.0}, "grasped": None,
            "code": code}, "youbot/base"), "rfc/youbot/cmd/state")

    refuse(cmd)
    again = [b for _, s, b in svc.published if s == "rfc.cmd"][-1]
    assert again["seq"] == 1 and again["action"] == "move_hand" and node.resyncs == 1  # a new first command
    refuse(again)  # refused again: not a loop of restarts, a failed motion as before
    assert node.resyncs == 1 and [b for _, s, b in svc.published if s == "rfc.cmd"][-1] is again


def test_what_the_robot_sensed_of_a_missed_close_reaches_the_task():
    """The grasp's ``rfc.cmd.state`` ``code`` (``contact``: a pad came down on the part) is kept with
    the miss; a grasp that held has none; a refused close comes as not closed (its rfc.error code
    beside it, which the task does not keep as an outcome)."""
    from rfcompass.planner.fetch import CloseGripper

    svc, node = planner()
    running_state(svc, node)
    seen = []
    node.task.on_grasp_result = lambda success, closed=True, outcome=None: seen.append((success, closed, outcome)) \
        or Scan()
    for state, grasped, code in (("done", False, "contact"), ("done", True, None), ("rejected", None, "stale")):
        node.command(CloseGripper(Rigid2(0.5, 0.0, 0.0)))
        c = [b for _, s, b in svc.published if s == "rfc.cmd"][-1]
        node.on_cmd_state(msg("rfc.cmd.state", {
            "cmd_id": c["cmd_id"], "robot": "youbot", "action": c["action"], "state": state, "message": "m",
            "hand": {"x": 0.5, "y": 0.0, "yaw": 0.0}, "grasped": grasped, "code": code}, "youbot/base"),
            "rfc/youbot/cmd/state")
    assert seen == [(False, True, "contact"), (True, True, None), (False, False, "stale")]


def test_a_planner_that_missed_the_estop_learns_it_from_the_robot_and_the_release_from_the_router():
    """The e-stop is not recovered: its message may not reach the planner while the robot got it.
    The robot's refusal (code ``estop``) pauses the task; while it holds the planner asks the
    router's kept e-stop, and a kept release resumes it (measuring first). Nothing moves meanwhile."""
    svc, n = planner()
    running_state(svc, n)
    n.execute(MoveHand(Rigid2(0.5, 0.0, 0.0)))
    cmd_id = n.wait[1]
    sent = len(svc.published)
    hand = {"x": 0.5, "y": 0.0, "yaw": 0.0}
    n.on_cmd_state(msg("rfc.cmd.state", {"robot": "youbot", "cmd_id": cmd_id, "action": "move_hand",
                                         "state": "rejected", "code": "estop", "message": "the e-stop is engaged: test",
                                         "hand": hand, "grasped": False},
                       frame="youbot/base"), "rfc/youbot/cmd/state")
    assert n.estopped and n.estops_inferred == 1 and n.wait is None
    assert [b["event"] for b in svc.states()][-1] == "estop" and svc.states()[-1]["state"] == "paused"
    assert not [p for p in svc.published[sent:] if p[1] == "rfc.cmd"]  # nothing sent
    # while it holds, the kept e-stop is asked; a kept stop changes nothing, a kept release resumes
    asked = []
    svc.request = lambda selector, on_reply, **kw: asked.append((selector, on_reply, kw))
    n.poll_estop()
    n.poll_estop()  # one query at a time
    assert [a[0] for a in asked] == [keys.ESTOP.key(robot="youbot")]
    stop = msg("rfc.estop", {"robot": "youbot", "estop_id": "e1", "action": "stop", "reason": "test"})
    asked[0][1](SimpleNamespace(msg=stop))
    asked[0][2]["on_done"]()
    assert n.estopped
    n.poll_estop()
    release = msg("rfc.estop", {"robot": "youbot", "estop_id": "e2", "action": "release", "reason": "test"})
    asked[1][1](SimpleNamespace(msg=release))
    assert not n.estopped and n.estops_inferred == 2 and "released" in [b["event"] for b in svc.states()]
    assert asked[-1][0] == "rfc/reader/scan"  # it measures again before anything moves
    n.poll_estop()  # not stopped: nothing asked
    assert [a[0] for a in asked if a[0].endswith("/estop")] == [keys.ESTOP.key(robot="youbot")] * 2


def test_the_localizations_history_forgets_a_clock_that_started_over():
    # the router's kept arm of the last world, stamped minutes ahead: once the new world's clock reached
    # that stamp it passed for the latest hand pose, and the hand tags were placed where the last fetch
    # ended (cluttered_office 2004 after 2003: five attempts, where alone it made ten)
    from rfcompass.localization.service import History

    minute, now = 60_000_000_000, time.time_ns()
    h = History(16)
    h.add(now + 5 * minute, "last world's hand")
    h.add(now, "this world's hand")
    assert h.at(now + 6 * minute) == "this world's hand" and h.restarts == 1
    late = History(16)  # a sample that merely came late is kept in its place
    late.add(now, "b")
    late.add(now - minute, "a")
    assert late.at(now - 1) == "a" and late.at(now) == "b" and late.restarts == 0
