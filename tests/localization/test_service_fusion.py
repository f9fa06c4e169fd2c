"""The localization service's task-long fusion: scans from a moving robot, a missed grasp, a new task."""

from __future__ import annotations

import math

import numpy as np

from rfcompass.catalog.model import default_catalog
from rfcompass.core.frames import Rigid2, concat
from rfcompass.localization.service import LocalizationNode, Settings
from rfcompass.mesh import keys
from rfcompass.mesh.codec import Message
from rfcompass.odometry.model import Odometry

CAT = default_catalog()
ROBOT, PART = CAT.robot("youbot"), CAT.part("table_leg_3")


class FakeService:
    def __init__(self):
        self.published = []

    def publish(self, key, schema, body, frame=None, stamp_ns=None):
        self.published.append((key, schema, body))


def proximity(part2base: Rigid2, sweep_id: str, stamp_ns: int, rng, sigma=0.01) -> Message:
    """Distances of the part's tags (each off by ``sigma``) to the robot's tags."""
    tags = ROBOT.tag_positions()
    d = []
    for _t, q in PART.tag_positions().items():
        p = part2base.apply(np.array(q)) + rng.normal(0.0, sigma, 2)
        d.append([math.dist(p, tags[r]) for r in tags])
    return Message("rfc.proximity", 1, stamp_ns, "youbot/base",
                   {"sweep_id": sweep_id, "robot": "youbot", "part": PART.name,
                    "object_tags": list(PART.tag_positions()), "robot_tags": list(tags), "distance": np.array(d)})


def odom(o: Odometry, stamp: int) -> Message:
    p = o.pose
    return Message("rfc.odom", 1, stamp, "youbot/odom", {"robot": "youbot", "pose": {"x": p.x, "y": p.y, "yaw": p.yaw},
                                                          "travel": o.travel, "covariance": o.cov.copy()})


def task_state(event, message="", task="t1", state="grasping") -> Message:
    return Message("rfc.task.state", 1, 0, "youbot/base", {"task_id": task, "part": PART.name, "state": state,
                                                            "event": event, "message": message})


def test_every_scan_of_the_task_counts_and_a_missed_grasp_or_a_new_task_discounts_them():
    rng = np.random.default_rng(4)
    svc = FakeService()
    node = LocalizationNode(svc, Settings(), CAT)
    k_odom, k_prox, k_state = (keys.ODOM.key(robot="youbot"), keys.PROXIMITY.key(robot="youbot", part=PART.name),
                               keys.TASK_STATE.key(robot="youbot"))
    # the robot drives between the scans (navigating: scans to drive by, from other places; fine
    # scans with the part in reach keep task_share of the best one's uncertainty, tests/localization/test_fusion.py)
    node.on_task_state(task_state("accepted", state="navigating"), k_state)
    part2odom = Rigid2(2.5, 0.4, 0.3)
    o = Odometry()
    errors, sigmas = [], []
    for i in range(6):
        stamp = 100 * (i + 1)
        node.on_odom(odom(o, stamp), k_odom)
        node.on_proximity(proximity(concat(part2odom, o.pose.inverse()), f"s{i}", stamp, rng), k_prox)
        body = svc.published[-1][2]
        assert body["status"] == "ok" and body["moves"] == i + 1
        true = concat(part2odom, o.pose.inverse())
        errors.append(math.hypot(body["x"] - true.x, body["y"] - true.y))
        sigmas.append(body["uncertainty"]["sigma_x"])
        o.add(stamp + 50, (0.3, 0.0, 0.05))  # drive on between scans
    assert sigmas[-1] < sigmas[0]  # every scan adds information
    assert errors[-1] < 0.03
    # a missed grasp: what was seen before may have moved; the uncertainty grows
    node.on_task_state(task_state("grasp_result", "grasp failed: the fingers missed the part"), k_state)
    node.on_proximity(proximity(concat(part2odom, o.pose.inverse()), "s6", 1000, rng), k_prox)
    after = svc.published[-1][2]["uncertainty"]["sigma_x"]
    assert node.bumps == 1 and after > 0.5 * sigmas[-1]
    # a new task: the part's track starts afresh
    node.on_task_state(task_state("accepted", task="t2"), k_state)
    node.on_odom(odom(o, 1100), k_odom)
    node.on_proximity(proximity(concat(part2odom, o.pose.inverse()), "n0", 1100, rng), k_prox)
    assert svc.published[-1][2]["moves"] == 1


def test_the_proximity_methods_covariance_is_the_fixs_and_a_bad_one_is_refused():
    import pytest

    from rfcompass.mesh.runtime import Refused

    part2base = Rigid2(0.55, 0.1, 0.4)
    k_prox, k_state = keys.PROXIMITY.key(robot="youbot", part=PART.name), keys.TASK_STATE.key(robot="youbot")
    sigma = {}
    for label, sd in (("tight", 0.005), ("wide", 0.05), ("none", None)):
        svc = FakeService()
        node = LocalizationNode(svc, Settings(), CAT)
        node.on_task_state(task_state("accepted"), k_state)
        msg = proximity(part2base, "s0", 100, np.random.default_rng(1), sigma=0.0)
        if sd is not None:
            msg = Message("rfc.proximity", 2, msg.stamp_ns, msg.frame,
                          {**msg.body, "covariance": np.tile(sd * sd * np.eye(2), (len(PART.tags), 1, 1))})
        node.on_proximity(msg, k_prox)
        body = svc.published[-1][2]
        assert body["status"] == "ok"
        sigma[label] = body["uncertainty"]["sigma_x"]
    # each tag's fix carries the method's covariance; without one the service's fix_sigma (2 cm)
    assert sigma["tight"] < sigma["none"] < sigma["wide"], sigma
    assert sigma["wide"] > 5 * sigma["tight"]
    node = LocalizationNode(FakeService(), Settings(), CAT)
    node.on_task_state(task_state("accepted"), k_state)
    msg = proximity(part2base, "s1", 100, np.random.default_rng(1))
    n = len(PART.tags)
    for bad, why in ((np.zeros((n, 3)), "shape"), (np.tile(-np.eye(2), (n, 1, 1)), "not positive")):
        with pytest.raises(Refused, match=why):
            node.on_proximity(Message("rfc.proximity", 2, 100, msg.frame, {**msg.body, "covariance": bad}), k_prox)
