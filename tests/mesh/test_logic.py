"""Pure logic of odometry, grasp and the fetch planner (no Zenoh)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rfcompass.catalog.model import default_catalog
from rfcompass.core.errors import InputError
from rfcompass.core.frames import Rigid2, concat
from rfcompass.experiments.grasping import closes_to_hold
from rfcompass.grasp.model import GraspModel, fold_half_turn, hand_yaw_for, plan_grasp
from rfcompass.odometry.model import Odometry, se2_exp, se2_log, split_motion
from rfcompass.planner.fetch import (
    CloseGripper,
    Estimate,
    FetchTask,
    Finish,
    MoveBase,
    MoveHand,
    Observation,
    PlanGrasp,
    PlannerSettings,
    Scan,
)

CAT = default_catalog()


# -- odometry ---------------------------------------------------------------------------------
@settings(max_examples=200, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3.0, 3.0), st.integers(1, 40))
def test_split_motion_composes_back(x, y, yaw, n):
    motion = Rigid2(x, y, yaw)
    pose = Rigid2.identity()
    for step in split_motion(motion, n):
        pose = concat(step, pose)
    assert pose.x == pytest.approx(x, abs=1e-9) and pose.y == pytest.approx(y, abs=1e-9)
    assert math.cos(pose.yaw - yaw) == pytest.approx(1.0, abs=1e-12)


def test_se2_log_exp_inverse():
    t = Rigid2(0.3, -0.2, 1.1)
    back = se2_exp(se2_log(t))
    assert (back.x, back.y, back.yaw) == pytest.approx((t.x, t.y, t.yaw))


def test_odometry_integrates_and_covariance_grows():
    odo = Odometry()
    for i in range(10):
        odo.add(i, (0.1, 0.0, 0.0))
    assert (odo.pose.x, odo.pose.y, odo.travel) == pytest.approx((1.0, 0.0, 1.0))
    c1 = odo.cov.copy()
    odo.add(11, (0.0, 0.0, math.pi / 2))
    odo.add(12, (0.5, 0.0, 0.0))
    assert odo.pose.y == pytest.approx(0.5)
    assert np.all(np.linalg.eigvalsh(odo.cov - c1) >= -1e-15)
    assert odo.cov[0, 0] > 0 and odo.cov[2, 2] > c1[2, 2]
    with pytest.raises(InputError):
        odo.add(5, (0.1, 0.0, 0.0))  # back in time
    with pytest.raises(InputError):
        odo.add(20, (float("nan"), 0.0, 0.0))


# -- grasp ------------------------------------------------------------------------------------
def test_grasp_success_model():
    m = GraspModel(width=0.05, length=0.4, aperture=0.075)
    assert m.slack == pytest.approx(0.0125)
    part = Rigid2(0.5, 0.0, 0.0)
    assert m.succeeds(Rigid2(0.5, 0.012, 0.0), part)
    assert not m.succeeds(Rigid2(0.5, 0.013, 0.0), part)
    # the orientation error widens the cut: w / cos(30°) = 5.77 cm leaves 0.86 cm along the closing axis
    def hand_off(lateral, yaw):
        return Rigid2(0.5 + lateral * math.sin(yaw), -lateral * math.cos(yaw), yaw)

    assert m.succeeds(hand_off(0.0085, math.radians(30)), part)
    assert not m.succeeds(hand_off(0.0087, math.radians(30)), part)
    # a bar turned by π is the same bar
    assert m.succeeds(Rigid2(0.5, 0.0, math.pi), part)
    # along the bar, the ends must stay clear of the fingers
    assert m.succeeds(Rigid2(0.5 + 0.18, 0.0, 0.0), part)
    assert not m.succeeds(Rigid2(0.5 + 0.195, 0.0, 0.0), part)
    with pytest.raises(InputError):
        GraspModel(width=0.08, length=0.4, aperture=0.075)


def test_bigger_gripper_tolerates_more():
    part = Rigid2(0.5, 0.0, 0.2)
    hand = Rigid2(0.5, 0.02, 0.25)
    assert not GraspModel(0.05, 0.4, 0.075).succeeds(hand, part)
    assert GraspModel(0.05, 0.4, 0.10).succeeds(hand, part)


def test_hand_yaw_folds_to_the_robot_heading():
    assert fold_half_turn(math.pi - 0.1) == pytest.approx(-0.1)
    assert hand_yaw_for(math.pi - 0.1) == pytest.approx(-0.1)
    assert hand_yaw_for(None, 0.3) == 0.3


def test_plan_grasp_decisions():
    m = GraspModel(0.05, 0.4, 0.075)
    sure = np.diag([0.002 ** 2, 0.002 ** 2, math.radians(2) ** 2])
    unsure = np.diag([0.03 ** 2, 0.03 ** 2, math.radians(15) ** 2])
    go = plan_grasp(m, 0.5, 0.05, 0.4, sure)
    assert go.decision == "go" and go.margin > 0 and go.hand.yaw == pytest.approx(0.4)
    again = plan_grasp(m, 0.5, 0.05, 0.4, unsure)
    assert again.decision == "remeasure" and again.margin < 0
    assert plan_grasp(m, 0.5, 0.0, None, sure).decision == "remeasure"
    assert plan_grasp(m, 2.0, 0.0, 0.0, sure).decision == "out_of_reach"
    assert plan_grasp(GraspModel(0.05, 0.4, 0.10), 0.5, 0.05, 0.4, unsure * 0.5).decision == "go"
    with pytest.raises(InputError):
        plan_grasp(m, float("nan"), 0, 0, sure)


class FakeRequest:
    """What :class:`rfcompass.grasp.service.GraspNode` needs of a query: key, message, reply."""

    def __init__(self, key, body):
        from types import SimpleNamespace

        self.key = key
        self.msg = SimpleNamespace(body=body, stamp_ns=7)
        self.replies = []

    def reply(self, schema, body, *, frame="", stamp_ns=None):
        self.replies.append((schema, body))


def test_grasp_service_decides_from_the_estimate_and_its_spread():
    from rfcompass.grasp.service import GraspNode
    from rfcompass.grasp.service import Settings as GraspSettings
    from rfcompass.mesh.runtime import Refused

    node = GraspNode(None, GraspSettings(), CAT)

    def ask(x, y, yaw, sd_xy, sd_yaw_deg, gripper=None, key="rfc/youbot/grasp/table_leg_3"):
        cov = np.diag([sd_xy ** 2, sd_xy ** 2, math.radians(sd_yaw_deg) ** 2])
        body = {"robot": "youbot", "part": "table_leg_3", "sweep_id": "s1",
                "estimate": {"x": x, "y": y, "yaw": yaw, "uncertainty": {"covariance": cov}}}
        if gripper:
            body["gripper"] = gripper
        req = FakeRequest(key, body)
        node.on_request(req)
        (schema, reply), = req.replies
        assert schema == "rfc.grasp"
        return reply

    go = ask(0.5, 0.05, 0.4, 0.002, 2.0)
    assert go["decision"] == "go" and go["margin"] > 0
    assert (go["hand"]["x"], go["hand"]["y"], go["hand"]["yaw"]) == pytest.approx((0.5, 0.05, 0.4))
    assert go["aperture"] == pytest.approx(0.075) and go["part_width"] == pytest.approx(0.05)
    unsure = ask(0.5, 0.05, 0.4, 0.03, 15.0)
    assert unsure["decision"] == "remeasure" and unsure["margin"] < 0
    # 5 mm and 3° of spread, on the service's error mix (a tail of wider Gaussians): the 1.25 cm of
    # slack of the robot's 7.5 cm gripper holds with 86 %, under the 97 % asked; the 2.5 cm of a
    # 10 cm gripper with 97.7 %. On the covariance as it comes the 7.5 cm gripper would hold with 97.3 %
    assert ask(0.5, 0.05, 0.4, 0.005, 3.0)["decision"] == "remeasure"
    assert ask(0.5, 0.05, 0.4, 0.005, 3.0, gripper="gripper_100")["decision"] == "go"
    assert ask(1.2, 0.0, 0.0, 0.002, 2.0)["decision"] == "out_of_reach"
    assert node.decisions == {"go": 2, "remeasure": 2, "out_of_reach": 1}
    with pytest.raises(Refused, match="ask rfc/youbot/grasp/table_leg_3"):
        ask(0.5, 0.05, 0.4, 0.002, 2.0, key="rfc/youbot/grasp/table_leg_1")


# -- planner ----------------------------------------------------------------------------------
class FakeWorld:
    """A base that moves exactly, a part on the floor, proximity = true tag distances (pure test double)."""

    def __init__(self, part2world: Rigid2, rng, noise=0.0):
        self.robot = CAT.robot("youbot")
        self.part = CAT.part("table_leg_3")
        self.base = Rigid2(0.0, 0.0, 0.0)
        self.hand = self.robot.default_hand
        self.part2world = part2world
        self.rng = rng
        self.noise = noise

    def observe(self) -> Observation:
        p2b = concat(self.part2world, self.base.inverse())
        tags = self.robot.tag_positions(self.hand)
        prox = {}
        for t in self.part.tags:
            pt = p2b.apply(t.xy)
            for rid, xy in tags.items():
                prox[(t.id, rid)] = float(np.hypot(*(pt - np.asarray(xy))))
        e = self.rng.normal(0, self.noise, 3)
        cov = np.diag([max(self.noise, 1e-3) ** 2] * 2 + [math.radians(2) ** 2])
        return Observation(Estimate(p2b.x + e[0], p2b.y + e[1], p2b.yaw + e[2] / 5, cov), prox, self.hand)


def run_task(world: FakeWorld, settings=None, fail_first=0, max_actions=200, policy="steps"):
    """Run a fetch task against ``world``: the paper's D/2 steps (``FetchTask``) or the default policy."""
    if policy == "steps":
        task = FetchTask(world.robot, world.part, CAT.gripper("youbot"), settings)
    else:
        from rfcompass.planner.informed import make_task

        task = make_task(world.robot, world.part, CAT.gripper("youbot"), settings or PlannerSettings())
    model = GraspModel(world.part.width, world.part.length, 0.075)
    action = task.start()
    failures = 0
    for _ in range(max_actions):
        if isinstance(action, Finish):
            return task, action
        if isinstance(action, Scan):
            action = task.on_observation(world.observe())
        elif isinstance(action, MoveBase):
            world.base = concat(action.target, world.base)
            action = task.on_motion_done(True)
        elif isinstance(action, MoveHand):
            world.hand = action.target
            action = task.on_motion_done(True)
        elif isinstance(action, PlanGrasp):
            e = action.estimate
            plan = plan_grasp(model, e.x, e.y, e.yaw, e.cov)
            action = task.on_grasp_plan(plan.decision, plan.hand)
        elif isinstance(action, CloseGripper):
            ok = model.succeeds(action.hand, concat(world.part2world, world.base.inverse()))
            if ok and failures < fail_first:
                ok = False
                failures += 1
            action = task.on_grasp_result(ok)
    raise AssertionError("task did not end")


