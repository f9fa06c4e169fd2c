"""Make the conformance recording (``services/conformance/recording.msgpack.xz``) from a demo run.

1. Runs the demo's mesh (every service as its own process with its default settings, on a free
   loopback port) and one fetch task, recording every publication under the prefix, the planner's scan
   and grasp queries, and the catalog.
2. Keeps what the checks play (the reads of the first three passes, the sweeps of the first three
   complete scans that placed the part, everything else whole), adds a grasp request for every estimate the planner
   did not ask about, cuts the wheel messages into batches of ten increments (the world sends one
   per base move; the odometry's checks need more than the task's few moves), and writes each
   scan's reply.
3. Runs each of our algorithmic stages alone on these inputs and stores its outputs as the
   reference, then checks every stage against the new recording (``--no-check`` skips that).

Rerun it after a change of keys or schemas (the conformance check says when the recording no
longer decodes)::

    python tools/make_conformance_recording.py --ideal    # the packaged one; about 3-10 minutes on 2 cores

It prints the task's result, the recording's size and, per stage, the conformance table.
"""

from __future__ import annotations

import argparse
import pathlib
import queue
import shutil
import sys
import tempfile
import threading
import time
from collections import defaultdict

import msgpack

from rfcompass import __version__
from rfcompass.conformance import checks, local, recording
from rfcompass.conformance.driver import Options
from rfcompass.mesh import codec, keys
from rfcompass.mesh.procs import ALL_SERVICES, Mesh, client_config, free_port
from rfcompass.mesh.runtime import LivenessWatch, query

ROOT = pathlib.Path(__file__).resolve().parents[1]
OUT = ROOT / "services" / "conformance" / recording.PACKAGED
# reference stages, in the order they are made (the planner's check needs the grasp reference)
REFERENCE_STAGES = ("tag_sensing", "odometry", "proximity", "localization", "mocap", "grasp")
KEEP_PASSES = 3
KEEP_SCANS = 3
WHEEL_BATCH = 10
PREFIX, ROBOT, READER = keys.DEFAULT_PREFIX, "youbot", "reader"


def record_demo(args, log_dir: pathlib.Path) -> tuple[list[dict], list[dict], dict, dict]:
    """Run the demo's task; (traffic, catalog replies, settings, final task state)."""
    import zenoh

    # the services' defaults (the demo's chain), the demo's room
    settings = {"world": [f"room={args.room}", f"seed={args.seed}", f"part={args.part}", f"distance={args.distance}"]
                + (["ideal=true"] if args.ideal else [])}
    # generous timeouts: on a busy machine a four-pass scan and its proximity can take longer than
    # the planner's defaults (20 s a scan, 5 s for its estimate), and a retried scan changes the task
    settings["planner"] = ["query_timeout=180", "scan_timeout=240", "estimate_timeout=90"]
    settings["proximity"] = ["group_timeout=120"]
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    events: queue.Queue = queue.Queue()
    traffic: list[dict] = []

    def drain() -> None:
        while (ev := events.get()) is not None:
            kind, key, payload, q = ev
            traffic.append({"kind": kind, "key": key, "payload": payload})
            if q is not None:
                q.drop()  # a tap: it never answers

    with Mesh(endpoint, log_dir, overrides=settings) as mesh:
        mesh.start(["router", *ALL_SERVICES])
        with zenoh.open(client_config(endpoint)) as s, LivenessWatch(s, PREFIX) as live:
            worker = threading.Thread(target=drain, daemon=True)
            worker.start()
            sub = s.declare_subscriber(f"{PREFIX}/**", lambda x: events.put(
                ("put", str(x.key_expr), x.payload.to_bytes(), None)))

            def tap(q):
                events.put(("query", str(q.key_expr), q.payload.to_bytes() if q.payload is not None else b"", q))

            taps = [s.declare_queryable(spec.pattern(PREFIX), tap) for spec in (keys.SCAN, keys.GRASP)]
            problem = mesh.wait_ready(live, ["router", *ALL_SERVICES], 90)
            if problem:
                raise SystemExit(f"the mesh did not start: {problem}")
            catalog = []
            for spec in (keys.CATALOG_ROBOT, keys.CATALOG_PART, keys.CATALOG_GRIPPER):
                for r in query(s, spec.pattern(PREFIX), timeout=10):
                    if r.msg is not None:
                        catalog.append({"key": r.key, "payload": codec.encode(
                            r.msg.schema, r.msg.body, frame=r.msg.frame, stamp_ns=r.msg.stamp_ns)})
            task = {"task_id": f"fetch-{args.part}-conformance", "action": "fetch", "part": args.part}
            task_key = keys.TASK.key(PREFIX, robot=ROBOT)
            payload = codec.encode("rfc.task", task, frame="")
            events.put(("query", task_key, payload, None))
            replies = query(s, task_key, schema="rfc.task", body=task, expect="rfc.task.state", timeout=20)
            if not replies or not replies[0].ok:
                raise SystemExit(f"the planner refused the task: {replies[0].describe() if replies else 'no reply'}")
            deadline = time.monotonic() + args.task_timeout
            final = None
            seen = 0
            while final is None and time.monotonic() < deadline:
                time.sleep(0.5)
                snap = traffic[seen:]
                seen += len(snap)
                for t in snap:
                    if t["key"] == keys.TASK_STATE.key(PREFIX, robot=ROBOT):
                        b = codec.decode(t["payload"]).body
                        if b["event"] == "finished":
                            final = b
            for t in taps:
                t.undeclare()
            sub.undeclare()
            events.put(None)
            worker.join(10)
    if final is None:
        raise SystemExit(f"the task did not finish within {args.task_timeout:.0f} s")
    return traffic, catalog, settings, {k: final[k] for k in ("state", "message", "scans", "attempts")}


