"""Scenes (room, bodies and their poses, reader tracks, seed) and the :class:`World` that runs them.

A scene is plain data: build it in code, with :func:`preset`, or from a dict/JSON
(:meth:`Scene.from_dict`). :class:`World` turns it into state: the manipulator (truth and
odometry), the parts, per-tag constants drawn from the seed, and SAR passes on demand.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources

import numpy as np

from ..core.errors import InputError
from ..core.frames import Rigid2, concat
from ..tag_sensing.reads import Pass
from .body import BASE_STANDOFF, HAND_STANDOFF, BodyModel, detuning_db, shift_weight
from .channel import Geometry
from .materials import Surface
from .reader import PassTruth, ReaderConfig, Track, simulate_pass
from .realism import (
    STREAM_BODY,
    STREAM_CHANNEL,
    STREAM_HAND,
    STREAM_PI,
    STREAM_PLACEMENT,
    STREAM_SLOTS,
    STREAM_TAG_PHASE,
    Realism,
)
from .robot import Manipulator, Repeatability, SlipModel
from .room import WALL_NAMES, Panel, Room, Scatterer
from .tags import N_CHANNELS_DRAWN, TagRadio, draw_aspect
from .tracks import track_at

PART_TAG_Z = 0.05  # tags on top of a 5 cm table leg lying on the floor


def load_catalog() -> dict:
    """The default catalog shipped with the package (robots, parts, grippers)."""
    text = resources.files("rfcompass.catalog").joinpath("default_catalog.json").read_text()
    return json.loads(text)


@dataclass(frozen=True)
class Scene:
    """Everything needed to simulate, as data.

    Parameters
    ----------
    room : Room
    panels, scatterers : tuple
    robot : str
        Catalog robot name.
    base_pose : tuple of 3 float
        Manipulator base in the room, ``(x, y, yaw)``.
    hand_pose : tuple of 3 float
        Hand in the base frame.
    parts : dict
        Catalog part name → ``(x, y, yaw)`` in the room.
    tracks : tuple of Track
    reader : ReaderConfig
    seed : int
    name : str
    realism : Realism
        Which non-ideal effects are on (default: all); :meth:`Realism.ideal` for closed forms.
    """

    room: Room
    panels: tuple[Panel, ...] = ()
    scatterers: tuple[Scatterer, ...] = ()
    robot: str = "youbot"
    base_pose: tuple[float, float, float] = (3.0, 2.5, 0.0)
    hand_pose: tuple[float, float, float] = (0.55, 0.0, 0.0)
    parts: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    tracks: tuple[Track, ...] = (Track(),)
    reader: ReaderConfig = field(default_factory=ReaderConfig)
    seed: int = 0
    name: str = "scene"
    realism: Realism = field(default_factory=Realism)

    def to_dict(self) -> dict:
        return {
            "name": self.name, "seed": self.seed, "room": self.room.to_dict(),
            "panels": [p.to_dict() for p in self.panels], "scatterers": [s.to_dict() for s in self.scatterers],
            "robot": self.robot, "base_pose": list(self.base_pose), "hand_pose": list(self.hand_pose),
            "parts": {k: list(v) for k, v in self.parts.items()}, "tracks": [t.to_dict() for t in self.tracks],
            "reader": self.reader.to_dict(), "realism": self.realism.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: Mapping) -> Scene:
        """Parse a scene dict; missing entries take the defaults, errors name the field."""
        if not isinstance(d, Mapping) or "room" not in d:
            raise InputError("a scene is an object with at least 'room'")
        try:
            return cls(
                room=Room.from_dict(d["room"]),
                panels=tuple(Panel.from_dict(p) for p in d.get("panels", ())),
                scatterers=tuple(Scatterer.from_dict(s) for s in d.get("scatterers", ())),
                robot=str(d.get("robot", "youbot")),
                base_pose=tuple(float(v) for v in d.get("base_pose", (3.0, 2.5, 0.0))),
                hand_pose=tuple(float(v) for v in d.get("hand_pose", (0.55, 0.0, 0.0))),
                parts={str(k): tuple(float(x) for x in v) for k, v in d.get("parts", {}).items()},
                tracks=tuple(Track.from_dict(t) for t in d.get("tracks", [{}])),
                reader=ReaderConfig.from_dict(d.get("reader", {})),
                seed=int(d.get("seed", 0)), name=str(d.get("name", "scene")),
                realism=Realism.from_dict(
                    # an older scene's "body_scatterers" is now a realism switch
                    {**({"body_scatterers": d["body_scatterers"]} if "body_scatterers" in d else {}),
                     **dict(d.get("realism") or {})}),
            )
        except (TypeError, ValueError) as exc:
            raise InputError(f"scene: {exc}") from exc


# --- presets --------------------------------------------------------------------------------
ROOMS = {
    # name: (size, wall surfaces, scatterer count, rcs range m²)
    "small_lab": ((6.0, 5.0, 3.0), {"x0": Surface("concrete", 0.2), "x1": Surface("plasterboard", 0.025),
                                    "y0": Surface("concrete", 0.2), "y1": Surface("glass", 0.01),
                                    "floor": Surface("concrete", 0.3), "ceiling": Surface("ceiling_board", 0.02)},
                  8, (0.05, 0.5)),
    "cluttered_office": ((8.0, 6.0, 2.8), {"x0": Surface("plasterboard", 0.025), "x1": Surface("glass", 0.01),
                                           "y0": Surface("brick", 0.12), "y1": Surface("plasterboard", 0.025),
                                           "floor": Surface("concrete", 0.3),
                                           "ceiling": Surface("ceiling_board", 0.02)},
                         25, (0.05, 1.0)),
    "large_hall": ((20.0, 15.0, 6.0), {n: Surface("concrete", 0.3) for n in WALL_NAMES}, 6, (0.1, 1.0)),
}


def _furniture(rng: np.random.Generator, room: Room, count: int, rcs: tuple[float, float],
               keep_out: Sequence[tuple[np.ndarray, float]]) -> list[Scatterer]:
    out: list[Scatterer] = []
    size = np.asarray(room.size)
    while len(out) < count:
        p = np.array([rng.uniform(0.3, size[0] - 0.3), rng.uniform(0.3, size[1] - 0.3), rng.uniform(0.2, 1.2)])
        if any(np.linalg.norm(p[:2] - c) < r for c, r in keep_out):
            continue
        out.append(Scatterer(tuple(p), float(np.exp(rng.uniform(*np.log(rcs)))), float(rng.uniform(0, 2 * np.pi)),
                             f"furniture_{len(out)}"))
    return out


def preset(room: str = "small_lab", nlos: bool = False, seed: int = 0, part: str = "table_leg_1",
           part_offset: tuple[float, float, float] | None = None, hopping: bool = True,
           n_tracks: int = 1, reader: ReaderConfig | None = None, stand: float = 2.0, track_length: float = 1.2,
           nlos_every_track: bool = False, realism: Realism | None = None, ideal: bool = False) -> Scene:
    """A ready scene: the youBot with its hand over ``part``, the reader robot's track(s) beside it.

    Parameters
    ----------
    room : {"small_lab", "cluttered_office", "large_hall"}
    nlos : bool
        Add the paper's §6.1 obstruction: a 1.5 m × 2.2 m solid wooden board (4 cm, ITU wood)
        between the track and the robot on two metal posts, and an office chair over the part
        (metal star base and column as scatterers, chipboard seat).
    seed : int
        Draws the part's offset from the hand (unless ``part_offset``), the furniture and (in
        :class:`World`) every random constant.
    part_offset : (dx, dy, dyaw), optional
        Part centre relative to the hand, hand frame; default uniform within 25 cm, any yaw.
    hopping : bool
        FCC hopping (the default, as a reader under FCC rules must) or one fixed 920 MHz channel.
    n_tracks : int
        1: one track along the robot's side; 2: adds a second track at 90° to the first; 3, 4:
        the opposite sides of those (the four sides of a square round the robot, in the order
        0°, -90°, 180°, +90° of look direction). Each is travelled with the robot on the
        antenna's left (:func:`rfcompass.world.tracks.track_at`).
    stand, track_length : float
        Distance of each track's middle from the robot centre and its length, metres (a
        deployment choice; 2 m and 1.2 m as the paper). :class:`InputError` if a track would
        leave the room.
    nlos_every_track : bool
        With ``nlos``, a board between the robot and *every* track (default: before the first
        track only, as the paper's single reader).
    realism : Realism, optional
        The world's non-ideal effects (default: all on).
    ideal : bool
        Shorthand for ``realism=Realism.ideal()`` (every effect off), for tests against closed forms.
    """
    try:
        size, walls, n_furn, rcs = ROOMS[room]
    except KeyError:
        raise InputError(f"unknown room preset {room!r}; known: {', '.join(ROOMS)}") from None
    rng = np.random.default_rng([seed, 7])
    r = Room(size, dict(walls), 2, room)
    base = np.array([0.45 * size[0], 0.55 * size[1]])
    base_yaw = float(rng.uniform(-np.pi, np.pi))
    hand = (0.55, 0.0, 0.0)
    b2w = Rigid2(base[0], base[1], base_yaw)
    hand_w = b2w.apply(np.array(hand[:2]))
    if part_offset is None:
        rad = 0.25 * math.sqrt(rng.uniform())
        ang = rng.uniform(-np.pi, np.pi)
        part_offset = (rad * math.cos(ang), rad * math.sin(ang), float(rng.uniform(-np.pi, np.pi)))
    part_w = hand_w + Rigid2(0, 0, base_yaw + hand[2]).apply(np.array(part_offset[:2]))
    part_pose = (float(part_w[0]), float(part_w[1]), float(base_yaw + part_offset[2]))
    # reader tracks: `stand` m from the robot centre, perpendicular look, centred on the robot
    if not 1 <= n_tracks <= 4:
        raise InputError(f"n_tracks is 1 to 4, got {n_tracks}")
    look = np.array([-1.0, -0.4]) / np.hypot(1.0, 0.4)  # from the robot towards the first track
    a0 = math.atan2(look[1], look[0])
    length = track_length
    tracks = [track_at(base, a0 + da, stand, length) for da in (0.0, -0.5 * np.pi, np.pi, 0.5 * np.pi)[:n_tracks]]
    for i, t in enumerate(tracks):
        end = t.end
        if not (r.contains(np.r_[t.start, 0.1], 0.1) and r.contains(np.r_[end, 0.1], 0.1)):
            raise InputError(f"track {i} ({stand:g} m from the robot, {length:g} m long) leaves room {room} "
                             f"({size[0]:g} x {size[1]:g} m); choose a shorter stand-off or track")
    keep = [(base, 1.0), (np.asarray(part_w), 0.6)] + [(np.asarray(t.start) + 0.5 * length *
                                                        np.array([math.cos(t.heading), math.sin(t.heading)]), 1.0)
                                                       for t in tracks]
    scat = _furniture(rng, r, n_furn, rcs, keep)
    panels: list[Panel] = []
    if nlos:
        for t in tracks if nlos_every_track else tracks[:1]:
            lk = -np.array([-math.sin(t.heading), math.cos(t.heading)])  # robot -> this track
            mid = base + 0.5 * stand * lk
            panels.append(Panel((mid[0], mid[1], 1.1 + 0.05), (lk[0], lk[1], 0.0), (0, 0, 1), 1.5, 2.2,
                                Surface("wood", 0.04), "board"))
            side = np.array([-lk[1], lk[0]])
            for sgn in (-1, 1):
                p = mid + sgn * 0.75 * side
                scat.append(Scatterer((p[0], p[1], 0.6), 0.3, float(rng.uniform(0, 2 * np.pi)), "board_post"))
        for i in range(5):
            a = 2 * np.pi * i / 5 + rng.uniform(0, 1)
            scat.append(Scatterer((part_w[0] + 0.3 * math.cos(a), part_w[1] + 0.3 * math.sin(a), 0.05), 0.02,
                                  float(rng.uniform(0, 2 * np.pi)), "chair_leg"))
        scat.append(Scatterer((part_w[0], part_w[1], 0.3), 0.05, float(rng.uniform(0, 2 * np.pi)), "chair_column"))
        panels.append(Panel((part_w[0], part_w[1], 0.45), (0, 0, 1), (1, 0, 0), 0.45, 0.45,
                            Surface("chipboard", 0.02), "chair_seat"))
    return Scene(room=r, panels=tuple(panels), scatterers=tuple(scat), base_pose=(base[0], base[1], base_yaw),
                 hand_pose=hand, parts={part: part_pose}, tracks=tuple(tracks),
                 reader=reader or ReaderConfig(hopping=hopping), seed=seed,
                 name=f"{room}/{'nlos' if nlos else 'los'}/seed{seed}",
                 realism=Realism.ideal() if ideal else (realism or Realism()))


@dataclass(frozen=True)
class TagTruth:
    epc: str
    tag_id: str
    body: str  # "hand", "base" or a part name
    xyz: np.ndarray


class World:
    """The simulated world built from a :class:`Scene`.

    Parameters
    ----------
    scene : Scene
    catalog : dict, optional
        Catalog file contents (default: the shipped catalog).
    """

    def __init__(self, scene: Scene, catalog: Mapping | None = None):
        self.scene = scene
        self.realism = scene.realism
        self.reader = scene.realism.reader(scene.reader)
        self.catalog = dict(catalog or load_catalog())
        self.rng = np.random.default_rng([scene.seed, 11])
        try:
            robot = self.catalog["robots"][scene.robot]
        except KeyError:
            raise InputError(f"robot {scene.robot!r} is not in the catalog") from None
        r = self.realism
        self.robot = Manipulator.from_catalog(
            robot, scene.robot, Rigid2.from_sequence(scene.base_pose), Rigid2.from_sequence(scene.hand_pose),
            slip=SlipModel(), rng=self.rng,
            repeatability=Repeatability(r.hand_sigma, r.hand_yaw_sigma) if r.hand_repeatability else None,
            hand_rng=np.random.default_rng([scene.seed, STREAM_HAND]))
        self.parts: dict[str, Rigid2] = {}
        for name, pose in scene.parts.items():
            if name not in self.catalog["parts"]:
                raise InputError(f"part {name!r} is not in the catalog")
            self.parts[name] = Rigid2.from_sequence(pose)
        # every tag: EPC -> (catalog id, body, position in the body's frame, axis azimuth in it)
        self.mounts: dict[str, tuple[str, str, np.ndarray, float]] = {
            t.epc: (t.tag_id, t.body, np.array(t.xyz, float), 0.0) for t in self.robot.tags}
        for name in self.parts:
            for t in self.catalog["parts"][name]["tags"]:
                self.mounts[t["epc"]] = (t["id"], name, np.array([*t["xy"], PART_TAG_Z], float),
                                         float(t.get("axis_yaw", 0.0)))
        axes = {t["epc"]: float(t.get("axis_yaw", 0.0)) for t in robot["tags"]}
        for e, (tid, body, xyz, _) in list(self.mounts.items()):
            if e in axes:
                self.mounts[e] = (tid, body, xyz, axes[e])
        epcs = list(self.mounts)
        # per-tag constants: gain spread of inlays and mounting (σ 2 dB), phase offset of the chip
        self.tag_gain_db = {e: float(self.rng.normal(0.0, 2.0)) for e in epcs}
        self.tag_phase = {e: float(self.rng.uniform(0, 2 * np.pi)) for e in epcs}
        self.channel_phase = np.random.default_rng([scene.seed, STREAM_CHANNEL]).uniform(0, 2 * np.pi,
                                                                                         len(self.reader.plan()))
        # the tags' phase over frequency and aspect (drawn whether used or not: the stream stays put)
        trng = np.random.default_rng([scene.seed, STREAM_TAG_PHASE])
        self.tag_delay = dict(zip(epcs, trng.normal(0.0, r.tag_delay_sigma, len(epcs)), strict=True))
        self.tag_aspect = dict(zip(epcs, draw_aspect(trng, len(epcs), r.tag_aspect_peak), strict=True))
        self.tag_jitter = dict(zip(epcs, trng.normal(0.0, r.tag_channel_sigma, (len(epcs), N_CHANNELS_DRAWN)),
                                   strict=True))
        # where each tag truly sits in its body's frame: (dx, dy, dz, dyaw), fixed per scene
        prng = np.random.default_rng([scene.seed, STREAM_PLACEMENT])
        n = len(epcs)
        off = np.column_stack([prng.normal(0.0, r.placement_sigma, (n, 2)),
                               prng.uniform(-r.placement_height, r.placement_height, n),
                               prng.normal(0.0, r.placement_yaw_sigma, n)])
        self.placement = {e: (off[i] if r.placement else np.zeros(4)) for i, e in enumerate(epcs)}
        # the robot's metal; near it, each tag's stand-off (robot tags: their mounting) and phase-centre shift
        fp = robot.get("footprint", {"length": 0.58, "width": 0.38})
        gripper = self.catalog.get("grippers", {}).get(robot.get("gripper", ""), {})
        base_z = [t.xyz[2] for t in self.robot.tags if t.body == "base"]
        self.body = BodyModel((float(fp["length"]), float(fp["width"])), base_z[0] if base_z else 0.12,
                              self.robot.arm_mount, float(gripper.get("aperture", 0.075)), r.shadow_loss_db)
        brng = np.random.default_rng([scene.seed, STREAM_BODY])
        mounted = {"base": BASE_STANDOFF, "hand": HAND_STANDOFF}
        self.standoff = {e: float(np.clip(brng.normal(*mounted.get(self.mounts[e][1], (0.0, 0.0))), 0.005, 0.06))
                         for e in epcs}
        mag = brng.uniform(r.centre_shift_min, r.centre_shift_max, n)
        ang = brng.uniform(-np.pi, np.pi, n)
        self.centre_shift = {e: mag[i] * np.array([np.cos(ang[i]), np.sin(ang[i])]) for i, e in enumerate(epcs)}
        self.flip_rng = np.random.default_rng([scene.seed, STREAM_PI])
        self.slot_rng = np.random.default_rng([scene.seed, STREAM_SLOTS])
        self.clock_us = 0

    # --- bodies ---------------------------------------------------------------------------
    def body_pose(self, body: str) -> Rigid2:
        """Pose of a tagged body in the room: ``base``, ``hand`` or a part name (truth)."""
        if body == "base":
            return self.robot.base2world
        if body == "hand":
            return concat(self.robot.hand2base, self.robot.base2world)
        return self.parts[body]

    def tags(self) -> list[TagTruth]:
        """Every tag with its true room position (its placement error included)."""
        out = []
        for e, (tid, body, xyz, _) in self.mounts.items():
            d = self.placement[e]
            xy = self.body_pose(body).apply(xyz[:2] + d[:2])
            out.append(TagTruth(e, tid, body, np.array([xy[0], xy[1], xyz[2] + d[2]])))
        return out

    def near_metal(self, truth: list[TagTruth] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Each tag's stand-off from metal (m) and the share of its phase-centre shift it shows.

        Base and hand tags: their mounting's stand-off, the whole shift; part tags: their distance
        to the gripper now, the shift weighed by it (:func:`rfcompass.world.body.shift_weight`).
        """
        truth = self.tags() if truth is None else truth
        hand2world = self.body_pose("hand")
        s = np.array([self.standoff[t.epc] for t in truth])
        w = np.ones(len(truth))
        part = np.array([t.body not in ("base", "hand") for t in truth])
        if part.any():
            s[part] = self.body.gripper_distance(hand2world, np.array([t.xyz for t in truth])[part])
            w[part] = shift_weight(s[part], self.realism.detune_length)
        return s, w

    def radio(self) -> TagRadio:
        """The tags as the radio sees them now (:class:`rfcompass.world.tags.TagRadio`)."""
        truth = self.tags()
        epcs = tuple(t.epc for t in truth)
        r = self.realism
        n_ch = len(self.reader.plan())
        yaw = np.array([self.body_pose(self.mounts[e][1]).yaw + self.mounts[e][3] + self.placement[e][3]
                        for e in epcs])
        xyz = np.array([t.xyz for t in truth])
        gain = np.array([self.tag_gain_db[e] for e in epcs])
        if r.near_metal:
            s, w = self.near_metal(truth)
            on_metal = np.array([r.robot_tags == "on_metal" and self.mounts[e][1] in ("base", "hand") for e in epcs])
            gain = gain - np.where(on_metal, r.on_metal_loss_db, detuning_db(s, r.detune_contact_db, r.detune_length))
            for i, t in enumerate(truth):
                xyz[i, :2] += w[i] * self.body_pose(t.body).rotation @ self.centre_shift[t.epc]
        return TagRadio(
            epcs, xyz, gain,
            np.array([self.tag_phase[e] for e in epcs]),
            delay_s=np.array([self.tag_delay[e] for e in epcs]) if r.tag_phase else None,
            channel_phase=np.array([self.tag_jitter[e][:n_ch] for e in epcs]) if r.tag_phase else None,
            axis_yaw=yaw if (r.tag_phase or r.tag_pattern) else None,
            aspect=np.array([self.tag_aspect[e] for e in epcs]) if r.tag_phase else None,
            pattern=r.tag_pattern, null_floor=10.0 ** (-r.tag_null_depth_db / 20.0),
            f0=float(np.mean(self.reader.plan().frequencies_hz)))

    def geometry(self) -> Geometry:
        """The room, its panels and scatterers, and the manipulator's metal where it is now."""
        sc = list(self.scene.scatterers)
        r = self.realism
        if r.body_scatterers:
            sc += self.body.scatterers(self.robot.base2world, self.robot.hand2base)
        boxes = (self.body.chassis(self.robot.base2world),) if r.shadowing else ()
        return Geometry(self.scene.room, self.scene.panels, tuple(sc), boxes)

    # --- sensing --------------------------------------------------------------------------
    def sar_pass(self, track: int | Track = 0, pass_id: str | None = None) -> tuple[Pass, PassTruth]:
        """Run one pass of the reader robot along ``track`` (index into the scene or a Track)."""
        tr = self.scene.tracks[track] if isinstance(track, int) else track
        p, truth = simulate_pass(self.geometry(), tr, self.reader, self.radio(), self.channel_phase, self.rng,
                                 t0_us=self.clock_us, pass_id=pass_id or f"pass{self.clock_us}",
                                 flip_rng=self.flip_rng, slot_rng=self.slot_rng,
                                 tag_truth={t.epc: t.xyz for t in self.tags()})
        self.clock_us = int(p.odometry.timestamp_us[-1]) + 1_000_000
        return p, truth

    def truth(self) -> dict:
        """Ground truth (evaluation only): base pose, hand pose (where it truly is), part poses, tag positions."""
        return {"base2world": self.robot.base2world.as_list(), "hand2base": self.robot.hand2base.as_list(),
                "parts": {k: v.as_list() for k, v in self.parts.items()},
                "tags": {t.epc: t.xyz.tolist() for t in self.tags()}}
