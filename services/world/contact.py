"""Whether a grasp holds, from the contact geometry of the fingers and the part (the world's truth).

Independent of :mod:`rfcompass.grasp.model`, the grasp service's decision model: here the part is
its true footprint (the catalog's ``size``, a rectangle at its true pose) and the gripper is two
finger pads descending at the hand's true pose. Pure geometry in the room's horizontal plane
(metres, radians); the hand frame has its origin between the fingers, x along the hand's heading,
the fingers closing along y.

- The pads (``pad_length`` along the hand's x, ``pad_thickness`` across, their inner faces the
  catalog aperture apart, tip to tip) come down first: a pad whose footprint overlaps the part's
  lands **on** it, pushes it (:class:`Push`) and the grasp fails.
- Otherwise the fingers close along y. If the part does not reach into the space between the pads
  they close on nothing (a **miss**, the part is not touched).
- Else both pads meet it from opposite sides, and it is **held** when the contact line (the
  hand's y axis) crosses the part's long axis within ``length / 2 - pad_length / 2`` of its centre
  and the part's turn relative to the fingers (folded by its half-turn symmetry) is at most
  ``square_up`` (20°): closing squares it up and centres it between the pads. A larger turn, or a
  contact beyond the part's end, makes it **slip** out: it is moved (:class:`Push`, along the
  closing axis) and the grasp fails.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError
from ..core.frames import Rigid2, concat, wrap_angle


@dataclass(frozen=True)
class Gripper:
    """Two parallel finger pads.

    Parameters
    ----------
    aperture : float
        Opening between the pads' inner faces (tip to tip), metres.
    pad_length, pad_thickness : float
        A pad's extent along the hand's x and across it, metres.
    square_up : float
        Largest turn of the part relative to the fingers that closing squares up, radians.
    """

    aperture: float
    pad_length: float = 0.02
    pad_thickness: float = 0.01
    square_up: float = math.radians(20.0)

    def __post_init__(self):
        for name in ("aperture", "pad_length", "pad_thickness", "square_up"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"gripper: {name} must be positive, got {v}")

    def pads(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """(centre, half-extents) of each pad in the hand frame."""
        y = 0.5 * self.aperture + 0.5 * self.pad_thickness
        half = np.array([0.5 * self.pad_length, 0.5 * self.pad_thickness])
        return [(np.array([0.0, s * y]), half) for s in (1.0, -1.0)]


@dataclass(frozen=True)
class Push:
    """How far a pad landing on the part, or a part slipping out, moves it: a displacement of
    uniform length in [``min_m``, ``max_m``] (away from the pad, or along the closing axis) and a
    turn ``N(0, turn_sigma)``."""

    min_m: float = 0.003
    max_m: float = 0.02
    turn_sigma: float = math.radians(5.0)

    def move(self, part2world: Rigid2, direction_world: np.ndarray, rng: np.random.Generator) -> Rigid2:
        d = np.asarray(direction_world, float)
        d = d / max(float(np.linalg.norm(d)), 1e-12)
        step = rng.uniform(self.min_m, self.max_m) * d
        return Rigid2(part2world.x + float(step[0]), part2world.y + float(step[1]),
                      float(wrap_angle(part2world.yaw + rng.normal(0.0, self.turn_sigma))))


# what the robot senses of each outcome that held nothing (the grasp model's OUTCOMES): the descent
# stopped on the part (the arm's effort), the fingers closed fully (the gripper's encoder), it slipped
SENSED = {"pad_on_part": "contact", "missed": "empty", "slipped": "slipped"}


@dataclass(frozen=True)
class Contact:
    """The outcome of one grasp.

    Attributes
    ----------
    outcome : str
        ``held``, ``pad_on_part``, ``slipped`` or ``missed``.
    part2world : Rigid2
        Where the part is afterwards (in the hand if held: squared up and centred).
    part2hand : Rigid2 or None
        The part in the hand frame while held.
    reason : str
    """

    outcome: str
    part2world: Rigid2
    part2hand: Rigid2 | None
    reason: str

    @property
    def held(self) -> bool:
        return self.outcome == "held"


def _overlap(c1: np.ndarray, axes1: np.ndarray, half1: np.ndarray, c2: np.ndarray, axes2: np.ndarray,
             half2: np.ndarray) -> bool:
    """Separating-axis test of two rectangles (centre, rows of unit axes, half-extents); touching is no overlap."""
    d = c2 - c1
    for axis in (*axes1, *axes2):
        r1 = np.sum(half1 * np.abs(axes1 @ axis))
        r2 = np.sum(half2 * np.abs(axes2 @ axis))
        if abs(float(d @ axis)) >= r1 + r2 - 1e-12:
            return False
    return True


def grasp(hand2world: Rigid2, part2world: Rigid2, size: tuple[float, float], gripper: Gripper,
          rng: np.random.Generator, push: Push | None = None) -> Contact:
    """Close the gripper at ``hand2world`` (truth) over a part of ``size`` = (length, width) at ``part2world``.

    Returns
    -------
    Contact
    """
    push = push or Push()
    length, width = float(size[0]), float(size[1])
    if not (length > 0 and width > 0):
        raise InputError(f"a part needs a positive size, got {size}")
    part2hand = concat(part2world, hand2world.inverse())
    c = np.array([part2hand.x, part2hand.y])
    turn = part2hand.yaw
    axes_part = np.array([[math.cos(turn), math.sin(turn)], [-math.sin(turn), math.cos(turn)]])
    half_part = np.array([0.5 * length, 0.5 * width])
    eye = np.eye(2)
    for centre, half in gripper.pads():
        if _overlap(centre, eye, half, c, axes_part, half_part):
            away = hand2world.rotation @ (c - centre)
            return Contact("pad_on_part", push.move(part2world, away, rng), None,
                           f"a finger pad came down on the part ({100 * abs(centre[1] - c[1]):.1f} cm from its "
                           "centre across the closing axis) and pushed it")
    between = np.array([0.5 * gripper.pad_length, 0.5 * gripper.aperture])
    if not _overlap(np.zeros(2), eye, between, c, axes_part, half_part):
        return Contact("missed", part2world, None, "the fingers closed on nothing: the part is not between them")
    folded = float(wrap_angle(2.0 * turn) / 2.0)  # the bar looks the same turned by π
    along = -c[0] / math.cos(turn)  # where the contact line meets the part's axis, from its centre
    reach = 0.5 * length - 0.5 * gripper.pad_length
    side = hand2world.rotation @ np.array([0.0, 1.0 if rng.random() < 0.5 else -1.0])
    if abs(along) > reach:
        return Contact("slipped", push.move(part2world, side, rng), None,
                       f"the fingers closed {100 * (abs(along) - reach):.1f} cm beyond the part's end and it "
                       "slipped out")
    if abs(folded) > gripper.square_up:
        return Contact("slipped", push.move(part2world, side, rng), None,
                       f"the part was turned {math.degrees(abs(folded)):.0f}° to the fingers (at most "
                       f"{math.degrees(gripper.square_up):.0f}° square up) and slipped out")
    squared = float(wrap_angle(turn - folded))  # 0 or π: the part's axis along the hand's x
    held = Rigid2(-along * math.cos(squared), 0.0, squared)
    return Contact("held", concat(held, hand2world), held, "held between the fingers")
