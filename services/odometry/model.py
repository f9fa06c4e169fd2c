"""Wheel odometry: integrate base increments into a pose with a growing covariance.

Pure code. Each increment ``delta = (dx, dy, dyaw)`` is the base's displacement since the
previous sample, in the base frame at the previous sample (what mecanum-wheel encoders give
once the wheel kinematics is applied). The pose ``base2odom`` composes increments; its
covariance follows the usual first-order propagation (Thrun, Burgard & Fox, *Probabilistic
Robotics* §5.4) with the slip model the simulated base uses: standard deviations
``trans · d`` on x and y and ``rot · |dyaw| + rot_per_m · d`` on yaw, ``d = hypot(dx, dy)``.

:func:`split_motion` cuts a commanded motion into equal increments that compose exactly to it
(an SE(2) root), so that a simulated base can report a stream of encoder samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import InputError
from ..core.frames import Rigid2, concat, wrap_angle


@dataclass(frozen=True)
class SlipSigma:
    """Standard deviations of odometry error per unit of motion (see the module doc)."""

    trans: float = 0.02
    rot: float = 0.02
    rot_per_m: float = math.radians(0.5)

    def __post_init__(self):
        for name in ("trans", "rot", "rot_per_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"slip sigma {name} must be >= 0, got {v}")


@dataclass
class Odometry:
    """Integrated pose of a base in its odometry frame.

    Attributes
    ----------
    pose : Rigid2
        ``base2odom``.
    cov : (3, 3) ndarray
        Covariance of (x, y, yaw), m² and rad².
    travel : float
        Path length so far, metres.
    stamp_ns : int
        Time of the last increment, ns since the Unix epoch.
    seq : int
        Increments integrated.
    """

    sigma: SlipSigma = field(default_factory=SlipSigma)
    pose: Rigid2 = field(default_factory=Rigid2.identity)
    cov: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    travel: float = 0.0
    stamp_ns: int = 0
    seq: int = 0

    def add(self, stamp_ns: int, delta) -> Rigid2:
        """Integrate one increment ``(dx, dy, dyaw)`` (metres, radians, base frame); returns the pose."""
        dx, dy, dyaw = (float(v) for v in delta)
        if not all(math.isfinite(v) for v in (dx, dy, dyaw)):
            raise InputError(f"odometry increment must be finite, got ({dx}, {dy}, {dyaw})")
        if stamp_ns < self.stamp_ns:
            raise InputError(f"odometry increment at {stamp_ns} ns is older than the last one ({self.stamp_ns} ns)")
        c, s = math.cos(self.pose.yaw), math.sin(self.pose.yaw)
        F = np.array([[1.0, 0.0, -s * dx - c * dy], [0.0, 1.0, c * dx - s * dy], [0.0, 0.0, 1.0]])
        G = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        d = math.hypot(dx, dy)
        st = self.sigma.trans * d
        sr = self.sigma.rot * abs(dyaw) + self.sigma.rot_per_m * d
        Q = np.diag([st * st, st * st, sr * sr])
        self.cov = F @ self.cov @ F.T + G @ Q @ G.T
        self.pose = concat(Rigid2(dx, dy, dyaw), self.pose)
        self.travel += d
        self.stamp_ns = int(stamp_ns)
        self.seq += 1
        return self.pose


def _ab(w: float) -> tuple[float, float]:
    """sin(w)/w and (1 - cos w)/w, by their series where the quotients lose precision."""
    if abs(w) < 1e-4:
        w2 = w * w
        return 1.0 - w2 / 6.0, w / 2.0 - w * w2 / 24.0
    return math.sin(w) / w, (1.0 - math.cos(w)) / w


def se2_log(t: Rigid2) -> np.ndarray:
    """Twist ``(vx, vy, w)`` whose exponential is ``t`` (unit time)."""
    w = float(wrap_angle(t.yaw))
    a, b = _ab(w)
    # V = [[a, -b], [b, a]]; p = V v  ->  v = V^-1 p
    det = a * a + b * b
    vx = (a * t.x + b * t.y) / det
    vy = (-b * t.x + a * t.y) / det
    return np.array([vx, vy, w])


def se2_exp(v) -> Rigid2:
    """Rigid transform reached by following the twist ``(vx, vy, w)`` for unit time."""
    vx, vy, w = (float(x) for x in v)
    a, b = _ab(w)
    return Rigid2(a * vx - b * vy, b * vx + a * vy, float(wrap_angle(w)))


def split_motion(motion: Rigid2, n: int) -> list[Rigid2]:
    """``n`` equal increments that, composed one after the other, give ``motion`` (|yaw| < π)."""
    if n < 1:
        raise InputError(f"need at least one increment, got {n}")
    step = se2_exp(se2_log(motion) / n)
    return [step] * n
