"""``rfcompass run world``: the simulated room as hardware would look on the wire.

Wraps :class:`rfcompass.world.World` (simulation only):

- answers ``{prefix}/{reader}/scan`` (``rfc.scan.request``): the reader robot makes one SAR
  pass; its reads go out on ``{prefix}/{reader}/reads`` (``rfc.reads`` batches, with the reader
  robot's odometry) and the reply (``rfc.scan.reply``) names the pass;
- executes ``{prefix}/{robot}/cmd`` (``rfc.cmd``): base moves (with the library's wheel slip),
  hand moves, grasps; reports ``{prefix}/{robot}/cmd/state``, the encoder stream on
  ``{prefix}/{robot}/wheel`` (``rfc.wheel``, the commanded motion: encoders do not see slip)
  and the hand pose on ``{prefix}/{robot}/arm`` (the commanded pose, as the joint encoders say;
  the hand lands within the arm's repeatability of it, the truth keys have where);
- publishes the truth on ``{prefix}/sim/truth/{body}`` for evaluation tools only.

Simulated time: every message is stamped with the world's clock, which advances by the time a
motion or a pass would take (``base_speed``, the track's speed) and never falls behind the wall
clock; the world runs as fast as it can compute. A motion advances in steps of at most 20 ms of
simulated time through the service loop (:mod:`rfcompass.world.motion`), so that the e-stop
(``{prefix}/{robot}/estop``) or the dead man (the planner's liveliness token gone) cuts it short:
the base and the hand stay where they got to, ``cmd/state`` says ``stopped``. Every command goes
through the robot's motion guard first (:mod:`rfcompass.guard`, settings ``guard``): commands of
the active task only, in order, stamped within 2 s, inside the safety envelope; a refusal is a
``cmd/state`` ``rejected`` with the guard's code.

What the runner adds to the library (and says so): the scene of a fetch task (the part placed
``distance`` from the robot, :func:`fetch_scene`) or of the localization experiment (the part
within 25 cm of the hand, :func:`reach_scene`), each in line of sight or not (``nlos``, the
paper's §6.1 obstruction, :func:`nlos_obstacles` and :func:`board_for`), the reader robot
following the manipulator (:func:`follow_tracks`: its tracks ``reader_stand`` m beside and in
front of or behind the manipulator's current position, on the sides with more room; or, with
``track_plan = "scan"``, :func:`rfcompass.world.tracks.scan_plan`'s up to four passes round it,
the clock advancing by the reader robot's transit between them), and the
grasp outcome from the contact geometry of the fingers and the part's true footprint
(:mod:`rfcompass.world.contact`: a pad landing on the part pushes it, a turned part slips out;
with ``Realism.contact_grasp`` off, the ideal world's :class:`rfcompass.grasp.model.GraspModel`
with the true part pose); a failed grasp that left the part untouched bumps it (``bump_sigma``,
``bump_yaw_sigma``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from ..catalog.model import Catalog
from ..core.errors import ConfigError, InputError
from ..core.frames import Rigid2, concat, wrap_angle
from ..grasp.model import GraspModel
from ..guard import GuardSettings, MotionGuard
from ..mesh import keys
from ..mesh.codec import Message
from ..mesh.runtime import Refused, Request, Service
from ..mesh.settings import ServiceSettings
from ..odometry.model import split_motion
from ..tag_sensing.convert import Group, pass_batches
from . import ROOMS, Panel, Realism, Scatterer, Scene, Surface, Track, World, contact, preset
from .clock import SimClock
from .motion import MAX_STEP, Motion, check_reach
from .realism import STREAM_CONTACT
from .tracks import drive_order, drives, keep_left, scan_plan

LAYOUTS = ("fetch", "reach")
TRACK_PLANS = ("follow", "scan")
PASS_ORDERS = ("shortest", "as_planned")
MAX_TRACKS = {"follow": 2, "scan": 4}
# what the robots' clock is spent on (the status's ``busy_s``): the reader robot's passes (with each
# pass's overhead) and its drives between them, the base's moves, the hand's, the grasps (the hand's
# move to the part, lowering, closing, lifting)
BUSY = ("passes", "transit", "base", "hand", "grasp")
MOTION_BUSY = {"move_base": "base", "move_hand": "hand", "grasp": "grasp"}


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
    pass_order : str
        In which order the reader robot drives a scan's passes: ``shortest`` (the order that leaves
        it the shortest drive from where it stands and between the passes,
        :func:`rfcompass.world.tracks.drive_order`; the scan reply lists the passes in that order)
        or ``as_planned`` (as the plan lists them: the side, then front or back, ...; a request's
        ``looks`` in their order). With ``shortest`` a scan of one or two passes without ``looks``
        also takes the side (and front or back) nearest the reader among those that fit the room
        whole (``scan_plan``'s ``near``): for a scan to drive by, which of the four L's round the
        robot measures is alike, the drive to it is not.
    tracks_per_scan : int
        Passes per scan request without a plan (their sweeps are combined): ``follow`` 1 or 2,
        ``scan`` 1 to 4.
    reader_stand, track_length : float
        Metres, for a request without a plan: by default four passes 2 m long, 1.2 m from the
        robot (0.4 m clear of the arm's reach), which resolves the part's tags from the ghosts of
        the robot's own base (docs/sensing.md §5.2); the ``paper`` profile makes the paper's
        1.2 m passes 2 m away, one beside the robot and one in front or behind (``follow``).
    transit_speed : float
        m/s of the reader robot driving to a scan's first pass and between its passes (simulated
        time, :func:`rfcompass.world.tracks.plan_time`).
    pass_speed : float
        Antenna speed of a pass when the scan request does not say, m/s.
    reader_max_speed : float
        The reader robot's top speed, m/s: a scan asking for faster passes is refused.
    pass_overhead : float
        Seconds each pass costs beyond its travel (the reader robot stops, turns and starts).
    base_speed, turn_speed, hand_speed : float
        m/s, rad/s, m/s: how long motions take in simulated time.
    wheel_rate : float
        Encoder samples per second of motion (rounded to whole motion steps).
    wheel_period : float
        Simulated seconds of motion between two ``rfc.wheel`` messages (each holds the samples since
        the last; a motion's end or stop sends the rest).
    reads_batch : int
        Reads per ``rfc.reads`` message.
    bump_sigma, bump_yaw_sigma : float
        A failed grasp that did not push the part (contact model) moves it by this much (m, rad, 1σ).
    gripper : str
        Gripper of the robot (empty: the catalog's).
    publish_truth : bool
        Publish ``{prefix}/sim/truth/**``.
    guard : dict
        Fields of :class:`rfcompass.guard.GuardSettings` (the safety envelope, the 2 s window).
    cell : str
        Instance name of this robot's cell (a fleet runs one cell of services per robot): the
        dead man counts only that planner's token; empty: any planner's (one robot).
    motion_step : float
        Simulated seconds per step of a motion (at most 0.02): the e-stop stops within one step.
    motion_pace : float
        Wall seconds per simulated second of a motion (0: as fast as the steps compute; 1: real
        time, so that a person or a test can stop it midway).
    arm_period : float
        Wall seconds between two ``rfc.arm`` messages while the arm stands (a robot's joint states
        come at a steady rate, not only after a motion: a service started or restarted later learns
        where the hand is within a period); 0 sends them only after motions.
    """

    reader_placement: str = "follow"
    track_plan: str = "scan"
    pass_order: str = "shortest"
    pass_speed: float = 0.1
    reader_max_speed: float = 0.5
    pass_overhead: float = 1.0
    tracks_per_scan: int = 4
    reader_stand: float = 1.2
    track_length: float = 2.0
    transit_speed: float = 0.3
    base_speed: float = 0.3
    turn_speed: float = 0.6
    hand_speed: float = 0.2
    wheel_rate: float = 20.0
    wheel_period: float = 0.25
    reads_batch: int = 2000
    bump_sigma: float = 0.01
    bump_yaw_sigma: float = math.radians(3.0)
    gripper: str = ""
    publish_truth: bool = True
    guard: dict = field(default_factory=dict)
    cell: str = ""
    motion_step: float = MAX_STEP
    motion_pace: float = 0.0
    arm_period: float = 1.0

    def check(self) -> None:
        self.check_scene()
        if not (isinstance(self.motion_step, int | float) and 0 < self.motion_step <= MAX_STEP):
            raise ConfigError(f"motion_step is in (0, {MAX_STEP}] s, got {self.motion_step!r}")
        if not (isinstance(self.arm_period, int | float) and self.arm_period >= 0):
            raise ConfigError(f"arm_period must be >= 0 s, got {self.arm_period!r}")
        if not (isinstance(self.motion_pace, int | float) and 0 <= self.motion_pace <= 10):
            raise ConfigError(f"motion_pace is 0 to 10 wall seconds per simulated second, got {self.motion_pace!r}")
        try:
            self.guard_settings()
        except TypeError as exc:
            raise ConfigError(f"world guard settings: {exc}") from exc
        if self.reader_placement not in ("follow", "between", "scene"):
            raise ConfigError("reader_placement is 'follow', 'between' or 'scene'")
        self.positive("reader_stand", "track_length", "transit_speed", "base_speed", "turn_speed", "hand_speed",
                      "wheel_rate", "wheel_period", "pass_speed", "reader_max_speed")
        if not (isinstance(self.pass_overhead, int | float) and self.pass_overhead >= 0):
            raise ConfigError(f"pass_overhead must be >= 0 s, got {self.pass_overhead!r}")
        if self.pass_speed > self.reader_max_speed:
            raise ConfigError(f"pass_speed {self.pass_speed} m/s is above the reader robot's top speed "
                              f"{self.reader_max_speed} m/s")
        if self.reads_batch < 1:
            raise ConfigError("reads_batch must be >= 1")
        if self.pass_order not in PASS_ORDERS:
            raise ConfigError(f"pass_order is one of {PASS_ORDERS}, got {self.pass_order!r}")
        if self.track_plan not in TRACK_PLANS:
            raise ConfigError(f"track_plan is one of {TRACK_PLANS}, got {self.track_plan!r}")
        most = MAX_TRACKS[self.track_plan]
        if not (isinstance(self.tracks_per_scan, int) and 1 <= self.tracks_per_scan <= most):
            raise ConfigError(f"tracks_per_scan is 1 to {most} with track_plan {self.track_plan!r}, got "
                              f"{self.tracks_per_scan!r}" + ("; track_plan 'scan' takes up to 4" if most < 4 else ""))
        if self.track_plan == "scan" and self.reader_placement == "scene":
            raise ConfigError("track_plan 'scan' places the passes round the manipulator; reader_placement 'scene' "
                              "uses the scene's fixed tracks: choose 'follow' or 'between'")

    def guard_settings(self) -> GuardSettings:
        g = dict(self.guard)
        if "workspace" in g:
            g["workspace"] = tuple(g["workspace"])
        return GuardSettings(**g)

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
    cen = track.point(0.5 * track.length)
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
    """The simulation and its handlers.

    ``background`` (default) simulates a scan's passes in a worker thread, so that the loop
    keeps answering while it computes; False computes them in the handler (in-process use).
    ``clock``: the world's clock (default a :class:`SimClock` on the wall clock; tests give one on
    a fixed wall, so that only the robots' actions move it).
    """

    def __init__(self, svc: Service, s: Settings, catalog: Catalog, background: bool = True,
                 clock: SimClock | None = None):
        self.svc = svc
        self.background = background
        self.s = s
        p, r, rd = s.prefix, s.robot, s.reader
        scene = scene_for(s)
        if not s.scene and scene.robot != r:
            # a preset layout holds whichever catalog robot the settings name (a fleet: youbot2, ...)
            scene = dataclasses.replace(scene, robot=r)
        if scene.robot != r:
            raise ConfigError(f"the scene's robot is {scene.robot!r} but settings.robot is {r!r}")
        self.scene = scene
        self.world = World(scene, catalog=catalog.to_file_dict())
        self.clock = clock or SimClock()
        self.catalog = catalog
        self.robot_entry = catalog.robot(r)
        self.gripper = catalog.gripper(s.gripper or self.robot_entry.gripper)
        self.rng = np.random.default_rng([scene.seed, 31])
        self.contact_rng = np.random.default_rng([scene.seed, STREAM_CONTACT])
        self.held_in_hand = Rigid2.identity()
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
        self.reader_at: np.ndarray | None = None  # where the reader robot stands (room frame), after its last pass
        self.reader_path = 0.0
        self.base_path = 0.0
        self.scanning: str | None = None  # scan id while a scan is simulated in the background
        self.held: list[tuple[Message, str]] = []  # commands that came during a scan, run after it
        rob = self.world.robot
        self.guard = MotionGuard(s.guard_settings(), tuple(rob.arm_mount), rob.reach)
        self.guard.check_speeds(s.base_speed, s.turn_speed, s.hand_speed)
        self.active: tuple[dict, Motion, object] | None = None  # the command in motion, its motion, what ends it
        self.motion_clock = 0  # where the world's clock should stand after the steps so far, ns
        self.wheel_buffer: list[tuple[int, Rigid2]] = []  # encoder samples not published yet
        self.wheel_pending: tuple[int, Rigid2] | None = None  # steps since the last sample: (start, motion)
        self.planner_tokens: set[str] = set()
        self.executed = 0
        self.last_estop: dict | None = None
        # the robots' clock spent on each activity, s: where a fetch's robot time goes (the rest of
        # it the robots stood while the other stages computed)
        self.busy = dict.fromkeys(BUSY, 0.0)

    # -- time ------------------------------------------------------------------------------
    def now_ns(self) -> int:
        return self.clock.now_ns()

    def advance(self, seconds: float) -> int:
        return self.clock.advance(seconds)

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
        h = self.world.robot.hand_commanded  # what the joint encoders say, not where the hand landed
        self.svc.publish(self.k_arm, "rfc.arm", {
            "robot": self.s.robot, "hand": {"x": h.x, "y": h.y, "yaw": h.yaw}, "moving": False,
            "gripper": "closed" if self.holding else "open", "holding": self.holding,
        }, frame=f"{self.s.robot}/base", stamp_ns=self.now_ns())

    def arm_tick(self) -> None:
        """The arm's state at its steady rate, while no motion is under way (a motion's end sends it)."""
        if self.active is None:
            self.publish_arm()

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

    def cmd_state(self, msg_body: dict, state: str, message: str = "", grasped: bool | None = None,
                  code: str | None = None) -> None:
        h = self.world.robot.hand_commanded
        self.svc.publish(self.k_state, "rfc.cmd.state", {
            "cmd_id": msg_body["cmd_id"], "robot": self.s.robot, "action": msg_body["action"], "state": state,
            "message": message, "hand": {"x": h.x, "y": h.y, "yaw": h.yaw}, "grasped": grasped, "code": code,
        }, frame=f"{self.s.robot}/base", stamp_ns=self.now_ns())

    def start(self) -> None:
        self.publish_wheel(Rigid2.identity(), 0.0)
        self.publish_arm()
        self.publish_truth()

    # -- scan ------------------------------------------------------------------------------
    def plan_scan(self, plan: dict) -> list[Track]:
        """The tracks of a scan from the request's ``plan`` (fields missing: the settings)."""
        n = int(plan.get("passes", self.s.tracks_per_scan))
        stand = float(plan.get("stand", self.s.reader_stand))
        length = float(plan.get("length", self.s.track_length))
        speed = float(plan.get("speed", self.s.pass_speed))
        looks = plan.get("looks")
        if speed > self.s.reader_max_speed:
            raise Refused("geometry", f"a pass at {speed:g} m/s is faster than the reader robot's top speed "
                          f"{self.s.reader_max_speed:g} m/s")
        if self.s.reader_placement == "scene":
            if looks is not None or "stand" in plan or "length" in plan:
                raise Refused("bad_request", "this reader makes the scene's fixed tracks (reader_placement 'scene'): "
                              "a plan may only give the number of passes and their speed")
            tracks = [self.scene.tracks[(self.passes + i) % len(self.scene.tracks)] for i in range(n)]
            return [dataclasses.replace(t, speed=speed) for t in tracks]
        robot = anchor = self.world.robot.base2world
        part = self.world.parts.get(self.s.part)
        if self.s.reader_placement == "between" and part is not None:
            anchor = Rigid2((anchor.x + part.x) / 2, (anchor.y + part.y) / 2, anchor.yaw)
        if self.s.track_plan == "scan":
            try:
                tracks = scan_plan(anchor, self.scene.room.size, n, stand, length, speed=speed, looks=looks,
                                   near=self.reader_at if self.s.pass_order == "shortest" else None)
            except ValueError as exc:
                raise Refused("geometry", f"no scan possible here: {exc}") from exc
        elif looks is not None:
            raise Refused("bad_request", "look directions need track_plan 'scan' (this reader follows the robot)")
        else:
            tracks = follow_tracks(anchor, self.scene.room.size, min(n, MAX_TRACKS["follow"]), stand, length, speed)
        # round another anchor, a pass may have the manipulator beyond it: driven the other way, the
        # manipulator stays on the antenna's left, as every pass round it has it
        return tracks if anchor is robot else keep_left(tracks, (robot.x, robot.y))

    def scan_cost(self, tracks: list[Track]) -> tuple[float, float, list[float]]:
        """(duration s, reader path m, transit before each pass s) of driving ``tracks`` from where
        the reader robot stands."""
        ds = drives(tracks, self.reader_at)
        transits = [d / self.s.transit_speed for d in ds]
        path = sum(d + tr.length for d, tr in zip(ds, tracks, strict=True))
        duration = sum(transits) + sum(tr.length / tr.speed + self.s.pass_overhead for tr in tracks)
        return duration, path, transits

    def pass_geometry(self, tr: Track) -> dict:
        """Look direction (base frame) and stand-off of a track's middle from the manipulator."""
        base = self.world.robot.base2world
        v = tr.point(0.5 * tr.length) - np.array([base.x, base.y])
        return {"look": float(wrap_angle(math.atan2(v[1], v[0]) - base.yaw)), "stand": float(np.hypot(*v)),
                "length": float(tr.length), "speed": float(tr.speed)}

    def on_scan(self, request: Request) -> None:
        body = request.msg.body
        if self.scanning is not None:
            raise Refused("busy", f"scan {self.scanning} is under way; ask again when it is done")
        if self.active is not None:
            raise Refused("busy", f"the robot is moving ({self.active[0]['cmd_id']}); ask again when it stands")
        tracks = self.plan_scan(body.get("plan") or {})
        if self.s.pass_order == "shortest":
            tracks = drive_order(tracks, self.reader_at)
        duration, path, transits = self.scan_cost(tracks)
        self.tracks = tracks
        self.scans += 1
        self.busy["transit"] += sum(transits)
        self.busy["passes"] += duration - sum(transits)
        self.svc.log.info("scan %s: %d pass(es), %.1f s of passes, %.1f s driving to them (%s s)", body["scan_id"],
                          len(tracks), duration - sum(transits), sum(transits), ", ".join(f"{t:.1f}" for t in transits))
        t0 = self.clock.begin(duration)
        group_id = f"{self.s.reader}-{self.scans}-{t0 // 1000}"
        self.scanning = body["scan_id"]
        passes = [{"index": i, **self.pass_geometry(tr)} for i, tr in enumerate(tracks)]
        reply = {"scan_id": body["scan_id"], "pass_id": group_id, "reader": self.s.reader, "reads": 0,
                 "t_start_ns": t0, "t_end_ns": t0 + round(duration * 1e9), "duration_s": duration,
                 "reader_path_m": path}
        request.reply("rfc.scan.reply", {**reply, "state": "accepted", "passes": passes}, frame="reader/odom",
                      stamp_ns=t0)
        request.defer()
        base_xy = self.world.robot.base2world.translation
        scene = self.scene

        post = self.svc.post if self.background else (lambda fn: fn())

        def work() -> None:
            try:
                made = self.simulate(tracks, transits, group_id, t0, base_xy, scene)
            except Exception as exc:  # handed to the loop, which logs it and answers the request
                post(lambda e=exc: self.scan_failed(request, reply, e))
                return
            post(lambda: self.scan_done(request, reply, passes, made, path))

        if self.background:
            # the RF simulation of the passes runs beside the loop, which keeps answering (status, say)
            threading.Thread(target=work, name=f"scan {group_id}", daemon=True).start()
        else:
            work()

    def simulate(self, tracks: list[Track], transits: list[float], group_id: str, t0_ns: int, base_xy,
                 scene: Scene) -> list:
        """The passes of one scan (runs in a worker thread; the world is not touched meanwhile)."""
        made = []
        t_us = t0_ns // 1000
        for i, (track, transit) in enumerate(zip(tracks, transits, strict=True)):
            t_us += round(transit * 1e6)
            if self.s.nlos:
                # §6.1: the board stands between this pass's track and the robot
                board, posts = board_for(track, base_xy, self.board_rng)
                self.world.scene = dataclasses.replace(scene, panels=(*scene.panels, board),
                                                       scatterers=(*scene.scatterers, *posts))
            self.world.clock_us = t_us
            p, _truth = self.world.sar_pass(track, pass_id=f"{group_id}.{i}")
            t_us = int(p.odometry.timestamp_us[-1]) + round(self.s.pass_overhead * 1e6)
            made.append(p)
        return made

    def scan_done(self, request: Request, reply: dict, passes: list[dict], made: list, path: float) -> None:
        group_id = reply["pass_id"]
        n = 0
        for i, p in enumerate(made):
            group = Group(group_id, len(made), i)
            reads = 0
            for b in pass_batches(p, self.s.reader, self.s.reads_batch, group):
                reads += len(b["tag_index"])
                self.svc.publish(self.k_reads, "rfc.reads", b, frame="reader/odom",
                                 stamp_ns=int(b["timestamp_us"][-1]) * 1000 if len(b["timestamp_us"])
                                 else int(p.odometry.timestamp_us[-1]) * 1000)
            passes[i] = {**passes[i], "reads": reads, "t_start_ns": int(p.odometry.timestamp_us[0]) * 1000,
                         "t_end_ns": int(p.odometry.timestamp_us[-1]) * 1000}
            n += reads
        self.passes += len(made)
        self.reader_at = self.tracks[-1].end
        self.reader_path += path
        t_end = self.clock.end()
        self.scanning = None
        self.publish_truth()
        request.reply("rfc.scan.reply", {**reply, "state": "done", "reads": n, "passes": passes, "t_end_ns": t_end},
                      frame="reader/odom", stamp_ns=t_end)
        request.finish()
        self.run_held()

    def scan_failed(self, request: Request, reply: dict, exc: Exception) -> None:
        self.clock.end()
        self.scanning = None
        self.svc.log.error("scan %s failed: %s", reply["pass_id"], exc)
        with contextlib.suppress(Exception):
            request.reply("rfc.scan.reply", {**reply, "state": "failed", "message": f"{type(exc).__name__}: {exc}"},
                          frame="reader/odom", stamp_ns=self.now_ns())
        request.finish()
        self.run_held()

    def run_held(self) -> None:
        held, self.held = self.held, []
        for msg, _key in held:
            self.svc._guard(f"command {msg['cmd_id']}", self.execute, msg.body)

    # -- commands --------------------------------------------------------------------------
    def on_cmd(self, msg: Message, key: str) -> None:
        b = msg.body
        if b["robot"] != self.s.robot:
            raise Refused("unknown_robot", f"command for robot {b['robot']!r}; this world drives {self.s.robot!r}")
        action = b["action"]
        if action in ("move_base", "move_hand", "grasp") and "target" not in b:
            self.cmd_state(b, "rejected", f"{action} needs a target", code="bad_request")
            raise Refused("bad_request", f"{action} needs a target")
        self.check_cmd(msg)
        if action == "stop" and self.active is not None:
            self.end_motion("stopped", f"stopped by command {b['cmd_id']}")
        if self.scanning is not None or self.active is not None:
            self.held.append((msg, key))  # the robot stands still while the reader robot scans it
            return
        self.execute(b)

    def check_cmd(self, msg: Message) -> None:
        """The motion guard, on arrival: a refusal is a ``rejected`` state and an ``rfc.error``-coded refusal."""
        v = self.guard.check(msg.body, msg.stamp_ns, time.time_ns(), self.world.robot.base2odom)
        if not v.ok:
            self.cmd_state(msg.body, "rejected", v.reason, code=v.code)
            raise Refused(v.code, f"command {msg['cmd_id']}: {v.reason}")

    def execute(self, b: dict) -> None:
        """Carry out a command the guard let through (now, or after the scan or motion it waited for)."""
        action = b["action"]
        stop = self.guard.stop_code()
        if action != "stop" and not stop.ok:  # the e-stop or the dead man came while it waited
            self.cmd_state(b, "rejected", stop.reason, code=stop.code)
            raise Refused(stop.code, f"command {b['cmd_id']}: {stop.reason}")
        try:
            if action == "move_base":
                self.move_base(b)
            elif action == "move_hand":
                self.move_hand(b)
            elif action == "grasp":
                self.grasp(b)
            elif action == "release":
                self.holding = None
                self.executed += 1
                self.publish_arm()
                self.cmd_state(b, "done")
            else:
                self.cmd_state(b, "done", "nothing to stop")
        except InputError as exc:
            self.cmd_state(b, "failed", str(exc), code=getattr(exc, "code", None) or "geometry")
            raise
        self.publish_truth()

    # -- motions in steps ------------------------------------------------------------------
    def begin_motion(self, b: dict, motion: Motion, on_done=None) -> None:
        """Start a command's motion; :meth:`step` carries it out through the loop."""
        self.active = (b, motion, on_done)
        self.motion_clock = self.now_ns()
        self.cmd_state(b, "accepted", f"{motion.total:.2f} s of motion")
        self.step()

    def step(self) -> None:
        """One step of the motion in progress (the loop handles any e-stop between two steps)."""
        if self.active is None:
            return
        stop = self.guard.stop_code()
        if not stop.ok:
            self.end_motion("stopped", stop.reason, code=stop.code)
            return
        m = self.active[1]
        increment, dt = m.step(self.s.motion_step)
        self.busy[MOTION_BUSY.get(self.active[0]["action"], "base")] += dt
        # the clock stands at least where the steps put it (and runs with the wall clock when paced)
        self.motion_clock += round(dt * 1e9)
        now = self.now_ns()
        if now < self.motion_clock:
            self.advance((self.motion_clock - now) / 1e9)
        if m.base is not None:
            self.sample_wheel(increment, dt, m.done, self.motion_clock)
        self._carry()
        if m.done:
            self.end_motion("done")
        else:
            self.svc.call_later(self.s.motion_pace * dt, self.step)

    def sample_wheel(self, increment: Rigid2, dt: float, last: bool, now: int) -> None:
        """The encoders: one sample every ``1 / wheel_rate`` s of motion (the steps' increments
        composed), one ``rfc.wheel`` message every ``wheel_period`` s and at the motion's end.

        ``now`` is the motion's own time (its start plus its steps), not the clock's reading: the
        clock runs on with the wall while a loaded machine is late with a step, and samples grouped
        by it would differ from run to run — the odometry's covariance grows with the square of each
        sample's length, so one fetch took another turn on a busy machine."""
        start, moved = self.wheel_pending or (now - round(dt * 1e9), Rigid2.identity())
        self.wheel_pending = (start, concat(increment, moved))
        if last or now - start >= 1e9 / self.s.wheel_rate:
            self.wheel_buffer.append((now, self.wheel_pending[1]))
            self.wheel_pending = None
        if self.wheel_buffer and (last or now - self.wheel_buffer[0][0] >= self.s.wheel_period * 1e9):
            self.flush_wheel(now)

    def flush_wheel(self, now: int | None = None) -> None:
        """Send the samples so far, the partial one too, stamped ``now`` (default: the clock's reading)."""
        if self.wheel_pending is not None:  # a motion cut short: the last partial sample
            self.wheel_buffer.append((self.now_ns() if now is None else now, self.wheel_pending[1]))
            self.wheel_pending = None
        if not self.wheel_buffer:
            return
        t = np.array([s for s, _ in self.wheel_buffer], dtype="<i8")
        delta = np.array([inc.as_list() for _, inc in self.wheel_buffer], dtype="<f8")
        self.wheel_buffer = []
        self.svc.publish(self.k_wheel, "rfc.wheel", {"robot": self.s.robot, "seq": self.wheel_seq, "t_ns": t,
                                                     "delta": delta}, frame=f"{self.s.robot}/base",
                         stamp_ns=int(t[-1]))
        self.wheel_seq += 1

    def end_motion(self, state: str, message: str = "", code: str | None = None) -> None:
        """The motion is over (``done``) or cut short (``stopped``: the base and hand stay where they got to)."""
        b, m, on_done = self.active
        self.active = None
        self.flush_wheel()
        if m.executed is not None:
            self.base_path += m.fraction * math.hypot(m.executed.x, m.executed.y)
        if state == "done" and on_done is not None:
            on_done()
        else:
            if m.hand is not None:
                self.publish_arm()
            grasped = False if b["action"] == "grasp" else None
            self.cmd_state(b, state, message or ("" if state == "done" else "stopped"), grasped=grasped, code=code)
        if state == "done":
            self.executed += 1
        self.publish_truth()
        self.run_held()

    # -- e-stop and dead man ---------------------------------------------------------------
    def on_estop(self, msg: Message, key: str) -> None:
        b = msg.body
        if b["robot"] != self.s.robot:
            raise Refused("unknown_robot", f"e-stop for robot {b['robot']!r}; this world drives {self.s.robot!r}")
        if b["action"] == "release":
            if self.guard.release():
                self.svc.log.warning("e-stop %s released: %s", b["estop_id"], b["reason"] or "no reason given")
                self.svc.set_state("ok")
            return
        received = self.now_ns()
        if not self.guard.estop(b["reason"]):
            # already engaged: the same stop sent again until the sender saw it confirmed, or another
            # one; nothing changes (the first one's record stays)
            return
        cut = self.active is not None
        # from here no step runs: the base and the hand stay where the last step (≤ 20 ms of motion)
        # left them. How long that took from the e-stop's stamp (the sender's wall clock; one way),
        # and from its receipt in the world's clock, before the states are published
        stopped, wall = self.now_ns(), time.time_ns()
        self.last_estop = {"estop_id": b["estop_id"], "cut_motion": cut, "received_ns": received,
                           "stopped_ns": stopped, "sim_latency_s": (stopped - received) / 1e9,
                           "wall_latency_s": (wall - msg.stamp_ns) / 1e9}
        if cut:
            self.end_motion("stopped", f"e-stop {b['estop_id']}: {b['reason'] or 'no reason given'}", code="estop")
        self.svc.log.warning("e-stop %s: %s%s", b["estop_id"], b["reason"] or "no reason given",
                             " (motion cut short)" if cut else "")
        self.svc.set_state(f"e-stop engaged ({b['estop_id']})")

    def on_planner_token(self, key: str, alive: bool) -> None:
        (self.planner_tokens.add if alive else self.planner_tokens.discard)(key)
        self.guard.planner(len(self.planner_tokens))
        if self.active is not None and not self.guard.may_move:
            stop = self.guard.stop_code()
            self.end_motion("stopped", stop.reason, code=stop.code)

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
        speed, turn_speed = b.get("speed", self.s.base_speed), b.get("turn_speed", self.s.turn_speed)
        duration = max(d / speed, abs(cmd.yaw) / turn_speed)
        cmd = Rigid2(cmd.x, cmd.y, float(wrap_angle(cmd.yaw)))
        self.begin_motion(b, Motion(self.world.robot, duration, base=cmd))

    def _hand_goal(self, t: dict, speed: float) -> tuple[Rigid2, float]:
        """The hand's goal (checked within reach) and how long the hand takes to get there."""
        rob = self.world.robot
        check_reach(rob, t["x"], t["y"])
        goal, old = Rigid2(t["x"], t["y"], t["yaw"]), rob.hand2base
        return goal, math.hypot(goal.x - old.x, goal.y - old.y) / speed

    def move_hand(self, b: dict) -> None:
        goal, duration = self._hand_goal(b["target"], b.get("speed", self.s.hand_speed))
        self.begin_motion(b, Motion(self.world.robot, duration, hand=goal))

    def _carry(self) -> None:
        """A held part moves with the hand (truth)."""
        if self.holding:
            self.world.parts[self.holding] = concat(self.held_in_hand, self.world.body_pose("hand"))

    def grasp(self, b: dict) -> None:
        part_name = b.get("part") or next(iter(self.world.parts), None)
        if part_name not in self.world.parts:
            raise Refused("unknown_part", f"there is no part {part_name!r} in the room")
        goal, duration = self._hand_goal(b["target"], b.get("speed", self.s.hand_speed))
        # lower, close, lift: 2 s after the hand arrives; the outcome at the end
        self.begin_motion(b, Motion(self.world.robot, duration, hand=goal, extra=2.0),
                          on_done=lambda: self.grasp_outcome(b, part_name))

    def grasp_outcome(self, b: dict, part_name: str) -> None:
        rob = self.world.robot
        part = self.catalog.part(part_name)
        part2world = self.world.parts[part_name]
        if self.world.realism.contact_grasp:
            # the fingers against the part's true footprint, at the hand's true pose
            c = contact.grasp(self.world.body_pose("hand"), part2world, (part.length, part.width),
                              contact.Gripper(self.gripper.aperture), self.contact_rng)
            ok, why, moved = c.held, c.reason, c.outcome in ("pad_on_part", "slipped")
            outcome = None if ok else contact.SENSED[c.outcome]  # what the robot senses of it
            if ok:
                self.held_in_hand = c.part2hand
            elif moved:
                self.world.parts[part_name] = c.part2world
        else:
            model = GraspModel(part.width, part.length, self.gripper.aperture)
            ok = model.succeeds(rob.hand2base, concat(part2world, rob.base2world.inverse()))
            why, moved = ("grasped" if ok else "the fingers missed the part"), False
            outcome = None  # the ideal world's model tells no more than held or not
            self.held_in_hand = Rigid2.identity()
        if ok:
            self.holding = part_name
            self._carry()
            self.grasps["ok"] += 1
        else:
            if not moved:
                # §6.3: a failed grasp may bump the part
                e = self.rng.normal(0.0, 1.0, 3) * [self.s.bump_sigma, self.s.bump_sigma, self.s.bump_yaw_sigma]
                self.world.parts[part_name] = Rigid2(part2world.x + e[0], part2world.y + e[1],
                                                     float(wrap_angle(part2world.yaw + e[2])))
            self.grasps["failed"] += 1
        self.publish_arm()
        self.cmd_state(b, "done", "grasped" if ok else why, grasped=ok, code=outcome)


