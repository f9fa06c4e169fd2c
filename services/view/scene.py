"""The scene of a running deployment as Foxglove messages: frames, room, robot, passes, estimates, truth, task.

Pure: :class:`Scene` takes decoded wire messages (:meth:`Scene.update`) and returns what to show
as ``(topic, message)`` pairs of the Foxglove SDK's well-known types (protobuf-encoded by the
SDK), the same for the live view (``rfcompass view``) and for MCAP recordings (:class:`McapScene`),
so that a recording plays as a movie.

Topics: ``/rfcompass/tf`` (``foxglove.FrameTransforms``), ``/rfcompass/scene``
(``foxglove.SceneUpdate``), ``/rfcompass/log`` (``foxglove.Log``, the task's events).

Frames: ``<robot>/odom`` → ``<robot>/base`` (odometry) → ``<robot>/hand`` (arm); where the
simulated world publishes its truth, ``world`` → ``truth/<body>`` for every body and ``world`` →
``<robot>/odom`` placed so that the odometry's base sits on the true base (so the estimates,
drawn in the robot's frames, land in the room). An estimate is drawn where the base was at its
time stamp (not frame-locked): the part's footprint at the estimated pose, its tags there, and
its 2-σ ellipse of position. A sweep's antenna track is drawn in its pass's frame: on the true
track (``truth/<reader>``) in simulation, else in the sweep's own frame.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..mesh import codec, keys

TF, SCENE, LOG = "/rfcompass/tf", "/rfcompass/scene", "/rfcompass/log"
WORLD = "world"
ELLIPSE_SIGMA = 2.0
_DEFAULT_FOOTPRINT = (0.58, 0.38)
_DEFAULT_PART = (0.05, 0.05)


def _fg():
    import foxglove.messages as fm

    return fm


def _rgba(r, g, b, a=1.0):
    return _fg().Color(r=r, g=g, b=b, a=a)


COLORS = {"robot": (0.2, 0.45, 0.85, 0.6), "hand": (0.1, 0.75, 0.85, 0.8), "tag": (0.95, 0.8, 0.1, 1.0),
          "estimate": (1.0, 0.5, 0.0, 0.7), "ellipse": (1.0, 0.3, 0.0, 1.0), "truth": (0.1, 0.8, 0.2, 0.35),
          "room": (0.8, 0.8, 0.8, 1.0), "track": (0.6, 0.6, 0.6, 1.0), "text": (1.0, 1.0, 1.0, 1.0)}


def ellipse_points(cov2: np.ndarray, sigma: float = ELLIPSE_SIGMA, n: int = 48) -> np.ndarray:
    """Points of the ``sigma``-σ ellipse of a 2 × 2 covariance around the origin, shape (n, 2), metres."""
    cov2 = np.asarray(cov2, float)
    vals, vecs = np.linalg.eigh(0.5 * (cov2 + cov2.T))
    radii = sigma * np.sqrt(np.clip(vals, 0.0, None))
    a = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    return (vecs @ (radii[:, None] * np.vstack([np.cos(a), np.sin(a)]))).T


@dataclass
class Scene:
    """What is known of the deployment so far, and its Foxglove messages.

    Parameters
    ----------
    prefix : str
        Key prefix of the deployment.
    """

    prefix: str = keys.DEFAULT_PREFIX
    robots: dict[str, dict] = field(default_factory=dict)   # catalog bodies by name
    parts: dict[str, dict] = field(default_factory=dict)
    room: tuple[float, float] | None = None
    truth: dict[str, tuple[str, dict, int]] = field(default_factory=dict)  # body -> (kind, pose, stamp)
    odom: dict[str, tuple[dict, int]] = field(default_factory=dict)          # robot -> (pose, stamp)
    entities: dict[str, Any] = field(default_factory=dict)                   # id -> SceneEntity (last drawn)

    # -- context -------------------------------------------------------------------------------
    def set_catalog(self, robots: Iterable[dict], parts: Iterable[dict]) -> list[tuple[str, Any]]:
        """Robot and part bodies (``rfc.catalog.robot`` / ``rfc.catalog.part``): footprints, sizes, tags."""
        self.robots.update({b["name"]: b for b in robots})
        self.parts.update({b["name"]: b for b in parts})
        if not self.robots:
            return []
        return [(SCENE, self._update([e for r in self.robots for e in (self._robot_entity(r), self._hand_entity(r))]))]

    def set_room(self, size: tuple[float, float] | None) -> list[tuple[str, Any]]:
        """The room's extent (x, y), metres, corner at the world's origin (the simulated world's status)."""
        if not size:
            return []
        self.room = (float(size[0]), float(size[1]))
        fm = _fg()
        lx, ly = self.room
        pts = [fm.Point3(x=x, y=y, z=0.0) for x, y in ((0, 0), (lx, 0), (lx, ly), (0, ly))]
        line = fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineLoop, thickness=0.03, points=pts,
                                color=_rgba(*COLORS["room"]), pose=self._pose(0, 0, 0))
        return [(SCENE, self._update([self._entity("room", WORLD, lines=[line])]))]

    # -- messages ------------------------------------------------------------------------------
    def update(self, key: str, msg: codec.Message) -> list[tuple[str, Any]]:
        """What ``msg`` (arrived on ``key``) changes in the scene."""
        handler = getattr(self, "_on_" + msg.schema.replace("rfc.", "").replace(".", "_"), None)
        return handler(msg) if handler is not None else []

    def snapshot(self) -> list[tuple[str, Any]]:
        """Every entity as last drawn (for a viewer that just connected)."""
        return [(SCENE, _fg().SceneUpdate(entities=list(self.entities.values())))] if self.entities else []

    def _on_odom(self, msg):
        robot, p = msg["robot"], msg["pose"]
        self.odom[robot] = (p, msg.stamp_ns)
        tfs = [self._tf(msg.frame, f"{robot}/base", p["x"], p["y"], p["yaw"], msg.stamp_ns)]
        tfs += self._anchor(robot)
        out = [(TF, _fg().FrameTransforms(transforms=tfs))]
        if f"robot/{robot}" not in self.entities:
            out.append((SCENE, self._update([self._robot_entity(robot), self._hand_entity(robot)])))
        return out

    def _on_arm(self, msg):
        h = msg["hand"]
        return [(TF, _fg().FrameTransforms(transforms=[
            self._tf(msg.frame, f"{msg['robot']}/hand", h["x"], h["y"], h["yaw"], msg.stamp_ns)]))]

    def _on_truth(self, msg):
        body, kind, p = msg["body"], msg["kind"], msg["pose"]
        self.truth[body] = (kind, p, msg.stamp_ns)
        tfs = [self._tf(WORLD, f"truth/{body}", p["x"], p["y"], p["yaw"], msg.stamp_ns)]
        out = []
        if kind == "robot":
            tfs += self._anchor(body)
        if kind == "part":
            w, d = self._part_size(body)
            fm = _fg()
            cube = fm.CubePrimitive(pose=self._pose(0, 0, 0, z=0.02), size=fm.Vector3(x=w, y=d, z=0.04),
                                    color=_rgba(*COLORS["truth"]))
            text = fm.TextPrimitive(pose=self._pose(0, 0, 0, z=0.15), billboard=True, font_size=12.0,
                                    scale_invariant=True, color=_rgba(*COLORS["truth"][:3]), text=f"{body} (truth)")
            out.append((SCENE, self._update([self._entity(f"truth/{body}", f"truth/{body}", cubes=[cube],
                                                          texts=[text])])))
        return [(TF, _fg().FrameTransforms(transforms=tfs)), *out]

    def _on_sweep(self, msg):
        fm = _fg()
        ant = np.asarray(msg["antenna"], float)
        if ant.ndim != 2 or len(ant) == 0:
            return []
        i = msg.get("group_index", 0)
        reader = msg["reader"] if i == 0 else f"{msg['reader']}.{i}"
        frame = f"truth/{reader}" if reader in self.truth else msg.frame
        line = fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip, thickness=0.02, pose=self._pose(0, 0, 0),
                                points=[fm.Point3(x=a[0], y=a[1], z=a[2]) for a in ant[:: max(1, len(ant) // 50)]],
                                color=_rgba(*COLORS["track"]))
        text = fm.TextPrimitive(pose=self._pose(*ant[0, :2], 0.0, z=0.5), billboard=True, font_size=11.0,
                                scale_invariant=True, color=_rgba(*COLORS["track"]),
                                text=f"pass {msg['sweep_id']}: {len(msg['epcs'])} tags")
        return [(SCENE, self._update([self._entity(f"pass/{i}", frame, msg.stamp_ns, lines=[line], texts=[text])]))]

    def _on_estimate(self, msg):
        b = msg.body
        part = b["part"]
        if b["status"] != "ok":
            return [(LOG, self._log(msg.stamp_ns, "Warning", f"estimate of {part}: {b['status']} ({b['message']})"))]
        fm = _fg()
        yaw = b["yaw"] if b["yaw"] is not None else 0.0
        w, d = self._part_size(part)
        pose = self._pose(b["x"], b["y"], yaw, z=0.02)
        cube = fm.CubePrimitive(pose=pose, size=fm.Vector3(x=w, y=d, z=0.04), color=_rgba(*COLORS["estimate"]))
        cov = np.asarray(b["uncertainty"]["covariance"], float)
        ring = ellipse_points(cov[:2, :2]) + np.array([b["x"], b["y"]])
        ellipse = fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineLoop, thickness=0.01, pose=self._pose(0, 0, 0),
                                   points=[fm.Point3(x=p[0], y=p[1], z=0.01) for p in ring],
                                   color=_rgba(*COLORS["ellipse"]))
        c, s = math.cos(yaw), math.sin(yaw)
        tags = self._tags([(b["x"] + c * t["x"] - s * t["y"], b["y"] + s * t["x"] + c * t["y"])
                           for t in self.parts.get(part, {}).get("tags", ())], 0.05, 0.02)
        u = b["uncertainty"]
        yaw_text = ("yaw unknown" if b["yaw"] is None
                    else f"{math.degrees(yaw):.0f}° ±{math.degrees(u['sigma_yaw']):.0f}°")
        text = fm.TextPrimitive(pose=self._pose(b["x"], b["y"], 0.0, z=0.25), billboard=True, font_size=12.0,
                                scale_invariant=True, color=_rgba(*COLORS["ellipse"]),
                                text=f"{part}: ±{100 * u['sigma_x']:.1f}/{100 * u['sigma_y']:.1f} cm, {yaw_text}")
        ent = self._entity(f"estimate/{part}", msg.frame, msg.stamp_ns, cubes=[cube], lines=[ellipse], spheres=tags,
                           texts=[text])
        return [(SCENE, self._update([ent]))]

    def _on_task_state(self, msg):
        b = msg.body
        fm = _fg()
        text = f"{b['state']} (step {b['step']}, {b['attempts']} attempts, {b['scans']} scans): {b['message']}"
        out = [(LOG, self._log(msg.stamp_ns, "Info", f"task {b['task_id']}: {b['event']}: {text}"))]
        for r in self.robots or self.odom:
            label = fm.TextPrimitive(pose=self._pose(0, 0, 0, z=0.6), billboard=True, font_size=13.0,
                                     scale_invariant=True, color=_rgba(*COLORS["text"]), text=text)
            out.append((SCENE, self._update([self._entity(f"task/{r}", f"{r}/base", texts=[label])])))
        return out

    # -- pieces --------------------------------------------------------------------------------
    def _robot_entity(self, name: str):
        fm = _fg()
        body = self.robots.get(name, {})
        fp = body.get("footprint")
        lx, ly = (fp["length"], fp["width"]) if fp else _DEFAULT_FOOTPRINT
        base = fm.CubePrimitive(pose=self._pose(0, 0, 0, z=0.05), size=fm.Vector3(x=lx, y=ly, z=0.1),
                                color=_rgba(*COLORS["robot"]))
        tags = self._tags([(t["x"], t["y"]) for t in body.get("tags", ()) if t["body"] == "base"], 0.12)
        return self._entity(f"robot/{name}", f"{name}/base", cubes=[base], spheres=tags)

    def _hand_entity(self, name: str):
        fm = _fg()
        body = self.robots.get(name, {})
        hand = fm.CubePrimitive(pose=self._pose(0, 0, 0, z=0.15), size=fm.Vector3(x=0.06, y=0.08, z=0.04),
                                color=_rgba(*COLORS["hand"]))
        tags = self._tags([(t["x"], t["y"]) for t in body.get("tags", ()) if t["body"] == "hand"], 0.18)
        return self._entity(f"hand/{name}", f"{name}/hand", cubes=[hand], spheres=tags)

    def _tags(self, xy: list[tuple[float, float]], z: float, size: float = 0.03) -> list:
        fm = _fg()
        return [fm.SpherePrimitive(pose=self._pose(x, y, 0.0, z=z), size=fm.Vector3(x=size, y=size, z=size),
                                   color=_rgba(*COLORS["tag"])) for x, y in xy]

    def _anchor(self, robot: str) -> list:
        """``world`` → ``<robot>/odom`` so that the odometry's base lies on the true base (simulation only)."""
        if robot not in self.truth or robot not in self.odom:
            return []
        _, t, t_stamp = self.truth[robot]
        o, o_stamp = self.odom[robot]
        # world2odom = base2world ∘ (base2odom)⁻¹
        dyaw = t["yaw"] - o["yaw"]
        c, s = math.cos(dyaw), math.sin(dyaw)
        x = t["x"] - (c * o["x"] - s * o["y"])
        y = t["y"] - (s * o["x"] + c * o["y"])
        return [self._tf(WORLD, f"{robot}/odom", x, y, dyaw, max(t_stamp, o_stamp))]

    def _part_size(self, part: str) -> tuple[float, float]:
        size = self.parts.get(part, {}).get("size")
        return (size["length"], size["width"]) if size else _DEFAULT_PART

    def _update(self, entities: list[tuple[str, Any]]):
        """Remember the entities by id (for :meth:`snapshot`) and wrap them in a ``SceneUpdate``."""
        self.entities.update(entities)
        return _fg().SceneUpdate(entities=[e for _, e in entities])

    def _entity(self, id: str, frame: str, stamp_ns: int | None = None, **primitives) -> tuple[str, Any]:
        """An ``(id, SceneEntity)``: frame-locked without a time stamp, else placed where ``frame`` was then."""
        kw = {"timestamp": self._stamp(stamp_ns)} if stamp_ns is not None else {}
        return id, _fg().SceneEntity(frame_id=frame, id=id, frame_locked=stamp_ns is None, **kw, **primitives)

    @staticmethod
    def _stamp(ns: int):
        return _fg().Timestamp(int(ns) // 1_000_000_000, int(ns) % 1_000_000_000)

    def _pose(self, x, y, yaw, z=0.0):
        fm = _fg()
        return fm.Pose(position=fm.Vector3(x=float(x), y=float(y), z=float(z)),
                       orientation=fm.Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)))

    def _tf(self, parent, child, x, y, yaw, stamp_ns):
        fm = _fg()
        return fm.FrameTransform(timestamp=self._stamp(stamp_ns), parent_frame_id=parent, child_frame_id=child,
                                 translation=fm.Vector3(x=float(x), y=float(y), z=0.0),
                                 rotation=fm.Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)))

    def _log(self, stamp_ns, level: str, text: str):
        fm = _fg()
        return fm.Log(timestamp=self._stamp(stamp_ns), level=getattr(fm.LogLevel, level), message=text,
                      name="rfcompass")


