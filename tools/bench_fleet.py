#!/usr/bin/env python3
"""One deployment, one then two robots fetching at the same time: latency, traffic, isolation.

    python tools/bench_fleet.py                  # one robot, then two; prints the table
    python tools/bench_fleet.py --robots 1,2,3   # up to as many cells as the machine carries

A *cell* is one robot's stages: its world (in simulation: its own room, its manipulator and its
reader robot), tag_sensing, odometry, proximity, localization, grasp and planner, all under one
instance name (``main``, ``cell2``, ...), the robot and reader named ``youbot``/``reader``,
``youbot2``/``reader2``, ... — the key layout (``{prefix}/{robot}/...``, ``{prefix}/{reader}/...``)
keeps each cell's traffic on its own keys; the planner's ``requires`` and the world's dead man
count only their cell's tokens (``cell`` setting). One router and one catalog (with a robot entry
per cell, its own EPCs) serve every cell. Every cell's world is its own room, the same one
(small_lab, seed 2, the part 2 m away): the same task side by side. Only the first cell's world
publishes the truth (evaluation only; parts of the same name would share its keys).

For every cell count it reports the sweep → estimate latency (from the last sweep of a scan
arriving at this tool to its estimate arriving, p50/p99 over every scan of every task), the
messages per second under the prefix while the tasks run, the tasks grasped, and checks that no
message of one cell reached another's: every estimate, proximity and command of a robot came
from its own reader's sweeps and its own task. The ideal world (this is about the wire), the
machine's load as it is: say it when you report.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter, defaultdict

import zenoh

from rfcompass.mesh import codec, keys
from rfcompass.mesh.procs import Mesh, client_config, free_port
from rfcompass.mesh.runtime import LivenessWatch, query, statuses

CELL_SERVICES = ("world", "tag_sensing", "odometry", "proximity", "localization", "grasp", "planner")
PART = "table_leg_3"  # every cell the same room, seed and part: the same task, side by side


def cell_names(i: int) -> dict:
    """Instance, robot and reader names of cell ``i`` (1-based)."""
    if i == 1:
        return {"instance": "main", "robot": "youbot", "reader": "reader"}
    return {"instance": f"cell{i}", "robot": f"youbot{i}", "reader": f"reader{i}"}


def fleet_catalog(n: int) -> dict:
    """The default catalog with robots ``youbot2`` … ``youbotN``: the youBot with EPCs of their own."""
    cat = json.loads((pathlib.Path(__file__).resolve().parents[1] / "services" / "catalog" /
                      "default_catalog.json").read_text())
    base = cat["robots"]["youbot"]
    for i in range(2, n + 1):
        r = json.loads(json.dumps(base))
        for t in r["tags"]:
            t["epc"] = t["epc"][:12] + f"{i:04d}" + t["epc"][16:]
        r["description"] = f"{base['description']} (cell {i})"
        cat["robots"][f"youbot{i}"] = r
    return cat


class Traffic:
    """Everything under the prefix while the tasks run: counts, sweep and estimate arrivals."""

    def __init__(self, session, prefix: str = keys.DEFAULT_PREFIX):
        self.lock = threading.Lock()
        self.count = 0
        self.t_first = self.t_last = None
        self.sweep_seen: dict[str, float] = {}  # group -> arrival of its last sweep
        self.estimate_seen: dict[tuple[str, str], float] = {}  # (robot, sweep_id) -> first arrival
        self.crossed: list[str] = []
        self.states: dict[str, list[dict]] = defaultdict(list)
        self.by_robot: Counter = Counter()
        self.prefix = prefix
        self.sub = session.declare_subscriber(f"{prefix}/**", zenoh.handlers.FifoChannel(200_000))
        self.thread = threading.Thread(target=self._drain, daemon=True)
        self.thread.start()

    def _drain(self) -> None:
        for s in self.sub:
            now = time.monotonic()
            key = str(s.key_expr)
            try:
                msg = codec.decode(s.payload.to_bytes())
            except codec.WireError:
                continue
            hit = keys.identify(key, self.prefix)
            with self.lock:
                self.count += 1
                self.t_first = self.t_first or now
                self.t_last = now
                if hit is None:
                    continue
                spec, fields = hit
                self._check(spec, fields, msg, now)

    def _check(self, spec, fields, msg, now) -> None:
        robot, reader = fields.get("robot"), fields.get("reader")
        if robot:
            self.by_robot[robot] += 1
        if spec is keys.SWEEP:
            self.sweep_seen[msg["group"]] = now
            if not msg["group"].startswith(f"{reader}-"):
                self.crossed.append(f"sweep of group {msg['group']} on {reader}'s key")
        elif spec in (keys.ESTIMATE, keys.PROXIMITY):
            sid = msg["sweep_id"]
            own = "reader" if robot == "youbot" else robot.replace("youbot", "reader")
            if not sid.startswith(f"{own}-"):
                self.crossed.append(f"{spec.name} of {robot} from sweep {sid} (not {own}'s)")
            if spec is keys.ESTIMATE:
                self.estimate_seen.setdefault((robot, sid), now)
        elif spec is keys.CMD:
            if msg["robot"] != robot:
                self.crossed.append(f"command for {msg['robot']} on {robot}'s key")
        elif spec is keys.TASK_STATE:
            self.states[robot].append(msg.body)

    def latencies(self) -> list[float]:
        with self.lock:
            return [t - self.sweep_seen[sid] for (_r, sid), t in self.estimate_seen.items() if sid in self.sweep_seen]

    def close(self) -> None:
        self.sub.undeclare()
        self.thread.join(5)


def run_cells(n: int, logs: pathlib.Path, timeout: float) -> dict:
    ep = f"tcp/127.0.0.1:{free_port()}"
    with tempfile.TemporaryDirectory(prefix="rfc-fleet-") as tmp:
        cat_file, db = pathlib.Path(tmp) / "fleet.json", pathlib.Path(tmp) / "fleet.sqlite"
        cat_file.write_text(json.dumps(fleet_catalog(n)))
        subprocess.run([sys.executable, "-m", "rfcompass.cli", "catalog", "import", str(cat_file), "--db", str(db),
                        "--no-seed"], check=True, capture_output=True)
        argvs, names = {}, ["router", "catalog"]
        for i in range(1, n + 1):
            c = cell_names(i)
            for svc in CELL_SERVICES:
                sets = [f"instance={c['instance']}", f"robot={c['robot']}", f"reader={c['reader']}"]
                if svc == "world":
                    sets += ["ideal=true", "seed=2", "distance=2.0", f"part={PART}",
                             f"cell={c['instance']}", f"publish_truth={'true' if i == 1 else 'false'}"]
                if svc == "planner":
                    sets += [f"cell={c['instance']}", 'fetch={"max_scans": 40}']
                name = svc if i == 1 else f"{svc}@{c['instance']}"
                argvs[name] = [sys.executable, "-m", "rfcompass.cli", "run", svc, "--mode", "peer", "--connect", ep,
                               "--listen", "tcp/127.0.0.1:0", *(a for kv in sets for a in ("--set", kv))]
                names.append(name)
        mesh = Mesh(ep, logs / f"cells{n}", overrides={"catalog": [f"db={db}"]}, argvs=argvs)
        with mesh, zenoh.open(client_config(ep)) as session, LivenessWatch(session) as live:
            mesh.start(names)
            want = {cell_names(i)["instance"] for i in range(1, n + 1)}
            ok = live.wait(lambda s: all(want <= s.get(svc, set()) for svc in CELL_SERVICES) and "catalog" in s,
                           120)
            if not ok:
                raise SystemExit(f"{n} cells: services did not start: {live.services()}")
            traffic = Traffic(session)
            t0 = time.monotonic()
            tasks = {}
            for i in range(1, n + 1):
                c = cell_names(i)
                task_id = f"fleet-{c['robot']}"
                r = query(session, keys.TASK.key(robot=c["robot"]), schema="rfc.task",
                          body={"task_id": task_id, "action": "fetch", "part": PART},
                          expect="rfc.task.state", timeout=10)
                assert r and r[0].ok, r[0].describe() if r else "no reply"
                tasks[c["robot"]] = task_id
            finals: dict[str, dict] = {}
            while len(finals) < n and time.monotonic() - t0 < timeout:
                time.sleep(0.5)
                with traffic.lock:
                    for robot, states in traffic.states.items():
                        for b in states:
                            if b["event"] == "finished" and b["task_id"] == tasks.get(robot):
                                finals[robot] = b
            wall = time.monotonic() - t0
            stats = statuses(session, timeout=5.0)
            traffic.close()
    guards = {k: v["extra"].get("guard", {}) for k, v in stats.items() if k.startswith("world/")}
    lat = sorted(traffic.latencies())
    span = (traffic.t_last - traffic.t_first) if traffic.t_first and traffic.t_last else wall
    return {
        "robots": n, "grasped": sum(b["state"] == "done" for b in finals.values()), "tasks_ended": len(finals),
        "wall_s": wall, "scans": len(lat),
        "p50_ms": 1000 * statistics.median(lat) if lat else None,
        "p99_ms": 1000 * lat[min(len(lat) - 1, int(0.99 * len(lat)))] if lat else None,
        "msgs": traffic.count, "msgs_per_s": traffic.count / span if span else None,
        "msgs_per_robot": dict(traffic.by_robot), "crossed": traffic.crossed[:10],
        "guards": {k: {"task_id": g.get("task_id"), "accepted": g.get("accepted"), "refused": g.get("refused")}
                   for k, g in guards.items()},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", default="1,2", help="cell counts to run, e.g. 1,2")
    ap.add_argument("--timeout", type=float, default=400.0, help="seconds the tasks may take")
    ap.add_argument("--logs", default="", help="folder for the services' logs (default: a temporary one)")
    ap.add_argument("--json", action="store_true", help="print the rows as JSON too")
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix="rfc-fleet-logs-") as tmp:
        logs = pathlib.Path(args.logs or tmp)
        for n in (int(x) for x in args.robots.split(",")):
            rows.append(run_cells(n, logs, args.timeout))
            print(f"{n} robot(s) done", file=sys.stderr, flush=True)
    load = os.getloadavg()
    print(f"{os.cpu_count()} cores, load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} at the end; "
          "ideal world, every service a process on loopback")
    print("| robots | tasks grasped | wall s | scans | sweep → estimate p50 ms | p99 ms | messages/s | "
          "messages of another cell |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        p50 = "—" if r["p50_ms"] is None else f"{r['p50_ms']:.0f}"
        p99 = "—" if r["p99_ms"] is None else f"{r['p99_ms']:.0f}"
        print(f"| {r['robots']} | {r['grasped']} / {r['robots']} | {r['wall_s']:.0f} | {r['scans']} | {p50} | {p99} | "
              f"{r['msgs_per_s']:.0f} | {len(r['crossed'])} |")
    for r in rows:
        for c in r["crossed"]:
            print(f"  {r['robots']} robots: CROSSED: {c}")
        for k, g in r["guards"].items():
            print(f"  {r['robots']} robots: {k} guard: task {g['task_id']}, accepted {g['accepted']}, "
                  f"refused {g['refused'] or 'none'}")
    if args.json:
        print(json.dumps(rows, indent=1, default=str))
    return 0 if all(not r["crossed"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
