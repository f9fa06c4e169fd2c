"""``rfcompass run ros2``: our estimates, odometry and frames in ROS 2, over rmw_zenoh's own keys.

A ROS 2 node (``/rfcompass`` by default) whose publishers rmw_zenoh_cpp nodes see directly —
``ros2 topic list`` shows them, ``ros2 topic echo`` reads them — without a bridge. It
republishes, on domain ``domain_id``:

- ``/rfcompass/<robot>/estimate/<part>`` — ``geometry_msgs/msg/PoseWithCovarianceStamped`` of every
  estimate with status ``ok`` (frame: the robot's base at the sweep's time, ``<robot>/base``);
- ``/rfcompass/<robot>/odom`` — ``nav_msgs/msg/Odometry`` (frame ``<robot>/odom``, child ``<robot>/base``);
- ``/tf`` — ``tf2_msgs/msg/TFMessage``: odom → base, base → hand (``<robot>/hand``), base → each part
  estimated (``<part>``), and from the catalog every tag at its place (``<robot>/tag/<id>`` on the
  base or hand, ``<part>/tag/<id>`` on the part), sent again every ``tf_period`` seconds.

Names that are not valid in ROS (a ``-`` or ``.`` in a part name) become ``_``. Payloads are CDR
from ``rosbags``' Jazzy type store, keys, tokens and attachments as :mod:`rfcompass.ros2.rmw_zenoh`
describes. Needs the ``ros2`` extra.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

from ..core.errors import ConfigError, InputError
from ..mesh import codec, keys
from ..mesh.codec import Message
from ..mesh.runtime import Service
from ..mesh.settings import ServiceSettings
from . import messages as rosmsg
from . import rmw_zenoh as rz

TOPIC_ROOT = "rfcompass"  # first chunk of every topic but /tf (the key table's ros2 rows name it)
TF_TOPIC = "/tf"
ODOM_QOS = rz.Qos(depth=10)
TF_QOS = rz.Qos(depth=100)  # tf2's dynamic broadcaster


@dataclass
class Settings(ServiceSettings):
    """Settings of the ROS 2 publisher.

    Attributes
    ----------
    domain_id : int
        ROS 2 domain (``ROS_DOMAIN_ID`` of the ROS side), 0–232.
    node_name : str
        The ROS 2 node's name.
    tf_period : float
        Seconds between two publications of every known frame on ``/tf``.
    """

    domain_id: int = 0
    node_name: str = "rfcompass"
    tf_period: float = 1.0

    def check(self) -> None:
        self.positive("tf_period")
        if not 0 <= self.domain_id <= 232:
            raise ConfigError(f"domain_id {self.domain_id} is outside ROS 2's 0..232")
        rz.check_topic("/" + self.node_name)


class RosPublisher:
    """One ROS 2 publisher: its liveliness token, a Zenoh publisher on the topic's key, the attachment."""

    def __init__(self, session, node: rz.Node, entity_id: int, topic: str, ros_type: str, type_hash: str,
                 qos: rz.Qos, on_close):
        self.topic, self.ros_type = topic, ros_type
        self.key = rz.topic_key(node.domain, topic, ros_type, type_hash)
        self.token_key = node.entity_token(entity_id, rz.PUBLISHER, topic, ros_type, type_hash, qos)
        self.gid = rz.gid(self.token_key)
        table = keys.ROS2_TF if topic == TF_TOPIC else keys.ROS2_TOPICS
        self._pub = session.declare_publisher(self.key, **table.qos.zenoh_options())
        on_close(self._pub.undeclare)
        token = session.liveliness().declare_token(self.token_key)
        on_close(token.undeclare)
        self.seq = 0

    def put(self, payload: bytes, stamp_ns: int) -> None:
        self.seq += 1
        self._pub.put(payload, attachment=rz.attachment(self.seq, stamp_ns, self.gid))