@pytest.mark.parametrize("distance,angle", [(2.0, 0.3), (4.0, 2.5), (6.0, -1.2)])
def test_fetch_navigates_positions_and_grasps(distance, angle):
    world = FakeWorld(Rigid2(distance * math.cos(angle), distance * math.sin(angle), 0.7), np.random.default_rng(1))
    task, end = run_task(world)
    assert end.success, end.reason
    assert task.phase == "done" and task.attempts >= 1
    # D/2 steps: the path is not much longer than the distance
    assert task.path < distance * 1.3
    assert 2 <= task.nav_steps <= 12


def test_failed_grasp_measures_again_then_succeeds():
    world = FakeWorld(Rigid2(2.0, 1.0, 0.2), np.random.default_rng(2))
    task, end = run_task(world, fail_first=2)
    assert end.success and task.attempts == 3


@pytest.mark.parametrize("distance,angle,fail_first", [(2.0, 0.3, 0), (4.0, 2.5, 0), (6.0, -1.2, 0), (2.0, 1.0, 2)])
def test_the_default_policy_fetches_and_closes_the_gripper_over_the_part(distance, angle, fail_first):
    """The planner's default (informed) policy: it reaches the part, closes the gripper over it and,
    after missed grasps, measures again and closes again."""
    assert PlannerSettings().policy == "informed"
    world = FakeWorld(Rigid2(distance * math.cos(angle), distance * math.sin(angle), 0.7), np.random.default_rng(1))
    task, end = run_task(world, fail_first=fail_first, policy="default")
    assert type(task).__name__ == "InformedFetch"
    assert end.success, end.reason
    assert task.phase == "done" and task.attempts == fail_first + 1
    p2b = concat(world.part2world, world.base.inverse())
    assert math.hypot(p2b.x - world.robot.arm_mount[0], p2b.y - world.robot.arm_mount[1]) <= world.robot.arm_reach


def test_no_estimate_ends_the_task():
    task = FetchTask(CAT.robot("youbot"), CAT.part("table_leg_3"), CAT.gripper("youbot"), PlannerSettings(lost_scans=3))
    assert isinstance(task.start(), Scan)
    hand = CAT.robot("youbot").default_hand
    assert isinstance(task.on_observation(Observation(None, {}, hand)), Scan)
    assert isinstance(task.on_observation(Observation(None, {}, hand)), Scan)
    end = task.on_observation(Observation(None, {}, hand))
    assert isinstance(end, Finish) and not end.success and task.phase == "failed"


def test_out_of_reach_goes_back_to_navigating():
    world = FakeWorld(Rigid2(0.6, 0.0, 0.0), np.random.default_rng(3))
    task = FetchTask(world.robot, world.part, CAT.gripper("youbot"))
    task.start()
    task.phase = "grasping"
    action = task.on_grasp_plan("out_of_reach", Rigid2(2, 0, 0))
    assert isinstance(action, Scan) and task.phase == "navigating"


def test_out_of_reach_after_a_fine_scan_drives_by_that_estimate_without_a_coarse_scan():
    from rfcompass.planner.informed import InformedFetch

    robot = CAT.robot("youbot")
    task = InformedFetch(robot, CAT.part("table_leg_3"), CAT.gripper("youbot"))
    task.start()
    task.phase = "grasping"
    far = Estimate(robot.arm_mount[0] + robot.arm_reach + 0.05, 0.0, 0.0, cov=np.diag([1e-4, 1e-4, 1e-3]))
    task.last = far
    action = task.on_grasp_plan("out_of_reach", Rigid2(0.5, 0, 0))
    assert isinstance(action, MoveBase) and task.phase == "navigating" and action.target.x > 0
    # with the part carried into reach by the move: the hand (or the grasp, the hand being there), no scan
    task.last = Estimate(robot.arm_mount[0] + 0.4, 0.0, 0.0, cov=np.diag([1e-4, 1e-4, 1e-3]))
    assert isinstance(task.on_motion_done(True), (MoveHand, PlanGrasp))


def test_an_uncertain_estimate_in_reach_with_no_move_left_positions_the_hand_instead_of_creeping():
    # the centre 0.60 m from the arm mount (reach 0.655 m) at σ 10 cm: not two σ inside the reach, but
    # a base step would not shrink σ (the base crept min_step at a time to max_nav_steps); the hand
    # goes over the estimate and the fine scans from here decide
    from rfcompass.planner.informed import InformedFetch

    rob = CAT.robot("youbot")
    cov = np.diag([0.1**2, 0.1**2, 0.2**2])

    def first_action(x):
        task = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"))
        task.start()
        return task, task.on_observation(Observation(Estimate(x, 0.0, 0.0, cov), {}, rob.default_hand))

    task, act = first_action(0.75)
    assert not task.reachable(task.last) and task.settled(task.last)
    # the last 10 cm to the stand-off first, at once (no scan), then the hand
    assert isinstance(act, MoveBase) and act.target.x == pytest.approx(0.75 - 0.65) and task.nav_steps == 1
    task.after_base_move(act.target)
    act = task.on_motion_done(True)
    assert not task.reachable(task.last) and task.settled(task.last)
    assert isinstance(act, MoveHand) and task.phase == "positioning" and task.nav_steps == 1
    task, act = first_action(1.2)  # out of reach: drives, short of the stand-off by 2 σ
    assert not task.settled(task.last)
    assert isinstance(act, MoveBase) and act.target.x == pytest.approx(1.2 - 0.65 - 2 * 0.1)
    # a far scan's σ (50 cm at 2.5 m): 2 σ short would be no move at all; it drives half the way
    cov = np.diag([0.5**2, 0.5**2, 0.2**2])
    task, act = first_action(2.5)
    assert isinstance(act, MoveBase) and act.target.x == pytest.approx(0.5 * (2.5 - 0.65))


def test_a_settled_estimate_short_of_the_stand_off_drives_the_rest_at_once_and_is_then_truly_in_reach():
    """The centre 0.59 m from the arm's mount at σ 5 cm (the end of a navigation run at 2a7269f, whose
    part was truly 0.67 m from it, outside the 0.655 m reach): no step left by nav_gap (half of the 9
    cm to the stand-off is under min_step), so navigating used to end there. Now the base drives the
    9 cm at once and, the estimate carried by the odometry, the part is two σ inside the reach:
    the navigate mode ends without a scan. Within ``position_tol`` of the stand-off, no move."""
    from rfcompass.planner.informed import InformedFetch

    rob = CAT.robot("youbot")
    hand = rob.default_hand
    cov = np.diag([0.05**2, 0.05**2, 0.1**2])
    task = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"), PlannerSettings(mode="navigate"))
    task.start()
    e = Estimate(0.73, -0.11, 0.0, cov)
    act = task.on_observation(Observation(e, {}, hand))
    assert task.settled(e) and not task.reachable(e)
    assert isinstance(act, MoveBase) and "to the stand-off" in act.why
    assert math.hypot(act.target.x, act.target.y) == pytest.approx(e.distance - task.s.standoff)
    task.after_base_move(act.target)
    assert task.last.distance == pytest.approx(task.s.standoff) and task.reachable(task.last)
    end = task.on_motion_done(True)
    assert isinstance(end, Finish) and end.success
    near = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"), PlannerSettings(mode="navigate"))
    near.start()
    act = near.on_observation(Observation(Estimate(0.665, 0.0, 0.0, np.diag([0.1**2, 0.1**2, 0.1**2])), {}, hand))
    assert isinstance(act, Finish) and near.nav_steps == 0  # settled, 1.5 cm from the stand-off: no move


def test_a_settled_estimate_too_uncertain_is_checked_by_one_scan_round_four_sides_first():
    """In reach by its centre with no move left, but σ 0.38 m towards the mount (a far scan's ghost
    put one so, 4 m from the part): one coarse scan round all four sides from this spot before the
    hand goes there; settled again after it, the hand goes (no second check, no creeping); a base
    move allows a check again."""
    from rfcompass.planner.informed import InformedFetch

    rob = CAT.robot("youbot")
    hand = rob.default_hand
    wide = np.diag([0.38**2, 0.38**2, 0.5**2])
    task = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"))
    task.start()
    act = task.on_observation(Observation(Estimate(0.66, 0.0, 0.0, wide), {}, hand))
    assert task.settled(task.last) and not task.reachable(task.last)
    assert isinstance(act, Scan) and act.plan["passes"] == 4 and "checked from here" in act.why
    assert task.phase == "navigating" and task.nav_steps == 0
    act = task.on_observation(Observation(Estimate(0.665, 0.02, 0.0, wide), {}, hand))
    assert isinstance(act, MoveHand) and task.phase == "positioning"
    # the check found the part elsewhere: drive there, and the new spot may be checked again
    task = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"))
    task.start()
    task.on_observation(Observation(Estimate(0.66, 0.0, 0.0, wide), {}, hand))
    move = task.on_observation(Observation(Estimate(3.0, 1.0, 0.0, np.diag([0.2**2, 0.2**2, 0.5**2])), {}, hand))
    assert isinstance(move, MoveBase) and task.checked
    task.after_base_move(move.target)
    assert not task.checked


