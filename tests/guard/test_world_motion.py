"""The world's motions through the guard, in steps, cut short by the e-stop and the dead man (in process).

The world node runs with a stand-in for the service runtime whose timers are driven by hand, so
an e-stop can be delivered between two given steps of a motion: deterministic, no Zenoh.
"""

from __future__ import annotations

import itertools
import math
import time

import pytest

from rfcompass.catalog.model import default_catalog
from rfcompass.core.errors import InputError
from rfcompass.mesh.codec import Message
from rfcompass.world.service import Settings as WorldSettings
from rfcompass.world.service import WorldNode

CAT = default_catalog()
PLANNER = "rfc/svc/planner/main"





def _cmd(seq, action="move_base", stamp_ns=None, task="t1", **target):
    t = {"x": 0.0, "y": 0.0, "yaw": 0.0, **target}
    body = {"cmd_id": f"{task}-cmd{seq}", "robot": "youbot", "task_id": task, "seq": seq, "action": action,
            "target": t}
    return Message("rfc.cmd", 2, time.time_ns() if stamp_ns is None else stamp_ns, "youbot/base", body)


def _estop(action="stop"):
    return Message("rfc.estop", 1, time.time_ns(), "", {"estop_id": "e1", "robot": "youbot", "action": action,
                                                         "reason": "test"})


def _send(node, msg):
    try:
        node.on_cmd(msg, "rfc/youbot/cmd")
    except InputError as exc:
        return getattr(exc, "code", None)
    return None


def test_refused_commands_do_not_move_the_robot_and_are_counted(stepped_world):
    svc, node = stepped_world()
    rob = node.world.robot
    start, odom0, clock0 = rob.base2world, rob.base2odom, node.now_ns()
    # a recording of a task's first command, played back 3 s later
    assert _send(node, _cmd(1, x=0.3, stamp_ns=time.time_ns() - 3_000_000_000)) == "stale"
    assert svc.pump() == 0 and rob.base2world == start
    assert _send(node, _cmd(1, x=0.3)) is None
    while svc.pump():
        pass
    moved = rob.base2world
    assert math.hypot(moved.x - start.x, moved.y - start.y) > 0.25
    after = (rob.base2world, rob.base2odom, rob.hand2base)
    refused = {
        "replay": _cmd(1, x=0.3),                                      # the same command again
        "out_of_sequence": _cmd(0, x=0.3),
        "not_active_task": _cmd(7, x=0.3, task="intruder"),
        "outside_envelope": _cmd(8, x=3.0),
    }
    for code, msg in refused.items():
        assert _send(node, msg) == code, code
        assert svc.pump() == 0  # nothing was started
    hand = _cmd(9, action="move_hand", x=0.95)
    assert _send(node, hand) == "outside_envelope"
    assert (rob.base2world, rob.base2odom, rob.hand2base) == after
    st = node.guard.status()
    assert st["accepted"] == 1 and node.executed == 1
    assert st["refused"] == {"replay": 1, "out_of_sequence": 1, "stale": 1, "not_active_task": 1,
                             "outside_envelope": 2}
    rejected = [b for b in svc.states() if b["state"] == "rejected"]
    assert [b["code"] for b in rejected] == ["stale", *refused, "outside_envelope"]
    assert all(b["message"] for b in rejected)
    assert odom0 != rob.base2odom and node.now_ns() > clock0


