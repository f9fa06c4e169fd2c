"""The catalog's data: robots and parts with their tag layouts, and grippers.

Pure data and checks, no storage: :mod:`rfcompass.catalog.store` keeps a :class:`Catalog` in
SQLite, :mod:`rfcompass.catalog.service` serves it over Zenoh and
:mod:`rfcompass.catalog.client` rebuilds it on the other side from the wire bodies
(``rfc.catalog.robot``, ``rfc.catalog.part``, ``rfc.catalog.gripper``).

Frames: a robot tag's ``xy`` is in the frame of its ``body`` (``base``: the robot base frame,
origin at the base centre; ``hand``: the hand frame, whose pose in the base frame the arm
reports). A part tag's ``xy`` is in the part frame (origin at the part centre, x along its
length). Metres, radians.
"""

from __future__ import annotations

import importlib.resources
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from ..core.errors import InputError
from ..core.frames import Rigid2
from ..mesh.keys import check_name

FILE_SCHEMA = "rfc.catalog.file"
FILE_VERSION = 1
BODIES = ("base", "hand")
ROLES = ("hand", "base_front", "base_end", "base_side", "arm_mount")


class CatalogError(InputError):
    """A catalog entry or file that cannot be used."""


def _num(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise CatalogError(f"{what} must be a finite number, got {value!r}")
    return float(value)


def _xy(value, what: str) -> tuple[float, float]:
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise CatalogError(f"{what} must be [x, y] in metres, got {value!r}")
    return _num(value[0], f"{what}[0]"), _num(value[1], f"{what}[1]")


def _epc(value, what: str) -> str:
    if not isinstance(value, str) or not 4 <= len(value) <= 64:
        raise CatalogError(f"{what} must be an EPC in hex (4 to 64 digits), got {value!r}")
    try:
        int(value, 16)
    except ValueError:
        raise CatalogError(f"{what} must be an EPC in hex, got {value!r}") from None
    return value.upper()


def _name(value, what: str) -> str:
    try:
        return check_name(value, what)
    except InputError as exc:
        raise CatalogError(str(exc)) from exc


@dataclass(frozen=True)
class RobotTag:
    id: str
    epc: str
    body: str
    role: str
    xy: tuple[float, float]


@dataclass(frozen=True)
class Robot:
    """A manipulator robot: footprint, arm, default gripper and tags.

    Attributes
    ----------
    footprint : (length, width)
        Base size, metres.
    arm_mount : (x, y)
        Arm base in the base frame, metres.
    arm_reach : float
        Farthest hand position from the arm mount, metres.
    default_hand : Rigid2
        Hand pose in the base frame when parked (hand2base).
    """

    name: str
    description: str
    footprint: tuple[float, float]
    arm_mount: tuple[float, float]
    arm_reach: float
    default_hand: Rigid2
    gripper: str
    tags: tuple[RobotTag, ...]

    def tag(self, tag_id: str) -> RobotTag:
        for t in self.tags:
            if t.id == tag_id:
                return t
        raise CatalogError(f"robot {self.name!r} has no tag {tag_id!r} (tags: {[t.id for t in self.tags]})")

    def ids(self, role: str | None = None) -> list[str]:
        """Tag ids, optionally only those of one role (``hand``, ``base_end``, ...)."""
        return [t.id for t in self.tags if role is None or t.role == role]

    def tag_positions(self, hand2base: Rigid2 | None = None) -> dict[str, tuple[float, float]]:
        """Every tag's position in the base frame, metres, with the hand at ``hand2base``."""
        hand2base = self.default_hand if hand2base is None else hand2base
        out = {}
        for t in self.tags:
            if t.body == "hand":
                p = hand2base.apply(t.xy)
                out[t.id] = (float(p[0]), float(p[1]))
            else:
                out[t.id] = t.xy
        return out

    def can_reach(self, hand2base: Rigid2) -> bool:
        """Whether the hand position is within the arm's reach from its mount."""
        return math.hypot(hand2base.x - self.arm_mount[0], hand2base.y - self.arm_mount[1]) <= self.arm_reach + 1e-9


@dataclass(frozen=True)
class PartTag:
    id: str
    epc: str
    xy: tuple[float, float]


@dataclass(frozen=True)
class Part:
    """A part: size (length along x, width along y) and tags in its frame."""

    name: str
    description: str
    size: tuple[float, float]
    tags: tuple[PartTag, ...]

    @property
    def length(self) -> float:
        return self.size[0]

    @property
    def width(self) -> float:
        return self.size[1]

    def tag_positions(self) -> dict[str, tuple[float, float]]:
        return {t.id: t.xy for t in self.tags}


@dataclass(frozen=True)
class Gripper:
    name: str
    aperture: float
    description: str = ""


@dataclass(frozen=True)
class Catalog:
    """Robots, parts and grippers; checks on construction that EPCs are unique and ids known."""

    robots: dict[str, Robot] = field(default_factory=dict)
    parts: dict[str, Part] = field(default_factory=dict)
    grippers: dict[str, Gripper] = field(default_factory=dict)
    revision: int = 0

    def __post_init__(self):
        seen: dict[str, str] = {}
        for owner, tags in [(f"robot {r.name}", r.tags) for r in self.robots.values()] + [
            (f"part {p.name}", p.tags) for p in self.parts.values()
        ]:
            ids = [t.id for t in tags]
            if len(set(ids)) != len(ids):
                raise CatalogError(f"{owner} has a tag id twice: {ids}")
            for t in tags:
                if t.epc in seen:
                    raise CatalogError(f"EPC {t.epc} is on {seen[t.epc]} and on {owner} tag {t.id}")
                seen[t.epc] = f"{owner} tag {t.id}"

    def robot(self, name: str) -> Robot:
        try:
            return self.robots[name]
        except KeyError:
            raise CatalogError(f"unknown robot {name!r} (catalog has {sorted(self.robots)})") from None

    def part(self, name: str) -> Part:
        try:
            return self.parts[name]
        except KeyError:
            raise CatalogError(f"unknown part {name!r} (catalog has {sorted(self.parts)})") from None

    def gripper(self, name: str) -> Gripper:
        try:
            return self.grippers[name]
        except KeyError:
            raise CatalogError(f"unknown gripper {name!r} (catalog has {sorted(self.grippers)})") from None

    def epc_index(self) -> dict[str, tuple[str, str, str]]:
        """EPC → (``robot`` or ``part``, its name, tag id)."""
        out = {}
        for r in self.robots.values():
            for t in r.tags:
                out[t.epc] = ("robot", r.name, t.id)
        for p in self.parts.values():
            for t in p.tags:
                out[t.epc] = ("part", p.name, t.id)
        return out

    def merged(self, other: Catalog) -> Catalog:
        """This catalog with ``other``'s entries added or replacing same-named ones."""
        return Catalog({**self.robots, **other.robots}, {**self.parts, **other.parts},
                       {**self.grippers, **other.grippers}, self.revision)

    # -- the plain file (default_catalog.json format) ---------------------------------------
    @classmethod
    def from_file_dict(cls, data: Mapping) -> Catalog:
        if not isinstance(data, Mapping):
            raise CatalogError("a catalog file is a JSON object")
        if data.get("schema") != FILE_SCHEMA or data.get("version") != FILE_VERSION:
            raise CatalogError(
                f"a catalog file has \"schema\": \"{FILE_SCHEMA}\", \"version\": {FILE_VERSION}; "
                f"got {data.get('schema')!r} version {data.get('version')!r}"
            )
        robots = {n: robot_from_file(n, r) for n, r in (data.get("robots") or {}).items()}
        parts = {n: part_from_file(n, p) for n, p in (data.get("parts") or {}).items()}
        grippers = {n: gripper_from_file(n, g) for n, g in (data.get("grippers") or {}).items()}
        cat = cls(robots, parts, grippers)
        for r in robots.values():
            if r.gripper and r.gripper not in grippers:
                raise CatalogError(f"robot {r.name!r} uses gripper {r.gripper!r}, which the file does not define")
        return cat

    def to_file_dict(self) -> dict:
        return {
            "schema": FILE_SCHEMA,
            "version": FILE_VERSION,
            "robots": {n: robot_to_file(r) for n, r in sorted(self.robots.items())},
            "parts": {n: part_to_file(p) for n, p in sorted(self.parts.items())},
            "grippers": {n: {"aperture": g.aperture, "description": g.description}
                         for n, g in sorted(self.grippers.items())},
        }


def robot_from_file(name: str, d: Mapping) -> Robot:
    where = f"robots.{name}"
    _name(name, "robot name")
    try:
        fp = d["footprint"]
        arm = d["arm"]
        tags = d["tags"]
    except (KeyError, TypeError) as exc:
        raise CatalogError(f"{where} needs footprint, arm and tags (missing {exc})") from None
    hand = arm.get("default_hand")
    if not isinstance(hand, list | tuple) or len(hand) != 3:
        raise CatalogError(f"{where}.arm.default_hand must be [x, y, yaw], got {hand!r}")
    out_tags = []
    for i, t in enumerate(tags):
        tw = f"{where}.tags[{i}]"
        if t.get("body") not in BODIES:
            raise CatalogError(f"{tw}.body must be one of {BODIES}, got {t.get('body')!r}")
        if t.get("role") not in ROLES:
            raise CatalogError(f"{tw}.role must be one of {ROLES}, got {t.get('role')!r}")
        if (t["role"] == "hand") != (t["body"] == "hand"):
            raise CatalogError(f"{tw}: tags with role 'hand' and only those sit on body 'hand'")
        out_tags.append(RobotTag(str(t.get("id", "")), _epc(t.get("epc"), f"{tw}.epc"), t["body"], t["role"],
                                 _xy(t.get("xy"), f"{tw}.xy")))
    if len(out_tags) < 2:
        raise CatalogError(f"{where} needs at least two tags")
    reach = _num(arm.get("reach"), f"{where}.arm.reach")
    length = _num(fp.get("length"), f"{where}.footprint.length")
    width = _num(fp.get("width"), f"{where}.footprint.width")
    if reach <= 0 or length <= 0 or width <= 0:
        raise CatalogError(f"{where}: footprint and reach must be positive")
    return Robot(
        name=name,
        description=str(d.get("description", "")),
        footprint=(length, width),
        arm_mount=_xy(arm.get("mount"), f"{where}.arm.mount"),
        arm_reach=reach,
        default_hand=Rigid2(*(_num(v, f"{where}.arm.default_hand") for v in hand)),
        gripper=str(d.get("gripper", "")),
        tags=tuple(out_tags),
    )


def robot_to_file(r: Robot) -> dict:
    return {
        "description": r.description,
        "footprint": {"length": r.footprint[0], "width": r.footprint[1]},
        "arm": {"mount": list(r.arm_mount), "reach": r.arm_reach, "default_hand": r.default_hand.as_list()},
        "gripper": r.gripper,
        "tags": [{"id": t.id, "epc": t.epc, "body": t.body, "xy": list(t.xy), "role": t.role} for t in r.tags],
    }


def part_from_file(name: str, d: Mapping) -> Part:
    where = f"parts.{name}"
    _name(name, "part name")
    size = d.get("size") if isinstance(d, Mapping) else None
    length, width = _xy(size, f"{where}.size")
    if length <= 0 or width <= 0:
        raise CatalogError(f"{where}.size must be positive, got {size!r}")
    tags = [PartTag(str(t.get("id", "")), _epc(t.get("epc"), f"{where}.tags[{i}].epc"),
                    _xy(t.get("xy"), f"{where}.tags[{i}].xy"))
            for i, t in enumerate(d.get("tags") or [])]
    if not tags:
        raise CatalogError(f"{where} needs at least one tag")
    return Part(name, str(d.get("description", "")), (length, width), tuple(tags))


def part_to_file(p: Part) -> dict:
    return {"description": p.description, "size": list(p.size),
            "tags": [{"id": t.id, "epc": t.epc, "xy": list(t.xy)} for t in p.tags]}


def gripper_from_file(name: str, d: Mapping) -> Gripper:
    _name(name, "gripper name")
    aperture = _num(d.get("aperture") if isinstance(d, Mapping) else None, f"grippers.{name}.aperture")
    if aperture <= 0:
        raise CatalogError(f"grippers.{name}.aperture must be positive, got {aperture}")
    return Gripper(name, aperture, str(d.get("description", "")))


def default_catalog() -> Catalog:
    """The catalog shipped with the package (``default_catalog.json``)."""
    text = importlib.resources.files("rfcompass.catalog").joinpath("default_catalog.json").read_text("utf-8")
    return Catalog.from_file_dict(json.loads(text))


# -- wire bodies -------------------------------------------------------------------------------

def robot_body(r: Robot) -> dict:
    """Body of an ``rfc.catalog.robot`` message."""
    return {
        "name": r.name,
        "description": r.description,
        "footprint": {"length": r.footprint[0], "width": r.footprint[1]},
        "arm": {"mount": {"x": r.arm_mount[0], "y": r.arm_mount[1]}, "reach": r.arm_reach,
                "default_hand": {"x": r.default_hand.x, "y": r.default_hand.y, "yaw": r.default_hand.yaw}},
        "gripper": r.gripper,
        "tags": [{"id": t.id, "epc": t.epc, "body": t.body, "role": t.role, "x": t.xy[0], "y": t.xy[1]}
                 for t in r.tags],
    }


def robot_from_body(b: Mapping) -> Robot:
    arm = b["arm"]
    h = arm["default_hand"]
    return Robot(
        name=b["name"], description=b["description"],
        footprint=(b["footprint"]["length"], b["footprint"]["width"]),
        arm_mount=(arm["mount"]["x"], arm["mount"]["y"]), arm_reach=arm["reach"],
        default_hand=Rigid2(h["x"], h["y"], h["yaw"]), gripper=b["gripper"],
        tags=tuple(RobotTag(t["id"], t["epc"], t["body"], t["role"], (t["x"], t["y"])) for t in b["tags"]),
    )


def part_body(p: Part) -> dict:
    return {"name": p.name, "description": p.description, "size": {"length": p.size[0], "width": p.size[1]},
            "tags": [{"id": t.id, "epc": t.epc, "x": t.xy[0], "y": t.xy[1]} for t in p.tags]}


def part_from_body(b: Mapping) -> Part:
    return Part(b["name"], b["description"], (b["size"]["length"], b["size"]["width"]),
                tuple(PartTag(t["id"], t["epc"], (t["x"], t["y"])) for t in b["tags"]))


def gripper_body(g: Gripper) -> dict:
    return {"name": g.name, "description": g.description, "aperture": g.aperture}


def gripper_from_body(b: Mapping) -> Gripper:
    return Gripper(b["name"], b["aperture"], b["description"])