def test_a_coarse_scan_without_an_estimate_is_followed_by_one_on_all_four_sides():
    from rfcompass.planner.informed import InformedFetch

    task = InformedFetch(CAT.robot("youbot"), CAT.part("table_leg_3"), CAT.gripper("youbot"))
    first = task.start()
    assert isinstance(first, Scan) and first.plan["passes"] == 2
    again = task.on_observation(Observation(None, {}, CAT.robot("youbot").default_hand))
    assert isinstance(again, Scan) and again.plan["passes"] == 4


def test_a_four_sided_scan_without_an_estimate_drives_towards_where_one_pass_read_the_part():
    """A search: one pass alone read the part (its focus, no range); once a scan round all four
    sides from here places nothing either, the base drives search_step towards where that pass read
    it and scans round four sides again — at most max_searches times, then the lost scans end the
    task as before."""
    from rfcompass.planner.informed import InformedFetch, InformedSettings

    rob = CAT.robot("youbot")
    hand = rob.default_hand
    task = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"), PlannerSettings(lost_scans=3),
                         InformedSettings(max_searches=2, explore=0.0))
    assert task.start().plan["passes"] == 2
    # the two-pass coarse scan: one pass read the part 3 m away, 60° left: first all four sides from here
    again = task.on_observation(Observation(None, {}, hand, (1.5, 1.5 * math.sqrt(3))))
    assert isinstance(again, Scan) and again.plan["passes"] == 4 and task.search_moves == 0
    move = task.on_observation(Observation(None, {}, hand))  # four sides, nothing: search
    assert isinstance(move, MoveBase) and task.search_moves == 1 and task.lost == 0
    assert math.hypot(move.target.x, move.target.y) == pytest.approx(1.5)  # search_step
    assert math.atan2(move.target.y, move.target.x) == pytest.approx(math.radians(60))
    assert move.target.yaw == pytest.approx(math.radians(60))  # facing it
    task.after_base_move(move.target)
    scan = task.on_motion_done(True)
    assert isinstance(scan, Scan) and scan.plan["passes"] == 4 and "searching" in scan.why
    # from there a pass reads it ahead: another search_step
    move = task.on_observation(Observation(None, {}, hand, (0.7, 0.0)))
    assert isinstance(move, MoveBase) and move.target.x == pytest.approx(1.5) and task.search_moves == 2
    task.after_base_move(move.target)
    task.on_motion_done(True)
    # the searches spent (and no exploring): lost scans end the task, however often a pass reads it
    assert isinstance(task.on_observation(Observation(None, {}, hand, (2.0, 0.0))), Scan)
    assert isinstance(task.on_observation(Observation(None, {}, hand, (2.0, 0.0))), Scan)
    end = task.on_observation(Observation(None, {}, hand, (2.0, 0.0)))
    assert isinstance(end, Finish) and not end.success and task.search_moves == 2


def test_a_four_sided_scan_that_read_nothing_explores_round_the_start():
    """No pass read the part at all: the base visits the points ``explore`` m ahead, left, behind and
    right of where the fetch started (carried through the moves), then twice as far between them, a
    four-sided scan at each; a scan that read the part but placed nothing does not explore at once,
    only after ``lost_scans`` of them."""
    from rfcompass.planner.informed import InformedFetch, InformedSettings

    rob = CAT.robot("youbot")
    hand = rob.default_hand
    task = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"), PlannerSettings(lost_scans=2),
                         InformedSettings(explore=2.0, max_explores=5))
    task.start()
    assert task.on_observation(Observation(None, {}, hand, read=False)).plan["passes"] == 4
    at = Rigid2.identity()  # the base in the start's frame
    a = math.radians(270 + 22.5)  # the second ring: twice as far, half its step on from the first's last
    for k, (x, y) in enumerate([(2, 0), (0, 2), (-2, 0), (0, -2), (4 * math.cos(a), 4 * math.sin(a))]):
        act = task.on_observation(Observation(None, {}, hand, read=False))
        assert task.explored == k + 1
        while isinstance(act, MoveBase):  # in legs of max_step at most (the guard refuses longer steps)
            assert math.hypot(act.target.x, act.target.y) <= task.s.max_step + 1e-9
            at = concat(act.target, at)
            task.after_base_move(act.target)
            act = task.on_motion_done(True)
        assert (at.x, at.y) == pytest.approx((x, y), abs=1e-9)
        assert isinstance(act, Scan) and act.plan["passes"] == 4 and "exploring" in act.why
    # max_explores points visited: the lost scans end it
    assert isinstance(task.on_observation(Observation(None, {}, hand, read=False)), Scan)
    assert isinstance(task.on_observation(Observation(None, {}, hand, read=False)), Finish)
    read = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"), PlannerSettings(lost_scans=3))
    read.start()
    acts = [read.on_observation(Observation(None, {}, hand)) for _ in range(3)]  # read, not placed, no focus
    assert [type(a) for a in acts] == [Scan, Scan, MoveBase] and read.explored == 1
    assert "3 scans in a row here placed nothing" in acts[-1].why


def test_scans_that_place_nothing_explore_from_elsewhere_until_the_exploration_is_spent():
    """``lost_scans`` scans in a row that read the part but placed nothing, with an estimate from
    afar that none of them confirmed: the estimate is dropped and the base explores round the
    start, as many times as ``max_explores`` allows; then the task gives up."""
    from rfcompass.planner.informed import InformedFetch, InformedSettings

    rob = CAT.robot("youbot")
    hand = rob.default_hand
    task = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"), PlannerSettings(lost_scans=2),
                         InformedSettings(explore=2.0, max_explores=2, max_searches=0))
    task.start()
    task.last = Estimate(4.0, 0.0, 0.0, np.diag([0.3**2, 0.3**2, 0.5**2]))  # placed from afar, carried
    for k in (1, 2):
        assert isinstance(task.on_observation(Observation(None, {}, hand)), Scan)
        act = task.on_observation(Observation(None, {}, hand))
        assert isinstance(act, MoveBase) and task.explored == k and task.last is None
        assert "exploring" in act.why and "scans in a row here placed nothing" in act.why
        if k == 1:
            assert "the last estimate put it 4.0 m away" in act.why
        while isinstance(act, MoveBase):
            task.after_base_move(act.target)
            act = task.on_motion_done(True)
        assert isinstance(act, Scan) and act.plan["passes"] == 4
    assert isinstance(task.on_observation(Observation(None, {}, hand)), Scan)
    end = task.on_observation(Observation(None, {}, hand))
    assert isinstance(end, Finish) and not end.success and "2 scans in a row" in end.reason


def test_an_estimate_that_a_four_sided_scan_there_cannot_read_was_a_ghost_and_the_fetch_explores():
    """A scan from afar placed the part 1.1 m ahead; the base drove there and a scan round all four
    sides read none of its tags: that estimate was a reflection. It is dropped and the fetch explores
    round its start; an estimate farther than ghost_range, or a scan that read the part, keeps it."""
    from rfcompass.planner.informed import InformedFetch, InformedSettings

    rob = CAT.robot("youbot")
    hand = rob.default_hand
    cov = np.diag([0.05**2, 0.05**2, 0.5**2])

    def task_with(ghost_range=2.0, x=1.1):
        t = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"), PlannerSettings(lost_scans=3),
                          InformedSettings(explore=2.0, ghost_range=ghost_range))
        t.start()
        t.last = Estimate(x, 0.0, 0.0, cov)  # what the scans from afar left (carried through the moves)
        assert t.on_observation(Observation(None, {}, hand, read=False)).plan["passes"] == 4
        return t, t.on_observation(Observation(None, {}, hand, read=False))

    task, act = task_with()
    assert task.last is None and task.explored == 1
    assert isinstance(act, MoveBase) and "exploring" in act.why and "the last estimate put it 1.1 m away" in act.why
    # beyond ghost_range the estimate stands (the part may lie beyond these passes' reach): no exploring
    for kw in ({"x": 3.0}, {"ghost_range": 0.0}):
        task, act = task_with(**kw)
        assert task.last is not None and task.explored == 0 and isinstance(act, Scan)
    # a scan round four sides that read the part but placed nothing does not discredit it
    task = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"), PlannerSettings(lost_scans=3))
    task.start()
    task.last = Estimate(1.1, 0.0, 0.0, cov)
    task.on_observation(Observation(None, {}, hand))
    task.on_observation(Observation(None, {}, hand))
    assert task.last is not None and task.explored == 0


def test_the_exploration_rings_cover_the_room_round_the_start_evenly():
    from rfcompass.planner.informed import explore_points

    pts = explore_points(2.5, 12)
    assert [r for r, _ in pts] == [2.5] * 4 + [5.0] * 8
    assert [round(math.degrees(a)) % 360 for _, a in pts[:4]] == [0, 90, 180, 270]
    ring2 = sorted(round(math.degrees(a) % 360, 1) for _, a in pts[4:])
    assert ring2 == [22.5 + 45 * j for j in range(8)]
    # every place 2-6 m from the start lies within 2.4 m of a point (a four-sided scan's passes read
    # the part's tags to about 3 m from the robot, docs/sensing.md section 5.10)
    xy = np.array([(r * math.cos(a), r * math.sin(a)) for r, a in pts])
    g = np.array([(d * math.cos(t), d * math.sin(t)) for d in np.linspace(2, 6, 17)
                  for t in np.linspace(-math.pi, math.pi, 73)])
    assert np.max(np.min(np.linalg.norm(g[:, None] - xy[None], axis=2), axis=1)) < 2.4
    assert len(explore_points(1.0, 30)) == 30 and explore_points(1.0, 0) == []


