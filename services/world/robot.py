"""Kinematics of the tagged manipulator: base pose in the room, hand pose in the base frame,
motion commands and wheel odometry with slip.

Slip model (after the odometry motion model of Thrun, Burgard & Fox, *Probabilistic Robotics*
§5.4, with mecanum-wheel magnitudes): a base move commanded as ``(dx, dy, dyaw)`` in the base
frame is executed as ``(dx + e_x, dy + e_y, dyaw + e_yaw)`` with independent Gaussian errors of
standard deviation ``trans * d`` (``d = hypot(dx, dy)``) for ``e_x, e_y`` and
``rot * |dyaw| + rot_per_m * d`` for ``e_yaw``. The wheel encoders report the commanded motion
(they cannot see slip), so the error of the odometry grows with distance travelled and turn.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import InputError
from ..core.frames import Rigid2, concat


@dataclass(frozen=True)
class SlipModel:
    """Standard deviations of the executed-vs-commanded error (see module doc).

    Parameters
    ----------
    trans : float
        Per metre of translation, metres/metre (2 %).
    rot : float
        Per radian of turn, radians/radian (2 %).
    rot_per_m : float
        Heading error per metre driven, radians/metre (0.5°/m).
    """

    trans: float = 0.02
    rot: float = 0.02
    rot_per_m: float = math.radians(0.5)


@dataclass(frozen=True)
class Repeatability:
    """How far the hand lands from a commanded pose: Gaussian, per axis of the base frame.

    Parameters
    ----------
    sigma_xy : float
        Metres (2 mm: a small arm's repeatability is about ±1 mm to a few mm; the youBot arm's
        datasheet gives ±1 mm, a mobile base's arm mounted on a moving platform does worse).
    sigma_yaw : float
        Radians (0.2°).
    """

    sigma_xy: float = 0.002
    sigma_yaw: float = math.radians(0.2)


@dataclass(frozen=True)
class TagMount:
    """A tag on a body: EPC, catalog id, body name (``hand``/``base``/part name), (x, y, z) in it."""

    epc: str
    tag_id: str
    body: str
    xyz: tuple[float, float, float]


@dataclass
class Manipulator:
    """The tagged mobile manipulator (truth and odometry).

    Parameters
    ----------
    name : str
    tags : list of TagMount
        Tags on ``hand`` and ``base``; ``xyz`` in the body's frame (hand frame: origin between
        the fingers, x along the gripper's heading).
    base2world : Rigid2
        True pose of the base in the room.
    hand2base : Rigid2
        Hand pose in the base frame as commanded; where it truly lands is ``hand2base`` after
        construction (with ``repeatability``, off the command), the command ``hand_commanded``.
    arm_mount : tuple of 2 float
        Shoulder position in the base frame; the hand must stay within ``reach`` of it.
    reach : float
        Metres.
    slip : SlipModel
    rng : numpy Generator
    repeatability : Repeatability, optional
        The hand lands this far off every commanded pose (``None``: exactly on it).
    hand_rng : numpy Generator, optional
        Source of the landing errors (default ``rng``).
    """

    name: str
    tags: list[TagMount]
    base2world: Rigid2
    hand2base: Rigid2
    arm_mount: tuple[float, float] = (0.15, 0.0)
    reach: float = 0.655
    slip: SlipModel = field(default_factory=SlipModel)
    rng: np.random.Generator = field(default_factory=np.random.default_rng)
    repeatability: Repeatability | None = None
    hand_rng: np.random.Generator | None = None
    hand_commanded: Rigid2 = field(init=False)
    odom2world: Rigid2 = field(init=False)
    base2odom: Rigid2 = field(init=False)
    travelled: float = field(init=False, default=0.0)

    def __post_init__(self):
        # the odometry frame is where the base started
        self.odom2world = self.base2world
        self.base2odom = Rigid2.identity()
        self._check_reach(self.hand2base)
        self.hand_commanded = self.hand2base
        self.hand2base = self._land(self.hand2base)

    def _land(self, cmd: Rigid2) -> Rigid2:
        """Where the hand truly goes when commanded to ``cmd``."""
        if self.repeatability is None:
            return cmd
        rng = self.rng if self.hand_rng is None else self.hand_rng
        e = rng.normal(0.0, 1.0, 3) * [self.repeatability.sigma_xy, self.repeatability.sigma_xy,
                                        self.repeatability.sigma_yaw]
        return Rigid2(cmd.x + float(e[0]), cmd.y + float(e[1]), cmd.yaw + float(e[2]))

    @classmethod
    def from_catalog(cls, robot: Mapping, name: str, base2world: Rigid2, hand2base: Rigid2 | None = None,
                     base_tag_z: float = 0.12, hand_tag_z: float = 0.10, **kw) -> Manipulator:
        """Build from a catalog robot entry (``tags`` with ``epc``, ``body``, ``xy``; ``arm``)."""
        try:
            arm = robot["arm"]
            tags = [TagMount(t["epc"], t["id"], t["body"],
                             (float(t["xy"][0]), float(t["xy"][1]),
                              hand_tag_z if t["body"] == "hand" else base_tag_z)) for t in robot["tags"]]
            hand = hand2base or Rigid2.from_sequence(arm.get("default_hand", (0.55, 0.0, 0.0)))
            return cls(name, tags, base2world, hand, tuple(arm.get("mount", (0.15, 0.0))),
                       float(arm.get("reach", 0.655)), **kw)
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise InputError(f"catalog robot {name!r} lacks tags/arm fields: {exc}") from exc

    def _check_reach(self, hand2base: Rigid2) -> None:
        d = math.hypot(hand2base.x - self.arm_mount[0], hand2base.y - self.arm_mount[1])
        if d > self.reach + 1e-9:
            raise InputError(f"hand pose ({hand2base.x:.3f}, {hand2base.y:.3f}) is {d:.3f} m from the arm "
                             f"mount, beyond the reach of {self.reach:.3f} m")

    # --- commands -------------------------------------------------------------------------
    def move_relative(self, dx: float, dy: float, dyaw: float) -> Rigid2:
        """Move the base by ``(dx, dy, dyaw)`` in its own frame; returns the executed motion (truth)."""
        if not all(math.isfinite(v) for v in (dx, dy, dyaw)):
            raise InputError(f"a base move needs finite numbers, got ({dx}, {dy}, {dyaw})")
        d = math.hypot(dx, dy)
        ex, ey = self.rng.normal(0.0, self.slip.trans * d, 2) if d > 0 else (0.0, 0.0)
        eyaw = self.rng.normal(0.0, self.slip.rot * abs(dyaw) + self.slip.rot_per_m * d) if d or dyaw else 0.0
        executed = Rigid2(dx + float(ex), dy + float(ey), dyaw + float(eyaw))
        commanded = Rigid2(dx, dy, dyaw)
        self.base2world = concat(executed, self.base2world)
        self.base2odom = concat(commanded, self.base2odom)
        self.travelled += d
        return executed

    def drive(self, distance: float, heading: float) -> Rigid2:
        """Drive ``distance`` metres towards ``heading`` (radians, base frame) without turning."""
        return self.move_relative(distance * math.cos(heading), distance * math.sin(heading), 0.0)

    def rotate(self, dyaw: float) -> Rigid2:
        return self.move_relative(0.0, 0.0, dyaw)

    def set_hand(self, x: float, y: float, yaw: float = 0.0) -> None:
        """Command the hand to ``(x, y, yaw)`` in the base frame; :class:`InputError` if out of reach.

        It lands within the arm's repeatability of it (``hand2base``, truth); the joint encoders
        report the command (``hand_commanded``)."""
        pose = Rigid2(float(x), float(y), float(yaw))
        self._check_reach(pose)
        self.hand_commanded = pose
        self.hand2base = self._land(pose)

    # --- state ---------------------------------------------------------------------------
    @property
    def odometry(self) -> Rigid2:
        """Base pose as the wheel odometry believes it, in the odometry frame (start pose)."""
        return self.base2odom

    def tag_positions(self) -> dict[str, np.ndarray]:
        """EPC → (x, y, z) in the room, truth."""
        hand2world = concat(self.hand2base, self.base2world)
        out = {}
        for t in self.tags:
            tf = hand2world if t.body == "hand" else self.base2world
            xy = tf.apply(np.array(t.xyz[:2]))
            out[t.epc] = np.array([xy[0], xy[1], t.xyz[2]])
        return out

    def tag_positions_base(self) -> dict[str, np.ndarray]:
        """Catalog id → (x, y) in the base frame (hand tags follow the hand)."""
        out = {}
        for t in self.tags:
            xy = np.array(t.xyz[:2])
            out[t.tag_id] = self.hand2base.apply(xy) if t.body == "hand" else xy
        return out
