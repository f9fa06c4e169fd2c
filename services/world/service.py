"""``rfcompass run world``: the simulated room as hardware would look on the wire.

Wraps :class:`rfcompass.world.World` (simulation only):

- answers ``{prefix}/{reader}/scan`` (``rfc.scan.request``): the reader robot makes one SAR
  pass; its reads go out on ``{prefix}/{reader}/reads`` (``rfc.reads`` batches, with the reader
  robot's odometry) and the reply (``rfc.scan.reply``) names the pass;
- executes ``{prefix}/{robot}/cmd`` (``rfc.cmd``): base moves (with the library's wheel slip),
  hand moves, grasps; reports ``{prefix}/{robot}/cmd/state``, the encoder stream on
  ``{prefix}/{robot}/wheel`` (``rfc.wheel``, the commanded motion: encoders do not see slip)
  and the hand pose on ``{prefix}/{robot}/arm``;
- publishes the truth on ``{prefix}/sim/truth/{body}`` for evaluation tools only.

Simulated time: every message is stamped with the world's clock, which advances by the time a
motion or a pass would take (``base_speed``, the track's speed) and never falls behind the wall
clock; the world runs as fast as it can compute.

What the runner adds to the library (and says so): the scene of a fetch task (the part placed
``distance`` from the robot, :func:`fetch_scene`) or of the localization experiment (the part
within 25 cm of the hand, :func:`reach_scene`), each in line of sight or not (``nlos``, the
paper's §6.1 obstruction, :func:`nlos_obstacles` and :func:`board_for`), the reader robot
following the manipulator (:func:`follow_tracks`: its tracks ``reader_stand`` m beside and in
front of or behind the manipulator's current position, on the sides with more room; or, with
``track_plan = "scan"``, :func:`rfcompass.world.tracks.scan_plan`'s up to four passes round it,
the clock advancing by the reader robot's transit between them), and the
grasp outcome from :class:`rfcompass.grasp.model.GraspModel` with the true part pose; a failed
grasp bumps the part (``bump_sigma``, ``bump_yaw_sigma``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..catalog.model import Catalog
from ..core.errors import ConfigError, InputError
from ..core.frames import Rigid2, concat, wrap_angle
from ..grasp.model import GraspModel
from ..mesh import keys
from ..mesh.codec import Message
from ..mesh.convert import Group, pass_batches
from ..mesh.runtime import Refused, Request, Service
from ..mesh.settings import ServiceSettings
from ..odometry.model import split_motion
from . import ROOMS, Panel, Realism, Scatterer, Scene, Surface, Track, World, preset
from .tracks import plan_time, scan_plan

LAYOUTS = ("fetch", "reach")
TRACK_PLANS = ("follow", "scan")
MAX_TRACKS = {"follow": 2, "scan": 4}


@dataclass
class SceneSettings:
    """Which scene to simulate: the fields the world and any simulated sensor of the same room share.

    Attributes
    ----------
    scene : str
        Scene file (JSON, :meth:`Scene.from_dict` format); empty: build the ``layout`` from
        ``room``, ``seed``, ``part`` and ``distance``.
    layout : str
        ``fetch``: the part ``distance`` m from the robot (:func:`fetch_scene`); ``reach``: the
        part within 25 cm of the hand, as the localization experiment wants (:func:`reach_scene`).
    nlos : bool
        The paper's §6.1 obstruction: a 1.5 m × 2.2 m wooden board between the track and the
        robot at every pass, the part under a chair-like obstacle (:func:`nlos_obstacles`).
    room : str
        Room preset (``small_lab``, ``cluttered_office``, ``large_hall``).
    seed : int
        Seed of the scene and of every random draw of the simulation.
    part : str
        Part placed in the room.
    distance : float
        Part centre's distance from the robot's base centre, metres; 0 draws it uniformly in
        [``distance_min``, ``distance_max``] (limited by the room).
    hopping : bool
        FCC frequency hopping (the default) or a fixed 920 MHz carrier.
    ideal : bool
        Turn every non-ideal effect of the world off (:meth:`rfcompass.world.Realism.ideal`: one
        fixed 920 MHz channel, no π ambiguity, ...), for tests against closed forms.
    realism : dict
        Single effects set on top (of the defaults, or of ``ideal``), e.g.
        ``{"pi_ambiguity": false}``; the entries are the fields of :class:`rfcompass.world.Realism`.
    """

    scene: str = ""
    layout: str = "fetch"
    nlos: bool = False
    room: str = "small_lab"
    seed: int = 0
    part: str = "table_leg_3"
    distance: float = 0.0
    distance_min: float = 2.0
    distance_max: float = 6.0
    hopping: bool = True
    ideal: bool = False
    realism: dict = field(default_factory=dict)

    def realism_for(self, base: Realism | None = None) -> Realism:
        """The scene's :class:`Realism`: ``base`` (all on) or ideal, then the ``realism`` table."""
        try:
            return Realism.from_dict(self.realism, Realism.ideal() if self.ideal else base)
        except InputError as exc:
            raise ConfigError(str(exc)) from exc

    def check_scene(self) -> None:
        """Raise :class:`ConfigError` for an unknown room or layout or impossible distances."""
        if self.room not in ROOMS:
            raise ConfigError(f"room must be one of {sorted(ROOMS)}, got {self.room!r}")
        if self.layout not in LAYOUTS:
            raise ConfigError(f"layout must be one of {LAYOUTS}, got {self.layout!r}")
        for name in ("distance_min", "distance_max"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be a positive number, got {v!r}")
        if self.distance < 0 or self.distance_min > self.distance_max:
            raise ConfigError("need distance >= 0 and distance_min <= distance_max")
        self.realism_for()


@dataclass
class Settings(SceneSettings, ServiceSettings):
    """World (simulation) settings: the scene (:class:`SceneSettings`) and how it runs.

    Attributes
    ----------
    reader_placement : str
        ``follow`` (the reader robot's track stays ``reader_stand`` m beside the manipulator),
        ``between`` (as ``follow``, but beside the midpoint of the manipulator and the part, so
        that a part metres away stays within the tags' read range, as the paper's reader saw
        both; the experiment's setup, which knows where the part was put) or ``scene`` (the
        scene's fixed tracks).
    track_plan : str
        Where the passes of a scan go, round the anchor of ``reader_placement``: ``follow``
        (:func:`follow_tracks`: beside it, then in front of or behind it) or ``scan``
        (:func:`rfcompass.world.tracks.scan_plan`: the side track, the L, then the square loop
        round it). Both keep the manipulator on the antenna's left during every pass.
    tracks_per_scan : int
        Passes per scan request (their sweeps are combined): ``follow`` 1 or 2, ``scan`` 1 to 4.
    reader_stand, track_length : float
        Metres.
    transit_speed : float
        m/s of the reader robot between the passes of a ``scan`` plan (simulated time,
        :func:`rfcompass.world.tracks.plan_time`).
    base_speed, turn_speed, hand_speed : float
        m/s, rad/s, m/s: how long motions take in simulated time.
    wheel_rate : float
        Encoder samples per second of motion.
    reads_batch : int
        Reads per ``rfc.reads`` message.
    bump_sigma, bump_yaw_sigma : float
        A failed grasp moves the part by this much (m, rad, 1σ).
    gripper : str
        Gripper of the robot (empty: the catalog's).
    publish_truth : bool
        Publish ``{prefix}/sim/truth/**``.
    """

    reader_placement: str = "follow"
    track_plan: str = "follow"
    tracks_per_scan: int = 2
    reader_stand: float = 2.0
    track_length: float = 1.2
    transit_speed: float = 0.3
    base_speed: float = 0.3
    turn_speed: float = 0.6
    hand_speed: float = 0.2
    wheel_rate: float = 20.0
    reads_batch: int = 2000
    bump_sigma: float = 0.01
    bump_yaw_sigma: float = math.radians(3.0)
    gripper: str = ""
    publish_truth: bool = True

    def check(self) -> None:
        self.check_scene()
        if self.reader_placement not in ("follow", "between", "scene"):
            raise ConfigError("reader_placement is 'follow', 'between' or 'scene'")
        self.positive("reader_stand", "track_length", "transit_speed", "base_speed", "turn_speed", "hand_speed",
                      "wheel_rate")
        if self.reads_batch < 1:
            raise ConfigError("reads_batch must be >= 1")
        if self.track_plan not in TRACK_PLANS:
            raise ConfigError(f"track_plan is one of {TRACK_PLANS}, got {self.track_plan!r}")
        most = MAX_TRACKS[self.track_plan]
        if not (isinstance(self.tracks_per_scan, int) and 1 <= self.tracks_per_scan <= most):
            raise ConfigError(f"tracks_per_scan is 1 to {most} with track_plan {self.track_plan!r}, got "
                              f"{self.tracks_per_scan!r}" + ("; track_plan 'scan' takes up to 4" if most < 4 else ""))
        if self.track_plan == "scan" and self.reader_placement == "scene":
            raise ConfigError("track_plan 'scan' places the passes round the manipulator; reader_placement 'scene' "
                              "uses the scene's fixed tracks: choose 'follow' or 'between'")

# The paper's §6.1 board: 1.5 m wide, 2.2 m tall, solid wood on two metal posts (as the library's preset).
BOARD_WIDTH, BOARD_HEIGHT = 1.5, 2.2
BOARD_SURFACE = Surface("wood", 0.04)
# Sides of the chair-like obstacle, from the floor to its seat (the library's chair: seat 0.45 m
# square at 0.45 m, chipboard): with them the part is hidden from every line of sight.
CHAIR_SIDE = 0.45
CHAIR_SEAT_Z = 0.45
CHAIR_SURFACE = Surface("chipboard", 0.02)
_CHAIR_PARTS = ("chair_seat", "chair_leg", "chair_column")
_BOARD_PARTS = ("board", "board_post")


def nlos_obstacles(sc: Scene, part: str, nlos_preset: Scene) -> Scene:
    """``sc`` with the part under a chair-like obstacle (the NLOS setting without the board).

    The library's office chair of ``nlos_preset`` (``preset(..., nlos=True)`` of the same room
    and seed: seat, star base, column) is moved over the part's position in ``sc``, and four
    chipboard sides close it down to the floor (``chair_side_*``), so that no straight line
    reaches the part. The preset's board stands where the preset's own track was; it is left out
    here, because the runner puts a board between each pass's track and the robot
    (:func:`board_for`).
    """
    px, py, _ = sc.parts[part]
    ox, oy, _ = nlos_preset.parts[part]
    dx, dy = px - ox, py - oy
    panels = [p for p in sc.panels if not p.name.startswith(_CHAIR_PARTS + _BOARD_PARTS)]
    scat = [c for c in sc.scatterers if not c.name.startswith(_CHAIR_PARTS + _BOARD_PARTS)]
    for p in nlos_preset.panels:
        if p.name.startswith(_CHAIR_PARTS):
            panels.append(dataclasses.replace(p, centre=(p.centre[0] + dx, p.centre[1] + dy, p.centre[2])))
    for c in nlos_preset.scatterers:
        if c.name.startswith(_CHAIR_PARTS):
            scat.append(dataclasses.replace(c, position=(c.position[0] + dx, c.position[1] + dy, c.position[2])))
    h = CHAIR_SIDE / 2
    for name, off, normal in (("x0", (-h, 0.0), (1, 0, 0)), ("x1", (h, 0.0), (1, 0, 0)),
                              ("y0", (0.0, -h), (0, 1, 0)), ("y1", (0.0, h), (0, 1, 0))):
        panels.append(Panel((px + off[0], py + off[1], CHAIR_SEAT_Z / 2), normal, (0, 0, 1), CHAIR_SIDE,
                            CHAIR_SEAT_Z, CHAIR_SURFACE, f"chair_side_{name}"))
    return dataclasses.replace(sc, panels=tuple(panels), scatterers=tuple(scat))


def board_for(track: Track, base_xy, rng: np.random.Generator) -> tuple[Panel, list[Scatterer]]:
    """The §6.1 board halfway between ``track``'s centre and the robot at ``base_xy``, facing both.

    Returns the board (1.5 m × 2.2 m, 4 cm of wood, bottom 5 cm above the floor) and its two
    metal posts (point scatterers at its edges, reflection phases drawn from ``rng``).
    """
    base = np.asarray(base_xy, float)[:2]
    cen = np.array(track.start) + 0.5 * track.length * np.array([math.cos(track.heading), math.sin(track.heading)])
    look = cen - base
    n = float(np.linalg.norm(look))
    look = look / n if n > 1e-9 else np.array([1.0, 0.0])
    mid = base + 0.5 * n * look
    board = Panel((float(mid[0]), float(mid[1]), 0.05 + BOARD_HEIGHT / 2), (float(look[0]), float(look[1]), 0.0),
                  (0, 0, 1), BOARD_WIDTH, BOARD_HEIGHT, BOARD_SURFACE, "board")
    side = np.array([-look[1], look[0]])
    posts = [Scatterer((float(q[0]), float(q[1]), 0.6), 0.3, float(rng.uniform(0, 2 * np.pi)), "board_post")
             for q in (mid - 0.5 * BOARD_WIDTH * side, mid + 0.5 * BOARD_WIDTH * side)]
    return board, posts


def reach_scene(room: str, seed: int, part: str, hopping: bool = True, nlos: bool = False,
                realism: Realism | None = None) -> Scene:
    """The localization experiment's scene (§6.2): the library's preset, part within 25 cm of the hand.

    With ``nlos`` the part is under the chair-like obstacle of :func:`nlos_obstacles` (the board
    comes per pass, :func:`board_for`). ``realism``: the world's effects (default: all on).
    """
    sc = preset(room, nlos=False, seed=seed, part=part, hopping=hopping, realism=realism)
    if nlos:
        sc = nlos_obstacles(sc, part, preset(room, nlos=True, seed=seed, part=part, hopping=hopping))
    return dataclasses.replace(sc, name=f"{room}/reach/{part}/{'nlos' if nlos else 'los'}/seed{seed}")


def fetch_scene(room: str, seed: int, part: str, distance: float = 0.0, d_range=(2.0, 6.0),
                hopping: bool = True, margin: float = 0.5, nlos: bool = False,
                realism: Realism | None = None) -> Scene:
    """A preset room with the robot at its place and ``part`` ``distance`` m away, any heading.

    The preset's own part placement (within 25 cm of the hand, for the localization
    experiments) is replaced; the furniture stays. With ``nlos`` the part is under the
    chair-like obstacle of :func:`nlos_obstacles` (the board comes per pass,
    :func:`board_for`). ``realism``: the world's effects (default: all on). Raises
    :class:`ConfigError` when the room is too small for the distance.
    """
    sc = preset(room, nlos=False, seed=seed, part=part, hopping=hopping, realism=realism)
    rng = np.random.default_rng([seed, 23])
    base = np.array(sc.base_pose[:2])
    size = np.array(sc.room.size[:2])
    for _ in range(2000):
        d = distance if distance > 0 else rng.uniform(*d_range)
        a = rng.uniform(-math.pi, math.pi)
        p = base + d * np.array([math.cos(a), math.sin(a)])
        if np.all(p >= margin) and np.all(p <= size - margin):
            break
    else:
        raise ConfigError(f"room {room} ({size[0]:g} x {size[1]:g} m) has no spot {distance or d_range} m from the "
                          "robot; choose a larger room or a shorter distance")
    yaw = float(rng.uniform(-math.pi, math.pi))
    sc = dataclasses.replace(sc, parts={part: (float(p[0]), float(p[1]), yaw)},
                             name=f"{room}/fetch/{part}/{'nlos' if nlos else 'los'}/seed{seed}")
    if nlos:
        sc = nlos_obstacles(sc, part, preset(room, nlos=True, seed=seed, part=part, hopping=hopping))
    return sc


def scene_for(s: SceneSettings) -> Scene:
    """The scene the settings describe: the ``scene`` file, else a ``fetch`` or ``reach`` layout.

    Shared by the world and by simulated sensors that must see the same room (``mocap``). A scene
    file's own realism is kept, unless ``ideal`` replaces it; the ``realism`` table applies on top.
    """
    if s.scene:
        try:
            with open(s.scene, encoding="utf-8") as f:
                sc = Scene.from_dict(json.load(f))
        except (OSError, json.JSONDecodeError, InputError) as exc:
            raise ConfigError(f"cannot read scene {s.scene}: {exc}") from exc
        return dataclasses.replace(sc, realism=s.realism_for(sc.realism))
    if s.layout == "reach":
        return reach_scene(s.room, s.seed, s.part, s.hopping, s.nlos, realism=s.realism_for())
    return fetch_scene(s.room, s.seed, s.part, s.distance, (s.distance_min, s.distance_max), s.hopping,
                       nlos=s.nlos, realism=s.realism_for())


def follow_tracks(base2world: Rigid2, room_size, n: int = 1, stand: float = 2.0, length: float = 1.2,
                  speed: float = 0.1, height: float = 0.3) -> list[Track]:
    """Where the reader robot makes its passes, following the manipulator.

    The first track runs ``stand`` m to the left or right of the manipulator (whichever side has
    more room), parallel to its heading, so that the antenna looks at it; a second one (``n`` = 2)
    runs ``stand`` m in front of or behind it, perpendicular to the first. Tracks are kept 0.2 m
    inside the room.
    """
    size = np.asarray(room_size[:2], float)
    base = np.array([base2world.x, base2world.y])
    tracks = []
    for sides in ([(0.0, 1.0), (0.0, -1.0)], [(1.0, 0.0), (-1.0, 0.0)])[:n]:
        best = None
        for side in sides:
            look = base2world.rotation @ np.array(side)
            cen = base + stand * look
            room_left = min(cen.min(), (size - cen).min())
            if best is None or room_left > best[0]:
                best = (room_left, cen, look)
        _, cen, look = best
        heading = math.atan2(look[0], -look[1])  # travel perpendicular to the look direction
        cen = np.clip(cen, 0.2 + length / 2, size - 0.2 - length / 2)
        start = (float(cen[0] - 0.5 * length * math.cos(heading)), float(cen[1] - 0.5 * length * math.sin(heading)))
        tracks.append(Track(start=start, heading=heading, length=length, speed=speed, height=height))
    return tracks


class WorldNode:
    """The simulation and its handlers."""

    def __init__(self, svc: Service, s: Settings, catalog: Catalog):
        self.svc = svc
        self.s = s
        p, r, rd = s.prefix, s.robot, s.reader
        scene = scene_for(s)
        if scene.robot != r:
            raise ConfigError(f"the scene's robot is {scene.robot!r} but settings.robot is {r!r}")
        self.scene = scene
        self.world = World(scene, catalog=catalog.to_file_dict())
        self.world.clock_us = time.time_ns() // 1000
        self.catalog = catalog
        self.robot_entry = catalog.robot(r)
        self.gripper = catalog.gripper(s.gripper or self.robot_entry.gripper)
        self.rng = np.random.default_rng([scene.seed, 31])
        self.board_rng = np.random.default_rng([scene.seed, 41])
        self.holding: str | None = None
        self.passes = 0
        self.scans = 0
        self.grasps = {"ok": 0, "failed": 0}
        self.k_reads = keys.READS.key(p, reader=rd)
        self.k_wheel = keys.WHEEL.key(p, robot=r)
        self.k_arm = keys.ARM.key(p, robot=r)
        self.k_state = keys.CMD_STATE.key(p, robot=r)
        self.tracks: list[Track] = []
        self.wheel_seq = 0

    # -- time ------------------------------------------------------------------------------
    def now_ns(self) -> int:
        self.world.clock_us = max(self.world.clock_us, time.time_ns() // 1000)
        return self.world.clock_us * 1000

    def advance(self, seconds: float) -> int:
        self.now_ns()
        self.world.clock_us += round(seconds * 1e6)
        return self.world.clock_us * 1000

    # -- outputs ---------------------------------------------------------------------------
    def publish_truth(self) -> None:
        if not self.s.publish_truth:
            return
        p = self.s.prefix
        stamp = self.now_ns()
        rob = self.world.robot
        bodies = [(self.s.robot, "robot", rob.base2world), (f"{self.s.robot}.hand", "hand",
                                                             concat(rob.hand2base, rob.base2world))]
        bodies += [(name, "part", pose) for name, pose in self.world.parts.items()]
        for i, tr in enumerate(self.tracks):
            bodies.append((self.s.reader if i == 0 else f"{self.s.reader}.{i}", "reader",
                           Rigid2(*tr.start, tr.heading)))
        for body, kind, pose in bodies:
            self.svc.publish(keys.TRUTH.key(p, body=body), "rfc.truth",
                             {"body": body, "kind": kind, "pose": {"x": pose.x, "y": pose.y, "yaw": pose.yaw}},
                             frame="world", stamp_ns=stamp)

    def publish_arm(self) -> None:
        h = self.world.robot.hand2base
        self.svc.publish(self.k_arm, "rfc.arm", {
            "robot": self.s.robot, "hand": {"x": h.x, "y": h.y, "yaw": h.yaw}, "moving": False,
            "gripper": "closed" if self.holding else "open", "holding": self.holding,
        }, frame=f"{self.s.robot}/base", stamp_ns=self.now_ns())

    def publish_wheel(self, commanded: Rigid2, duration: float) -> None:
        n = max(1, math.ceil(duration * self.s.wheel_rate))
        t0 = self.now_ns()
        steps = split_motion(commanded, n) if (commanded.x, commanded.y, commanded.yaw) != (0, 0, 0) else [commanded]
        n = len(steps)
        t = np.array([t0 + round((i + 1) * duration * 1e9 / n) for i in range(n)], dtype="<i8")
        delta = np.array([s.as_list() for s in steps], dtype="<f8")
        self.advance(duration)
        self.svc.publish(self.k_wheel, "rfc.wheel", {"robot": self.s.robot, "seq": self.wheel_seq, "t_ns": t,
                                                     "delta": delta}, frame=f"{self.s.robot}/base",
                         stamp_ns=int(t[-1]))
        self.wheel_seq += 1

    def cmd_state(self, msg_body: dict, state: str, message: str = "", grasped: bool | None = None) -> None:
        h = self.world.robot.hand2base
        self.svc.publish(self.k_state, "rfc.cmd.state", {
            "cmd_id": msg_body["cmd_id"], "robot": self.s.robot, "action": msg_body["action"], "state": state,
            "message": message, "hand": {"x": h.x, "y": h.y, "yaw": h.yaw}, "grasped": grasped,
        }, frame=f"{self.s.robot}/base", stamp_ns=self.now_ns())

    def start(self) -> None:
        self.publish_wheel(Rigid2.identity(), 0.0)
        self.publish_arm()
        self.publish_truth()

    # -- scan ------------------------------------------------------------------------------
    def on_scan(self, request: Request) -> None:
        body = request.msg.body
        n_tracks = self.s.tracks_per_scan
        if self.s.reader_placement in ("follow", "between"):
            anchor = self.world.robot.base2world
            part = self.world.parts.get(self.s.part)
            if self.s.reader_placement == "between" and part is not None:
                anchor = Rigid2((anchor.x + part.x) / 2, (anchor.y + part.y) / 2, anchor.yaw)
            if self.s.track_plan == "scan":
                try:
                    self.tracks = scan_plan(anchor, self.scene.room.size, n_tracks, self.s.reader_stand,
                                            self.s.track_length)
                except ValueError as exc:
                    raise Refused("geometry", f"no scan possible here: {exc}") from exc
            else:
                self.tracks = follow_tracks(anchor, self.scene.room.size, n_tracks, self.s.reader_stand,
                                            self.s.track_length)
        else:
            self.tracks = [self.scene.tracks[(self.passes + i) % len(self.scene.tracks)] for i in range(n_tracks)]
        self.now_ns()
        self.scans += 1
        group_id = f"{self.s.reader}-{self.scans}-{self.world.clock_us}"
        n, t0, t1 = 0, None, 0
        for i, track in enumerate(self.tracks):
            if i and self.s.track_plan == "scan":
                # the reader robot drives from the end of the last pass to the start of this one
                self.advance(plan_time(self.tracks[i - 1:i + 1], self.s.transit_speed)[1])
            self.passes += 1
            if self.s.nlos:
                # §6.1: the board stands between this pass's track and the robot
                board, posts = board_for(track, self.world.robot.base2world.translation, self.board_rng)
                self.world.scene = dataclasses.replace(self.scene, panels=(*self.scene.panels, board),
                                                       scatterers=(*self.scene.scatterers, *posts))
            p, _truth = self.world.sar_pass(track, pass_id=f"{group_id}.{i}")
            group = Group(group_id, len(self.tracks), i)
            for b in pass_batches(p, self.s.reader, self.s.reads_batch, group):
                n += len(b["tag_index"])
                self.svc.publish(self.k_reads, "rfc.reads", b, frame="reader/odom",
                                 stamp_ns=int(b["timestamp_us"][-1]) * 1000 if len(b["timestamp_us"])
                                 else self.now_ns())
            t0 = int(p.odometry.timestamp_us[0]) * 1000 if t0 is None else t0
            t1 = int(p.odometry.timestamp_us[-1]) * 1000
        self.publish_truth()
        request.reply("rfc.scan.reply", {"scan_id": body["scan_id"], "pass_id": group_id, "reader": self.s.reader,
                                         "state": "done", "reads": n, "t_start_ns": t0, "t_end_ns": t1},
                      frame="reader/odom", stamp_ns=t1)

    # -- commands --------------------------------------------------------------------------
    def on_cmd(self, msg: Message, key: str) -> None:
        b = msg.body
        if b["robot"] != self.s.robot:
            raise Refused("unknown_robot", f"command for robot {b['robot']!r}; this world drives {self.s.robot!r}")
        action = b["action"]
        if action in ("move_base", "move_hand", "grasp") and "target" not in b:
            self.cmd_state(b, "rejected", f"{action} needs a target")
            raise Refused("bad_request", f"{action} needs a target")
        try:
            if action == "move_base":
                self.move_base(b)
            elif action == "move_hand":
                self.move_hand(b)
            elif action == "grasp":
                self.grasp(b)
            elif action == "release":
                self.holding = None
                self.publish_arm()
                self.cmd_state(b, "done")
            else:
                self.cmd_state(b, "done", "nothing to stop")
        except InputError as exc:
            self.cmd_state(b, "failed", str(exc))
            raise
        self.publish_truth()

    def move_base(self, b: dict) -> None:
        t = b["target"]
        cmd = Rigid2(t["x"], t["y"], t["yaw"])
        d = math.hypot(cmd.x, cmd.y)
        if d > 5.0 or abs(cmd.yaw) > math.pi + 1e-9:
            raise Refused("geometry", f"a base move of {d:.2f} m and {cmd.yaw:.2f} rad is not one step")
        goal = concat(cmd, self.world.robot.base2world)
        half = max(self.robot_entry.footprint) / 2
        size = self.scene.room.size
        if not (half <= goal.x <= size[0] - half and half <= goal.y <= size[1] - half):
            raise Refused("geometry", f"the base would leave the room at ({goal.x:.2f}, {goal.y:.2f})")
        self.world.robot.move_relative(cmd.x, cmd.y, float(wrap_angle(cmd.yaw)))
        duration = max(d / self.s.base_speed, abs(cmd.yaw) / self.s.turn_speed)
        self.publish_wheel(cmd, duration)
        if self.holding:
            self.world.parts[self.holding] = concat(self.world.robot.hand2base, self.world.robot.base2world)
        self.cmd_state(b, "done")

    def _hand_to(self, t: dict) -> float:
        old = self.world.robot.hand2base
        self.world.robot.set_hand(t["x"], t["y"], t["yaw"])
        new = self.world.robot.hand2base
        return math.hypot(new.x - old.x, new.y - old.y) / self.s.hand_speed

    def move_hand(self, b: dict) -> None:
        self.advance(self._hand_to(b["target"]))
        self.publish_arm()
        self.cmd_state(b, "done")

    def grasp(self, b: dict) -> None:
        part_name = b.get("part") or next(iter(self.world.parts), None)
        if part_name not in self.world.parts:
            raise Refused("unknown_part", f"there is no part {part_name!r} in the room")
        self.advance(self._hand_to(b["target"]) + 2.0)  # lower, close, lift
        rob = self.world.robot
        part = self.catalog.part(part_name)
        model = GraspModel(part.width, part.length, self.gripper.aperture)
        part2world = self.world.parts[part_name]
        ok = model.succeeds(rob.hand2base, concat(part2world, rob.base2world.inverse()))
        if ok:
            self.holding = part_name
            self.world.parts[part_name] = concat(rob.hand2base, rob.base2world)
            self.grasps["ok"] += 1
        else:
            # §6.3: a failed grasp may bump the part
            e = self.rng.normal(0.0, 1.0, 3) * [self.s.bump_sigma, self.s.bump_sigma, self.s.bump_yaw_sigma]
            self.world.parts[part_name] = Rigid2(part2world.x + e[0], part2world.y + e[1],
                                                 float(wrap_angle(part2world.yaw + e[2])))
            self.grasps["failed"] += 1
        self.publish_arm()
        self.cmd_state(b, "done", "grasped" if ok else "the fingers missed the part", grasped=ok)


def main(settings: Settings, zconf) -> int:
    from ..catalog.client import CatalogCache

    with Service("world", settings, zconf) as svc:
        node: dict = {}

        def start(catalog: Catalog) -> None:
            n = node["w"] = WorldNode(svc, settings, catalog)
            p = settings.prefix
            svc.serve(keys.SCAN.key(p, reader=settings.reader), n.on_scan, expect="rfc.scan.request")
            svc.subscribe(keys.CMD.key(p, robot=settings.robot), n.on_cmd, expect="rfc.cmd")
            svc.extra = lambda: {"scene": n.scene.name, "room_size": list(n.scene.room.size[:2]),
                                 "layout": settings.layout, "nlos": settings.nlos,
                                 "scans": n.scans, "passes": n.passes, "grasps": dict(n.grasps),
                                 "holding": n.holding}
            n.start()
            svc.ready()

        CatalogCache(svc, start)
        svc.set_state("waiting for the catalog")
        svc.run()
    return 0
