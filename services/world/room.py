"""Geometry of the simulated room: a box of walls, panels (boards, seats) and point scatterers."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import InputError
from .materials import Surface

WALL_NAMES = ("x0", "x1", "y0", "y1", "floor", "ceiling")
BOX_MARGIN = 0.005  # a box is shrunk by this for crossings: a segment ending on its surface does not cross it


@dataclass(frozen=True)
class Room:
    """A box ``[0, Lx] x [0, Ly] x [0, Lz]`` (metres) in the world frame.

    Parameters
    ----------
    size : tuple of 3 float
    walls : dict
        ``x0, x1`` (the walls at x = 0 and x = Lx), ``y0, y1``, ``floor``, ``ceiling`` → Surface.
    max_order : int
        Highest reflection order of the image method (sum over the three axes).
    name : str
    """

    size: tuple[float, float, float] = (6.0, 5.0, 3.0)
    walls: dict[str, Surface] = field(default_factory=lambda: {n: Surface() for n in WALL_NAMES})
    max_order: int = 2
    name: str = "room"

    def __post_init__(self):
        if len(self.size) != 3 or not all(s > 0 for s in self.size):
            raise InputError(f"room size is three positive lengths, got {self.size}")
        missing = set(WALL_NAMES) - set(self.walls)
        if missing:
            raise InputError(f"room {self.name} lacks surfaces {sorted(missing)}")
        if not 0 <= self.max_order <= 4:
            raise InputError(f"max_order is 0..4, got {self.max_order}")

    def contains(self, p: np.ndarray, margin: float = 0.0) -> bool:
        p = np.asarray(p, dtype=float)
        return bool(np.all(p >= margin) and np.all(p <= np.asarray(self.size) - margin))

    def to_dict(self) -> dict:
        return {"size": list(self.size), "max_order": self.max_order, "name": self.name,
                "walls": {k: {"material": s.material, "thickness": s.thickness} for k, s in self.walls.items()}}

    @classmethod
    def from_dict(cls, d: Mapping) -> Room:
        try:
            walls = {k: Surface(**v) for k, v in d.get("walls", {}).items()}
            default = Surface(**d["default_wall"]) if "default_wall" in d else Surface()
            for n in WALL_NAMES:
                walls.setdefault(n, default)
            return cls(tuple(float(v) for v in d["size"]), walls, int(d.get("max_order", 2)),
                       str(d.get("name", "room")))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"a room needs 'size' [Lx, Ly, Lz] and optional 'walls': {exc}") from exc


@dataclass(frozen=True)
class Panel:
    """A rectangular slab inside the room (the NLOS board, a chair seat): rays crossing it are
    attenuated and phase-shifted by its plane-wave transmission coefficient.

    Parameters
    ----------
    centre : tuple of 3 float
    normal : tuple of 3 float
        Unit normal (normalised on construction).
    up : tuple of 3 float
        An in-plane direction; ``height`` is measured along it, ``width`` along ``normal x up``.
    width, height : float
    surface : Surface
    name : str
    """

    centre: tuple[float, float, float]
    normal: tuple[float, float, float]
    up: tuple[float, float, float]
    width: float
    height: float
    surface: Surface = field(default_factory=lambda: Surface("wood", 0.04))
    name: str = "panel"

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit normal, width axis, height axis."""
        n = np.asarray(self.normal, float)
        n = n / np.linalg.norm(n)
        v = np.asarray(self.up, float)
        v = v - n * np.dot(v, n)
        if np.linalg.norm(v) < 1e-9:
            raise InputError(f"panel {self.name}: 'up' lies along the normal")
        v = v / np.linalg.norm(v)
        return n, np.cross(n, v), v

    def to_dict(self) -> dict:
        return {"centre": list(self.centre), "normal": list(self.normal), "up": list(self.up),
                "width": self.width, "height": self.height, "name": self.name,
                "surface": {"material": self.surface.material, "thickness": self.surface.thickness}}

    @classmethod
    def from_dict(cls, d: Mapping) -> Panel:
        try:
            return cls(tuple(d["centre"]), tuple(d["normal"]), tuple(d.get("up", (0, 0, 1))),
                       float(d["width"]), float(d["height"]), Surface(**d.get("surface", {})),
                       str(d.get("name", "panel")))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"a panel needs centre, normal, width, height: {exc}") from exc


@dataclass(frozen=True)
class Scatterer:
    """A piece of furniture or metal as a point scatterer of bistatic radar cross-section ``rcs``.

    Parameters
    ----------
    position : tuple of 3 float
    rcs : float
        m²; amplitude of the scattered path is ``lambda/(4 pi) * sqrt(rcs/(4 pi)) / (d1 d2)``.
    phase : float
        Reflection phase, radians (depends on shape and material; drawn once per scene).
    name : str
    """

    position: tuple[float, float, float]
    rcs: float = 0.1
    phase: float = np.pi
    name: str = "scatterer"

    def to_dict(self) -> dict:
        return {"position": list(self.position), "rcs": self.rcs, "phase": self.phase, "name": self.name}

    @classmethod
    def from_dict(cls, d: Mapping) -> Scatterer:
        try:
            return cls(tuple(float(v) for v in d["position"]), float(d.get("rcs", 0.1)),
                       float(d.get("phase", np.pi)), str(d.get("name", "scatterer")))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"a scatterer needs 'position' [x, y, z]: {exc}") from exc


@dataclass(frozen=True)
class Box:
    """An opaque metal box (the robot's chassis): a straight ray that crosses it does not pass
    freely but reaches round it by diffraction, ``loss_db`` weaker (the phase of the straight ray
    is kept).

    Parameters
    ----------
    centre : tuple of 3 float
        Room frame, metres.
    size : tuple of 3 float
        Edge lengths along the box's x, y (turned by ``yaw``) and z, metres.
    yaw : float
        Radians.
    loss_db : float
        Attenuation of a crossing ray, dB.
    name : str
    """

    centre: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0
    loss_db: float = 18.0
    name: str = "box"

    def crossed(self, p0: np.ndarray, p1: np.ndarray, margin: float = BOX_MARGIN) -> np.ndarray:
        """Whether each segment ``p0[r] -> p1[r]`` (R, 3) passes through the box shrunk by ``margin``
        (so that a segment that starts or ends on its surface, as a tag or a scatterer on it, does not count)."""
        p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
        half = np.maximum(0.5 * np.asarray(self.size, float) - margin, 0.0)
        cz = self.centre[2]
        # most rays pass above or below: test the height first, the rest only where it overlaps
        z0, z1 = p0[:, 2] - cz, p1[:, 2] - cz
        out = np.zeros(len(p0), bool)
        cand = np.flatnonzero((np.minimum(z0, z1) < half[2]) & (np.maximum(z0, z1) > -half[2]))
        if not len(cand):
            return out
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        rot = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # room -> box axes
        q0 = (p0[cand] - np.asarray(self.centre, float)) @ rot.T
        d = (p1[cand] - p0[cand]) @ rot.T
        with np.errstate(divide="ignore", invalid="ignore"):
            ta, tb = (-half - q0) / d, (half - q0) / d
        flat = d == 0.0  # parallel to a pair of faces: inside that slab for every t, or never
        inside = np.abs(q0) <= half
        lo = np.where(flat, np.where(inside, -np.inf, np.inf), np.minimum(ta, tb))
        hi = np.where(flat, np.where(inside, np.inf, -np.inf), np.maximum(ta, tb))
        out[cand] = np.maximum(lo.max(axis=1), 0.0) < np.minimum(hi.min(axis=1), 1.0)
        return out
