"""The key table: every Zenoh key the services use, with its kind, schema and producers.

This module is the one place the code reads keys from; the README's "Key table" section is
generated from :data:`KEYS` (``python -m rfcompass.mesh.keys``) and a test keeps both equal.

A key is a template such as ``{prefix}/{reader}/sweep``; :meth:`KeySpec.key` fills it in and
:meth:`KeySpec.pattern` gives the key expression that matches every instance
(``rfc/*/sweep``). Names that fill a template (robots, readers, parts, services) are single
Zenoh chunks: letters, digits, ``_`` and ``-``, and not one of the reserved first chunks.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from ..core.errors import ConfigError, InputError

DEFAULT_PREFIX = "rfc"

# First chunks after the prefix that are not robot or reader names.
RESERVED = frozenset({"catalog", "sim", "svc"})

_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")
_FIELD = re.compile(r"\{(\w+)\}")


def check_name(name: str, what: str = "name") -> str:
    """Check that ``name`` can fill one chunk of a key; returns it.

    Raises
    ------
    InputError
        When it is empty, has ``/``, ``*``, ``$``, ``?``, ``#`` or spaces, or is reserved.
    """
    if not isinstance(name, str) or not _NAME.match(name):
        raise InputError(
            f"{what} {name!r} cannot be used in a key: use letters, digits, '_', '-' or '.' "
            "(no '/', '*', '$', '?', '#' or spaces)"
        )
    return name


def check_prefix(prefix: str) -> str:
    """Check a key prefix (one or more chunks, no wildcards); raises :class:`ConfigError`."""
    chunks = prefix.split("/") if isinstance(prefix, str) else [""]
    if not all(_NAME.match(c) for c in chunks):
        raise ConfigError(f"key prefix {prefix!r} must be chunks of letters, digits, '_', '-', '.' joined by '/'")
    return prefix


# Who may use a key: service names, and three identities that are not services.
OPERATOR = "operator"      # a person or tool that gives tasks and the e-stop
MONITOR = "monitor"        # read-only watchers (rfcompass monitor, record, view)
EVALUATION = "evaluation"  # the demo's and the report's evaluation side (the only readers of the truth)
ROUTER = "router"          # the cell's router: keeps the latest message of the kept keys (KEPT) and answers for it
SERVICES = ("catalog", "world", "tag_sensing", "odometry", "proximity", "localization", "grasp", "planner",
            "mocap", "ros2")
CATALOG_USERS = ("world", "proximity", "localization", "grasp", "planner", "mocap", "ros2")
PRIORITIES = ("real_time", "interactive_high", "interactive_low", "data_high", "data", "data_low", "background")


@dataclass(frozen=True, slots=True)
class QoS:
    """How a key's publications travel (Zenoh publisher options).

    Attributes
    ----------
    congestion : {"block", "drop"}
        ``block`` where a lost message would cost a pass or a command; ``drop`` for state that is
        published again soon (the next one replaces it).
    priority : str
        Zenoh priority, one of :data:`PRIORITIES` (``real_time`` highest): the e-stop and
        commands above data.
    express : bool
        Send at once instead of batching (small messages where latency matters).
    reliable : bool
        Reliable transport (retransmitted by the link) rather than best effort.
    recover : int
        Samples the publisher keeps for subscribers that missed them (0: none). A reliable link
        loses nothing while it lasts, but what is sent while a router restarts or a link is down is
        gone; with ``recover`` the key is published by a Zenoh advanced publisher (``zenoh.ext``:
        this many samples cached, a sporadic heartbeat of its sequence number) and read by an
        advanced subscriber that detects a gap and queries the publisher's cache for it. What is
        no longer cached is counted as ``missed`` in the subscriber's status, never silently lost.
    why : str
        The reason for these choices, in words (the key table and ``docs/wire.md`` print it).
    """

    congestion: str = "block"
    priority: str = "data"
    express: bool = False
    reliable: bool = True
    recover: int = 0
    why: str = ""

    def __post_init__(self):
        if self.congestion not in ("block", "drop"):
            raise ValueError(f"congestion is 'block' or 'drop', not {self.congestion!r}")
        if self.priority not in PRIORITIES:
            raise ValueError(f"priority is one of {PRIORITIES}, not {self.priority!r}")
        if isinstance(self.recover, bool) or not isinstance(self.recover, int) or self.recover < 0:
            raise ValueError(f"recover is a number of samples >= 0, not {self.recover!r}")

    def describe(self) -> str:
        return (f"{'reliable' if self.reliable else 'best effort'}, {self.congestion}, {self.priority}"
                + (", express" if self.express else "")
                + (f", recovered (last {self.recover} cached)" if self.recover else ""))

    def zenoh_options(self) -> dict:
        """Keyword arguments for ``Session.declare_publisher`` / ``put``."""
        import zenoh

        return {"congestion_control": (zenoh.CongestionControl.BLOCK if self.congestion == "block"
                                       else zenoh.CongestionControl.DROP),
                "priority": getattr(zenoh.Priority, self.priority.upper()),
                "express": self.express,
                "reliability": zenoh.Reliability.RELIABLE if self.reliable else zenoh.Reliability.BEST_EFFORT}


DEFAULT_QOS = QoS()


@dataclass(frozen=True, slots=True)
class KeySpec:
    """One row of the key table.

    Attributes
    ----------
    name : str
        Short name used in code (``keys.SWEEP``).
    template : str
        Key with ``{prefix}`` and named fields, e.g. ``{prefix}/{reader}/sweep``.
    kind : str
        ``publication``, ``queryable``, ``publication + queryable`` or ``liveliness token``.
    schema : str or None
        Schema of what is published, or of the query payload of a queryable (``None``: the
        query carries no payload).
    reply : str or None
        Schema of the replies of a queryable (errors are always ``rfc.error``).
    producer, consumers : str
        Who publishes or answers, and who listens or asks, in words (the README's table).
    put, sub, serve, get : tuple of str
        The same, exactly: the services (or :data:`OPERATOR`, :data:`MONITOR`,
        :data:`EVALUATION`) that put on the key, subscribe to it, answer queries on it (declare
        the queryable or the liveliness token) and send queries (or watch the token). Access
        control is generated from these.
    qos : QoS
        Publisher options of its publications.
    frame, reply_frame : str or None
        Frame every message in ``schema`` (published, or sent as a query's payload) and every
        reply in ``reply`` carries, as a template over the key's fields and the deployment's
        ``{robot}`` and ``{reader}`` (:meth:`frame_of`); ``""`` for messages without
        coordinates (catalog entries, status), ``None`` where the key carries no such message.
        Error replies (``rfc.error``) carry ``""``.
    ros_types : tuple of str
        For ROS 2's own keys (rmw_zenoh's layout, outside our prefix): the ROS types they carry
        (CDR, no schema of ours).
    """

    name: str
    template: str
    kind: str
    schema: str | None
    reply: str | None
    producer: str
    consumers: str
    put: tuple[str, ...] = ()
    sub: tuple[str, ...] = ()
    serve: tuple[str, ...] = ()
    get: tuple[str, ...] = ()
    qos: QoS = DEFAULT_QOS
    frame: str | None = None
    reply_frame: str | None = None
    ros_types: tuple[str, ...] = ()

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(f for f in _FIELD.findall(self.template) if f != "prefix")

    def key(self, prefix: str = DEFAULT_PREFIX, **names: str) -> str:
        """The concrete key, e.g. ``SWEEP.key("rfc", reader="reader")`` → ``rfc/reader/sweep``."""
        missing = set(self.fields) - set(names)
        extra = set(names) - set(self.fields)
        if missing or extra:
            raise TypeError(f"key {self.name!r} takes fields {self.fields}, got {sorted(names)}")
        for field, value in names.items():
            check_name(value, field)
            if field in ("robot", "reader") and value in RESERVED:
                raise InputError(f"{field} name {value!r} is reserved for {prefix}/{value}/...; choose another")
        return self.template.format(prefix=prefix, **names)

    def pattern(self, prefix: str = DEFAULT_PREFIX, **names: str) -> str:
        """Key expression matching every instance; fields not given become ``*``."""
        filled = {f: names.get(f, "*") for f in self.fields}
        for field, value in names.items():
            if value != "*":
                check_name(value, field)
        return self.template.format(prefix=prefix, **filled)

    def match(self, key: str, prefix: str = DEFAULT_PREFIX) -> dict[str, str] | None:
        """Fields of a concrete ``key`` if it is an instance of this template, else ``None``."""
        regex = "^" + re.escape(self.template).replace(r"\{prefix\}", re.escape(prefix))
        for field in self.fields:
            regex = regex.replace(re.escape("{" + field + "}"), f"(?P<{field}>[^/]+)")
        m = re.match(regex + "$", key)
        return m.groupdict() if m else None

    def frame_of(self, kind: str, key: str, prefix: str = DEFAULT_PREFIX, *, robot: str = "youbot",
                 reader: str = "reader") -> str | None:
        """The frame a message on the concrete ``key`` must carry.

        ``kind`` is ``message`` (a publication or a query's payload) or ``reply``; ``robot`` and
        ``reader`` fill the template where the key does not name them. ``None`` when this key
        carries no such message.
        """
        template = self.frame if kind == "message" else self.reply_frame
        if template is None:
            return None
        fields = {"robot": robot, "reader": reader, **(self.match(key, prefix) or {})}
        return template.format(**fields)

    @property
    def schemas(self) -> tuple[str, ...]:
        """Every schema this key carries (payload, then reply)."""
        return tuple(s for s in (self.schema, self.reply) if s)


CATALOG_ROBOT = KeySpec("catalog_robot", "{prefix}/catalog/robot/{robot}", "queryable", None,
                        "rfc.catalog.robot", "catalog", "all", serve=("catalog",), get=(*CATALOG_USERS, MONITOR),
                        reply_frame="")
CATALOG_PART = KeySpec("catalog_part", "{prefix}/catalog/part/{part}", "queryable", None,
                       "rfc.catalog.part", "catalog", "all", serve=("catalog",), get=(*CATALOG_USERS, MONITOR),
                       reply_frame="")
CATALOG_GRIPPER = KeySpec("catalog_gripper", "{prefix}/catalog/gripper/{gripper}", "queryable", None,
                          "rfc.catalog.gripper", "catalog", "grasp, planner", serve=("catalog",),
                          get=(*CATALOG_USERS, MONITOR),
                          reply_frame="")
CATALOG_CHANGED = KeySpec("catalog_changed", "{prefix}/catalog/changed", "publication", "rfc.catalog.changed",
                          None, "catalog", "caches everywhere", put=("catalog",), sub=(*CATALOG_USERS, MONITOR),
                          qos=QoS(priority="interactive_low", why="rare; a lost one leaves a stale cache everywhere"),
                          frame="")
SCAN = KeySpec("scan", "{prefix}/{reader}/scan", "queryable", "rfc.scan.request", "rfc.scan.reply",
               "reader (world in simulation)", "planner", serve=("world",), get=("planner", OPERATOR),
               frame="", reply_frame="{reader}/odom")
READS = KeySpec("reads", "{prefix}/{reader}/reads", "publication", "rfc.reads", None,
                "reader (world, LLRP)", "tag_sensing", put=("world",), sub=("tag_sensing", MONITOR),
                qos=QoS(recover=64, why="a lost batch costs its pass; large and many: batched, below commands and "
                        "state; recovered from the reader's cache (ten passes of batches)"),
                frame="{reader}/odom")
WHEEL = KeySpec("wheel", "{prefix}/{robot}/wheel", "publication", "rfc.wheel", None,
                "robot base (world)", "odometry", put=("world",), sub=("odometry", MONITOR),
                qos=QoS(priority="data_high", recover=256,
                        why="increments: a lost one is an odometry error for good, so recovered (12 s of them); "
                            "small, ahead of the reads"),
                frame="{robot}/base")
ODOM = KeySpec("odom", "{prefix}/{robot}/odom", "publication + queryable", "rfc.odom", "rfc.odom",
               "odometry; the router keeps the latest", "localization, planner, ros2; a restarted odometry asks",
               put=("odometry",), sub=("localization", "planner", "ros2", MONITOR, ROUTER), serve=(ROUTER,),
               get=("odometry", MONITOR),
               qos=QoS(congestion="drop", priority="data_high",
                       why="the whole pose, again every half second: the next replaces a dropped one"),
               frame="{robot}/odom", reply_frame="{robot}/odom")
ARM = KeySpec("arm", "{prefix}/{robot}/arm", "publication + queryable", "rfc.arm", "rfc.arm",
              "robot arm (world); the router keeps the latest",
              "localization, planner, proximity (multitrack), ros2; a restarted planner or localization asks",
              put=("world",),
              sub=("localization", "planner", "proximity", "ros2", MONITOR, ROUTER), serve=(ROUTER,),
              get=("planner", "localization", MONITOR),
              qos=QoS(priority="data_high", recover=8,
                      why="sent only when the arm moves: a lost one leaves a wrong hand pose, so recovered"),
              frame="{robot}/base", reply_frame="{robot}/base")
SWEEP = KeySpec("sweep", "{prefix}/{reader}/sweep", "publication", "rfc.sweep", None,
                "tag_sensing", "proximity", put=("tag_sensing",), sub=("proximity", "planner", MONITOR),
                qos=QoS(recover=32, why="one per pass: a lost one costs the pass, so recovered"),
                frame="{reader}/odom")
PROXIMITY = KeySpec("proximity", "{prefix}/{robot}/proximity/{part}", "publication", "rfc.proximity", None,
                    "proximity", "localization, planner", put=("proximity",),
                    sub=("localization", "planner", "mocap", MONITOR),
                    qos=QoS(recover=16, why="one per scan: a lost one costs the scan, so recovered"),
                    frame="{reader}/odom")
ESTIMATE = KeySpec("estimate", "{prefix}/{robot}/estimate/{part}", "publication + queryable", "rfc.estimate",
                   "rfc.estimate", "localization", "planner, ros2, anyone", put=("localization", "mocap"),
                   sub=("planner", "ros2", MONITOR, EVALUATION), serve=("localization", "mocap"),
                   get=("planner", OPERATOR, MONITOR, EVALUATION),
                   qos=QoS(recover=16, why="one per scan, the step's input: a lost one costs the scan (and the "
                                         "planner's wait), so recovered"),
                   frame="{robot}/base", reply_frame="{robot}/base")
GRASP = KeySpec("grasp", "{prefix}/{robot}/grasp/{part}", "queryable", "rfc.grasp.request", "rfc.grasp",
                "grasp", "planner", serve=("grasp",), get=("planner", OPERATOR),
                frame="{robot}/base", reply_frame="{robot}/base")
CMD = KeySpec("cmd", "{prefix}/{robot}/cmd", "publication", "rfc.cmd", None,
              "planner", "robot base and arm (world)", put=("planner",), sub=("world", MONITOR),
              qos=QoS(priority="interactive_high", express=True,
                      why="motion: never dropped, ahead of all data, sent at once"),
              frame="{robot}/base")
CMD_STATE = KeySpec("cmd_state", "{prefix}/{robot}/cmd/state", "publication", "rfc.cmd.state", None,
                    "robot (world)", "planner", put=("world",), sub=("planner", MONITOR, EVALUATION),
                    qos=QoS(priority="interactive_high", express=True, recover=16,
                            why="the planner waits on it: never dropped, recovered, ahead of data, sent at once"),
                    frame="{robot}/base")
TASK = KeySpec("task", "{prefix}/{robot}/task", "queryable", "rfc.task", "rfc.task.state", "planner", "user",
               serve=("planner",), get=(OPERATOR, EVALUATION),
               frame="", reply_frame="{robot}/base")
TASK_STATE = KeySpec("task_state", "{prefix}/{robot}/task/state", "publication + queryable", "rfc.task.state",
                     "rfc.task.state", "planner; the router keeps the latest",
                     "user, monitor, localization (reach bound); a restarted planner or localization asks",
                     put=("planner",), sub=("localization", OPERATOR, MONITOR, EVALUATION, ROUTER), serve=(ROUTER,),
                     get=("planner", "localization", OPERATOR, MONITOR, EVALUATION),
                     qos=QoS(priority="interactive_low",
                             why="the kept state a restarted planner resumes from: never dropped, ahead of data"),
                     frame="{robot}/base", reply_frame="{robot}/base")
ESTOP = KeySpec("estop", "{prefix}/{robot}/estop", "publication + queryable", "rfc.estop", "rfc.estop",
                "operator; the router keeps the latest",
                "robot base and arm (world), planner; a restarted planner asks",
                put=(OPERATOR,), sub=("world", "planner", MONITOR, EVALUATION, ROUTER), serve=(ROUTER,),
                get=("planner", MONITOR),
                qos=QoS(priority="real_time", express=True, why="the e-stop: highest priority, sent at once"),
                frame="", reply_frame="")
TRUTH = KeySpec("truth", "{prefix}/sim/truth/{body}", "publication", "rfc.truth", None,
                "world", "evaluation tools only", put=("world",), sub=(EVALUATION, "mocap"),
                qos=QoS(priority="data_low", why="evaluation only: after everything the robots need"),
                frame="world")
SVC_TOKEN = KeySpec("svc_token", "{prefix}/svc/{service}/{instance}", "liveliness token", None, None,
                    "every service", "planner, demo, monitor", serve=SERVICES,
                    get=(*SERVICES, OPERATOR, MONITOR, EVALUATION))
SVC_STATUS = KeySpec("svc_status", "{prefix}/svc/{service}/{instance}/status", "queryable", None, "rfc.status",
                     "every service", "monitor, planner, demo", serve=SERVICES,
                     get=(*SERVICES, OPERATOR, MONITOR, EVALUATION),
                     reply_frame="")

# ROS 2's own keys (rmw_zenoh_cpp's layout, docs/design.md), outside our prefix: the ros2 service's
# topics are /rfcompass/... and /tf on domain {domain}; its entities' liveliness tokens make ROS see them.
ROS2_TOPICS = KeySpec("ros2_topics", "{domain}/rfcompass/**", "publication", None, None, "ros2",
                      "ROS 2 nodes (rmw_zenoh)", put=("ros2",), sub=(OPERATOR, MONITOR),
                      ros_types=("geometry_msgs/msg/PoseWithCovarianceStamped", "nav_msgs/msg/Odometry"))
ROS2_TF = KeySpec("ros2_tf", "{domain}/tf/**", "publication", None, None, "ros2", "ROS 2 nodes (rmw_zenoh)",
                  put=("ros2",), sub=(OPERATOR, MONITOR), ros_types=("tf2_msgs/msg/TFMessage",))
ROS2_TOKEN = KeySpec("ros2_token", "@ros2_lv/{domain}/**", "liveliness token", None, None, "ros2",
                     "ROS 2 graph (ros2 topic list)", serve=("ros2",), get=(OPERATOR, MONITOR))

KEYS: tuple[KeySpec, ...] = (
    CATALOG_ROBOT, CATALOG_PART, CATALOG_GRIPPER, CATALOG_CHANGED,
    SCAN, READS, WHEEL, ODOM, ARM, SWEEP, PROXIMITY, ESTIMATE, GRASP,
    CMD, CMD_STATE, ESTOP, TASK, TASK_STATE, TRUTH, SVC_TOKEN, SVC_STATUS,
    ROS2_TOPICS, ROS2_TF, ROS2_TOKEN,
)

BY_NAME: dict[str, KeySpec] = {k.name: k for k in KEYS}

# Keys whose latest message the router keeps and answers queries with (a Zenoh storage would do
# the same in zenohd): what a restarted service recovers its state from (docs/mesh.md, "State
# after a restart").
KEPT: tuple[KeySpec, ...] = tuple(k for k in KEYS if ROUTER in k.serve)

# Every schema a message on the wire may carry (errors are replies to any queryable).
ERROR_SCHEMA = "rfc.error"


def all_schemas() -> set[str]:
    """Every schema name used by the key table, plus ``rfc.error``."""
    return {s for k in KEYS for s in k.schemas} | {ERROR_SCHEMA}


def identify(key: str, prefix: str = DEFAULT_PREFIX) -> tuple[KeySpec, dict[str, str]] | None:
    """Which row of the table a concrete key belongs to, and its fields (``None`` if none)."""
    for spec in KEYS:
        fields = spec.match(key, prefix)
        if fields is not None:
            # `rfc/catalog/...` would also match `{prefix}/{robot}/...` rows; reserved names decide.
            if any(fields.get(f) in RESERVED for f in ("robot", "reader")):
                continue
            return spec, fields
    return None


def qos_of(key: str, prefix: str = DEFAULT_PREFIX) -> QoS:
    """Publisher options of a concrete key (the table's row; :data:`DEFAULT_QOS` outside the table)."""
    hit = identify(key, prefix)
    return hit[0].qos if hit is not None else DEFAULT_QOS


def markdown_table() -> str:
    """The README's key table, generated from :data:`KEYS`."""
    lines = [
        "| key | kind | schema | producer → consumers | QoS of publications |",
        "|---|---|---|---|---|",
    ]
    for k in KEYS:
        if k.ros_types:
            schema = ", ".join(f"`{t}` (CDR)" for t in k.ros_types)
        elif k.kind == "liveliness token":
            schema = "—"
        elif k.schema and k.reply and k.schema != k.reply:
            schema = f"`{k.schema}` → `{k.reply}`"
        else:
            schema = f"`{k.schema or k.reply}`"
        key = k.template.replace("{prefix}", DEFAULT_PREFIX)
        qos = k.qos.describe() if "publication" in k.kind else "—"
        lines.append(f"| `{key}` | {k.kind} | {schema} | {k.producer} → {k.consumers} | {qos} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown_table())
