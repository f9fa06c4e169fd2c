"""Rigid 2-D transforms, named ``a2b`` (maps coordinates in frame ``a`` to frame ``b``).

Frames follow ROS REP-103: x forward, y left, yaw counter-clockwise, metres and radians.
A point in frame ``a`` is named ``pA``; ``a2b.apply(pA)`` gives ``pB``;
``concat(a2b, b2c)`` gives ``a2c``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import FrameError


def wrap_angle(angle):
    """Wrap an angle (or array of angles) to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def angle_diff(a, b):
    """Smallest signed difference ``a - b`` of two angles, in [-pi, pi)."""
    return wrap_angle(np.asarray(a) - np.asarray(b))


def rotation(yaw: float) -> np.ndarray:
    """2x2 rotation matrix of ``yaw`` radians (counter-clockwise)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


@dataclass(frozen=True, slots=True)
class Rigid2:
    """A rigid 2-D transform ``a2b``: frame ``a``'s origin at (x, y) in ``b``, rotated by ``yaw``.

    Parameters
    ----------
    x, y : float
        Position of frame ``a``'s origin in frame ``b``, metres.
    yaw : float
        Rotation of frame ``a`` relative to ``b``, radians, counter-clockwise.
    """

    x: float
    y: float
    yaw: float

    def __post_init__(self):
        if not all(math.isfinite(v) for v in (self.x, self.y, self.yaw)):
            raise FrameError(f"transform has a non-finite component: ({self.x}, {self.y}, {self.yaw})")

    @classmethod
    def identity(cls) -> Rigid2:
        return cls(0.0, 0.0, 0.0)

    @classmethod
    def from_sequence(cls, seq) -> Rigid2:
        """Build from ``[x, y, yaw]``; raises :class:`FrameError` on anything else."""
        try:
            x, y, yaw = (float(v) for v in seq)
        except (TypeError, ValueError) as exc:
            raise FrameError(f"a pose is [x, y, yaw] (three numbers), got {seq!r}") from exc
        return cls(x, y, yaw)

    @property
    def rotation(self) -> np.ndarray:
        return rotation(self.yaw)

    @property
    def translation(self) -> np.ndarray:
        return np.array([self.x, self.y])

    def apply(self, pA: np.ndarray) -> np.ndarray:
        """Map points of shape (..., 2) from frame ``a`` to frame ``b``."""
        pA = np.asarray(pA, dtype=float)
        return pA @ self.rotation.T + self.translation

    def apply_yaw(self, yawA):
        """Map an orientation in frame ``a`` to frame ``b``."""
        return wrap_angle(np.asarray(yawA) + self.yaw)

    def inverse(self) -> Rigid2:
        """``b2a`` from ``a2b``."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return Rigid2(-(c * self.x + s * self.y), s * self.x - c * self.y, float(wrap_angle(-self.yaw)))

    def as_list(self) -> list[float]:
        return [self.x, self.y, self.yaw]


def concat(a2b: Rigid2, b2c: Rigid2) -> Rigid2:
    """Chain ``a2b`` then ``b2c`` into ``a2c``."""
    pC = b2c.apply(a2b.translation)
    return Rigid2(float(pC[0]), float(pC[1]), float(wrap_angle(a2b.yaw + b2c.yaw)))
