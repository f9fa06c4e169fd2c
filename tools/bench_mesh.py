#!/usr/bin/env python3
"""Mesh benchmarks over loopback, every service a separate process; prints tables.

1. Latency from a sweep published to its estimate received (median, p90, p99 over ``--sweeps``
   sweeps, one at a time): router, catalog, proximity and localization run as processes; the
   benchmark publishes sweeps made by the simulator (``rfc.sweep``) and an odometry pose, and
   times each ``rfc.estimate`` on arrival.
2. 50 parts in view of one sweep: a catalog of ``--parts`` extra parts (2 tags each) is imported
   into an SQLite file, the sweep holds all their tags and the robot's, and the time from the
   sweep to the last of the parts' estimates is measured.
3. Resident memory (VmRSS) of every service after one fetch task of the full mesh.

    python tools/bench_mesh.py                 # all three
    python tools/bench_mesh.py --only latency --sweeps 200
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import statistics
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np
import zenoh

from rfcompass.catalog.model import default_catalog
from rfcompass.experiments.tables import cpu_model
from rfcompass.mesh import codec, keys
from rfcompass.mesh.procs import ALL_SERVICES, Mesh, client_config, free_port
from rfcompass.mesh.runtime import LivenessWatch, query
from rfcompass.tag_sensing import SweepConfig, assemble_sweep
from rfcompass.tag_sensing.convert import Group, sweep_body
from rfcompass.world import World
from rfcompass.world.service import fetch_scene, follow_tracks


def machine() -> str:
    from importlib.metadata import version

    return (f"{os.cpu_count()} cores ({cpu_model()}), Python {platform.python_version()}, "
            f"eclipse-zenoh {version('eclipse-zenoh')}")


def make_sweeps(n: int, seed: int = 0) -> list:
    """``n`` sweeps of the fetch scene (robot ~0.5 m from table_leg_3), one SAR pass each."""
    cat = default_catalog()
    out = []
    for i in range(n):
        sc = fetch_scene("small_lab", seed + i, "table_leg_3", 0.5)
        w = World(sc, catalog=cat.to_file_dict())
        track = follow_tracks(w.robot.base2world, sc.room.size, 1)[0]
        p, _ = w.sar_pass(track, pass_id=f"bench{i}")
        out.append(assemble_sweep(p, SweepConfig()))
    return out


class Arrivals:
    """Estimates as they arrive, keyed by sweep id (own thread drains a channel)."""

    def __init__(self, session, keyexpr):
        self.cond = threading.Condition()
        self.t: dict[str, list[float]] = {}
        self.sub = session.declare_subscriber(keyexpr, zenoh.handlers.FifoChannel(100_000))
        self.thread = threading.Thread(target=self._drain, daemon=True)
        self.thread.start()

    def _drain(self):
        for s in self.sub:
            t = time.perf_counter()
            name, _ = codec.peek(s.payload.to_bytes())
            if name != "rfc.estimate":
                continue
            msg = codec.decode(s.payload.to_bytes(), "rfc.estimate")
            with self.cond:
                self.t.setdefault(msg["sweep_id"], []).append(t)
                self.cond.notify_all()

    def wait(self, sweep_id, count, timeout):
        with self.cond:
            ok = self.cond.wait_for(lambda: len(self.t.get(sweep_id, ())) >= count, timeout)
            return self.t.get(sweep_id, []) if ok else None

    def close(self):
        self.sub.undeclare()
        self.thread.join(5)


def publish_odom(session, stamp_ns):
    session.put(keys.ODOM.key(robot="youbot"), codec.encode("rfc.odom", {
        "robot": "youbot", "seq": 1, "pose": {"x": 0.0, "y": 0.0, "yaw": 0.0}, "covariance": np.zeros((3, 3)),
        "travel": 0.0, "moving": False}, frame="youbot/odom", stamp_ns=stamp_ns))


def pct(xs, q):
    return float(np.percentile(np.asarray(xs), q))


def bench_latency(n_sweeps: int, logs: pathlib.Path, method: str) -> dict:
    sweeps = make_sweeps(10)
    ep = f"tcp/127.0.0.1:{free_port()}"
    with Mesh(ep, logs / f"latency-{method}", overrides={"proximity": [f"method={method}"]}) as m:
        m.start(["router", "catalog", "proximity", "localization"])
        with zenoh.open(client_config(ep)) as s, LivenessWatch(s) as live:
            if m.wait_ready(live, ["router", "catalog", "proximity", "localization"], 60):
                raise SystemExit("latency: services did not start")
            arrivals = Arrivals(s, keys.ESTIMATE.pattern(robot="youbot"))
            pub = s.declare_publisher(keys.SWEEP.key(reader="reader"))
            publish_odom(s, time.time_ns())
            r = time_sweeps(pub, arrivals, sweeps, n_sweeps, "latency")
            pub.undeclare()
            arrivals.close()
    return r


def time_sweeps(pub, arrivals: Arrivals, sweeps: list, n_sweeps: int, label: str, timeout: float = 10.0) -> dict:
    """Publish ``n_sweeps`` sweeps one at a time (after 5 that warm up), each timed to its first estimate."""
    lat = []
    for i in range(n_sweeps + 5):
        sw = sweeps[i % len(sweeps)]
        gid = f"lat{i}"
        body = sweep_body(sw, "reader", Group(gid))
        body["sweep_id"] = gid
        payload = codec.encode("rfc.sweep", body, frame=sw.frame, stamp_ns=time.time_ns())
        t0 = time.perf_counter()
        pub.put(payload)
        got = arrivals.wait(gid, 1, timeout)
        if got is None:
            raise SystemExit(f"{label}: no estimate for sweep {i}")
        if i >= 5:  # the first few warm the caches and the connections
            lat.append((got[0] - t0) * 1e3)
    return {"n": len(lat), "median_ms": statistics.median(lat), "p90_ms": pct(lat, 90), "p99_ms": pct(lat, 99),
            "max_ms": max(lat), "bytes": len(payload)}


def many_parts_catalog(n: int) -> dict:
    cat = default_catalog().to_file_dict()
    for k in range(n):
        cat["parts"][f"bench_part_{k}"] = {"description": "benchmark part", "size": [0.4, 0.05], "tags": [
            {"id": "P1", "epc": f"E2801160009{k:05d}00000001", "xy": [-0.19, 0.0]},
            {"id": "P2", "epc": f"E2801160009{k:05d}00000002", "xy": [0.19, 0.0]}]}
    return cat


def bench_parts(n_parts: int, logs: pathlib.Path, repeats: int = 5) -> dict:
    base = make_sweeps(1)[0]
    cat = many_parts_catalog(n_parts)
    robot_epcs = [t["epc"] for t in cat["robots"]["youbot"]["tags"]]
    part_epcs = [t["epc"] for k in range(n_parts) for t in cat["parts"][f"bench_part_{k}"]["tags"]]
    # every part tag gets the channel of one of the real part tags, every robot tag its own
    rows = {e: base.iq[base.epcs.index(e)] for e in base.epcs}
    real_part = [e for e in base.epcs if e not in robot_epcs]
    epcs = [e for e in robot_epcs if e in rows] + part_epcs
    iq = np.vstack([rows[e] if e in rows else rows[real_part[i % len(real_part)]] for i, e in enumerate(epcs)])
    with tempfile.TemporaryDirectory() as tmp:
        cat_file = pathlib.Path(tmp) / "parts.json"
        cat_file.write_text(json.dumps(cat))
        db = pathlib.Path(tmp) / "parts.sqlite"
        subprocess.run([sys.executable, "-m", "rfcompass.cli", "catalog", "import", str(cat_file), "--db", str(db),
                        "--no-seed"], check=True, capture_output=True)
        ep = f"tcp/127.0.0.1:{free_port()}"
        with Mesh(ep, logs / "parts", overrides={"catalog": [f"db={db}"]}) as m:
            m.start(["router", "catalog", "proximity", "localization"])
            with zenoh.open(client_config(ep)) as s, LivenessWatch(s) as live:
                if m.wait_ready(live, ["router", "catalog", "proximity", "localization"], 60):
                    raise SystemExit("parts: services did not start")
                n_known = len(query(s, keys.CATALOG_PART.pattern(), timeout=10))
                arrivals = Arrivals(s, keys.ESTIMATE.pattern(robot="youbot"))
                pub = s.declare_publisher(keys.SWEEP.key(reader="reader"))
                publish_odom(s, time.time_ns())
                times, firsts = [], []
                for r in range(repeats + 1):
                    gid = f"parts{r}"
                    body = sweep_body(base, "reader", Group(gid))
                    body.update(sweep_id=gid, epcs=epcs, iq=iq, reads_per_tag=np.full(len(epcs), 50))
                    payload = codec.encode("rfc.sweep", body, frame=base.frame, stamp_ns=time.time_ns())
                    t0 = time.perf_counter()
                    pub.put(payload)
                    got = arrivals.wait(gid, n_parts, 120.0)
                    if got is None:
                        raise SystemExit(f"parts: only {len(arrivals.t.get(gid, []))} of {n_parts} estimates")
                    if r > 0:
                        times.append((max(got) - t0) * 1e3)
                        firsts.append((min(got) - t0) * 1e3)
                pub.undeclare()
                arrivals.close()
    return {"parts": n_parts, "tags": len(epcs), "catalog_parts": n_known, "repeats": repeats,
            "first_ms": statistics.median(firsts), "last_ms": statistics.median(times),
            "per_part_ms": statistics.median(times) / n_parts, "bytes": len(payload)}


def rss_kib(pid: int) -> int | None:
    try:
        for line in pathlib.Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def bench_memory(logs: pathlib.Path) -> dict:
    ep = f"tcp/127.0.0.1:{free_port()}"
    names = ["router", *ALL_SERVICES]
    with Mesh(ep, logs / "memory", overrides={"world": ["distance=2.0"],
                                               "planner": ['fetch={"max_scans": 12}']}) as m:
        m.start(names)
        with zenoh.open(client_config(ep)) as s, LivenessWatch(s) as live:
            if m.wait_ready(live, names, 60):
                raise SystemExit("memory: services did not start")
            idle = {n: rss_kib(m.procs[n].pid) for n in names}
            done = threading.Event()
            sub = s.declare_subscriber(keys.TASK_STATE.key(robot="youbot"), lambda smp: done.set()
                                       if b"finished" in smp.payload.to_bytes() else None)
            query(s, keys.TASK.key(robot="youbot"), schema="rfc.task",
                  body={"task_id": "mem", "action": "fetch", "part": "table_leg_3"}, timeout=10)
            done.wait(120)
            sub.undeclare()
            after = {n: rss_kib(m.procs[n].pid) for n in names}
    return {n: {"idle_mib": idle[n] / 1024, "after_task_mib": after[n] / 1024} for n in names}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=["latency", "parts", "memory"])
    ap.add_argument("--sweeps", type=int, default=200)
    ap.add_argument("--parts", type=int, default=50)
    ap.add_argument("--methods", nargs="+", default=["sar_dtw", "phase_along"],
                    help="proximity methods to time (the service's default is sar_dtw)")
    ap.add_argument("--logs", default=None, help="folder for the services' logs (default: a temporary one)")
    args = ap.parse_args()
    print(f"machine: {machine()}")
    print(f"command: python tools/bench_mesh.py {' '.join(sys.argv[1:])}".rstrip())
    with tempfile.TemporaryDirectory() as tmp:
        logs = pathlib.Path(args.logs or tmp)
        if args.only in (None, "latency"):
            print(f"\nsweep → estimate, loopback, {args.sweeps} sweeps one at a time (2 part tags x 9 robot tags, "
                  "3-move window; target: median ≤ 20 ms)")
            print("| proximity method | sweep size | median | p90 | p99 | max |\n|---|---|---|---|---|---|")
            for method in args.methods:
                r = bench_latency(args.sweeps, logs, method)
                print(f"| {method} | {r['bytes'] / 1024:.0f} KiB | {r['median_ms']:.1f} ms | {r['p90_ms']:.1f} ms | "
                      f"{r['p99_ms']:.1f} ms | {r['max_ms']:.1f} ms |", flush=True)
        if args.only in (None, "parts"):
            r = bench_parts(args.parts, logs)
            print(f"\n{r['parts']} parts in view of one sweep ({r['tags']} tags, {r['bytes'] / 1024:.0f} KiB; catalog "
                  f"answers {r['catalog_parts']} parts), median of {r['repeats']}")
            print("| first estimate | last estimate | per part |\n|---|---|---|")
            print(f"| {r['first_ms']:.0f} ms | {r['last_ms']:.0f} ms | {r['per_part_ms']:.1f} ms |")
        if args.only in (None, "memory"):
            r = bench_memory(logs)
            print("\nresident memory (VmRSS) per service process")
            print("| service | idle | after one fetch task |\n|---|---|---|")
            for n, v in r.items():
                print(f"| {n} | {v['idle_mib']:.0f} MiB | {v['after_task_mib']:.0f} MiB |")
            total = sum(v["after_task_mib"] for v in r.values())
            print(f"| total | | {total:.0f} MiB |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