class McapScene:
    """The scene, written beside the wire channels of an MCAP recording (protobuf, Foxglove's schemas).

    Parameters
    ----------
    recording : rfcompass.mesh.mcapfile.McapRecording
        Where to write.
    prefix : str
        Key prefix of the deployment.
    """

    def __init__(self, recording, prefix: str = keys.DEFAULT_PREFIX):
        import foxglove  # noqa: F401 - the scene needs the SDK's message types (extra 'view')

        self.recording = recording
        self.scene = Scene(prefix)
        self.errors = 0

    def write(self, items: list[tuple[str, Any]], log_ns: int) -> None:
        for topic, m in items:
            schema = type(m).get_schema()
            self.recording.add_other(topic, (schema.name, schema.encoding, schema.data), "protobuf", m.encode(),
                                     log_ns)

    def add(self, rec) -> None:
        """Draw one recorded sample (a :class:`rfcompass.mesh.mcapfile.Record`); invalid payloads draw nothing."""
        if rec.kind != "put":
            return
        try:
            msg = codec.decode(rec.payload)
        except codec.WireError:
            return
        try:
            items = self.scene.update(rec.key, msg)
        except Exception:  # what the scene cannot draw is still recorded on its wire channel
            self.errors += 1
            return
        self.write(items, rec.t_ns)