def main(settings: Settings, zconf) -> int:
    from ..catalog.client import CatalogCache

    with Service("world", settings, zconf) as svc:
        node: dict = {}

        def start(catalog: Catalog) -> None:
            n = node["w"] = WorldNode(svc, settings, catalog)
            p = settings.prefix
            svc.serve(keys.SCAN.key(p, reader=settings.reader), n.on_scan, expect="rfc.scan.request")
            svc.subscribe(keys.CMD.key(p, robot=settings.robot), n.on_cmd, expect="rfc.cmd")
            svc.subscribe(keys.ESTOP.key(p, robot=settings.robot), n.on_estop, expect="rfc.estop")
            # the dead man: with `cell`, only the planner of this robot's cell (another robot's does not count)
            svc.watch(keys.SVC_TOKEN.pattern(p, service="planner", instance=settings.cell or "*"), n.on_planner_token)
            svc.extra = lambda: {"scene": n.scene.name, "room_size": list(n.scene.room.size[:2]),
                                 "layout": settings.layout, "nlos": settings.nlos,
                                 "scans": n.scans, "passes": n.passes, "grasps": dict(n.grasps),
                                 "holding": n.holding, "clock_ns": n.now_ns(), "scanning": n.scanning,
                                 "reader_path_m": round(n.reader_path, 4), "base_path_m": round(n.base_path, 4),
                                 "busy_s": {k: round(v, 3) for k, v in n.busy.items()},
                                 "executed": n.executed, "moving": n.active is not None,
                                 "guard": n.guard.status(), "last_estop": n.last_estop}
            n.start()
            if settings.arm_period > 0:
                svc.call_every(settings.arm_period, n.arm_tick)
            svc.ready()

        CatalogCache(svc, start)
        svc.set_state("waiting for the catalog")
        svc.run()
    return 0
