"""``rfcompass run mocap``: a simulated motion-capture system in place of ``localization``.

The paper's baseline (§5, §6.1) is a VICON system: cameras that locate reflective markers to a
millimetre when they see them, and nothing when the part is occluded. This service keeps the
keys and schemas of ``localization`` so the planner drives with it unchanged:

- subscribes ``{prefix}/{robot}/proximity/*`` only as the clock of the scans: after every
  proximity message (also one of ``status: unplaced``, a scan the RF stage could not place the
  part from: the cameras do not need it) it publishes an ``rfc.estimate`` for that part and sweep on
  ``{prefix}/{robot}/estimate/{part}`` (the same key, frame ``{robot}/base``), and answers
  queries there with the latest one;
- the pose comes from the simulated truth (``{prefix}/sim/truth/**``: the robot base and the
  part, as the cameras would measure them), with ``noise_xy`` / ``noise_yaw`` of error, when
  :class:`~rfcompass.mocap.model.MocapModel` says the part is in sight; otherwise the estimate
  has ``status: invalid`` and says the part is occluded (a VICON reports an occluded body as
  such), which the planner counts as a scan without an estimate.

It is part of the simulation: it must be given the same scene settings as ``world`` (room,
layout, seed, part, distance, nlos, or the scene file) to know where the occluders stand.
The board the world puts in front of each pass (:func:`rfcompass.world.service.board_for`) is
not among them; the chair-like obstacle over the part is.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..catalog.model import Catalog, CatalogError
from ..core.errors import ConfigError
from ..core.frames import Rigid2
from ..mesh import keys
from ..mesh.codec import Message
from ..mesh.runtime import Refused, Request, Service
from ..mesh.settings import ServiceSettings
from ..world.service import SceneSettings, scene_for
from .model import MocapModel, describe_occlusion, ring_cameras


@dataclass
class Settings(SceneSettings, ServiceSettings):
    """Motion-capture settings: the world's scene fields (:class:`SceneSettings`) and the cameras.

    Attributes
    ----------
    cameras : list of [x, y, z]
        Camera positions in the room, metres; empty: eight around the room (corners and wall
        middles) at ``camera_height``.
    camera_height : float
        Metres.
    markers : int
        Markers on the part, evenly along its length.
    marker_height : float
        Metres above the floor.
    min_markers, min_cameras : int
        The part is tracked when ``min_markers`` markers are each seen by ``min_cameras`` cameras.
    noise_xy, noise_yaw : float
        1σ error of the reported centre (m) and orientation (rad).
    """

    cameras: list = field(default_factory=list)
    camera_height: float = 2.8
    markers: int = 4
    marker_height: float = 0.06
    min_markers: int = 3
    min_cameras: int = 2
    noise_xy: float = 0.001
    noise_yaw: float = 0.005

    def check(self) -> None:
        self.check_scene()
        self.positive("camera_height", "marker_height", "markers", "min_markers", "min_cameras")
        if self.noise_xy < 0 or self.noise_yaw < 0:
            raise ConfigError("noise_xy and noise_yaw must be >= 0")
        if self.min_markers > self.markers:
            raise ConfigError(f"min_markers ({self.min_markers}) cannot exceed markers ({self.markers})")
        cams = np.asarray(self.cameras, dtype=float) if self.cameras else np.zeros((0, 3))
        if self.cameras and (cams.ndim != 2 or cams.shape[1] != 3 or not np.isfinite(cams).all()):
            raise ConfigError("cameras is a list of [x, y, z] positions in metres")


class MocapNode:
    def __init__(self, svc: Service, s: Settings, catalog: Catalog):
        self.svc = svc
        self.s = s
        self.catalog = catalog
        scene = scene_for(s)
        cams = np.asarray(s.cameras, float) if s.cameras else ring_cameras(scene.room.size, s.camera_height)
        self.model = MocapModel(cams, tuple(scene.panels), s.markers, s.marker_height, s.min_markers,
                                s.min_cameras, s.noise_xy, s.noise_yaw)
        self.scene_name = scene.name
        self.rng = np.random.default_rng([scene.seed, 53])
        self.truth: dict[str, Rigid2] = {}
        self.latest: dict[str, tuple[dict, int]] = {}
        self.tracked = 0
        self.occluded = 0

    def on_truth(self, msg: Message, key: str) -> None:
        p = msg["pose"]
        self.truth[msg["body"]] = Rigid2(p["x"], p["y"], p["yaw"])

    def on_proximity(self, msg: Message, key: str) -> None:
        b = msg.body
        robot, part = b["robot"], b["part"]
        if robot != self.s.robot:
            raise Refused("unknown_robot", f"proximity of {robot!r}; this system reports for {self.s.robot!r}")
        try:
            length = self.catalog.part(part).length
        except CatalogError as exc:
            raise Refused("unknown_part", str(exc)) from exc
        t0 = time.perf_counter()
        k = keys.ESTIMATE.key(self.s.prefix, robot=robot, part=part)
        base = {"robot": robot, "part": part, "sweep_id": b["sweep_id"], "moves": 0, "window_travel": 0.0}
        base2world, part2world = self.truth.get(robot), self.truth.get(part)
        if base2world is None or part2world is None:
            missing = robot if base2world is None else part
            self.svc.publish(k, "rfc.estimate", {**base, "status": "invalid",
                                                 "message": f"no camera data of {missing} yet"},
                             frame=f"{robot}/base", stamp_ns=msg.stamp_ns)
            return
        pose = self.model.measure(part2world, base2world, length, self.rng)
        if pose is None:
            self.occluded += 1
            seen = self.model.seen(part2world, length)
            self.svc.publish(k, "rfc.estimate", {**base, "status": "invalid",
                                                 "message": describe_occlusion(seen, self.model.min_cameras)},
                             frame=f"{robot}/base", stamp_ns=msg.stamp_ns)
            return
        self.tracked += 1
        s = self.model
        body = {**base, "status": "ok", "message": "", "x": pose.x, "y": pose.y, "yaw": pose.yaw,
                "phi": float(np.arctan2(pose.y, pose.x)), "distance": float(np.hypot(pose.x, pose.y)),
                "uncertainty": {"sigma_x": s.noise_xy, "sigma_y": s.noise_xy, "sigma_yaw": s.noise_yaw,
                                "radius": 3.0 * s.noise_xy * np.sqrt(2.0),
                                "covariance": np.asarray(s.covariance(), dtype="<f8")},
                "epsilon": 0.0, "used": 0, "dropped": 0, "solve_ms": (time.perf_counter() - t0) * 1e3}
        self.latest[part] = (body, msg.stamp_ns)
        self.svc.publish(k, "rfc.estimate", body, frame=f"{robot}/base", stamp_ns=msg.stamp_ns)

    def on_query(self, request: Request) -> None:
        import zenoh

        asked = zenoh.KeyExpr(request.key)
        hits = 0
        for part, (body, stamp) in self.latest.items():
            key = keys.ESTIMATE.key(self.s.prefix, robot=self.s.robot, part=part)
            if asked.intersects(zenoh.KeyExpr(key)):
                request.reply("rfc.estimate", body, frame=f"{self.s.robot}/base", stamp_ns=stamp, key=key)
                hits += 1
        if hits:
            return
        raise Refused("no_estimate", f"no estimate matching {request.key}: the part has not been in sight "
                      "during a scan yet")


def main(settings: Settings, zconf) -> int:
    from ..catalog.client import run_with_catalog

    with Service("mocap", settings, zconf) as svc:
        def start(catalog: Catalog):
            n = MocapNode(svc, settings, catalog)
            p, r = settings.prefix, settings.robot
            svc.subscribe(keys.TRUTH.pattern(p), n.on_truth, expect="rfc.truth")
            svc.subscribe(keys.PROXIMITY.pattern(p, robot=r), n.on_proximity, expect="rfc.proximity")
            svc.serve(keys.ESTIMATE.pattern(p, robot=r), n.on_query, expect=None)
            svc.extra = lambda: {"scene": n.scene_name, "cameras": len(n.model.cameras), "tracked": n.tracked,
                                 "occluded": n.occluded}
            svc.ready()
            return n

        run_with_catalog(svc, start)
    return 0