@pytest.mark.parametrize("bad", [{"max_searches": -1}, {"max_explores": 2.5}, {"search_step": 0.0},
                                 {"ghost_range": -1.0}, {"ghost_range": float("inf")},
                                 {"explore": float("nan")}, {"explore": "far"}, {"max_fine": True}])
def test_the_search_settings_are_checked_with_a_clear_error(bad):
    from rfcompass.core.errors import ConfigError
    from rfcompass.planner.service import Settings as PlannerServiceSettings

    with pytest.raises(ConfigError, match=f"informed.{next(iter(bad))}"):
        PlannerServiceSettings(informed=bad).check()


def test_a_coarse_plan_of_four_passes_goes_round_already_and_searches_after_its_first_scan():
    from rfcompass.planner.informed import InformedFetch, InformedSettings

    rob = CAT.robot("youbot")
    coarse = {"passes": 4, "length": 2.0, "stand": 1.2, "speed": 0.5}
    task = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"), informed=InformedSettings(coarse=coarse))
    assert task.start().plan["passes"] == 4 and task.went_round()
    move = task.on_observation(Observation(None, {}, rob.default_hand, (0.0, 2.0)))
    assert isinstance(move, MoveBase) and task.search_moves == 1 and "searching" in move.why


def test_without_a_one_pass_focus_the_planner_does_not_search():
    from rfcompass.planner.informed import InformedFetch

    rob = CAT.robot("youbot")
    task = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"), PlannerSettings(lost_scans=3))
    task.start()
    acts = [task.on_observation(Observation(None, {}, rob.default_hand)) for _ in range(3)]
    assert [type(a) for a in acts] == [Scan, Scan, MoveBase] and task.search_moves == 0
    assert "exploring" in acts[-1].why  # the lost scans explore from elsewhere, never a search


def test_a_one_pass_focus_is_carried_through_a_base_move():
    from rfcompass.planner.informed import InformedFetch

    rob = CAT.robot("youbot")
    task = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"))
    task.start()
    task.on_observation(Observation(None, {}, rob.default_hand, (2.0, 0.0)))
    task.after_base_move(Rigid2(0.0, 0.0, 0.5 * math.pi))  # turned left: the focus is now on the right
    assert (task.focus.x, task.focus.y) == pytest.approx((0.0, -2.0))


def test_nav_move_is_half_the_distance_capped_and_faces_the_part():
    task = FetchTask(CAT.robot("youbot"), CAT.part("table_leg_3"), CAT.gripper("youbot"), PlannerSettings(max_step=1.5))
    m = task.nav_move(Estimate(2.0, 0.0, None))
    assert (m.x, m.y, m.yaw) == pytest.approx((1.0, 0.0, 0.0))
    m = task.nav_move(Estimate(0.0, 6.0, None))
    assert math.hypot(m.x, m.y) == pytest.approx(1.5) and m.yaw == pytest.approx(math.pi / 2)
    m = task.nav_move(Estimate(0.8, 0.0, None))
    assert m.x == pytest.approx(0.15)  # never closer than the standoff (0.65 m)


def test_blocked_base_move_is_halved_then_measured_again():
    task = FetchTask(CAT.robot("youbot"), CAT.part("table_leg_3"), CAT.gripper("youbot"), PlannerSettings(min_step=0.2))
    task.start()
    first = task.on_observation(Observation(Estimate(3.0, 0.0, None), {}, CAT.robot("youbot").default_hand))
    assert isinstance(first, MoveBase) and first.target.x == pytest.approx(1.5)
    half = task.on_motion_done(False, "would leave the room")
    assert isinstance(half, MoveBase) and half.target.x == pytest.approx(0.75)
    quarter = task.on_motion_done(False, "would leave the room")
    assert isinstance(quarter, MoveBase) and quarter.target.x == pytest.approx(0.375)
    assert isinstance(task.on_motion_done(False, "would leave the room"), Scan)
    assert task.path == pytest.approx(0.0)  # none of the moves happened


def test_the_default_policy_scans_all_round_when_the_base_cannot_drive_where_the_estimate_is():
    from rfcompass.planner.informed import InformedFetch

    rob = CAT.robot("youbot")
    task = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"), PlannerSettings(min_step=0.2))
    task.start()
    move = task.on_observation(Observation(Estimate(2.0, 0.0, None, cov=np.diag([1e-4, 1e-4, 1e-3])), {},
                                           rob.default_hand))
    assert isinstance(move, MoveBase)
    n = 0
    act = task.on_motion_done(False, "the base would leave the room")
    while isinstance(act, MoveBase):  # halved while it is still a step
        n += 1
        act = task.on_motion_done(False, "the base would leave the room")
    assert n >= 1 and isinstance(act, Scan) and act.plan["passes"] == 4 and "could not drive" in act.why
    assert task.path == pytest.approx(0.0) and task.phase == "navigating"
    # the scan after it is the usual coarse one again
    act = task.on_observation(Observation(Estimate(2.0, 0.0, None, cov=np.diag([1e-4, 1e-4, 1e-3])), {},
                                          rob.default_hand))
    act = task.on_motion_done(True)
    assert isinstance(act, Scan) and act.plan["passes"] == 2


def test_the_default_policy_navigates_again_when_two_fine_scans_place_nothing():
    from rfcompass.planner.informed import InformedFetch

    rob = CAT.robot("youbot")
    task = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"))
    task.start()
    task.phase = "grasping"
    first = task.on_observation(Observation(None, {}, rob.default_hand))
    assert isinstance(first, Scan) and "fine" in first.why and task.phase == "grasping"
    second = task.on_observation(Observation(None, {}, rob.default_hand))
    assert isinstance(second, Scan) and second.plan["passes"] == 4 and task.phase == "navigating"
    # with the hand over where the estimate was (it may sit on a part tag): back to rest first
    task = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"))
    task.start()
    task.phase = "grasping"
    over = Rigid2(0.5, 0.2, 0.3)
    task.on_observation(Observation(None, {}, over))
    park = task.on_observation(Observation(None, {}, over))
    assert isinstance(park, MoveHand) and park.target == rob.default_hand and task.phase == "navigating"
    after = task.on_motion_done(True)
    assert isinstance(after, Scan) and after.plan["passes"] == 4 and task.hand == rob.default_hand


