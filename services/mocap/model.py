"""A motion-capture system (VICON-like) as geometry: cameras, markers, lines of sight.

Pure code (no Zenoh, no files). A body carries ``n`` reflective markers; a camera sees a marker
when the straight segment between them crosses no panel of the room (boards, seats, the sides
of a chair-like obstacle). A body is *tracked* when at least ``min_markers`` of its markers are
each seen by at least ``min_cameras`` cameras (a marker needs two views to be triangulated, a
rigid body three markers to have a pose); then the system reports its pose to about a
millimetre. Otherwise it reports nothing: the body is occluded (the paper's §6.1 baseline,
which "cannot locate" a part under a chair).

Frames: room (``world``) coordinates, metres, radians.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError
from ..core.frames import Rigid2, concat, wrap_angle
from ..world.room import Panel


def ring_cameras(room_size: Sequence[float], height: float = 2.8, inset: float = 0.3) -> np.ndarray:
    """Eight cameras around the room: its four corners and the middle of each wall.

    Parameters
    ----------
    room_size : (Lx, Ly[, Lz])
        Metres; a height above ``Lz - 0.1`` is lowered to it.
    height : float
        Mounting height, metres.
    inset : float
        Distance from the walls, metres.

    Returns
    -------
    (8, 3) ndarray
        Camera positions, room frame.
    """
    lx, ly = float(room_size[0]), float(room_size[1])
    z = min(height, float(room_size[2]) - 0.1) if len(room_size) > 2 else height
    xs, ys = (inset, lx / 2, lx - inset), (inset, ly / 2, ly - inset)
    cams = [(x, y, z) for x in xs for y in ys if (x, y) != (lx / 2, ly / 2)]
    return np.array(cams, dtype=float)


def marker_points(part2world: Rigid2, length: float, n: int = 4, z: float = 0.06) -> np.ndarray:
    """``n`` markers evenly spaced along a bar's axis (its x axis), at height ``z``.

    Returns
    -------
    (n, 3) ndarray
        Marker positions, room frame: at ``(i + 0.5) / n - 0.5`` of the length from the centre.
    """
    if n < 1:
        raise InputError(f"a body needs at least one marker, got {n}")
    s = (np.arange(n) + 0.5) / n - 0.5
    local = np.stack([s * length, np.zeros(n)], axis=1)
    xy = part2world.apply(local)
    return np.column_stack([xy, np.full(n, z)])


def blocked(cameras: np.ndarray, points: np.ndarray, panels: Sequence[Panel]) -> np.ndarray:
    """Whether the segment camera ``c`` → point ``m`` crosses a panel.

    Parameters
    ----------
    cameras : (C, 3) ndarray
    points : (M, 3) ndarray
    panels : sequence of Panel

    Returns
    -------
    (C, M) bool ndarray
    """
    c = np.asarray(cameras, float)[:, None, :]
    d = np.asarray(points, float)[None, :, :] - c  # (C, M, 3)
    out = np.zeros(d.shape[:2], bool)
    for pan in panels:
        n, e1, e2 = pan.axes()
        centre = np.asarray(pan.centre, float)
        den = d @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((centre - c) @ n) / den
        hit = (np.abs(den) > 1e-12) & (t > 0.0) & (t < 1.0)
        q = c + np.where(hit, t, 0.0)[..., None] * d - centre
        inside = (np.abs(q @ e1) <= 0.5 * pan.width) & (np.abs(q @ e2) <= 0.5 * pan.height)
        out |= hit & inside
    return out


def sightings(cameras: np.ndarray, points: np.ndarray, panels: Sequence[Panel]) -> np.ndarray:
    """How many cameras see each point, ``(M,)`` ints."""
    return (~blocked(cameras, points, panels)).sum(axis=0)


@dataclass(frozen=True)
class MocapModel:
    """What the motion-capture system sees of one part and how well it measures it.

    Parameters
    ----------
    cameras : (C, 3) ndarray
        Camera positions, room frame, metres.
    panels : sequence of Panel
        Everything in the room that blocks a line of sight.
    markers : int
        Markers on the part (the paper: 4 on the table leg).
    marker_height : float
        Height of the markers above the floor, metres.
    min_markers, min_cameras : int
        Tracked when ``min_markers`` markers are each seen by ``min_cameras`` cameras.
    noise_xy, noise_yaw : float
        1σ of the reported centre (m, per axis) and orientation (rad).
    """

    cameras: np.ndarray
    panels: tuple[Panel, ...] = ()
    markers: int = 4
    marker_height: float = 0.06
    min_markers: int = 3
    min_cameras: int = 2
    noise_xy: float = 0.001
    noise_yaw: float = 0.005

    def __post_init__(self):
        cams = np.asarray(self.cameras, float)
        if cams.ndim != 2 or cams.shape[1] != 3 or len(cams) == 0 or not np.isfinite(cams).all():
            raise InputError(f"cameras must be a finite (C, 3) array with C >= 1, got shape {cams.shape}")
        if not 1 <= self.min_markers <= self.markers:
            raise InputError(f"need 1 <= min_markers <= markers, got {self.min_markers} and {self.markers}")
        if self.min_cameras < 1:
            raise InputError(f"min_cameras must be >= 1, got {self.min_cameras}")
        if self.noise_xy < 0 or self.noise_yaw < 0:
            raise InputError("noise_xy and noise_yaw must be >= 0")

    def seen(self, part2world: Rigid2, length: float) -> np.ndarray:
        """Cameras that see each marker of the part, ``(markers,)`` ints."""
        pts = marker_points(part2world, length, self.markers, self.marker_height)
        return sightings(self.cameras, pts, self.panels)

    def tracked(self, part2world: Rigid2, length: float) -> bool:
        """Whether the part's pose can be measured (enough markers seen by enough cameras)."""
        return int((self.seen(part2world, length) >= self.min_cameras).sum()) >= self.min_markers

    def measure(self, part2world: Rigid2, base2world: Rigid2, length: float,
                rng: np.random.Generator) -> Rigid2 | None:
        """The part's pose in the robot base frame as the system reports it, or None when occluded.

        The robot's own markers are taken as always visible (they stand high on its base).
        """
        if not self.tracked(part2world, length):
            return None
        part2base = concat(part2world, base2world.inverse())
        e = rng.normal(0.0, 1.0, 3) * [self.noise_xy, self.noise_xy, self.noise_yaw]
        return Rigid2(part2base.x + e[0], part2base.y + e[1], float(wrap_angle(part2base.yaw + e[2])))

    def covariance(self) -> np.ndarray:
        """(3, 3) covariance of a reported (x, y, yaw)."""
        return np.diag([self.noise_xy**2, self.noise_xy**2, self.noise_yaw**2])


def describe_occlusion(seen: np.ndarray, min_cameras: int) -> str:
    """One sentence saying how many markers were visible to enough cameras."""
    ok = int((np.asarray(seen) >= min_cameras).sum())
    return (f"occluded: {ok} of {len(seen)} markers seen by {min_cameras}+ cameras "
            f"(best marker seen by {int(np.max(seen)) if len(seen) else 0})")


__all__ = ["MocapModel", "blocked", "describe_occlusion", "marker_points", "ring_cameras", "sightings"]
