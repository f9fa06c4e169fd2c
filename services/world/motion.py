"""A motion of the simulated robot carried out in small steps of simulated time, so it can be cut short.

The executed motion (with the slip of :meth:`Manipulator.move_relative`, drawn once for the whole
command, so the slip statistics do not depend on the step) is followed at a constant twist:
after a fraction ``f`` of the duration the base is at ``start ∘ exp(f · log(executed))`` in the
room and the wheel odometry at ``start ∘ exp(f · log(commanded))``. The hand moves in a straight
line at constant speed. Stopped early, the base and hand stay where they got to, and truth and
odometry agree on the partial motion (up to the slip).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..core.errors import InputError
from ..core.frames import Rigid2, concat
from ..odometry.model import se2_exp, se2_log
from .robot import Manipulator

# Longest step of simulated time, seconds: an e-stop or the dead man stops a motion within one step.
MAX_STEP = 0.02


def _part(motion: Rigid2, f: float) -> Rigid2:
    """The first fraction ``f`` of ``motion`` at a constant twist."""
    if f <= 0.0:
        return Rigid2.identity()
    if f >= 1.0:
        return motion
    return se2_exp(se2_log(motion) * f)


@dataclass
class Motion:
    """One command's motion in progress.

    Parameters
    ----------
    robot : Manipulator
        Moved in place.
    duration : float
        Simulated seconds the whole motion takes (0: done at the first step).
    base : Rigid2, optional
        The commanded base displacement (base frame); the executed one is drawn here.
    hand : Rigid2, optional
        The hand's goal (base frame), reached in a straight line.
    extra : float
        Seconds after the hand arrives during which nothing moves (a grasp lowers, closes, lifts).
    """

    robot: Manipulator
    duration: float
    base: Rigid2 | None = None
    hand: Rigid2 | None = None
    extra: float = 0.0
    elapsed: float = 0.0
    executed: Rigid2 | None = field(init=False, default=None)

    def __post_init__(self):
        rob = self.robot
        self.base2world0, self.base2odom0, self.travelled0 = rob.base2world, rob.base2odom, rob.travelled
        self.hand0 = rob.hand2base
        if self.base is not None:
            # the slip of the whole command, drawn once; the base then follows it step by step
            self.executed = rob.move_relative(self.base.x, self.base.y, self.base.yaw)
            rob.base2world, rob.base2odom, rob.travelled = self.base2world0, self.base2odom0, self.travelled0
        self.total = self.duration + self.extra

    @property
    def done(self) -> bool:
        return self.elapsed >= self.total - 1e-12

    @property
    def fraction(self) -> float:
        """Fraction of the moving part done (1 once the base and hand arrived)."""
        return 1.0 if self.duration <= 0 else min(1.0, self.elapsed / self.duration)

    def step(self, dt: float = MAX_STEP) -> tuple[Rigid2, float]:
        """Advance up to ``dt`` simulated seconds; returns the commanded base increment of this step
        (what the wheel encoders report) and the seconds it took."""
        dt = min(dt, MAX_STEP, self.total - self.elapsed)
        before = self.fraction
        self.elapsed += max(dt, 0.0)
        f = self.fraction
        rob = self.robot
        increment = Rigid2.identity()
        if self.base is not None and f > before:
            rob.base2world = concat(_part(self.executed, f), self.base2world0)
            odom_before = _part(self.base, before)
            odom_now = _part(self.base, f)
            rob.base2odom = concat(odom_now, self.base2odom0)
            rob.travelled = self.travelled0 + f * math.hypot(self.base.x, self.base.y)
            increment = concat(odom_now, odom_before.inverse())
        if self.hand is not None and f > before:
            h0, h1 = self.hand0, self.hand
            if f >= 1.0:
                rob.set_hand(h1.x, h1.y, h1.yaw)  # the arm's own placing, once, at the goal
            else:
                # on the way: a straight line between two poses in reach stays in reach (a disc)
                dyaw = math.atan2(math.sin(h1.yaw - h0.yaw), math.cos(h1.yaw - h0.yaw))
                rob.hand2base = Rigid2(h0.x + f * (h1.x - h0.x), h0.y + f * (h1.y - h0.y), h0.yaw + f * dyaw)
        return increment, max(dt, 0.0)


def check_reach(robot: Manipulator, x: float, y: float) -> None:
    """Raise :class:`InputError` when a hand target is beyond the arm's reach (nothing moves)."""
    d = math.hypot(x - robot.arm_mount[0], y - robot.arm_mount[1])
    if not d <= robot.reach + 1e-9:
        raise InputError(f"hand pose ({x:.3f}, {y:.3f}) is {d:.3f} m from the arm mount, beyond the reach of "
                         f"{robot.reach:.3f} m")