def test_a_base_move_carries_the_estimate_and_turns_its_covariance():
    rob = CAT.robot("youbot")
    task = FetchTask(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"))
    task.last = Estimate(1.0, 0.0, 0.0, cov=np.diag([0.04, 0.0001, 0.01]))  # long along x
    task.after_base_move(Rigid2(0.0, 0.0, math.pi / 2))  # turned left a quarter: x is now -y
    e = task.last
    assert (e.x, e.y) == pytest.approx((0.0, -1.0), abs=1e-9)
    assert np.allclose(np.asarray(e.cov), np.diag([0.0001, 0.04, 0.01]), atol=1e-12)


def test_the_grasp_request_carries_the_tasks_estimate_on_the_wire():
    # the planner asks the grasp service with the task's estimate (carried through base moves), not
    # the last one observed; the body must be a valid rfc.grasp.request
    from rfcompass.mesh.codec import decode, encode
    from rfcompass.planner.service import _solution

    for e in (Estimate(0.5, -0.1, 0.3, cov=np.diag([1e-4, 4e-4, 1e-2])), Estimate(0.5, -0.1, None)):
        body = {"robot": "youbot", "part": "table_leg_3", "gripper": "youbot", "sweep_id": "s1",
                "estimate": _solution(e)}
        msg = decode(encode("rfc.grasp.request", body, frame="youbot/base"), expect="rfc.grasp.request")
        got = msg["estimate"]
        assert (got["x"], got["y"], got["yaw"]) == (0.5, -0.1, e.yaw)
        assert got["uncertainty"]["sigma_y"] == pytest.approx(math.sqrt(np.asarray(e.cov)[1, 1]))
        assert got["distance"] == pytest.approx(math.hypot(0.5, 0.1))


def _in_reach_proximity(robot):
    """Hand tags nearer the part's tag than every base tag (the §4.2.B reach test passes)."""
    return {("P1", t.id): (0.1 if t.body == "hand" else 0.5) for t in robot.tags}


def test_part_at_the_base_backs_off_to_the_standoff_first():
    rob = CAT.robot("youbot")
    task = FetchTask(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"))
    task.start()
    prox = _in_reach_proximity(rob)
    act = task.on_observation(Observation(Estimate(0.40, 0.0, 0.0), prox, rob.default_hand))
    assert isinstance(act, MoveBase) and task.phase == "positioning" and task.backoffs == 1
    assert (act.target.x, act.target.y) == pytest.approx((-0.25, 0.0))  # back to the 0.65 m standoff
    assert isinstance(task.on_motion_done(True), Scan)
    act = task.on_observation(Observation(Estimate(0.65, 0.0, 0.0), prox, rob.default_hand))
    assert isinstance(act, MoveHand)


def test_back_offs_are_bounded_and_never_in_localize_mode():
    rob = CAT.robot("youbot")
    prox = _in_reach_proximity(rob)
    task = FetchTask(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"), PlannerSettings(max_backoffs=2))
    task.start()
    kinds = []
    for _ in range(3):
        act = task.on_observation(Observation(Estimate(0.35, 0.1, 0.0), prox, rob.default_hand))
        kinds.append(type(act).__name__)
        task.on_motion_done(True)
    assert kinds == ["MoveBase", "MoveBase", "MoveHand"]
    local = FetchTask(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"), PlannerSettings(mode="localize"))
    local.start()
    assert isinstance(local.on_observation(Observation(Estimate(0.35, 0.1, 0.0), prox, rob.default_hand)), MoveHand)


def test_remeasures_in_a_row_turn_the_base_to_either_side_then_go():
    rob = CAT.robot("youbot")
    task = FetchTask(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"),
                     PlannerSettings(reposition_after=2, reposition_turn=0.4, max_repositions=2, max_remeasure=3))
    task.start()
    task.phase = "grasping"
    hand = rob.default_hand
    seen = []
    for _ in range(12):
        act = task.on_grasp_plan("remeasure", hand)
        seen.append(round(act.target.yaw, 6) if isinstance(act, MoveBase) else type(act).__name__)
        if isinstance(act, CloseGripper):
            break
    assert seen == ["Scan", 0.4, "Scan", -0.8, "Scan", "Scan", "Scan", "CloseGripper"]
    assert task.repositions == 2 and task.attempts == 1
    # the experiments' localize mode never moves the base
    local = FetchTask(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"), PlannerSettings(mode="localize"))
    local.start()
    local.phase = "grasping"
    assert not any(isinstance(local.on_grasp_plan("remeasure", hand), MoveBase) for _ in range(3))


def test_a_failed_grasp_turns_the_base_before_measuring_again_while_turns_remain():
    rob = CAT.robot("youbot")
    task = FetchTask(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"),
                     PlannerSettings(reposition_turn=0.3, max_repositions=2, max_attempts=5))
    assert _after_misses(task, 3) == [0.3, -0.6, "Scan"] and task.attempts == 3


def _after_misses(task, n):
    """What ``task`` does after each of ``n`` missed grasps: the base turn (yaw) or the action's type."""
    task.start()
    task.phase = "grasping"
    kinds = []
    for _ in range(n):
        task.on_grasp_plan("go", task.robot.default_hand)
        act = task.on_grasp_result(False)
        kinds.append(round(act.target.yaw, 6) if isinstance(act, MoveBase) else type(act).__name__)
    return kinds


def test_the_default_policy_closes_when_a_fine_scan_no_longer_shrinks_the_uncertainty():
    """A fine scan that leaves the centre's σ as it was (repeats from one spot share their multipath)
    ends the attempt: the gripper closes then, not after ``max_fine`` scans; a shrinking σ scans on."""
    from rfcompass.planner.informed import InformedFetch, InformedSettings

    rob = CAT.robot("youbot")
    hand = rob.default_hand

    def run(sigmas, **kw):
        task = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"), PlannerSettings(),
                             InformedSettings(**kw))
        task.start()
        task.phase = "grasping"
        seen = []
        for sd in sigmas:
            task.last = Estimate(0.5, 0.0, 0.0, cov=np.diag([sd ** 2, sd ** 2, 1e-3]))
            act = task.on_grasp_plan("remeasure", hand)
            seen.append(type(act).__name__)
            if isinstance(act, CloseGripper):
                break
        return task, seen

    task, seen = run([0.04, 0.038, 0.03])  # 5 % less: stalled at the second plan
    assert seen == ["Scan", "CloseGripper"] and task.stalls == 1 and task.attempts == 1
    task, seen = run([0.04, 0.03, 0.02, 0.015, 0.01, 0.008])  # 25-33 % less each: up to max_fine
    assert seen == ["Scan"] * 4 + ["CloseGripper"] and task.stalls == 0
    task, seen = run([0.04] * 6, min_shrink=0.0)  # off: max_fine as before
    assert seen == ["Scan"] * 4 + ["CloseGripper"]


def test_the_default_policy_does_not_close_blind_on_an_estimate_without_orientation():
    """One part tag placed (yaw None): where a known orientation would close after ``max_fine``
    scans, the base turns to another heading and the fine scans start again, while turns remain;
    then it closes."""
    from rfcompass.planner.informed import InformedFetch, InformedSettings

    rob = CAT.robot("youbot")
    four = ["Scan"] * 4
    for yaw, want in ((0.0, [*four, "CloseGripper"]),
                      (None, [*four, "MoveBase", *four, "MoveBase", *four, "CloseGripper"])):
        task = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"),
                             PlannerSettings(max_repositions=2), InformedSettings(min_shrink=0.0))
        task.start()
        task.phase = "grasping"
        seen = []
        while len(seen) < 20:
            task.last = Estimate(0.5, 0.0, yaw, cov=np.diag([0.02**2, 0.02**2, 0.0 if yaw is None else 1e-3]))
            act = task.on_grasp_plan("remeasure", rob.default_hand)
            seen.append(type(act).__name__)
            if isinstance(act, MoveBase):
                assert act.target.x == act.target.y == 0.0 and act.target.yaw != 0.0  # a turn in place
            if isinstance(act, CloseGripper):
                break
        assert seen == want, seen
        assert task.blind_turns == (0 if yaw is not None else 2) and task.attempts == 1


def test_the_default_policy_turns_the_base_after_a_missed_grasp_while_turns_remain():
    from rfcompass.planner.informed import InformedFetch, InformedSettings

    rob = CAT.robot("youbot")
    for turn, want in ((True, [0.3, -0.6, "Scan"]), (False, ["Scan", "Scan", "Scan"])):
        task = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"),
                             PlannerSettings(reposition_turn=0.3, max_repositions=2, max_attempts=5),
                             InformedSettings(turn_after_miss=turn))
        assert _after_misses(task, 3) == want and task.attempts == 3


def test_success_probability_follows_the_gaussian_and_decides_go():
    from scipy.stats import norm

    from rfcompass.grasp.model import success_probability

    m = GraspModel(width=0.05, length=0.4, aperture=0.075)
    hand = Rigid2(0.5, 0.0, 0.0)
    exact = np.zeros((3, 3))
    assert success_probability(m, hand, 0.5, 0.0, 0.0, exact) == 1.0
    # lateral error of σ = slack / 2 only: holds within ±2σ
    cov = np.diag([1e-8, (m.slack / 2) ** 2, 1e-12])
    p = success_probability(m, hand, 0.5, 0.0, 0.0, cov)
    assert p == pytest.approx(norm.cdf(2) - norm.cdf(-2), abs=0.01)
    assert success_probability(m, hand, 0.5, 0.0, None, exact) < 0.6  # orientation unknown: a coin toss
    go = plan_grasp(m, 0.5, 0.0, 0.0, np.diag([1e-6, 1e-6, 1e-4]), p_go=0.97)
    again = plan_grasp(m, 0.5, 0.0, 0.0, cov, p_go=0.97)
    assert (go.decision, again.decision) == ("go", "remeasure") and again.probability == pytest.approx(p)
    # a synthetic estimator whose errors follow its covariance: its "go"s hold at least p_go of the time
    rng = np.random.default_rng(0)
    model = GraspModel(0.05, 0.4, 0.075, pad=0.02, max_misalign=math.radians(20))
    held = gos = 0
    for _ in range(400):
        s = rng.uniform(0.002, 0.009)
        c = np.diag([s * s, s * s, (s / 0.19) ** 2])
        err = rng.multivariate_normal(np.zeros(3), c)
        est = (0.5, 0.0, 0.3)
        plan = plan_grasp(model, *est, c, p_go=0.9)
        if plan.decision == "go":
            gos += 1
            held += model.succeeds(plan.hand, Rigid2(est[0] + err[0], est[1] + err[1], est[2] + err[2]))
    assert gos > 50 and held / gos >= 0.9 - 2 * math.sqrt(0.09 / gos)


def test_a_miss_moves_the_next_close_across_the_part_and_the_search_finds_it():
    """A close that held nothing says where the part is not: the next hand goes across the part,
    its chance is the one given the miss, and a search of a few closes holds
    a part that a Gaussian estimate put off the first hand much more often than closing again there."""
    from rfcompass.grasp.model import search_hand, success_probability

    m = GraspModel(0.05, 0.4, 0.075)
    cov = np.diag([0.03 ** 2, 0.03 ** 2, math.radians(6) ** 2])
    first, p0 = search_hand(m, 0.5, 0.0, 0.3, cov, [])
    assert (first.x, first.y, first.yaw) == pytest.approx((0.5, 0.0, 0.3))
    assert p0 == pytest.approx(success_probability(m, first, 0.5, 0.0, 0.3, cov))
    second, p1 = search_hand(m, 0.5, 0.0, 0.3, cov, [first])
    across = -math.sin(first.yaw) * (second.x - 0.5) + math.cos(first.yaw) * (second.y - 0.0)
    # the next window of the gripper's ±slack beside the one that missed
    assert abs(across) == pytest.approx(2 * m.slack, abs=1e-9) and 0.1 < p1 < 0.6
    plan = plan_grasp(m, 0.5, 0.0, 0.3, cov, p_go=0.97, misses=[first])
    assert plan.hand == second and plan.probability == pytest.approx(p1) and "1 miss" in plan.reason
    assert plan_grasp(m, 0.5, 0.0, 0.3, cov, p_go=0.97).hand == first  # no misses: as before
    # a part at the edge of the reach: the search closes only where the arm reaches
    # (misses at the estimate and 2.5 cm inwards: without the reach the next would be 2.5 cm outwards)
    u = np.array([-math.sin(1.5), math.cos(1.5)])
    misses = [Rigid2(0.8, 0.0, 1.5), Rigid2(0.8 + 0.025 * u[0], 0.025 * u[1], 1.5)]
    out, _ = search_hand(m, 0.8, 0.0, 1.5, cov, misses)
    assert math.hypot(out.x - 0.15, out.y) > 0.655
    edge = plan_grasp(m, 0.8, 0.0, 1.5, cov, p_go=0.97, misses=misses, arm_mount=(0.15, 0.0), reach=0.655)
    assert math.hypot(edge.hand.x - 0.15, edge.hand.y) <= 0.655 + 1e-9
    # true poses drawn from the estimate's Gaussian: five closes of the search against five at the estimate
    rng = np.random.default_rng(4)
    found = again = 0
    for _ in range(200):
        e = rng.multivariate_normal(np.zeros(3), cov)
        truth = Rigid2(0.5 + e[0], e[1], 0.3 + e[2])
        misses = []
        for _k in range(5):
            hand, _p = search_hand(m, 0.5, 0.0, 0.3, cov, misses)
            if m.succeeds(hand, truth):
                found += 1
                break
            misses.append(hand)
        again += m.succeeds(first, truth)
    assert found > 0.6 * 200 and found > 2 * again


def test_what_the_robot_sensed_of_a_miss_narrows_the_search():
    """``contact`` (a pad came down on the part): it lies under one of the pads; ``empty``: neither
    between them nor under one. With the world's contact model deciding (pushes included), the
    search that uses them holds more parts within six closes than the one told only "not held"."""
    from rfcompass.grasp.model import search_hand
    from rfcompass.world import contact

    m = GraspModel(0.05, 0.4, 0.075, pad=0.02, max_misalign=math.radians(20.0))
    hand = Rigid2(0.5, 0.0, 0.0)
    lateral = np.array([0.0, 0.0425, -0.0425, 0.1])
    zero = np.zeros(4)
    assert m.lands_on(zero, lateral, zero).tolist() == [False, True, True, False]
    assert m.between(zero, lateral, zero).tolist() == [True, True, True, False]
    like = m.outcome_likelihood("contact", zero, lateral, zero, 0.8)
    assert like.tolist() == pytest.approx([0.2, 1.0, 1.0, 0.2])
    assert m.outcome_likelihood("empty", zero, lateral, zero, 0.8).tolist() == pytest.approx([0.2, 0.2, 0.2, 1.0])
    # after a contact, the next close goes to one of the pads' sides, about a pad's offset across
    cov = np.diag([0.03 ** 2, 0.03 ** 2, math.radians(5) ** 2])
    nxt, p = search_hand(m, 0.5, 0.0, 0.0, cov, [hand], outcomes=["contact"])
    assert 0.024 <= abs(nxt.y) <= 0.06 and p > 0.3, (nxt, p)
    grip = contact.Gripper(0.075)
    cov = np.diag([0.04 ** 2, 0.04 ** 2, math.radians(5) ** 2])
    held = {True: 0, False: 0}
    for i in range(60):
        e = np.random.default_rng([7, i]).multivariate_normal(np.zeros(3), cov)
        for use in (True, False):
            def choose(misses, outcomes, use=use):
                return search_hand(m, 0.55, 0.0, 0.3, cov, misses, outcomes=outcomes if use else ())[0]
            held[use] += closes_to_hold(choose, Rigid2(0.55 + e[0], e[1], 0.3 + e[2]), (0.4, 0.05), grip,
                                        np.random.default_rng([7, i, 1]), 6) is not None
    assert held[True] >= held[False] + 8, held  # measured 48 against 32 of 60


def test_an_error_mix_with_a_tail_widens_the_search_after_misses_it_alone_explains():
    """The grasp's model of the estimate's error may be a mixture of Gaussians of its covariance times
    each scale²: without misses it lowers the chance at the estimate (the tail misses); misses that
    the covariance as it comes makes unlikely (the fingers closing fully at the estimate and 4 cm
    either side, σ 1.5 cm) lower the chance of the next close much more on the mix (the planner
    then measures again rather than searching on). With the world's contact model deciding and the
    estimate 4 cm off where it claims 1.5 cm, the search on the mix holds more parts within six
    closes than the search on the covariance as it comes."""
    from rfcompass.grasp.model import GAUSSIAN, check_mix, search_hand, success_probability
    from rfcompass.world import contact

    m = GraspModel(0.05, 0.4, 0.075, pad=0.02, max_misalign=math.radians(20.0))
    cov = np.diag([0.015 ** 2, 0.015 ** 2, math.radians(4) ** 2])
    mix = ((1.0, 0.6), (2.0, 0.35), (4.0, 0.05))
    hand = Rigid2(0.5, 0.0, 0.0)
    p1 = success_probability(m, hand, 0.5, 0.0, 0.0, cov)
    pm = success_probability(m, hand, 0.5, 0.0, 0.0, cov, mix=mix)
    p2 = success_probability(m, hand, 0.5, 0.0, 0.0, cov * 4)
    assert p2 < pm < p1 and success_probability(m, hand, 0.5, 0.0, 0.0, cov, mix=((1.0, 2.0),)) == pytest.approx(p1)
    assert pm == pytest.approx(0.6 * p1 + 0.35 * p2 + 0.05 * success_probability(m, hand, 0.5, 0.0, 0.0, cov * 16))
    misses = [hand, Rigid2(0.5, 0.04, 0.0), Rigid2(0.5, -0.04, 0.0)]
    _, p_narrow = search_hand(m, 0.5, 0.0, 0.0, cov, misses, outcomes=["empty"] * 3, mix=GAUSSIAN)
    wide, p_wide = search_hand(m, 0.5, 0.0, 0.0, cov, misses, outcomes=["empty"] * 3, mix=mix)
    assert p_wide < 0.5 * p_narrow, (p_narrow, p_wide)  # measured 0.22 against 0.53
    plan = plan_grasp(m, 0.5, 0.0, 0.0, cov, p_go=0.97, misses=misses, outcomes=["empty"] * 3, mix=mix)
    assert plan.hand == wide and plan.probability == pytest.approx(p_wide)
    for bad in ([], [(0.5, 1.0)], [(1.0, -1.0)], [(1.0, 0.0)], [(1.0, float("nan"))], [1.0]):
        with pytest.raises(InputError, match="error mix"):
            check_mix(bad)
    grip = contact.Gripper(0.075)
    held = {mix: 0, GAUSSIAN: 0}
    for i in range(60):
        e = np.random.default_rng([11, i]).normal(0.0, 0.04, 2)
        for mx in held:
            def choose(misses, outcomes, mx=mx):
                return plan_grasp(m, 0.55, 0.0, 0.3, cov, p_go=0.97, misses=misses, outcomes=outcomes, mix=mx).hand
            held[mx] += closes_to_hold(choose, Rigid2(0.55 + e[0], e[1], 0.3), (0.4, 0.05), grip,
                                       np.random.default_rng([11, i, 1]), 6) is not None
    assert held[mix] >= held[GAUSSIAN] + 5, held  # measured 49 against 40 of 60


def test_a_wide_search_reaches_an_estimate_far_off_its_covariance():
    """An estimate 12–18 cm off where it claims 3 cm (a tag placed through the robot's multipath):
    closes near it hold nothing, and only a search that reaches that far across finds the part.
    ``search_range`` 0.25 m with ``miss_trust`` 0.99 goes past six slacks (7.5 cm, the default)
    once the misses near the estimate ruled it out, and holds such parts within eight closes far
    more often (world's contact model, pushes included); at 0.8 the search comes back to the
    estimate after three closes on nothing there and 7.5 cm either side, whatever its range.
    Without misses the hand is the estimate's whatever the range."""
    from rfcompass.core.errors import ConfigError
    from rfcompass.grasp.model import search_hand
    from rfcompass.grasp.service import Settings as GraspSettings
    from rfcompass.world import contact

    m = GraspModel(0.05, 0.4, 0.075, pad=0.02, max_misalign=math.radians(20.0))
    cov = np.diag([0.03 ** 2, 0.03 ** 2, math.radians(5) ** 2])
    mix = ((1.0, 0.6), (2.0, 0.35), (4.0, 0.05))
    assert search_hand(m, 0.55, 0.0, 0.0, cov, [], mix=mix, search_range=0.25)[0] == Rigid2(0.55, 0.0, 0.0)
    # the fingers closed fully at the estimate and 7.5 cm either side: the part is further across
    misses = [Rigid2(0.55, 0.0, 0.0), Rigid2(0.55, 0.075, 0.0), Rigid2(0.55, -0.075, 0.0)]
    empty = ["empty"] * 3
    near, _ = search_hand(m, 0.55, 0.0, 0.0, cov, misses, outcomes=empty, mix=mix, miss_trust=0.99)
    back, _ = search_hand(m, 0.55, 0.0, 0.0, cov, misses, outcomes=empty, mix=mix, search_range=0.25)
    far, p = search_hand(m, 0.55, 0.0, 0.0, cov, misses, outcomes=empty, mix=mix, search_range=0.25,
                         miss_trust=0.99)
    assert abs(near.y) <= 0.075 + 1e-9 and back.y == 0.0 and abs(far.y) > 0.075 and p > 0.0, (near, back, far, p)
    with pytest.raises(ConfigError, match="search_range"):
        GraspSettings(search_range=0.0).check()
    GraspSettings(search_range=None).check()
    grip = contact.Gripper(0.075)
    held = {(None, 0.8): 0, (0.25, 0.99): 0}
    for i in range(6):
        rng = np.random.default_rng([13, i])
        truth = Rigid2(0.55 + rng.normal(0, 0.01), rng.choice([-1, 1]) * rng.uniform(0.12, 0.18), rng.normal(0, 0.05))
        for how in held:
            def choose(misses, outcomes, how=how):
                return search_hand(m, 0.55, 0.0, 0.0, cov, misses, outcomes=outcomes, mix=mix, search_range=how[0],
                                   miss_trust=how[1])[0]
            rng_close = np.random.default_rng([13, i, 1])
            held[how] += closes_to_hold(choose, truth, (0.4, 0.05), grip, rng_close, 8) is not None
    assert held[(0.25, 0.99)] >= held[(None, 0.8)] + 4, held  # measured 5 of 6 against 0


def test_a_search_whose_likeliest_close_is_beyond_the_reach_says_out_of_reach():
    """An estimate 5.5 cm inside the edge of the reach (0.60 m from the mount, 0.655 reach), the part
    turned so that the fingers close along the line from the mount: closes on nothing at the
    estimate, inwards and a little outwards leave the likeliest close beyond the reach. With ``reach_gain`` the plan
    says ``out_of_reach`` with that hand and its chance; without it the search keeps to the reach,
    and with the estimate's own centre beyond the reach the answer is the old one."""
    from rfcompass.core.errors import ConfigError
    from rfcompass.grasp.service import Settings as GraspSettings

    m = GraspModel(0.05, 0.4, 0.075, pad=0.02, max_misalign=math.radians(20.0))
    yaw = math.pi / 2  # the part lies across the line from the mount: the fingers close along it
    cov = np.diag([0.03 ** 2, 0.03 ** 2, math.radians(5) ** 2])
    mix = ((1.0, 0.6), (2.0, 0.35), (4.0, 0.05))
    x = 0.15 + 0.60  # the estimate, 0.60 m from the mount at (0.15, 0)
    misses = [Rigid2(x + d, 0.0, hand_yaw_for(yaw)) for d in (0.0, -0.0125, -0.025, -0.0375, -0.05, 0.0125, 0.025)]
    kw = dict(p_go=0.97, misses=misses, outcomes=["empty"] * len(misses), mix=mix, arm_mount=(0.15, 0.0), reach=0.655)
    far = plan_grasp(m, x, 0.0, yaw, cov, reach_gain=2.0, **kw)
    keep = plan_grasp(m, x, 0.0, yaw, cov, **kw)
    assert far.decision == "out_of_reach" and math.hypot(far.hand.x - 0.15, far.hand.y) > 0.655, far
    assert far.probability > 2.0 * keep.probability and "beyond its reach" in far.reason, (far, keep)
    assert keep.decision == "remeasure" and math.hypot(keep.hand.x - 0.15, keep.hand.y) <= 0.655, keep
    # no misses: the hand over the estimate, whatever the gain
    assert plan_grasp(m, x, 0.0, yaw, cov, p_go=0.97, mix=mix, reach_gain=2.0).hand.x == pytest.approx(x)
    # the estimate's centre itself beyond the reach: out_of_reach over the centre, as always
    beyond = plan_grasp(m, 0.9, 0.0, yaw, cov, reach_gain=2.0, **{**kw, "misses": misses[:1], "outcomes": ["empty"]})
    assert beyond.decision == "out_of_reach" and beyond.hand.x == pytest.approx(0.9)
    with pytest.raises(ConfigError, match="reach_gain"):
        GraspSettings(reach_gain=0.0).check()
    GraspSettings(reach_gain=None).check()


def test_the_default_policy_moves_the_base_closer_for_a_close_beyond_the_reach():
    """After misses, a plan that says ``out_of_reach`` with a hand beyond the reach while the
    estimate is within it moves the base along the line from the mount to that hand, so that the
    hand ends where the stand-off puts a part, and asks for the plan again at once (no scan), the
    misses carried; once ``max_reach_moves`` are spent it closes at the edge of the reach. An
    ``out_of_reach`` for an estimate beyond the reach still navigates."""
    from rfcompass.planner.informed import InformedFetch, InformedSettings

    rob = CAT.robot("youbot")
    task = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"), PlannerSettings(max_attempts=9),
                         InformedSettings(max_reach_moves=1))
    task.start()
    task.phase = "grasping"
    task.last = Estimate(0.70, 0.0, math.pi / 2, cov=np.diag([4e-4, 4e-4, 1e-3]))
    hand0 = Rigid2(0.70, 0.0, math.pi / 2)
    task.close(hand0)
    assert isinstance(task.on_grasp_result(False), PlanGrasp)
    far = Rigid2(0.83, 0.0, math.pi / 2)  # 0.68 m from the mount
    move = task.on_grasp_plan("out_of_reach", far, 0.4)
    r0 = math.hypot(task.s.standoff - rob.arm_mount[0], rob.arm_mount[1])
    assert isinstance(move, MoveBase) and move.target.yaw == 0.0 and move.target.y == pytest.approx(0.0)
    assert move.target.x == pytest.approx(0.68 - r0) and "beyond the arm's reach" in move.why
    task.after_base_move(move.target)
    again = task.on_motion_done(True)
    assert isinstance(again, PlanGrasp) and again.misses[0].x == pytest.approx(0.70 - move.target.x)
    assert again.estimate.x == pytest.approx(0.70 - move.target.x)
    # the plan after the move holds poorly: a fine scan from here, no turn first
    assert isinstance(task.on_grasp_plan("remeasure", Rigid2(0.52, 0.0, math.pi / 2), 0.01), Scan)
    # the move spent: a close beyond the reach is made at its edge
    task.phase = "grasping"
    task.last = Estimate(0.60, 0.0, math.pi / 2, cov=np.diag([4e-4, 4e-4, 1e-3]))
    edge = task.on_grasp_plan("out_of_reach", Rigid2(0.85, 0.0, math.pi / 2), 0.3)
    assert isinstance(edge, CloseGripper) and math.hypot(edge.hand.x - 0.15, edge.hand.y) <= rob.arm_reach
    assert edge.hand.x == pytest.approx(0.15 + rob.arm_reach - 1e-3)
    # the estimate itself beyond the reach: back to navigating, as before
    task.on_grasp_result(False)
    task.searching = False
    task.last = Estimate(1.2, 0.0, 0.0, cov=np.diag([4e-4, 4e-4, 1e-3]))
    nav = task.on_grasp_plan("out_of_reach", Rigid2(1.2, 0.0, 0.0), None)
    assert isinstance(nav, MoveBase) and task.phase == "navigating"


def test_the_grasp_service_takes_misses_and_says_the_chance():
    from rfcompass.grasp.service import GraspNode
    from rfcompass.grasp.service import Settings as GraspSettings

    node = GraspNode(None, GraspSettings(), CAT)
    cov = np.diag([0.02 ** 2, 0.02 ** 2, math.radians(5) ** 2])
    body = {"robot": "youbot", "part": "table_leg_3", "sweep_id": "s1",
            "estimate": {"x": 0.5, "y": 0.0, "yaw": 0.0, "uncertainty": {"covariance": cov}}}
    req = FakeRequest("rfc/youbot/grasp/table_leg_3", body)
    node.on_request(req)
    first = req.replies[0][1]
    assert first["hand"]["y"] == pytest.approx(0.0) and 0 < first["probability"] < 0.97
    req = FakeRequest("rfc/youbot/grasp/table_leg_3", {**body, "misses": [first["hand"]]})
    node.on_request(req)
    after = req.replies[0][1]
    assert abs(after["hand"]["y"]) > 0.01 and after["probability"] < first["probability"] + 0.2
    assert node.searched == 1
    # v3: what the robot sensed of the miss. The fingers closed fully: the part is not within a pad's
    # reach of that hand (7 cm), which this estimate (σ 2 cm) does not believe: the close that missed
    # is taken as the likeliest again, not the window beside it; on the service's error mix
    # (error_mix: a tail of wider Gaussians, which such a miss weighs up) with a lower chance
    sensed_body = {**body, "misses": [first["hand"]], "outcomes": ["empty"]}
    asis = GraspNode(None, GraspSettings(error_mix=((1.0, 1.0),)), CAT)
    req = FakeRequest("rfc/youbot/grasp/table_leg_3", sensed_body)
    asis.on_request(req)
    sensed = req.replies[0][1]
    assert sensed["hand"]["y"] == pytest.approx(0.0) and sensed["probability"] != pytest.approx(after["probability"])
    req = FakeRequest("rfc/youbot/grasp/table_leg_3", sensed_body)
    node.on_request(req)
    widened = req.replies[0][1]
    assert widened["hand"]["y"] == pytest.approx(0.0) and widened["probability"] < sensed["probability"] - 0.05
    with pytest.raises(Exception, match="one per miss"):
        node.on_request(FakeRequest("rfc/youbot/grasp/table_leg_3",
                                    {**body, "misses": [first["hand"]], "outcomes": ["contact", "empty"]}))


def test_the_misses_evidence_says_how_well_they_agree_with_the_estimate():
    """Without misses the evidence is 1; closes that held nothing at and beside the estimate take its
    weight away, one after the other, and a miss that the estimate's own hand contradicts (the
    fingers closed fully there, σ 2 cm) takes more than one far from it. The grasp service says it
    with the chance (``rfc.grasp`` v3 ``evidence``), null without misses, and the reply is valid."""
    from rfcompass.grasp.model import misses_evidence
    from rfcompass.grasp.service import GraspNode
    from rfcompass.grasp.service import Settings as GraspSettings
    from rfcompass.mesh import registry

    m = GraspModel(0.05, 0.4, 0.075, pad=0.02, max_misalign=math.radians(20.0))
    cov = np.diag([0.02 ** 2, 0.02 ** 2, math.radians(5) ** 2])
    assert misses_evidence(m, 0.55, 0.0, 0.0, cov, []) == pytest.approx(1.0)
    hands = [Rigid2(0.55, d, 0.0) for d in (0.0, 0.0125, -0.0125)]
    ev = [misses_evidence(m, 0.55, 0.0, 0.0, cov, hands[:k], outcomes=["empty"] * k) for k in (1, 2, 3)]
    assert 1.0 > ev[0] > ev[1] > ev[2] > 0.0, ev
    far = misses_evidence(m, 0.55, 0.0, 0.0, cov, [Rigid2(0.55, 0.2, 0.0)], outcomes=["empty"])
    assert far > ev[0] and far == pytest.approx(1.0, abs=0.01), (far, ev)
    node = GraspNode(None, GraspSettings(), CAT)
    body = {"robot": "youbot", "part": "table_leg_3", "sweep_id": "s1",
            "estimate": {"x": 0.5, "y": 0.0, "yaw": 0.0, "uncertainty": {"covariance": cov}}}
    for extra, expect in (({}, None), ({"misses": [{"x": 0.5, "y": 0.0, "yaw": 0.0}], "outcomes": ["empty"]}, "share")):
        req = FakeRequest("rfc/youbot/grasp/table_leg_3", {**body, **extra})
        node.on_request(req)
        reply = req.replies[0][1]
        assert (reply["evidence"] is None) if expect is None else (0.0 < reply["evidence"] < 1.0), reply
        if expect:
            assert f"leave {reply['evidence']:.0%} of the estimate's weight" in reply["reason"]
        registry.validate({"schema": "rfc.grasp", "version": 3, "stamp_ns": 1, "frame": "youbot/base", **reply})


def test_the_default_policy_scans_rather_than_closes_when_the_misses_refute_the_estimate():
    """After a miss, a plan whose chance would have it close again at once (``search_p``) still turns
    the base and scans when its misses leave less than ``min_evidence`` of the estimate's weight; a
    grasp service that sends no evidence counts as agreeing; the setting is a share."""
    from rfcompass.core.errors import ConfigError
    from rfcompass.planner.informed import InformedFetch, InformedSettings

    rob = CAT.robot("youbot")

    def after_miss(evidence):
        task = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"), PlannerSettings(max_attempts=9),
                             InformedSettings(search_p=0.02, max_search=10, min_evidence=0.15))
        task.start()
        task.phase = "grasping"
        task.last = Estimate(0.5, 0.0, 0.0, cov=np.diag([4e-4, 4e-4, 1e-3]))
        task.close(Rigid2(0.5, 0.0, 0.0))
        assert isinstance(task.on_grasp_result(False), PlanGrasp)
        return task.on_grasp_plan("remeasure", Rigid2(0.5, 0.0125, 0.0), 0.2, evidence)

    assert isinstance(after_miss(0.5), CloseGripper)
    assert isinstance(after_miss(None), CloseGripper)
    refuted = after_miss(0.1)
    assert isinstance(refuted, MoveBase) and refuted.target.yaw != 0.0  # the turn before the next fine scan
    with pytest.raises(ConfigError, match="min_evidence"):
        InformedSettings(min_evidence=1.5)


