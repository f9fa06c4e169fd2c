"""The world's grasp outcome from contact geometry, on hand-computed cases.

The part is the catalog's table leg, 40 x 5 cm; the youBot gripper opens 7.5 cm tip to tip, its
pads 2 cm along the hand's x and 1 cm thick: the pads' inner faces at y = +-3.75 cm, their outer
faces at +-4.75 cm.
"""

import math

import numpy as np
import pytest

from rfcompass.core.errors import InputError
from rfcompass.core.frames import Rigid2, concat
from rfcompass.world.contact import Gripper, Push, grasp

SIZE = (0.4, 0.05)
GRIP = Gripper(0.075)
HAND = Rigid2(2.0, 1.0, 0.4)  # the hand somewhere in the room


def _try(dx, dy, dyaw, seed=0, size=SIZE, gripper=GRIP):
    """Grasp with the part at (dx, dy, dyaw) in the hand frame."""
    part = concat(Rigid2(dx, dy, dyaw), HAND)
    return part, grasp(HAND, part, size, gripper, np.random.default_rng(seed))


def _in_hand(pose: Rigid2) -> Rigid2:
    return concat(pose, HAND.inverse())


def test_centred_and_aligned_is_held_where_it_lies():
    part, c = _try(0.0, 0.0, 0.0)
    assert c.held and c.outcome == "held"
    assert c.part2hand.as_list() == pytest.approx([0.0, 0.0, 0.0])
    assert c.part2world.as_list() == pytest.approx(part.as_list())


def test_one_centimetre_across_is_held_and_centred_by_the_closing():
    # the part spans y in [-1.5, 3.5] cm: clear of the pad at [3.75, 4.75] cm
    _, c = _try(0.0, 0.01, 0.0)
    assert c.held and c.part2hand.as_list() == pytest.approx([0.0, 0.0, 0.0])


def test_two_centimetres_across_puts_a_pad_on_the_part_and_pushes_it_away():
    # the part spans y in [-0.5, 4.5] cm: the +y pad (3.75-4.75 cm) lands on it
    _, c = _try(0.0, 0.02, 0.0)
    assert c.outcome == "pad_on_part" and not c.held and c.part2hand is None
    moved = _in_hand(c.part2world)
    step = moved.y - 0.02
    assert -0.02 - 1e-9 <= step <= -0.003 + 1e-9  # 3 mm to 2 cm, away from the pad (towards -y)
    assert moved.x == pytest.approx(0.0, abs=1e-9)


def test_eight_centimetres_across_is_a_miss_and_the_part_stays():
    # the part spans y in [5.5, 10.5] cm: beyond the pad's outer face, not between the pads
    part, c = _try(0.0, 0.08, 0.0)
    assert c.outcome == "missed" and c.part2world == part


def test_a_turn_of_15_degrees_is_squared_up_25_slips_60_lands_on_a_pad():
    # across the pads' 2 cm band the turned bar needs w / (2 cos a) + 1 cm * tan a of half-opening:
    # 15°: 2.85 cm, 25°: 3.22 cm (both under 3.75 cm: the pads come down clear); 60°: 6.7 cm
    _, c15 = _try(0.0, 0.0, math.radians(15))
    assert c15.held and c15.part2hand.as_list() == pytest.approx([0.0, 0.0, 0.0])
    _, c25 = _try(0.0, 0.0, math.radians(25))
    assert c25.outcome == "slipped" and "25°" in c25.reason
    moved = _in_hand(c25.part2world)
    assert 0.003 - 1e-9 <= abs(moved.y) <= 0.02 + 1e-9 and moved.x == pytest.approx(0.0, abs=1e-9)
    _, c60 = _try(0.0, 0.0, math.radians(60))
    assert c60.outcome == "pad_on_part"


def test_the_contact_line_must_cross_the_part_short_of_its_end():
    # the contact line may cross the part's axis up to 20 - 1 = 19 cm from its centre
    _, c15 = _try(0.15, 0.0, 0.0)
    assert c15.held and c15.part2hand.as_list() == pytest.approx([0.15, 0.0, 0.0])
    _, c195 = _try(0.195, 0.0, 0.0)
    assert c195.outcome == "slipped" and "beyond the part's end" in c195.reason
    # beyond the end altogether: nothing between the fingers
    _, c25 = _try(0.25, 0.0, 0.0)
    assert c25.outcome == "missed"


def test_a_half_turned_bar_is_the_same_bar():
    _, c = _try(0.15, 0.0, math.pi)
    assert c.held and c.part2hand.as_list()[:2] == pytest.approx([0.15, 0.0])
    assert abs(math.cos(c.part2hand.yaw) + 1.0) < 1e-12  # squared up half a turn round


def test_a_wider_gripper_tolerates_more_and_pushes_are_of_the_stated_size():
    # 10 cm opening: inner faces at 5 cm, the 2 cm offset that landed on the 7.5 cm gripper's pad is held
    _, c = _try(0.0, 0.02, 0.0, gripper=Gripper(0.10))
    assert c.held
    steps = []
    for seed in range(300):
        _, c = _try(0.0, 0.02, 0.0, seed=seed)
        moved = _in_hand(c.part2world)
        steps.append(math.hypot(moved.x, moved.y - 0.02))
    assert min(steps) >= 0.003 - 1e-9 and max(steps) <= 0.02 + 1e-9
    assert np.mean(steps) == pytest.approx(0.0115, abs=0.001)  # uniform on [3 mm, 2 cm]
    with pytest.raises(InputError):
        Gripper(0.0)
    with pytest.raises(InputError):
        grasp(HAND, HAND, (0.0, 0.05), GRIP, np.random.default_rng(0), Push())