def trim(traffic: list[dict]) -> tuple[list[dict], list[bytes]]:
    """What the checks play, and one synthesised rfc.scan.reply per scan query."""
    used = {k for s in checks.STAGES for r in ("sub", "serve") for k in checks.roles(s)[r]}
    passes: list[str] = []
    groups: dict[str, dict] = defaultdict(lambda: {"size": 0, "n": 0, "reads": 0, "t0": None, "t1": None})
    placed: set[str] = set()
    for t in traffic:
        spec = keys.identify(t["key"], PREFIX)
        if spec and spec[0] is keys.READS:
            b = msgpack.unpackb(t["payload"], raw=False)
            if b["pass_id"] not in passes:
                passes.append(b["pass_id"])
            g = groups[b["group"]]
            g["reads"] += len(checks.lenient(t["payload"])["tag_index"])
            odo_t = checks.lenient(t["payload"])["odom_timestamp_us"]
            if len(odo_t):
                g["t0"] = int(odo_t[0]) * 1000 if g["t0"] is None else g["t0"]
                g["t1"] = int(odo_t[-1]) * 1000
        if spec and spec[0] is keys.SWEEP:
            b = msgpack.unpackb(t["payload"], raw=False)
            groups[b["group"]]["size"] = b["group_size"]
            groups[b["group"]]["n"] += 1
        if spec and spec[0] is keys.PROXIMITY:
            placed.add(msgpack.unpackb(t["payload"], raw=False).get("sweep_id"))
    # the scans whose sweeps the checks play: complete ones that placed the part in the demo (a
    # scan placing nothing gives a stage no output to compare, nor to answer valid input with)
    complete = [g for g, v in groups.items() if v["size"] and v["n"] == v["size"] and g in placed][:KEEP_SCANS]
    keep_passes = set(passes[:KEEP_PASSES])
    out, replies, pending_scan = [], [], []
    for t in traffic:
        hit = keys.identify(t["key"], PREFIX)
        spec = hit[0] if hit else None
        if spec is None or spec not in used:
            continue
        b = msgpack.unpackb(t["payload"], raw=False) if t["payload"] else {}
        if spec is keys.SCAN and t["kind"] == "query":
            pending_scan.append(len(replies))
            replies.append(None)
        if spec is keys.READS:
            if pending_scan:  # the first reads after a scan query are that scan's
                i = pending_scan.pop(0)
                g = groups[b["group"]]
                replies[i] = codec.encode("rfc.scan.reply", {
                    "scan_id": "recorded", "pass_id": b["group"], "reader": b["reader"], "state": "done",
                    "reads": g["reads"], "t_start_ns": g["t0"] or 0, "t_end_ns": g["t1"] or 0},
                    frame=f"{b['reader']}/odom", stamp_ns=g["t1"] or 0)
            if b["pass_id"] not in keep_passes:
                continue
        if spec is keys.SWEEP and b["group"] not in complete:
            continue
        out.append(t)
    for i, r in enumerate(replies):
        if r is None:
            replies[i] = codec.encode("rfc.scan.reply", {"scan_id": "recorded", "pass_id": "none", "reader": READER,
                                                         "state": "failed", "reads": 0, "t_start_ns": 0,
                                                         "t_end_ns": 0, "message": "no reads came"},
                                      frame=f"{READER}/odom", stamp_ns=0)
    return out, replies


def split_wheels(traffic: list[dict], most: int = WHEEL_BATCH) -> list[dict]:
    """Wheel messages cut into batches of at most ``most`` increments (consecutive, same samples).

    The world sends one message per base move; a base that reports more often sends the same
    increments in more messages, and the odometry's checks need more than the task's two or three
    moves to have a head, a middle and a tail.
    """
    out, seq = [], 0
    for t in traffic:
        hit = keys.identify(t["key"], PREFIX)
        if t["kind"] != "put" or hit is None or hit[0] is not keys.WHEEL:
            out.append(t)
            continue
        m = codec.decode(t["payload"], "rfc.wheel")
        for i in range(0, len(m["t_ns"]), most):
            ts, d = m["t_ns"][i:i + most], m["delta"][i:i + most]
            out.append({**t, "payload": codec.encode("rfc.wheel", {"robot": m["robot"], "seq": seq, "t_ns": ts,
                                                                   "delta": d}, frame=m.frame, stamp_ns=int(ts[-1]))})
            seq += 1
    return out


