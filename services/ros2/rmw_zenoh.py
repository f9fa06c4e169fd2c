"""rmw_zenoh's wire layout, so that ROS 2 nodes on ``rmw_zenoh_cpp`` see our topics without a bridge.

Pure functions, after rmw_zenoh's ``docs/design.md`` (Jazzy, rmw_zenoh_cpp 0.2):

- a topic's data key is ``<domain_id>/<fully_qualified_name>/<type_name>/<type_hash>``, the name
  without its leading ``/``, the type as DDS names it (``geometry_msgs::msg::dds_::Pose_``) and the
  RIHS01 hash of REP-2011 (:func:`type_hash`, from ``rosbags``' type store);
- every entity holds a liveliness token, for a node
  ``@ros2_lv/<domain>/<zid>/<node_id>/<node_id>/NN/<enclave>/<namespace>/<node_name>`` and for a
  publisher ``@ros2_lv/<domain>/<zid>/<node_id>/<entity_id>/MP/<enclave>/<namespace>/<node_name>/
  <topic>/<type_name>/<type_hash>/<qos>``, each name *mangled* (``/`` → ``%``, empty → ``%``) and
  the QoS in rmw_zenoh's compact form (:meth:`Qos.keyexpr`);
- every sample carries an attachment: sequence number (int64 LE), source time stamp (int64 LE, ns
  since the Unix epoch), the GID's length (one byte, 16) and the GID — rmw_zenoh's GID of an
  entity is the XXH3-128 hash of its token (low 64 bits then high 64 bits, little-endian).

Examples
--------
>>> topic_key(0, "/chatter", "std_msgs/msg/String", "RIHS01_df66...")
'0/chatter/std_msgs::msg::dds_::String_/RIHS01_df66...'
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass

from ..core.errors import BackendUnavailable, InputError

ADMIN_SPACE = "@ros2_lv"
NODE, PUBLISHER, SUBSCRIPTION = "NN", "MP", "MS"

# rmw/types.h enums
RELIABLE, BEST_EFFORT = 1, 2
TRANSIENT_LOCAL, VOLATILE = 1, 2
KEEP_LAST, KEEP_ALL = 1, 2

_ROS_NAME = re.compile(r"^(/[A-Za-z][A-Za-z0-9_]*)+$")
_TYPE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/(msg|srv|action)/([A-Z][A-Za-z0-9]*)$")


def check_topic(name: str) -> str:
    """A fully qualified ROS 2 topic name (``/a/b_c``); :class:`InputError` otherwise."""
    if not isinstance(name, str) or not _ROS_NAME.match(name) or "__" in name:
        raise InputError(f"{name!r} is not a fully qualified ROS 2 name: '/' then letters, digits and '_' "
                         "per chunk, each chunk starting with a letter")
    return name


def ros_chunk(text: str) -> str:
    """``text`` as one chunk of a ROS 2 name: letters, digits, ``_`` (others become ``_``)."""
    chunk = re.sub(r"[^A-Za-z0-9_]", "_", text)
    chunk = re.sub(r"__+", "_", chunk)
    return chunk if chunk[:1].isalpha() else "n" + chunk


def dds_type_name(ros_type: str) -> str:
    """``geometry_msgs/msg/Pose`` → ``geometry_msgs::msg::dds_::Pose_`` (the DDS name rmw_zenoh uses)."""
    m = _TYPE.match(ros_type)
    if not m:
        raise InputError(f"{ros_type!r} is not a ROS 2 interface type like 'pkg/msg/Name'")
    return f"{m[1]}::{m[2]}::dds_::{m[3]}_"


def mangle(name: str) -> str:
    """A name as one key chunk: every ``/`` → ``%``; an empty name is ``%``."""
    return name.replace("/", "%") if name else "%"


def topic_key(domain: int, topic: str, ros_type: str, type_hash: str) -> str:
    """The data key of a topic: ``<domain>/<name without leading '/'>/<dds type>/<hash>``."""
    return f"{int(domain)}/{check_topic(topic).strip('/')}/{dds_type_name(ros_type)}/{type_hash}"


@dataclass(frozen=True)
class Qos:
    """The QoS rmw_zenoh writes into a token; defaults are rmw_zenoh's own (reliable, volatile, keep last 42).

    Attributes
    ----------
    reliability, durability, history : int
        rmw enum values (:data:`RELIABLE`, :data:`VOLATILE`, :data:`KEEP_LAST`, ...).
    depth : int
        History depth.
    """

    reliability: int = RELIABLE
    durability: int = VOLATILE
    history: int = KEEP_LAST
    depth: int = 42

    def keyexpr(self) -> str:
        """``<rel>:<dur>:<hist>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:<liveliness>,<s>,<ns>``, every value
        equal to rmw_zenoh's default left empty (deadline, lifespan and liveliness are always the defaults
        here), e.g. ``::,10:,:,:,,`` for keep last 10."""
        d = Qos()

        def v(mine, default):
            return "" if mine == default else str(mine)

        return (f"{v(self.reliability, d.reliability)}:{v(self.durability, d.durability)}:"
                f"{v(self.history, d.history)},{v(self.depth, d.depth)}:,:,:,,")


@dataclass(frozen=True)
class Node:
    """A ROS 2 node as rmw_zenoh announces it (one per Zenoh session here)."""

    domain: int
    zid: str
    name: str
    namespace: str = "/"
    node_id: int = 0
    enclave: str = ""

    def token(self) -> str:
        return "/".join([ADMIN_SPACE, str(self.domain), self.zid, str(self.node_id), str(self.node_id), NODE,
                         mangle(self.enclave), mangle(self.namespace if self.namespace != "/" else ""),
                         mangle(self.name)])

    def entity_token(self, entity_id: int, kind: str, topic: str, ros_type: str, type_hash: str, qos: Qos) -> str:
        """Token of a publisher (``MP``) or subscription (``MS``) of this node on ``topic``."""
        if kind not in (PUBLISHER, SUBSCRIPTION):
            raise InputError(f"entity kind is {PUBLISHER} or {SUBSCRIPTION}, not {kind!r}")
        return "/".join([ADMIN_SPACE, str(self.domain), self.zid, str(self.node_id), str(entity_id), kind,
                         mangle(self.enclave), mangle(self.namespace if self.namespace != "/" else ""),
                         mangle(self.name), mangle(check_topic(topic)), dds_type_name(ros_type), type_hash,
                         qos.keyexpr()])


def gid(token: str) -> bytes:
    """rmw_zenoh's GID of the entity holding ``token``: XXH3-128 of the token, low then high 64 bits (LE)."""
    try:
        import xxhash
    except ImportError as exc:
        raise BackendUnavailable("the ros2 service needs xxhash: pip install 'rf-compass[ros2]'") from exc
    h = xxhash.xxh3_128(token.encode()).intdigest()
    return struct.pack("<QQ", h & 0xFFFF_FFFF_FFFF_FFFF, h >> 64)