def test_each_miss_keeps_what_the_robot_sensed_of_it_and_the_request_carries_them():
    from rfcompass.mesh.codec import decode, encode
    from rfcompass.planner.informed import InformedFetch, InformedSettings
    from rfcompass.planner.service import _solution

    rob = CAT.robot("youbot")
    task = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"), PlannerSettings(max_attempts=9),
                         InformedSettings(search_p=0.2, max_search=3))
    task.start()
    task.phase = "grasping"
    task.last = Estimate(0.5, 0.0, 0.3, cov=np.diag([4e-4, 4e-4, 1e-2]))
    for outcome in ("contact", "empty", "made-up", None):
        task.close(Rigid2(0.5, 0.0, 0.3))
        ask = task.on_grasp_result(False, outcome=outcome)
    assert isinstance(ask, PlanGrasp) and ask.outcomes == ("contact", "empty", "unknown", "unknown")
    assert len(ask.misses) == len(ask.outcomes) == 4
    task.after_base_move(Rigid2(0.1, 0.0, 0.2))  # carried with their misses, in order
    assert task.outcomes == ["contact", "empty", "unknown", "unknown"] and len(task.misses) == 4
    body = {"robot": "youbot", "part": "table_leg_3", "estimate": _solution(task.last),
            "misses": [{"x": m.x, "y": m.y, "yaw": m.yaw} for m in ask.misses], "outcomes": list(ask.outcomes)}
    msg = decode(encode("rfc.grasp.request", body, frame="youbot/base"), expect="rfc.grasp.request")
    assert msg.version == 3 and msg["outcomes"] == ["contact", "empty", "unknown", "unknown"]
    with pytest.raises(Exception, match="outcomes"):
        encode("rfc.grasp.request", {**body, "outcomes": ["pushed"] * 4}, frame="youbot/base")
    # one vocabulary: the grasp model's, the schema's, and what the world's contact outcomes map to
    import json
    import pathlib

    from rfcompass.grasp.model import OUTCOMES
    from rfcompass.world.contact import SENSED

    schema = json.loads((pathlib.Path(__file__).parents[2] / "schemas" / "rfc.grasp.request.v3.json").read_text())
    assert schema["properties"]["outcomes"]["items"]["enum"] == [*OUTCOMES, "unknown"]
    assert set(SENSED.values()) == set(OUTCOMES)


