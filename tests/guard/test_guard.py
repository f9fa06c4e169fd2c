"""The motion guard on its own: sequence, replay, staleness, envelope, e-stop and dead man (pure, no Zenoh)."""

from __future__ import annotations

import math

import pytest

from rfcompass.core.errors import ConfigError
from rfcompass.core.frames import Rigid2
from rfcompass.guard import GuardSettings, MotionGuard

S = 1_000_000_000
NOW = 1_800_000_000 * S
HOME = Rigid2.identity()


def cmd(seq, task="t1", action="move_base", x=0.5, y=0.0, yaw=0.0, **extra):
    return {"cmd_id": f"{task}-{seq}", "robot": "youbot", "task_id": task, "seq": seq, "action": action,
            "target": {"x": x, "y": y, "yaw": yaw}, **extra}


@pytest.fixture
def guard():
    g = MotionGuard(GuardSettings(), arm_mount=(0.15, 0.0), reach=0.655)
    g.planner(1)
    return g


def test_a_task_s_commands_in_order_pass_and_each_refusal_has_its_code(guard):
    assert guard.check(cmd(1), NOW, NOW, HOME).ok
    assert guard.check(cmd(2), NOW + 1, NOW, HOME).ok
    assert guard.check(cmd(2), NOW + 2, NOW, HOME).code == "replay"
    assert guard.check(cmd(1), NOW + 3, NOW, HOME).code == "out_of_sequence"
    assert guard.check(cmd(4), NOW - S, NOW, HOME).code == "out_of_sequence"  # older than its predecessor
    assert guard.check(cmd(3, x=3.0), NOW + 2, NOW, HOME).code == "outside_envelope"
    assert guard.check(cmd(3), NOW + 3, NOW, HOME).code == "replay"  # the refused one counts as received
    assert guard.check(cmd(5, task="other"), NOW + 4, NOW, HOME).code == "not_active_task"
    assert guard.check(cmd(6), NOW + 5, NOW + 5 + 3 * S, HOME).code == "stale"
    assert guard.check(cmd(7), NOW + 10 * S, NOW, HOME).code == "stale"  # from the future
    assert guard.check(cmd(8), NOW + 6, NOW + 6, HOME).ok  # gaps are fine
    assert guard.status()["accepted"] == 3
    assert guard.status()["refused"] == {"replay": 2, "out_of_sequence": 2, "not_active_task": 1, "stale": 2,
                                         "outside_envelope": 1}


def test_a_new_task_starts_with_seq_1_stamped_after_the_last_command(guard):
    assert guard.check(cmd(1), NOW, NOW, HOME).ok
    assert guard.check(cmd(2, task="t2"), NOW + 1, NOW, HOME).code == "not_active_task"
    assert guard.check(cmd(1, task="t2"), NOW - 1, NOW, HOME).code == "not_active_task"  # the old one replayed
    assert guard.check(cmd(1, task="t2"), NOW + 1, NOW, HOME).ok
    assert guard.check(cmd(3), NOW + 2, NOW, HOME).code == "not_active_task"  # t1 is over


def test_a_new_task_outside_the_envelope_does_not_take_over(guard):
    assert guard.check(cmd(1), NOW, NOW, HOME).ok
    assert guard.check(cmd(1, task="t2", x=40.0), NOW + 1, NOW, HOME).code == "outside_envelope"
    assert guard.check(cmd(2), NOW + 2, NOW, HOME).ok  # t1 goes on


def test_a_v1_command_without_task_is_refused(guard):
    old = {"cmd_id": "x", "robot": "youbot", "action": "move_base", "target": {"x": 0.1, "y": 0.0, "yaw": 0.0}}
    assert guard.check(old, NOW, NOW, HOME).code == "not_active_task"


@pytest.mark.parametrize("command", [
    cmd(1, x=2.5),                                      # a longer step than 2 m
    cmd(1, yaw=3.5),                                    # more than a half turn
    cmd(1, speed=0.9),                                  # faster than 0.5 m/s
    cmd(1, turn_speed=2.0),
    cmd(1, action="move_hand", x=0.9),                  # beyond the arm's reach
    cmd(1, action="grasp", x=0.5, y=0.6),
    cmd(1, action="move_hand", x=0.4, speed=1.0),
])
def test_outside_the_envelope(guard, command):
    v = guard.check(command, NOW, NOW, HOME)
    assert v.code == "outside_envelope" and v.reason


def test_workspace_in_the_odometry_frame(guard):
    far = Rigid2(9.5, 0.0, 0.0)
    assert guard.check(cmd(1, x=-1.0), NOW, NOW, far).ok
    assert guard.check(cmd(2, x=1.0), NOW, NOW, far).code == "outside_envelope"  # 10.5 m from the start
    boxed = MotionGuard(GuardSettings(workspace=(-1.0, -1.0, 1.0, 1.0)))
    boxed.planner(1)
    assert boxed.check(cmd(1, x=0.5, y=0.5), NOW, NOW, HOME).ok
    assert boxed.check(cmd(2, x=1.5), NOW, NOW, HOME).code == "outside_envelope"


def test_estop_and_dead_man_refuse_motion_but_not_stop(guard):
    guard.estop("test")
    assert guard.check(cmd(1), NOW, NOW, HOME).code == "estop"
    assert guard.check(cmd(2, action="stop"), NOW, NOW, HOME).ok
    assert not guard.may_move
    guard.release()
    assert guard.check(cmd(3), NOW, NOW, HOME).ok
    guard.planner(0)
    assert not guard.may_move and guard.check(cmd(4), NOW, NOW, HOME).code == "no_planner"
    guard.planner(1)
    assert guard.check(cmd(5), NOW + 1, NOW, HOME).ok


def test_settings_checked():
    with pytest.raises(ConfigError, match="max_step"):
        GuardSettings(max_step=0)
    with pytest.raises(ConfigError, match="workspace"):
        GuardSettings(workspace=(1.0, 0.0, 0.0, 1.0))
    g = MotionGuard(GuardSettings(max_speed=0.2))
    with pytest.raises(ConfigError, match="speed"):
        g.check_speeds(0.3, 0.5, 0.1)
    assert math.isclose(GuardSettings().max_age, 2.0)
