"""The localization service's reach bound: while the planner positions the hand over a part, the
part's estimate stays within the arm's reach; outside that phase it is not bounded."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rfcompass.catalog.model import default_catalog
from rfcompass.core.frames import Rigid2
from rfcompass.localization.service import LocalizationNode, Settings
from rfcompass.mesh import keys
from rfcompass.mesh.codec import Message


class FakeService:
    """What the node needs of a service: ``publish`` (recorded)."""

    def __init__(self):
        self.published: list[tuple[str, str, dict]] = []

    def publish(self, key, schema, body, frame=None, stamp_ns=None):
        self.published.append((key, schema, body))


def proximity_msg(robot, part, pose: Rigid2, sweep_id: str, stamp_ns: int) -> Message:
    """True distances of the part at ``pose`` (base frame) to the robot's tags at their default places."""
    tags = robot.tag_positions()
    ptags = part.tag_positions()
    world = {k: pose.apply(np.array(v)) for k, v in ptags.items()}
    d = np.array([[math.dist(world[o], tags[r]) for r in tags] for o in ptags])
    return Message("rfc.proximity", 1, stamp_ns, f"{robot.name}/base",
                   {"sweep_id": sweep_id, "robot": robot.name, "part": part.name, "object_tags": list(ptags),
                    "robot_tags": list(tags), "distance": d})


def state_msg(part: str, state: str) -> Message:
    return Message("rfc.task.state", 1, 0, "youbot/base", {"part": part, "state": state})


def _bearing(xy) -> float:
    return math.atan2(xy[1], xy[0])


@pytest.mark.parametrize("estimator", ["comparisons", "ranges"])
def test_estimates_are_bounded_by_the_arm_reach_only_while_positioning(estimator):
    cat = default_catalog()
    robot, part = cat.robot("youbot"), cat.part("table_leg_1")
    svc = FakeService()
    node = LocalizationNode(svc, Settings(fusion="window", engine={"estimator": estimator}), cat)
    prox_key = keys.PROXIMITY.key("rfc", robot="youbot", part=part.name)
    state_key = keys.TASK_STATE.key("rfc", robot="youbot")
    far = Rigid2(3.0, 0.8, 0.4)  # well beyond the arm: navigation would drive towards it

    def estimate(sweep_id, stamp):
        node.on_proximity(proximity_msg(robot, part, far, sweep_id, stamp), prox_key)
        body = svc.published[-1][2]
        assert body["status"] == "ok", body
        return np.array([body["x"], body["y"]])

    def towards_the_part(xy):
        # comparisons alone bound the direction, not the range, at 3 m (a cone out to max_range:
        # its centre lies 4.2 m beyond the part, 4.3° off its bearing); the fit to the distances
        # lands on it (measured 0 mm)
        assert abs(math.remainder(_bearing(xy) - _bearing((far.x, far.y)), 2 * math.pi)) < math.radians(10), xy
        if estimator == "ranges":
            assert math.dist(xy, (far.x, far.y)) < 0.02, xy

    (mx, my), reach = robot.arm_mount, robot.arm_reach
    free = estimate("s1", 1)
    assert abs(free[0] - mx) > reach  # unbounded: the estimate follows the measurements out
    towards_the_part(free)

    node.on_task_state(state_msg(part.name, "positioning"), state_key)
    bounded = estimate("s2", 2)
    assert abs(bounded[0] - mx) <= reach + 1e-9 and abs(bounded[1] - my) <= reach + 1e-9
    # the box cuts the region; the estimate stays on the part's side (measured at 11°, the part at 15°)
    assert bounded[0] > mx
    assert abs(math.remainder(_bearing(bounded) - _bearing((far.x, far.y)), 2 * math.pi)) < math.radians(10)

    node.on_task_state(state_msg(part.name, "navigating"), state_key)
    again = estimate("s3", 3)
    assert abs(again[0] - mx) > reach
    towards_the_part(again)


def test_reach_bound_can_be_turned_off():
    # the node still notes the phase (the task fusion's ``near``), but the estimate is not bounded
    cat = default_catalog()
    robot, part = cat.robot("youbot"), cat.part("table_leg_1")
    svc = FakeService()
    node = LocalizationNode(svc, Settings(fusion="window", reach_bound=False, engine={"estimator": "ranges"}), cat)
    node.on_task_state(state_msg(part.name, "positioning"), keys.TASK_STATE.key("rfc", robot="youbot"))
    assert node.in_reach == {part.name}
    far = Rigid2(3.0, 0.8, 0.4)
    prox_key = keys.PROXIMITY.key("rfc", robot="youbot", part=part.name)
    node.on_proximity(proximity_msg(robot, part, far, "s1", 1), prox_key)
    body = svc.published[-1][2]
    assert body["status"] == "ok" and abs(body["x"] - robot.arm_mount[0]) > robot.arm_reach


def test_late_proximity_is_placed_in_time_order_and_a_stale_one_is_not_used():
    import logging

    cat = default_catalog()
    robot, part = cat.robot("youbot"), cat.part("table_leg_1")
    svc = FakeService()
    svc.log = logging.getLogger("test-localization")
    node = LocalizationNode(svc, Settings(fusion="window", max_moves=3, max_travel=10.0), cat)
    odom_key = keys.ODOM.key("rfc", robot="youbot")
    for i in range(6):  # the base drives 0.2 m between odometry samples
        node.on_odom(Message("rfc.odom", 1, 10 * i, "youbot/odom",
                             {"robot": "youbot", "pose": {"x": 0.2 * i, "y": 0.0, "yaw": 0.0}, "travel": 0.2 * i,
                              "covariance": np.zeros((3, 3))}),
                     odom_key)
    prox_key = keys.PROXIMITY.key("rfc", robot="youbot", part=part.name)

    def send(sweep_id, stamp):
        pose = Rigid2(1.5 - 0.2 * stamp / 10, 0.3, 0.2)  # the part stays put in the odometry frame
        n = len(svc.published)
        node.on_proximity(proximity_msg(robot, part, pose, sweep_id, stamp), prox_key)
        return svc.published[n:]

    for sid, stamp, travel in (("s1", 10, 0.0), ("s3", 30, 0.4), ("s4", 40, 0.6)):
        assert send(sid, stamp)[-1][2]["window_travel"] == pytest.approx(travel)
    late = send("s2", 20)  # arrives after s3 and s4: it goes between them, s1 leaves the window
    assert late and late[-1][2]["window_travel"] == pytest.approx(0.4) and late[-1][2]["moves"] == 3
    assert [m.sweep_id for m in node.moves[("youbot", part.name)]] == ["s2", "s3", "s4"]
    assert send("s0", 0) == []  # older than every move of the window: not used, nothing published