def test_the_default_policy_closes_again_across_the_part_after_a_miss_then_scans():
    """After a miss the task asks for a plan with the miss; a plan that holds with ``search_p`` is
    closed at once (no scan), at most ``max_search`` times; a poorer one turns the base and scans.
    The misses are carried through base moves."""
    from rfcompass.planner.informed import InformedFetch, InformedSettings

    rob = CAT.robot("youbot")
    task = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"),
                         PlannerSettings(reposition_turn=0.3, max_repositions=2, max_attempts=9),
                         InformedSettings(search_p=0.2, max_search=2))
    task.start()
    task.phase = "grasping"
    task.last = Estimate(0.5, 0.0, 0.0, cov=np.diag([4e-4, 4e-4, 1e-3]))
    hand0 = Rigid2(0.5, 0.0, 0.0)
    assert isinstance(task.close(hand0), CloseGripper)
    ask = task.on_grasp_result(False)
    assert isinstance(ask, PlanGrasp) and ask.misses == (hand0,)
    hand1 = Rigid2(0.5, 0.0125, 0.0)
    close = task.on_grasp_plan("remeasure", hand1, 0.3)
    assert isinstance(close, CloseGripper) and close.hand == hand1 and task.attempts == 2
    ask = task.on_grasp_result(False)
    assert isinstance(ask, PlanGrasp) and ask.misses == (hand0, hand1)
    assert isinstance(task.on_grasp_plan("remeasure", Rigid2(0.5, -0.0125, 0.0), 0.25), CloseGripper)
    turn = task.on_grasp_result(False)  # max_search closes made: the base turns
    assert isinstance(turn, MoveBase) and turn.target.yaw == pytest.approx(0.3)
    task.after_base_move(turn.target)
    carried = task.misses[0]
    assert math.hypot(carried.x, carried.y) == pytest.approx(0.5) and carried.yaw == pytest.approx(-0.3)
    assert isinstance(task.on_motion_done(True), Scan) and task.searches == 0
    # a poor plan after a miss: no close, the base turns
    task.phase = "grasping"
    task.close(Rigid2(0.5, 0.0, 0.0))
    assert isinstance(task.on_grasp_result(False), PlanGrasp)
    low = task.on_grasp_plan("remeasure", Rigid2(0.5, 0.02, 0.0), 0.05)
    assert isinstance(low, MoveBase) and task.attempts == 4
    # a failed command (not a close on nothing) is no miss
    n = len(task.misses)
    task.close(Rigid2(0.4, 0.0, 0.0))
    task.on_grasp_result(False, closed=False)
    assert len(task.misses) == n


