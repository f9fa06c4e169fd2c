#!/usr/bin/env python3
"""What the security costs, over loopback, every service a separate process; prints tables.

1. Latency from a sweep published to its estimate received (as ``tools/bench_mesh.py --only
   latency``: router, catalog, proximity, localization; ``--sweeps`` simulator sweeps one at a
   time), in the same run over three set-ups: ``tcp/`` with the services as peers (the open
   default), ``tcp/`` with the services as clients of the router (the secure layout without its
   crypto), and ``tls/`` with mutual TLS, every service its host's identity and the router's
   access control generated from the key table. Ratios against the first two.
2. E-stop wall-clock latency: the world (``motion_pace = 1``: motions take their real time) is
   given a base move, an operator's e-stop is put ``--estop-delay`` s after the move started,
   and the time is taken from that put to the ``stopped`` command state arriving (round trip),
   next to what the world reports (from the e-stop's stamp to the stop, one way; and the stop in
   its own clock). Over ``tcp/`` and ``tls/`` + ACL.

    python tools/bench_secure.py
    python tools/bench_secure.py --sweeps 100 --stops 10
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import sys
import tempfile
import threading
import time

import numpy as np
import zenoh

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from bench_mesh import Arrivals, machine, make_sweeps, time_sweeps

from rfcompass.mesh import codec, keys
from rfcompass.mesh.procs import Mesh, client_config, free_port
from rfcompass.mesh.runtime import LivenessWatch, statuses
from rfcompass.secure import local

SETUPS = ("tcp peers", "tcp clients", "tls + ACL")
LOCALIZATION = ["fusion=window", 'engine={"estimator": "comparisons"}']


class Setup:
    """A mesh in one of :data:`SETUPS` and a way to open the benchmark's sessions as an identity."""

    def __init__(self, name: str, logs: pathlib.Path, tmp: pathlib.Path, overrides: dict):
        self.name = name
        secure = name == "tls + ACL"
        self.sec = local.make(tmp / f"certs-{len(list(tmp.iterdir()))}") if secure else None
        self.ep = f"{'tls' if secure else 'tcp'}/127.0.0.1:{free_port()}"
        ov = dict(overrides)
        if secure:
            ov["router"] = [f"acl={self.sec.acl}"]
        self.mesh = Mesh(self.ep, logs / name.replace(" ", "_").replace("+", "plus"), overrides=ov,
                         certs=str(self.sec.certs) if secure else None,
                         identities=self.sec.identities if secure else {},
                         mode="peer" if name == "tcp peers" else "client")

    def session(self, identity: str):
        if self.sec is None:
            return zenoh.open(client_config(self.ep))
        return zenoh.open(client_config(self.ep, certs=self.sec.certs, identity=identity))


def wait_matching(*pubs, timeout: float = 10.0) -> None:
    """Until every publisher knows a subscriber (a fresh client learns of them shortly after it opens)."""
    end = time.monotonic() + timeout
    while not all(p.matching_status for p in pubs):
        if time.monotonic() > end:
            raise SystemExit("no subscriber for the benchmark's publications")
        time.sleep(0.01)


def bench_latency(setup: Setup, n_sweeps: int, sweeps: list) -> dict:
    names = ["router", "catalog", "proximity", "localization"]
    with setup.mesh as m:
        m.start(names)
        # a reader host publishes the sweeps, the robot host the odometry, an evaluation side listens
        with setup.session("evaluation") as s, setup.session("reader") as rd, setup.session("robot") as rb, \
                LivenessWatch(s) as live:
            problem = m.wait_ready(live, names, 90)
            if problem:
                raise SystemExit(f"latency ({setup.name}): services did not start: {problem}")
            arrivals = Arrivals(s, keys.ESTIMATE.pattern(robot="youbot"))
            pub = rd.declare_publisher(keys.SWEEP.key(reader="reader"), **keys.SWEEP.qos.zenoh_options())
            odom = rb.declare_publisher(keys.ODOM.key(robot="youbot"), **keys.ODOM.qos.zenoh_options())
            wait_matching(pub, odom)
            odom.put(codec.encode("rfc.odom", {
                "robot": "youbot", "seq": 1, "pose": {"x": 0.0, "y": 0.0, "yaw": 0.0},
                "covariance": np.zeros((3, 3)), "travel": 0.0, "moving": False}, frame="youbot/odom"))
            r = time_sweeps(pub, arrivals, sweeps, n_sweeps, f"latency ({setup.name})", timeout=20.0)
            pub.undeclare()
            arrivals.close()
    return r


class CmdStates:
    def __init__(self, session):
        self.cond = threading.Condition()
        self.seen: list[tuple[float, dict]] = []
        self.sub = session.declare_subscriber(keys.CMD_STATE.key(robot="youbot"), self._add)

    def _add(self, sample):
        t = time.perf_counter()
        b = codec.decode(sample.payload.to_bytes(), "rfc.cmd.state").body
        with self.cond:
            self.seen.append((t, b))
            self.cond.notify_all()

    def wait(self, cmd_id: str, states: tuple[str, ...], timeout: float):
        with self.cond:
            def hit():
                return next(((t, b) for t, b in self.seen if b["cmd_id"] == cmd_id and b["state"] in states), None)
            self.cond.wait_for(lambda: hit() is not None, timeout)
            return hit()


