"""``rfcompass run odometry``: wheel increments in, the base pose with covariance out.

Subscribes ``{prefix}/{robot}/wheel`` (``rfc.wheel``), integrates with
:class:`~rfcompass.odometry.model.Odometry` and publishes ``{prefix}/{robot}/odom``
(``rfc.odom``) after every wheel message, and again every ``republish_period`` seconds so that
a consumer that (re)starts late learns the current pose.

An odometry that restarts continues from the last pose it published, as the router keeps it
(:data:`rfcompass.mesh.keys.KEPT`): pose, covariance, travel, stamp and sequence
(:meth:`OdometryNode.take_up`). Wheel increments published while it was down are lost to it
(``rfc.wheel`` carries increments, not absolute encoder counts); the pose is off by what the base
moved meanwhile, which the guard's dead man keeps to the motion under way.

Wheel samples from a robot whose clock started over (a restarted robot or simulated world, a clock
stepped back: :func:`rfcompass.mesh.codec.clock_restarted`, older than the pose by more than 5 s
while the pose is stamped more than 5 s in the future) start the odometry over too, from the
robot's pose at identity; it logs it and counts it (``restarted`` in the status). Any other sample
older than the pose is refused (it came late).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.frames import Rigid2
from ..mesh import keys
from ..mesh.codec import Message, clock_restarted
from ..mesh.keeper import recover
from ..mesh.runtime import Refused, Service
from ..mesh.settings import ServiceSettings
from .model import Odometry, SlipSigma


@dataclass
class Settings(ServiceSettings):
    """Odometry settings.

    Attributes
    ----------
    trans_sigma, rot_sigma, rot_per_m_sigma : float
        Slip model behind the covariance (m/m, rad/rad, rad/m).
    republish_period : float
        Seconds between repeats of the last pose.
    max_step : float
        Largest believable single increment, metres (a bigger one is refused).
    """

    trans_sigma: float = 0.02
    rot_sigma: float = 0.02
    rot_per_m_sigma: float = math.radians(0.5)
    republish_period: float = 0.5
    max_step: float = 1.0

    def check(self) -> None:
        self.positive("republish_period", "max_step")


class OdometryNode:
    """The service's state and handlers."""

    def __init__(self, svc: Service, settings: Settings):
        self.svc = svc
        self.s = settings
        self.odo = Odometry(SlipSigma(settings.trans_sigma, settings.rot_sigma, settings.rot_per_m_sigma))
        self.key = keys.ODOM.key(settings.prefix, robot=settings.robot)
        self.started = False
        self.moving = False
        self.restarted = 0

    def on_wheel(self, msg: Message, key: str) -> None:
        if msg["robot"] != self.s.robot:
            raise Refused("unknown_robot", f"wheel message for robot {msg['robot']!r} on {key}; this odometry "
                          f"integrates {self.s.robot!r}")
        t, d = msg["t_ns"], msg["delta"]
        if t.shape[0] != d.shape[0]:
            raise Refused("shape", f"t_ns has {t.shape[0]} samples but delta has {d.shape[0]}")
        if t.shape[0] == 0:
            raise Refused("shape", "wheel message without samples")
        backwards = bool(np.any(np.diff(t) < 0))
        if self.started and not backwards and clock_restarted(self.odo.stamp_ns, int(t[0])):
            self.svc.log.warning("wheel samples %.1f s older than the pose: the robot's clock started over (a "
                                 "restarted robot or simulated world); the odometry starts over from identity",
                                 (self.odo.stamp_ns - int(t[0])) / 1e9)
            self.odo = Odometry(self.odo.sigma, seq=self.odo.seq)
            self.started = False
            self.restarted += 1
        if backwards or (self.started and t[0] < self.odo.stamp_ns):
            raise Refused("geometry", "wheel samples go back in time")
        steps = np.hypot(d[:, 0], d[:, 1])
        if np.any(steps > self.s.max_step) or np.any(np.abs(d[:, 2]) > math.pi):
            raise Refused("geometry", f"a wheel increment moves more than {self.s.max_step} m or turns more than "
                          "π: not a physical encoder sample")
        for ti, di in zip(t, d, strict=True):
            self.odo.add(int(ti), di)
        self.started = True
        self.moving = bool(np.any(steps > 0) or np.any(d[:, 2] != 0))
        self.publish()

    def take_up(self, kept: Message | None) -> bool:
        """Continue from a kept ``rfc.odom`` of this robot (True when it did)."""
        if kept is None or kept["robot"] != self.s.robot or self.started:
            return False
        p = kept["pose"]
        o = self.odo
        o.pose = Rigid2(p["x"], p["y"], p["yaw"])
        o.cov = np.array(kept["covariance"], dtype=float)
        o.travel, o.stamp_ns, o.seq = float(kept["travel"]), kept.stamp_ns, int(kept["seq"])
        self.started = True
        self.svc.log.info("continuing from the kept pose (%.3f, %.3f, %.3f) at seq %d", p["x"], p["y"], p["yaw"],
                          o.seq)
        return True

    def publish(self) -> None:
        if not self.started:
            return
        p = self.odo.pose
        self.svc.publish(self.key, "rfc.odom", {
            "robot": self.s.robot, "seq": self.odo.seq, "pose": {"x": p.x, "y": p.y, "yaw": p.yaw},
            "covariance": self.odo.cov, "travel": self.odo.travel, "moving": self.moving,
        }, frame=f"{self.s.robot}/odom", stamp_ns=self.odo.stamp_ns)


def main(settings: Settings, zconf) -> int:
    with Service("odometry", settings, zconf) as svc:
        node = OdometryNode(svc, settings)
        taken_up = node.take_up(recover(svc, keys.ODOM, robot=settings.robot))
        svc.subscribe(keys.WHEEL.key(settings.prefix, robot=settings.robot), node.on_wheel, expect="rfc.wheel")
        svc.call_every(settings.republish_period, node.publish)
        svc.extra = lambda: {"seq": node.odo.seq, "travel": round(node.odo.travel, 4), "taken_up": taken_up,
                             "restarted": node.restarted}
        svc.ready()
        svc.run()
    return 0