def test_a_motion_advances_in_steps_of_at_most_20_ms(stepped_world):
    svc, node = stepped_world()
    t0 = node.now_ns()
    svc.published.clear()                            # the wheel's first message, at the start
    _send(node, _cmd(1, x=0.6))                      # 2 s at 0.3 m/s
    assert svc.states()[-1]["state"] == "accepted"
    motion = node.active[1]
    took = []
    step = motion.step
    motion.step = lambda dt: (lambda r: took.append(r[1]) or r)(step(dt))
    while svc.pump():
        pass
    assert len(took) >= 99 and max(took) <= 0.02 and sum(took) == pytest.approx(2.0 - 0.02)
    # the robots' clock spent on the base's move (its first step came before the count above), as the status says
    assert node.busy["base"] == pytest.approx(2.0) and node.busy["hand"] == node.busy["passes"] == 0.0
    assert svc.states()[-1]["state"] == "done"
    wheel = [b for _k, s, b, _t in svc.published if s == "rfc.wheel"]
    stamps = [int(t) for b in wheel for t in b["t_ns"]]
    gaps = [b - a for a, b in itertools.pairwise(stamps)]
    # the encoders sample every 1/wheel_rate = 50 ms of motion, in whole 20 ms steps: 60 ms
    assert max(gaps) <= 65_000_000 and sorted(gaps)[len(gaps) // 2] == pytest.approx(60_000_000, abs=1_000_000)
    assert len(wheel) <= 2.0 / node.s.wheel_period + 1  # one message per wheel_period, not one per step
    assert (node.now_ns() - t0) / 1e9 >= 2.0 - 1e-6
    dx = sum(float(d[0]) for b in wheel for d in b["delta"])
    assert dx == pytest.approx(0.6, abs=1e-9)      # the encoders report the commanded motion


@pytest.mark.parametrize("cut", ["estop", "dead_man"])
def test_a_motion_cut_short_stops_within_one_step_where_it_got_to(cut, stepped_world):
    svc, node = stepped_world()
    rob = node.world.robot
    start, odom0 = rob.base2world, rob.base2odom
    _send(node, _cmd(1, x=1.2))                     # 4 s of motion
    svc.pump(60)                                     # 1.2 s of it
    before = node.now_ns()
    if cut == "estop":
        node.on_estop(_estop(), "rfc/youbot/estop")
    else:
        node.on_planner_token(PLANNER, False)
    stopped_at = (rob.base2world, rob.base2odom)
    svc.pump(10)
    assert (rob.base2world, rob.base2odom) == stopped_at  # no step after the stop
    final = svc.states()[-1]
    assert final["state"] == "stopped" and final["code"] == ("estop" if cut == "estop" else "no_planner")
    assert (node.now_ns() - before) / 1e9 <= 0.1    # in the world's clock
    if cut == "estop":
        assert node.last_estop["cut_motion"] and node.last_estop["sim_latency_s"] <= 0.1
        first = dict(node.last_estop)
        node.on_estop(_estop(), "rfc/youbot/estop")  # the same stop again (sent until confirmed): no change
        assert node.last_estop == first
    went = math.hypot(rob.base2world.x - start.x, rob.base2world.y - start.y)
    odom = math.hypot(rob.base2odom.x - odom0.x, rob.base2odom.y - odom0.y)
    assert 0.3 < went < 0.45                         # about 1.2 s at 0.3 m/s, not the 1.2 m asked
    assert 1.0 < node.busy["base"] < 1.5             # the motion's time until the stop, not the 4 s planned
    assert odom == pytest.approx(0.36, abs=0.021)
    assert abs(went - odom) < 0.03                   # truth and odometry agree (up to the slip)
    wheel = [b for _k, s, b, _t in svc.published if s == "rfc.wheel"]
    assert sum(float(d[0]) for b in wheel for d in b["delta"]) == pytest.approx(odom, abs=1e-9)
    # no new motion until the e-stop is released / a planner is back
    assert _send(node, _cmd(2, x=0.1)) == ("estop" if cut == "estop" else "no_planner")
    if cut == "estop":
        node.on_estop(_estop("release"), "rfc/youbot/estop")
    else:
        node.on_planner_token(PLANNER, True)
    assert _send(node, _cmd(3, x=0.1)) is None
    while svc.pump():
        pass
    assert svc.states()[-1]["state"] == "done"


def test_a_grasp_cut_short_grasps_nothing(stepped_world):
    svc, node = stepped_world()
    _send(node, _cmd(1, action="grasp", x=0.5, y=0.1))
    svc.pump(5)
    node.on_estop(_estop(), "rfc/youbot/estop")
    final = svc.states()[-1]
    assert final["state"] == "stopped" and final["grasped"] is False
    assert node.grasps == {"ok": 0, "failed": 0} and node.holding is None


def test_no_motion_without_a_planner(stepped_world):
    s = WorldSettings(seed=3, distance=2.0)
    svc = stepped_world.service()
    node = WorldNode(svc, s, CAT, background=False)
    assert _send(node, _cmd(1, x=0.1)) == "no_planner"


def test_the_arm_state_comes_at_its_rate_while_the_arm_stands_not_during_a_motion(stepped_world):
    """A proximity service started after the world learns where the hand is from the steady
    ``rfc.arm`` (the multitrack's hand references); during a motion the tick sends nothing."""
    svc, node = stepped_world()
    arms = lambda: [b for _k, s, b, _t in svc.published if s == "rfc.arm"]  # noqa: E731
    n = len(arms())
    node.arm_tick()
    assert len(arms()) == n + 1 and arms()[-1]["moving"] is False
    assert _send(node, _cmd(1, action="move_hand", x=0.5, y=0.1)) is None
    assert node.active is not None
    node.arm_tick()
    assert len(arms()) == n + 1
    while svc.pump():
        pass
    assert node.active is None and abs(arms()[-1]["hand"]["y"] - 0.1) < 1e-9
    with pytest.raises(Exception, match="arm_period"):
        WorldSettings(arm_period=-1.0).check()


def test_the_encoders_sample_the_same_motion_alike_on_a_slow_machine(stepped_world):
    # the world's clock runs on with the wall while a loaded machine is late with a step; the
    # encoders must sample by the motion's own time, or the odometry (whose covariance grows with
    # the square of each sample's length) differs from run to run
    def wheel_of_a_move(late_ns):
        svc, node = stepped_world()
        if late_ns:
            wall = node.clock._wall
            extra = itertools.count()
            node.clock._wall = lambda: wall() + late_ns * next(extra)  # each reading later by late_ns
        svc.published.clear()
        _send(node, _cmd(1, x=0.45, yaw=0.3))
        while svc.pump():
            pass
        assert svc.states()[-1]["state"] == "done"
        wheel = [b for _k, s, b, _t in svc.published if s == "rfc.wheel"]
        t = [int(v) for b in wheel for v in b["t_ns"]]
        return [[float(x) for x in d] for b in wheel for d in b["delta"]], [v - t[0] for v in t]

    deltas, stamps = wheel_of_a_move(0)
    late, late_stamps = wheel_of_a_move(30_000_000)  # 30 ms late at every reading: slower than the 20 ms steps
    assert len(deltas) > 10
    assert late == deltas and late_stamps == stamps