def test_an_estop_is_sent_again_until_the_robot_confirms_it():
    """One put may be lost on its way: the command repeats the same message every ``resend`` s until
    the robot's status confirms it, and gives up (reporting how often it sent it) at the timeout."""
    from rfcompass.mesh.estop import send_until_confirmed

    puts = []
    ok, n = send_until_confirmed(lambda: puts.append(1), lambda t: len(puts) >= 3, timeout=5.0, resend=0.01)
    assert ok and n == 3 and len(puts) == 3
    waited = []

    def never(t):
        waited.append(t)
        time.sleep(t)
        return False

    ok, n = send_until_confirmed(lambda: puts.append(1), never, timeout=0.2, resend=0.05)
    assert not ok and 3 <= n <= 6 and all(0.0 <= t <= 0.05 for t in waited)


def test_after_a_miss_an_attempt_takes_at_most_max_fine_after_miss_fine_scans():
    """Before any miss a remeasure after one fine scan scans again (``max_fine`` 4); once a grasp
    missed, ``max_fine_after_miss`` 1 closes instead; None (the default) keeps ``max_fine`` throughout."""
    from rfcompass.planner.informed import InformedFetch, InformedSettings

    rob = CAT.robot("youbot")
    hand = Rigid2(0.55, 0.0, 0.0)

    def decide(misses, **informed):
        task = InformedFetch(rob, CAT.part("table_leg_3"), CAT.gripper("youbot"), informed=InformedSettings(**informed))
        task.phase, task.fine_scans, task.hand = "grasping", 1, hand
        task.last = Estimate(0.55, 0.0, 0.1, np.diag([0.03**2, 0.03**2, 0.1**2]))
        task.misses = list(misses)
        return task.on_grasp_plan("remeasure", hand, 0.1)

    missed = [Rigid2(0.55, 0.02, 0.1)]
    assert InformedSettings().max_fine_after_miss is None  # the default: max_fine throughout
    assert isinstance(decide(missed), Scan)
    assert isinstance(decide([], max_fine_after_miss=1), Scan)
    assert isinstance(decide(missed, max_fine_after_miss=1), CloseGripper)


def test_the_grasp_search_table_runs_with_the_defaults_and_a_wide_search():
    """``tools/grasp_search_table.py`` prints its table with the grasp service's defaults (no search
    range: six slacks) and with ``--far``, ``--search-range`` and ``--miss-trust`` (a few draws)."""
    import pathlib
    import subprocess
    import sys

    tool = pathlib.Path(__file__).resolve().parents[2] / "tools" / "grasp_search_table.py"
    for extra in ([], ["--far", "0.1", "0.2", "--search-range", "0.25", "--miss-trust", "0.99"]):
        out = subprocess.run([sys.executable, str(tool), "--draws", "3", "--closes", "2", "--hows", "mix", "estimate",
                              *extra], capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr
        lines = out.stdout.splitlines()
        assert ("six slacks" if not extra else "search range 25 cm, miss trust 0.99") in lines[0], lines[0]
        assert [x.split("|")[1].strip() for x in lines if x.startswith("| ") and x[2].isdigit()] == ["1", "2"]