def bench_estop(setup: Setup, n_stops: int, delay: float) -> dict:
    names = ["router", "catalog", "world"]
    rows = []
    with setup.mesh as m:
        m.start(names)
        # the planner's host sends the moves (and holds a planner token: the world's dead man wants
        # one); an operator sends the e-stops
        with setup.session("workstation") as ws, setup.session("operator") as op, LivenessWatch(ws) as live:
            problem = m.wait_ready(live, names, 90)
            if problem:
                raise SystemExit(f"e-stop ({setup.name}): services did not start: {problem}")
            token = ws.liveliness().declare_token(keys.SVC_TOKEN.key(service="planner", instance="bench"))
            states = CmdStates(ws)
            cmd_pub = ws.declare_publisher(keys.CMD.key(robot="youbot"), **keys.CMD.qos.zenoh_options())
            stop_pub = op.declare_publisher(keys.ESTOP.key(robot="youbot"), **keys.ESTOP.qos.zenoh_options())
            wait_matching(cmd_pub, stop_pub)
            for i in range(n_stops):
                cmd_id = f"bench-{i}"
                sign = 1 if i % 2 == 0 else -1  # to and fro: the base stays in the room
                cmd_pub.put(codec.encode("rfc.cmd", {
                    "cmd_id": cmd_id, "robot": "youbot", "task_id": "bench", "seq": i + 1, "action": "move_base",
                    "target": {"x": 0.3 * sign, "y": 0.0, "yaw": 0.0}}, frame="youbot/base"))
                if states.wait(cmd_id, ("accepted",), 20) is None:
                    raise SystemExit(f"e-stop ({setup.name}): move {i} was not accepted")
                time.sleep(delay)  # into the motion (0.3 m at 0.3 m/s: 1 s)
                t0 = time.perf_counter()
                stop_pub.put(codec.encode("rfc.estop", {"estop_id": f"e{i}", "robot": "youbot", "action": "stop",
                                                        "reason": "bench"}, frame=""))
                got = states.wait(cmd_id, ("stopped", "done"), 20)
                if got is None or got[1]["state"] != "stopped":
                    raise SystemExit(f"e-stop ({setup.name}): move {i} was not stopped: {got}")
                world = statuses(ws, service="world", timeout=3.0)["world/main"]["extra"]["last_estop"]
                rows.append(((got[0] - t0) * 1e3, world["wall_latency_s"] * 1e3, world["sim_latency_s"] * 1e3))
                stop_pub.put(codec.encode("rfc.estop", {"estop_id": f"r{i}", "robot": "youbot", "action": "release",
                                                        "reason": "bench"}, frame=""))
                end = time.monotonic() + 10
                while time.monotonic() < end:
                    g = statuses(ws, service="world", timeout=3.0)["world/main"]["extra"]["guard"]
                    if not g["estop"]:
                        break
                    time.sleep(0.02)
            token.undeclare()
    rt, one, sim = (np.array(c) for c in zip(*rows, strict=True))
    return {"n": len(rows), "round_trip_ms": (statistics.median(rt), rt.max()),
            "one_way_ms": (statistics.median(one), one.max()), "sim_ms": (statistics.median(sim), sim.max())}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=["latency", "estop"])
    ap.add_argument("--sweeps", type=int, default=200)
    ap.add_argument("--stops", type=int, default=20)
    ap.add_argument("--estop-delay", type=float, default=0.4, help="seconds into the motion the e-stop is sent")
    ap.add_argument("--method", default="sar_dtw", help="proximity method of the latency run (default sar_dtw)")
    args = ap.parse_args()
    print(f"machine: {machine()}")
    print(f"command: python tools/bench_secure.py {' '.join(sys.argv[1:])}".rstrip())
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        logs = tmp / "logs"
        logs.mkdir()
        certs = tmp / "sec"
        certs.mkdir()
        if args.only in (None, "latency"):
            sweeps = make_sweeps(10)
            print(f"\nsweep → estimate, loopback, {args.sweeps} sweeps one at a time (proximity {args.method}, "
                  "localization: comparisons over a 3-move window, 2 part tags x 9 robot tags)")
            print("| set-up | median | p90 | p99 | max | median / tcp peers | median / tcp clients |")
            print("|---|---|---|---|---|---|---|")
            base = {}
            for name in SETUPS:
                # the paper's localization (comparisons, a 3-move window) keeps each estimate's work
                # small and the same (the ranges fit of sar_dtw's unitless proximities, or task fusion
                # carrying every sweep before, would hide the transport's share)
                r = bench_latency(Setup(name, logs, certs, {"proximity": [f"method={args.method}"],
                                                            "localization": LOCALIZATION}), args.sweeps, sweeps)
                base[name] = r["median_ms"]
                ratios = [f"{r['median_ms'] / base[b]:.2f}" if b in base else "" for b in SETUPS[:2]]
                print(f"| {name} | {r['median_ms']:.1f} ms | {r['p90_ms']:.1f} ms | {r['p99_ms']:.1f} ms | "
                      f"{r['max_ms']:.1f} ms | {ratios[0]} | {ratios[1]} |", flush=True)
        if args.only in (None, "estop"):
            print(f"\ne-stop {args.estop_delay:g} s into a base move (world motion_pace 1), {args.stops} stops: "
                  "median / max")
            print("| set-up | put → 'stopped' received (round trip) | e-stop stamp → stop, world (one way) | "
                  "stop in the world's clock |\n|---|---|---|---|")
            for name in ("tcp peers", "tls + ACL"):
                r = bench_estop(Setup(name, logs, certs, {"world": ["motion_pace=1.0", "seed=1", "distance=2.0"]}),
                                args.stops, args.estop_delay)
                print(f"| {name} | {r['round_trip_ms'][0]:.1f} / {r['round_trip_ms'][1]:.1f} ms | "
                      f"{r['one_way_ms'][0]:.1f} / {r['one_way_ms'][1]:.1f} ms | "
                      f"{r['sim_ms'][0]:.1f} / {r['sim_ms'][1]:.1f} ms |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
