"""The pieces the experiments add to the stages: NLOS scenes of the world runner, the motion-capture
model, the planner's navigate / localize modes (pure code, no Zenoh)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rfcompass.catalog.model import default_catalog
from rfcompass.core.errors import ConfigError, InputError
from rfcompass.core.frames import Rigid2, concat
from rfcompass.mocap.model import MocapModel, blocked, marker_points, ring_cameras
from rfcompass.planner.fetch import (
    Estimate,
    FetchTask,
    Finish,
    MoveBase,
    MoveHand,
    Observation,
    PlannerSettings,
    Scan,
)
from rfcompass.world import Panel, World
from rfcompass.world.channel import one_way
from rfcompass.world.service import Settings, board_for, fetch_scene, follow_tracks, reach_scene, scene_for

CAT = default_catalog()


# -- world runner scenes ------------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 3, 7])
def test_nlos_fetch_scene_puts_the_chair_over_the_moved_part(seed):
    los = fetch_scene("large_hall", seed, "table_leg_3")
    nlos = fetch_scene("large_hall", seed, "table_leg_3", nlos=True)
    assert los.parts == nlos.parts  # same placement, only obstacles added
    px, py, _ = nlos.parts["table_leg_3"]
    d = math.hypot(px - los.base_pose[0], py - los.base_pose[1])
    assert 2.0 <= d <= 6.0
    seat = next(p for p in nlos.panels if p.name == "chair_seat")
    assert seat.centre[:2] == pytest.approx((px, py))
    sides = [p for p in nlos.panels if p.name.startswith("chair_side")]
    assert len(sides) == 4
    legs = [s for s in nlos.scatterers if s.name == "chair_leg"]
    assert len(legs) == 5 and all(math.hypot(s.position[0] - px, s.position[1] - py) < 0.31 for s in legs)
    # the preset's board stood by the preset's own track: the runner places one per pass instead
    assert not any(p.name == "board" for p in nlos.panels)
    assert not los.panels
    # the furniture is the same in both
    assert [s for s in los.scatterers] == [s for s in nlos.scatterers if s.name.startswith("furniture")]


def test_reach_scene_keeps_the_part_within_reach_of_the_hand():
    for seed in range(4):
        sc = reach_scene("large_hall", seed, "table_leg_6", nlos=True)
        w = World(sc)
        hand = concat(w.robot.hand_commanded, w.robot.base2world)  # the preset places the part by the command
        part = w.parts["table_leg_6"]
        assert math.hypot(part.x - hand.x, part.y - hand.y) <= 0.25 + 1e-9
        assert any(p.name == "chair_seat" for p in sc.panels)


def test_board_stands_between_each_track_and_the_robot():
    sc = fetch_scene("large_hall", 2, "table_leg_3", nlos=True)
    w = World(sc)
    base = w.robot.base2world
    for tr in follow_tracks(base, sc.room.size, 2):
        board, posts = board_for(tr, base.translation, np.random.default_rng(0))
        cen = np.array(tr.start) + 0.5 * tr.length * np.array([math.cos(tr.heading), math.sin(tr.heading)])
        # the straight line from the track's centre to the robot crosses the board
        seg = np.array([[cen[0], cen[1], 0.3]]), np.array([[base.x, base.y, 0.3]])
        assert blocked(seg[0], seg[1], [board])[0, 0]
        assert board.width == 1.5 and board.height == 2.2 and len(posts) == 2


def test_board_attenuates_the_channel_to_the_robot():
    sc = fetch_scene("large_hall", 2, "table_leg_3")
    w = World(sc)
    tr = follow_tracks(w.robot.base2world, sc.room.size, 1)[0]
    board, _ = board_for(tr, w.robot.base2world.translation, np.random.default_rng(0))
    from rfcompass.world.channel import Geometry

    ant = np.array([[*tr.start, tr.height]])
    tag = np.array([[w.robot.base2world.x, w.robot.base2world.y, 0.3]])
    free = one_way(Geometry(sc.room), ant, tag, 920e6)
    through = one_way(Geometry(sc.room, (board,)), ant, tag, 920e6)
    assert abs(through[0]) < 0.95 * abs(free[0])  # weaker, not just different: measured 0.88 (-1.1 dB)


def test_world_settings_check_layout_and_build_the_scene():
    s = Settings(room="large_hall", layout="reach", part="table_leg_1", nlos=True, seed=1)
    assert scene_for(s).name == "large_hall/reach/table_leg_1/nlos/seed1"
    with pytest.raises(ConfigError, match="layout"):
        Settings(layout="somewhere")


# -- motion capture -------------------------------------------------------------------------------
def test_mocap_sees_a_part_in_the_open_and_not_under_the_chair():
    for nlos in (False, True):
        sc = fetch_scene("large_hall", 5, "table_leg_3", nlos=nlos)
        m = MocapModel(ring_cameras(sc.room.size), tuple(sc.panels))
        part = Rigid2.from_sequence(sc.parts["table_leg_3"])
        assert m.tracked(part, 0.4) is (not nlos)
        base = Rigid2.from_sequence(sc.base_pose)
        got = m.measure(part, base, 0.4, np.random.default_rng(0))
        if nlos:
            assert got is None
        else:
            true = concat(part, base.inverse())
            assert math.hypot(got.x - true.x, got.y - true.y) < 0.01


def test_mocap_needs_enough_markers_and_cameras():
    cams = np.array([[0.0, 0.0, 2.0], [4.0, 0.0, 2.0]])
    part = Rigid2(2.0, 2.0, 0.0)
    # a wall-like panel hiding the markers from the second camera only
    wall = Panel((3.0, 1.0, 1.0), (1, -1, 0), (0, 0, 1), 3.0, 2.0)
    m = MocapModel(cams, (wall,), markers=4, min_markers=3, min_cameras=2)
    assert list(m.seen(part, 0.4)) == [1, 1, 1, 1]
    assert not m.tracked(part, 0.4)
    assert MocapModel(cams, (wall,), min_cameras=1).tracked(part, 0.4)
    assert marker_points(part, 0.4, 4)[:, 0] == pytest.approx([1.85, 1.95, 2.05, 2.15])
    with pytest.raises(InputError):
        MocapModel(np.zeros((0, 3)))
    with pytest.raises(InputError):
        MocapModel(cams, markers=2, min_markers=3)


# -- planner modes --------------------------------------------------------------------------------
def _obs(p2b: Rigid2, hand: Rigid2) -> Observation:
    robot, part = CAT.robot("youbot"), CAT.part("table_leg_3")
    tags = robot.tag_positions(hand)
    prox = {}
    for t in part.tags:
        pt = p2b.apply(t.xy)
        for rid, xy in tags.items():
            prox[(t.id, rid)] = float(np.hypot(*(pt - np.asarray(xy))))
    cov = np.diag([1e-6, 1e-6, 1e-4])
    return Observation(Estimate(p2b.x, p2b.y, p2b.yaw, cov), prox, hand)


@pytest.mark.parametrize("policy", ["steps", "informed"])
def test_navigate_mode_ends_in_reach(policy):
    """Both policies end the §6.1 task once the part is in reach, the hand never moved: the informed
    one also when the estimate carried through its last move (no scan after it) says so."""
    from rfcompass.planner.informed import make_task

    robot = CAT.robot("youbot")
    task = make_task(robot, CAT.part("table_leg_3"), CAT.gripper("youbot"),
                     PlannerSettings(mode="navigate", policy=policy))
    part2world, base = Rigid2(3.0, 1.0, 0.4), Rigid2.identity()
    action = task.start()
    kinds = []
    for _ in range(50):
        kinds.append(type(action).__name__)
        if isinstance(action, Finish):
            break
        if isinstance(action, Scan):
            action = task.on_observation(_obs(concat(part2world, base.inverse()), robot.default_hand))
        else:
            assert isinstance(action, MoveBase), kinds
            base = concat(action.target, base)
            task.after_base_move(action.target)  # as the planner's runner does after every base move
            action = task.on_motion_done(True)
    assert isinstance(action, Finish) and action.success and "in reach" in action.reason
    if policy == "informed":
        assert kinds[-2] == "MoveBase", kinds  # ended on the carried estimate, without a scan
    assert task.phase == "done" and task.attempts == 0
    p2b = concat(part2world, base.inverse())
    assert math.hypot(p2b.x - robot.arm_mount[0], p2b.y - robot.arm_mount[1]) <= robot.arm_reach


def test_localize_mode_positions_the_hand_and_stops_before_the_grasp():
    robot = CAT.robot("youbot")
    task = FetchTask(robot, CAT.part("table_leg_3"), CAT.gripper("youbot"),
                     PlannerSettings(mode="localize", max_hand_moves=2))
    assert task.phase == "positioning"
    p2b = Rigid2(0.5, 0.1, 0.3)
    hand = robot.default_hand
    action = task.start()
    moves = 0
    while not isinstance(action, Finish):
        if isinstance(action, Scan):
            action = task.on_observation(_obs(p2b, hand))
        else:
            assert isinstance(action, MoveHand)  # the base never moves in this mode
            hand = action.target
            moves += 1
            action = task.on_motion_done(True)
    assert action.success and action.reason.startswith("localized") and 1 <= moves <= 2
    assert task.attempts == 0


def test_unknown_planner_mode_is_refused():
    with pytest.raises(ConfigError, match="mode"):
        PlannerSettings(mode="dance")
