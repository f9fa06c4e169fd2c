"""A minimal odometry stage written from the wire contract alone (docs/wire.md).

It imports nothing from ``rfcompass``: only ``zenoh``, ``msgpack``, ``jsonschema`` and the JSON
Schemas that ``rfcompass schemas export DIR`` writes. It does what ``rfcompass run odometry``
does — wheel increments in on ``{prefix}/{robot}/wheel`` (``rfc.wheel``), the base pose with its
covariance out on ``{prefix}/{robot}/odom`` (``rfc.odom``) after every wheel message and again
every ``--republish`` seconds, a liveliness token and a status queryable — and refuses bad input
as the contract says. It passes ``rfcompass conformance odometry`` and the demo grasps with it::

    rfcompass schemas export /tmp/rfc-schemas
    python tools/minimal_odometry.py --schemas /tmp/rfc-schemas --connect tcp/127.0.0.1:7447
    rfcompass demo --replace odometry="python tools/minimal_odometry.py --schemas /tmp/rfc-schemas"

The covariance follows the same first-order propagation with the same slip model as ours
(standard deviations ``trans·d`` on x and y, ``rot·|dyaw| + rot_per_m·d`` on yaw).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import pathlib
import queue
import signal
import socket
import struct
import sys
import threading
import time

import jsonschema
import msgpack
import zenoh

SOFTWARE = "minimal-odometry 1"


# -- schemas (the exported files: $refs name sibling files) ------------------------------------

def load_schemas(folder: pathlib.Path) -> dict[str, dict]:
    """file name -> schema, every ``$ref`` inlined (so that no resolver is needed)."""
    docs = {p.name: json.loads(p.read_text(encoding="utf-8")) for p in folder.glob("*.json")}
    if not docs:
        raise SystemExit(f"no schema files in {folder}: run 'rfcompass schemas export {folder}' first")

    def resolve(node, here: str):
        if isinstance(node, list):
            return [resolve(x, here) for x in node]
        if not isinstance(node, dict):
            return node
        out = {k: resolve(v, here) for k, v in node.items() if k != "$ref"}
        if "$ref" in node:
            target, _, frag = node["$ref"].partition("#")
            target = target or here
            sub = docs[target]
            for part in [p for p in frag.split("/") if p]:
                sub = sub[part]
            out = {"allOf": [resolve(sub, target)], **out}
        return out

    return {name: resolve(doc, name) for name, doc in docs.items()}


class Refused(Exception):
    """A bad input: ``code`` as in rfc.error."""

    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code = code


def array(dtype: str, shape: list[int], values: list) -> dict:
    fmt = {"<f8": "d", "<i8": "q"}[dtype]
    return {"dtype": dtype, "shape": shape, "data": struct.pack(f"<{len(values)}{fmt}", *values)}


def unarray(a: dict) -> list:
    fmt = {"<f8": "d", "<i8": "q"}[a["dtype"]]
    n = len(a["data"]) // struct.calcsize(fmt)
    if n != math.prod(a["shape"]):
        raise Refused("shape", f"shape {a['shape']} of {a['dtype']} needs {math.prod(a['shape'])} items, got {n}")
    return list(struct.unpack(f"<{n}{fmt}", a["data"]))


def wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def matmul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def transpose(a):
    return [[a[j][i] for j in range(3)] for i in range(3)]


class MinimalOdometry:
    def __init__(self, args, schemas: dict[str, dict]):
        self.a = args
        self.validators = {n: jsonschema.Draft202012Validator(d) for n, d in schemas.items()}
        self.wheel_key = f"{args.prefix}/{args.robot}/wheel"
        self.odom_key = f"{args.prefix}/{args.robot}/odom"
        self.status_key = f"{args.prefix}/svc/odometry/{args.instance}/status"
        self.token_key = f"{args.prefix}/svc/odometry/{args.instance}"
        self.x = self.y = self.yaw = 0.0
        self.cov = [[0.0] * 3 for _ in range(3)]
        self.travel = 0.0
        self.stamp = 0
        self.seq = 0
        self.started = False
        self.moving = False
        self.t0 = time.monotonic()
        self.started_ns = time.time_ns()
        self.counters = dict.fromkeys(("in", "out", "rejected", "errors", "dropped", "queries"), 0)
        self.keys = {self.wheel_key: {"in": 0, "out": 0, "rejected": 0}, self.odom_key: {"in": 0, "out": 0,
                                                                                          "rejected": 0}}
        self.last_error = None
        self.last_error_ns = None
        self.last_log = 0.0

    def check(self, msg: dict, schema: str) -> None:
        v = self.validators.get(f"{schema}.v{msg.get('version')}.json")
        error = next(iter(v.iter_errors(msg)), None) if v else None
        if error is not None:
            raise Refused("schema", f"{schema}: {error.message}")

    # -- input -----------------------------------------------------------------------------
    def on_wheel(self, payload: bytes) -> None:
        try:
            msg = msgpack.unpackb(payload, raw=False, strict_map_key=True)
        except Exception as exc:
            raise Refused("msgpack", f"payload is not msgpack ({type(exc).__name__})") from exc
        if not isinstance(msg, dict) or not isinstance(msg.get("schema"), str) or type(msg.get("version")) is not int:
            raise Refused("envelope", "not a message map with a schema and a version")
        if msg["schema"] != "rfc.wheel":
            raise Refused("unexpected", f"expected rfc.wheel, got {msg['schema']}")
        if msg["version"] != 1:
            raise Refused("version", f"rfc.wheel version {msg['version']} is not supported here (supported: [1])")
        self.check(msg, "rfc.wheel")
        if msg["robot"] != self.a.robot:
            raise Refused("unknown_robot", f"wheel message for {msg['robot']!r}; this integrates {self.a.robot!r}")
        t = unarray(msg["t_ns"])
        d = unarray(msg["delta"])
        rows = [d[i:i + 3] for i in range(0, len(d), 3)]
        if not all(math.isfinite(v) for v in d):
            raise Refused("nonfinite", "delta has NaN or infinite values")
        if len(t) != len(rows) or not t:
            raise Refused("shape", f"t_ns has {len(t)} samples, delta {len(rows)}")
        if any(b < a for a, b in itertools.pairwise(t)) or (self.started and t[0] < self.stamp):
            raise Refused("geometry", "wheel samples go back in time")
        if any(math.hypot(dx, dy) > self.a.max_step or abs(dyaw) > math.pi for dx, dy, dyaw in rows):
            raise Refused("geometry", f"an increment moves more than {self.a.max_step} m or turns more than π")
        for ti, (dx, dy, dyaw) in zip(t, rows, strict=True):
            self.integrate(ti, dx, dy, dyaw)
        self.started = True
        self.moving = any(dx or dy or dyaw for dx, dy, dyaw in rows)
        self.publish()

    def integrate(self, stamp: int, dx: float, dy: float, dyaw: float) -> None:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        F = [[1.0, 0.0, -s * dx - c * dy], [0.0, 1.0, c * dx - s * dy], [0.0, 0.0, 1.0]]
        G = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        d = math.hypot(dx, dy)
        st = self.a.trans_sigma * d
        sr = self.a.rot_sigma * abs(dyaw) + self.a.rot_per_m_sigma * d
        Q = [[st * st, 0.0, 0.0], [0.0, st * st, 0.0], [0.0, 0.0, sr * sr]]
        A = matmul(matmul(F, self.cov), transpose(F))
        B = matmul(matmul(G, Q), transpose(G))
        self.cov = [[A[i][j] + B[i][j] for j in range(3)] for i in range(3)]
        self.x, self.y = dx * c + dy * -s + self.x, dx * s + dy * c + self.y
        self.yaw = wrap(self.yaw + dyaw)
        self.travel += d
        self.stamp = int(stamp)
        self.seq += 1

    # -- output ----------------------------------------------------------------------------
    def odom(self) -> dict:
        return {"schema": "rfc.odom", "version": 1, "stamp_ns": self.stamp, "frame": f"{self.a.robot}/odom",
                "robot": self.a.robot, "seq": self.seq, "pose": {"x": self.x, "y": self.y, "yaw": self.yaw},
                "covariance": array("<f8", [3, 3], [v for r in self.cov for v in r]), "travel": self.travel,
                "moving": self.moving}

    def publish(self) -> None:
        if not self.started:
            return
        msg = self.odom()
        self.check(msg, "rfc.odom")
        self.pub.put(msgpack.packb(msg, use_bin_type=True))
        self.counters["out"] += 1
        self.keys[self.odom_key]["out"] += 1

    def status(self) -> bytes:
        msg = {"schema": "rfc.status", "version": 1, "stamp_ns": time.time_ns(), "frame": "", "service": "odometry",
               "instance": self.a.instance, "software": SOFTWARE,
               "schemas": ["rfc.odom.v1", "rfc.status.v1", "rfc.wheel.v1"], "pid": os.getpid(),
               "host": socket.gethostname(), "started_ns": self.started_ns,
               "uptime_s": round(time.monotonic() - self.t0, 3), "ready": True, "state": "ok",
               "counters": dict(self.counters), "keys": {k: dict(v) for k, v in self.keys.items()},
               "last_error": self.last_error, "last_error_ns": self.last_error_ns,
               "extra": {"seq": self.seq, "travel": round(self.travel, 4)}}
        self.check(msg, "rfc.status")
        return msgpack.packb(msg, use_bin_type=True)

    def reject(self, exc: Refused) -> None:
        self.counters["rejected"] += 1
        self.keys[self.wheel_key]["rejected"] += 1
        self.last_error = f"rejected on {self.wheel_key}: {exc.code}: {exc}"[:500]
        self.last_error_ns = time.time_ns()
        if time.monotonic() - self.last_log >= 1.0:  # one line a second, whatever arrives
            print(f"minimal-odometry: {self.last_error}", file=sys.stderr, flush=True)
            self.last_log = time.monotonic()

    # -- loop ------------------------------------------------------------------------------
    def run(self, conf: zenoh.Config) -> int:
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        inbox: queue.Queue = queue.Queue(maxsize=10000)

        def hand_over(event) -> None:  # Zenoh threads only hand the event over
            try:
                inbox.put_nowait(event)
            except queue.Full:
                self.counters["dropped"] += 1

        with zenoh.open(conf) as session:
            enc = zenoh.Encoding("application/msgpack")
            self.pub = session.declare_publisher(self.odom_key, encoding=enc.with_schema("rfc.odom.v1"),
                                                 congestion_control=zenoh.CongestionControl.DROP,
                                                 priority=zenoh.Priority.DATA_HIGH)
            sub = session.declare_subscriber(self.wheel_key, lambda s: hand_over(("wheel", s.payload.to_bytes())))
            qbl = session.declare_queryable(self.status_key, lambda q: hand_over(("status", q)))
            token = session.liveliness().declare_token(self.token_key)
            print(f"minimal-odometry: ready ({self.token_key})", file=sys.stderr, flush=True)
            next_republish = time.monotonic() + self.a.republish
            while not stop.is_set():
                try:
                    kind, item = inbox.get(timeout=max(0.0, min(0.1, next_republish - time.monotonic())))
                except queue.Empty:
                    kind = None
                if kind == "wheel":
                    self.counters["in"] += 1
                    self.keys[self.wheel_key]["in"] += 1
                    try:
                        self.on_wheel(item)
                    except Refused as exc:
                        self.reject(exc)
                    except Exception as exc:  # our own bug: counted, and the loop goes on
                        self.counters["errors"] += 1
                        self.last_error = f"{type(exc).__name__}: {exc}"
                elif kind == "status":
                    self.counters["queries"] += 1
                    with item:
                        if item.payload is not None and len(item.payload.to_bytes()):
                            err = {"schema": "rfc.error", "version": 1, "stamp_ns": time.time_ns(), "frame": "",
                                   "code": "bad_request", "message": "the status query takes no payload",
                                   "service": "odometry", "key": self.status_key}
                            item.reply_err(msgpack.packb(err, use_bin_type=True), encoding=enc.with_schema(
                                "rfc.error.v1"))
                        else:
                            item.reply(self.status_key, self.status(), encoding=enc.with_schema("rfc.status.v1"))
                if time.monotonic() >= next_republish:
                    self.publish()
                    next_republish = time.monotonic() + self.a.republish
            token.undeclare()
            qbl.undeclare()
            sub.undeclare()
            self.pub.undeclare()
        return 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--schemas", required=True, type=pathlib.Path, help="folder of 'rfcompass schemas export'")
    p.add_argument("--connect", action="append", default=[], help="router endpoint (repeatable)")
    p.add_argument("--prefix", default="rfc")
    p.add_argument("--robot", default="youbot")
    p.add_argument("--instance", default="main")
    p.add_argument("--republish", type=float, default=0.5, help="seconds between repeats of the last pose")
    p.add_argument("--max-step", type=float, default=1.0, help="largest believable increment, metres")
    p.add_argument("--trans-sigma", type=float, default=0.02)
    p.add_argument("--rot-sigma", type=float, default=0.02)
    p.add_argument("--rot-per-m-sigma", type=float, default=math.radians(0.5))
    args = p.parse_args()
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("connect/endpoints", json.dumps(args.connect or ["tcp/127.0.0.1:7447"]))
    conf.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    # start before the router is up and keep trying (processes may start in any order)
    conf.insert_json5("connect/exit_on_failure", json.dumps({"router": False, "peer": False, "client": True}))
    conf.insert_json5("connect/retry", json.dumps({"period_init_ms": 100, "period_max_ms": 1000,
                                                    "period_increase_factor": 2}))
    return MinimalOdometry(args, load_schemas(args.schemas)).run(conf)


if __name__ == "__main__":
    raise SystemExit(main())