def attachment(seq: int, stamp_ns: int, source_gid: bytes) -> bytes:
    """The attachment of a sample: int64 LE sequence number, int64 LE time stamp (ns), GID length, GID."""
    if len(source_gid) != 16:
        raise InputError(f"a GID has 16 bytes, got {len(source_gid)}")
    return struct.pack("<qqB", seq, stamp_ns, 16) + bytes(source_gid)


def decode_attachment(data: bytes) -> tuple[int, int, bytes]:
    """Inverse of :func:`attachment`: ``(seq, stamp_ns, gid)``; :class:`InputError` when malformed."""
    if len(data) < 17 or data[16] != len(data) - 17:
        raise InputError(f"an rmw_zenoh attachment is 8 + 8 + 1 + GID bytes, got {len(data)} bytes")
    seq, stamp = struct.unpack_from("<qq", data)
    return seq, stamp, bytes(data[17:])


def type_hash(ros_type: str, store=None) -> str:
    """RIHS01 hash (REP-2011) of a ROS 2 Jazzy type, computed by ``rosbags`` from its type description."""
    return (store or typestore()).hash_rihs01(ros_type)


def typestore():
    """``rosbags``' type store of ROS 2 Jazzy."""
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError as exc:
        raise BackendUnavailable("the ros2 service needs rosbags: pip install 'rf-compass[ros2]'") from exc
    return get_typestore(Stores.ROS2_JAZZY)