def add_grasp_requests(traffic: list[dict], gripper: str) -> list[dict]:
    """A grasp request (as the planner makes it) after every ok estimate the planner did not ask about."""
    asked = set()
    for t in traffic:
        if t["kind"] == "query" and keys.identify(t["key"], PREFIX)[0] is keys.GRASP:
            asked.add(msgpack.unpackb(t["payload"], raw=False).get("sweep_id"))
    out = []
    for t in traffic:
        out.append(t)
        hit = keys.identify(t["key"], PREFIX)
        if t["kind"] != "put" or hit[0] is not keys.ESTIMATE:
            continue
        e = codec.decode(t["payload"])
        if e["status"] != "ok" or e["sweep_id"] in asked:
            continue
        asked.add(e["sweep_id"])
        body = {"robot": e["robot"], "part": e["part"], "gripper": gripper, "sweep_id": e["sweep_id"],
                "estimate": {k: e[k] for k in ("x", "y", "yaw", "phi", "distance", "uncertainty")}}
        out.append({"kind": "query", "key": keys.GRASP.key(PREFIX, robot=e["robot"], part=e["part"]),
                    "payload": codec.encode("rfc.grasp.request", body, frame=f"{e['robot']}/base",
                                            stamp_ns=e.stamp_ns)})
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(OUT), help=f"where to write it (default {OUT.relative_to(ROOT)})")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--room", default="small_lab")
    parser.add_argument("--part", default="table_leg_3")
    parser.add_argument("--distance", type=float, default=0.0)
    parser.add_argument("--task-timeout", type=float, default=400.0)
    parser.add_argument("--ideal", action="store_true",
                        help="the world without its non-ideal effects: a shorter task, fewer branches for the "
                             "planner's check to follow (the checks test the wire and the stages' behaviour)")
    parser.add_argument("--no-check", action="store_true", help="do not check every stage against the result")
    parser.add_argument("--demo", metavar="FILE", help="keep the demo's capture in FILE, or read it from there if "
                                                       "it exists (to remake the references without the demo)")
    args = parser.parse_args()
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="rfc-conformance-"))
    try:
        t0 = time.monotonic()
        if args.demo and pathlib.Path(args.demo).exists():
            traffic, catalog, settings, final = msgpack.unpackb(pathlib.Path(args.demo).read_bytes(), raw=False)
        else:
            traffic, catalog, settings, final = record_demo(args, tmp / "demo")
            if args.demo:
                pathlib.Path(args.demo).write_bytes(msgpack.packb([traffic, catalog, settings, final],
                                                                  use_bin_type=True))
        print(f"demo task: {final['state']} ({final['message']}) after {final['scans']} scans, "
              f"{final['attempts']} grasp attempt(s), {time.monotonic() - t0:.0f} s; {len(traffic)} messages")
        if final["state"] != "done":
            print(f"the demo did not grasp: the recording needs a task that ends done; try another --seed "
                  f"(logs in {tmp})", file=sys.stderr)
            return 1
        robot_body = next(codec.decode(c["payload"]).body for c in catalog if c["key"].endswith(f"/robot/{ROBOT}"))
        kept, scan_replies = trim(traffic)
        kept = split_wheels(add_grasp_requests(kept, robot_body["gripper"]))
        header = {"made_ns": time.time_ns(), "software": __version__, "prefix": PREFIX, "robot": ROBOT,
                  "reader": READER, "part": args.part, "settings": settings,
                  "task": final}
        rec = recording.Recording(header, kept, catalog, scan_replies)
        for stage in REFERENCE_STAGES:
            t1 = time.monotonic()
            res = local.check_alone(stage, rec, tmp / stage, Options(timeout=60.0), make_reference=True)
            bad = [r for r in res.rows if r.failed]
            if bad:
                print(checks.table(res.rows))
                print(f"{stage}: the reference run failed checks; logs in {tmp / stage}", file=sys.stderr)
                return 1
            rec.reference[stage] = [{"kind": o.kind, "key": o.key, "payload": o.payload, "phase": o.phase,
                                     "ident": list(o.ident) if o.ident else None} for o in res.outputs]
            print(f"reference {stage}: {len(res.outputs)} outputs in {time.monotonic() - t1:.0f} s")
        size = recording.save(rec, args.out)
        print(f"wrote {args.out}: {size / 1024:.0f} KiB")
        if args.no_check:
            return 0
        rec = recording.load(args.out)
        failed = []
        for stage in checks.STAGES:
            res = local.check_alone(stage, rec, tmp / f"check-{stage}", Options(timeout=60.0))
            print(f"\n== {stage}: {'PASS' if res.ok else 'FAIL'}")
            print(checks.table(res.rows))
            if not res.ok:
                failed.append(stage)
        if failed:
            print(f"\nfailed: {', '.join(failed)}; logs in {tmp}", file=sys.stderr)
            return 1
    except BaseException:
        print(f"logs in {tmp}", file=sys.stderr)
        raise
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