class Ros2Node:
    """What the service keeps: the ROS node, its publishers and the frames it knows."""

    def __init__(self, svc: Service, s: Settings):
        self.svc, self.s = svc, s
        self.store = rz.typestore()
        self.build = rosmsg.Builder(self.store)
        self.node = rz.Node(s.domain_id, str(svc.session.zid()), s.node_name)
        token = svc.session.liveliness().declare_token(self.node.token())
        svc.on_close(token.undeclare)
        self.publishers: dict[str, RosPublisher] = {}
        self.frames: dict[str, tuple[str, str, float, float, float, int]] = {}  # child -> transform
        self.tags: dict[str, tuple[str, str, float, float, float]] = {}  # child -> (parent, child, x, y, yaw)
        self.robot = s.robot
        self.sent: dict[str, int] = {}

    def publisher(self, topic: str, ros_type: str, qos: rz.Qos) -> RosPublisher:
        if topic not in self.publishers:
            self.publishers[topic] = RosPublisher(self.svc.session, self.node, len(self.publishers) + 1, topic,
                                                  ros_type, rz.type_hash(ros_type, self.store), qos, self.svc.on_close)
            self.svc.log.info("ROS 2 publisher %s (%s) on %s", topic, ros_type, self.publishers[topic].key)
        return self.publishers[topic]

    def send(self, topic: str, ros_type: str, qos: rz.Qos, msg, stamp_ns: int) -> None:
        self.publisher(topic, ros_type, qos).put(self.build.cdr(msg, ros_type), stamp_ns)
        self.sent[topic] = self.sent.get(topic, 0) + 1
        self.svc.counters["out"] += 1

    def topic(self, *chunks: str) -> str:
        return "/" + "/".join([TOPIC_ROOT, *(rz.ros_chunk(c) for c in chunks)])

    # -- inputs ----------------------------------------------------------------------------
    def on_estimate(self, msg: Message, key: str) -> None:
        b = msg.body
        if b["status"] != "ok":
            return  # nothing to place: infeasible or invalid estimates stay on our keys
        part = b["part"]
        ros_msg = self.build.pose_with_covariance(b, msg.stamp_ns, msg.frame)
        self.send(self.topic(b["robot"], "estimate", part), rosmsg.POSE, ODOM_QOS, ros_msg, msg.stamp_ns)
        self.frames[part] = (msg.frame, part, b["x"], b["y"], b["yaw"] or 0.0, msg.stamp_ns)
        self.send_tf([self.frames[part]])

    def on_odom(self, msg: Message, key: str) -> None:
        b = msg.body
        base = f"{b['robot']}/base"
        ros_msg = self.build.odometry(b, msg.stamp_ns, msg.frame, base)
        self.send(self.topic(b["robot"], "odom"), rosmsg.ODOMETRY, ODOM_QOS, ros_msg, msg.stamp_ns)
        p = b["pose"]
        self.frames[base] = (msg.frame, base, p["x"], p["y"], p["yaw"], msg.stamp_ns)
        self.send_tf([self.frames[base]])

    def on_arm(self, msg: Message, key: str) -> None:
        h = msg["hand"]
        hand = f"{msg['robot']}/hand"
        self.frames[hand] = (msg.frame, hand, h["x"], h["y"], h["yaw"], msg.stamp_ns)
        self.send_tf([self.frames[hand]])

    def on_catalog(self, catalog) -> None:
        self.tags.clear()
        with contextlib.suppress(InputError):  # a catalog without our robot: its tags are not drawn
            robot = catalog.robot(self.robot)
            for t in robot.tags:
                parent = f"{self.robot}/{'hand' if t.body == 'hand' else 'base'}"
                self.tags[f"{self.robot}/tag/{t.id}"] = (parent, f"{self.robot}/tag/{t.id}", *t.xy, 0.0)
        for part in catalog.parts.values():
            for t in part.tags:
                self.tags[f"{part.name}/tag/{t.id}"] = (part.name, f"{part.name}/tag/{t.id}", *t.xy, 0.0)

    # -- outputs ---------------------------------------------------------------------------
    def send_tf(self, frames) -> None:
        frames = list(frames)
        if frames:
            stamp = max(f[5] for f in frames)
            self.send(TF_TOPIC, rosmsg.TF, TF_QOS, self.build.transforms(frames), stamp)

    def every_period(self) -> None:
        now = codec.now_ns()
        self.send_tf([*self.frames.values(), *((*t, now) for t in self.tags.values())])


def start(svc: Service, settings: Settings) -> Ros2Node:
    """Declare the ROS node and our subscriptions in ``svc``; the service is ready afterwards."""
    from ..catalog.client import CatalogCache

    node = Ros2Node(svc, settings)
    p, r = settings.prefix, settings.robot
    svc.subscribe(keys.ESTIMATE.pattern(p, robot=r), node.on_estimate, expect="rfc.estimate")
    svc.subscribe(keys.ODOM.key(p, robot=r), node.on_odom, expect="rfc.odom")
    svc.subscribe(keys.ARM.key(p, robot=r), node.on_arm, expect="rfc.arm")
    CatalogCache(svc, node.on_catalog, node.on_catalog)
    svc.call_every(settings.tf_period, node.every_period)
    svc.extra = lambda: {"domain_id": settings.domain_id, "node": node.node.token(),
                         "topics": {t: {"key": pub.key, "sent": node.sent.get(t, 0)}
                                    for t, pub in node.publishers.items()}}
    svc.ready()
    return node


def main(settings: Settings, zconf) -> int:
    with Service("ros2", settings, zconf) as svc:
        start(svc, settings)
        svc.run()
    return 0
