"""``rfcompass demo``: every service as its own process on this machine, one fetch task, a summary.

Starts a Zenoh router (``rfcompass run router``, listening on ``tcp/127.0.0.1:7447`` unless
``--listen`` says otherwise, multicast scouting off) and the eight services as peers of it,
waits for their liveliness tokens, asks the planner to fetch the part in a simulated room with
the robot 2–6 m from it, and prints one line per step: the estimate, the distance to go and
the error against the truth (only this evaluation side reads ``rfc/sim/truth/**``). It ends
with a summary, ``summary.json``, a PNG of the path and every service's log in ``--out``, and
exits 0 when the part was grasped (1 when the task failed, 2 when the mesh did not start).
The services run with their defaults — the chain that works best as measured — or the
``--profile`` given (``paper``: the paper's chain), ``--settings`` and ``--set`` on top.

Everything that flows under the prefix is decoded and checked against its schema and the key
table while the demo runs; the summary counts what did not validate.

The router is open on loopback so that any Zenoh tool on the machine can watch. ``--secure``
runs the same task closed: certificates for the launch profiles' hosts, an operator, a monitor
and the demo's own evaluation side in a temporary folder (:func:`rfcompass.secure.local.make`),
mutual TLS on the router's endpoint (``tls/127.0.0.1:7447``), the router's access control
generated from the key table, every service a client of the router with its host's identity;
the demo then reads only what an evaluation identity may.

``--replace SERVICE=CMD`` runs another implementation in place of one of ours: ``CMD`` (split
as a shell would) is started as that service's process with ``--connect ENDPOINT`` (the router)
appended, and is waited for through the service's liveliness token like ours::

    rfcompass demo --replace odometry="python tools/minimal_odometry.py --schemas /tmp/rfc-schemas"
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import pathlib
import shlex
import sys
import tempfile
import threading
import time
from collections import defaultdict

import numpy as np

from ..core.errors import ConfigError
from ..mesh import keys
from ..mesh.procs import ALL_SERVICES, Mesh, client_config
from ..mesh.runtime import LivenessWatch, query, statuses
from ..mesh.supervise import RestartPolicy
from .watch import Recorder, describe_robot_time, fault_summary, path_length, robot_costs, truth_error


def view_child(endpoint: str, log_path, port: int):
    """The live view as a child process (``rfcompass view``), imported only when asked for."""
    from ..view.cli import child

    return child(endpoint, log_path, port)

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
SECURE_LISTEN = "tls/127.0.0.1:7447"
# identity of the secure demo's own session (beside one per host of the launch profiles)
DEMO_IDENTITY = "evaluation"


def configure(parser: argparse.ArgumentParser) -> None:
    from ..run import add_profile_argument

    add_profile_argument(parser)
    parser.add_argument("--part", default="table_leg_3", help="part to fetch (default table_leg_3)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the room and of every random draw")
    parser.add_argument("--room", default="small_lab", help="room preset (small_lab, cluttered_office, large_hall)")
    parser.add_argument("--distance", type=float, default=0.0,
                        help="start distance robot-part, metres (default: drawn in 2-6 m as the room allows)")
    parser.add_argument("--gripper", default="", help="gripper (default: the robot's, from the catalog)")
    parser.add_argument("--listen", default=None,
                        help=f"router endpoint (default {DEFAULT_LISTEN}, with --secure {SECURE_LISTEN})")
    parser.add_argument("--secure", action="store_true",
                        help="certificates in a temporary folder, mutual TLS, the access control generated from "
                             "the key table, every service with its host's identity (default: open on loopback)")
    parser.add_argument("--out", default="rfcompass-demo", help="folder for the summary, PNG and logs")
    parser.add_argument("--settings", metavar="FILE", help="settings file passed to every service")
    parser.add_argument("--set", dest="overrides", metavar="SERVICE.KEY=VALUE", action="append", default=[],
                        help="override one service's setting, e.g. --set world.seed=3 (repeatable)")
    parser.add_argument("--timeout", type=float, default=600.0,
                        help="wall seconds the task may take (a scan of the realistic world costs 10-40 s of "
                             "compute on 2 cores)")
    parser.add_argument("--start-timeout", type=float, default=60.0, help="seconds the services may take to start")
    parser.add_argument("--quiet", action="store_true", help="print only the summary")
    parser.add_argument("--replace", metavar="SERVICE=CMD", action="append", default=[],
                        help="run CMD in place of one of our services, e.g. --replace odometry='python "
                             "tools/minimal_odometry.py --schemas DIR'; CMD gets --connect ENDPOINT (the router) "
                             "as its last arguments (repeatable)")
    parser.add_argument("--view", type=int, nargs="?", const=8765, default=None, metavar="PORT",
                        help="serve the live view for Foxglove on ws://127.0.0.1:PORT (8765) while it runs "
                             "(extra 'view')")
    parser.add_argument("--ros2", action="store_true",
                        help="run the ros2 service too: estimates, odometry and /tf in ROS 2 (extra 'ros2')")
    parser.add_argument("--no-restart", action="store_true",
                        help="do not restart a service that exits or is killed (default: restart it after 0.5-5 s, "
                             "at most 10 times a minute, as deploy/systemd does)")


def _fmt_est(e: dict | None) -> str:
    if not e:
        return "(no estimate)".ljust(27)
    yaw = "  —  " if e["yaw"] is None else f"{math.degrees(e['yaw']):+5.0f}°"
    return f"({e['x']:+6.2f}, {e['y']:+6.2f}, {yaw})".ljust(27)


def plot(path: pathlib.Path, rec: Recorder, robot: str, part: str, steps: list[dict], title: str,
         room_size=None) -> str | None:
    """PNG of the base path, the hand, the part and the estimates in the room frame."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return "matplotlib is not installed (pip install '.[plot]'): no PNG"
    base = [p for _, p in rec.truth.get(robot, [])]
    hand = [p for _, p in rec.truth.get(f"{robot}.hand", [])]
    prt = [p for _, p in rec.truth.get(part, [])]
    reader = [p for _, p in rec.truth.get("reader", [])]
    fig, ax = plt.subplots(figsize=(7, 6))
    if room_size:
        lx, ly = room_size
        ax.plot([0, lx, lx, 0, 0], [0, 0, ly, ly, 0], "-", color="k", lw=1, label="room walls")
    if base:
        xs, ys = [p.x for p in base], [p.y for p in base]
        ax.plot(xs, ys, "-o", color="tab:blue", ms=3, label="robot base (truth)")
        ax.plot(xs[0], ys[0], "s", color="tab:blue", ms=9, label="start")
    if hand:
        ax.plot([p.x for p in hand], [p.y for p in hand], ".", color="tab:cyan", ms=4, label="hand (truth)")
    if prt:
        ax.plot([p.x for p in prt], [p.y for p in prt], "*", color="tab:red", ms=14, label=f"{part} (truth)")
    for r in reader[:1]:
        ax.plot(r.x, r.y, "^", color="tab:gray", label="reader track start")
    for r in reader[1:]:
        ax.plot(r.x, r.y, "^", color="tab:gray")
    first = True
    for b in steps:
        e = b["estimate"]
        if e is None or b["scan_stamp_ns"] is None:
            continue
        bp = rec.truth_at(robot, b["scan_stamp_ns"])
        if bp is None:
            continue
        w = bp.apply(np.array([e["x"], e["y"]]))
        ax.plot(w[0], w[1], "x", color="tab:orange", ms=6, label="estimates (placed with the true base pose)"
                if first else None)
        first = False
    if room_size:
        # estimates far outside the room would squash the picture: keep the room in view
        ax.set_xlim(-1.0, room_size[0] + 1.0)
        ax.set_ylim(-1.0, room_size[1] + 1.0)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return None


def _split_overrides(items: list[str]) -> dict[str, list[str]]:
    out: dict[str, list[str]] = defaultdict(list)
    for item in items:
        name, dot, kv = item.partition(".")
        if not dot or "=" not in kv or name not in (*ALL_SERVICES, "router", "ros2"):
            raise ConfigError(f"--set expects SERVICE.KEY=VALUE with a service of {list(ALL_SERVICES)}, got {item!r}")
        out[name].append(kv)
    return out


def _replacements(items: list[str]) -> dict[str, list[str]]:
    """``SERVICE=CMD`` items → service → argv of the command that takes its place."""
    out = {}
    for item in items:
        name, eq, cmd = item.partition("=")
        argv = shlex.split(cmd)
        if not eq or name not in ALL_SERVICES or not argv:
            raise ConfigError(f"--replace expects SERVICE=CMD with a service of {list(ALL_SERVICES)}, got {item!r}")
        out[name] = argv
    return out


def run(args: argparse.Namespace) -> int:
    import zenoh

    t_start = time.monotonic()
    out = pathlib.Path(args.out)
    try:
        overrides = _split_overrides(args.overrides)
        commands = _replacements(args.replace)
    except ConfigError as exc:
        print(f"rfcompass demo: {exc}", file=sys.stderr)
        return 2
    overrides["world"] = [f"room={args.room}", f"seed={args.seed}", f"part={args.part}",
                          f"distance={args.distance}", *overrides.get("world", [])]
    out.mkdir(parents=True, exist_ok=True)
    if args.secure and (args.ros2 or args.view is not None):
        # neither has an identity in the launch profiles, so the access control has no place for it
        print("rfcompass demo: --secure runs the launch profiles' services only; drop --ros2 and --view",
              file=sys.stderr)
        return 2
    listen = args.listen or (SECURE_LISTEN if args.secure else DEFAULT_LISTEN)
    with contextlib.ExitStack() as stack:
        secured = None
        if args.secure:
            from ..secure import local

            folder = stack.enter_context(tempfile.TemporaryDirectory(prefix="rfcompass-secure-"))
            secured = local.make(folder, router_addresses=[_host_of(listen)], evaluation=[DEMO_IDENTITY])
            overrides["router"] = [f"acl={secured.acl}", *overrides.get("router", [])]
        mesh = Mesh(listen, out / "logs", settings_file=args.settings, overrides=overrides, profile=args.profile,
                    commands=commands, certs=str(secured.certs) if secured else None,
                    identities=secured.identities if secured else {},
                    supervise=None if args.no_restart else RestartPolicy(), log=print)
        code = _run_task(args, mesh, listen, secured, overrides, out, t_start, zenoh)
    return code


def _host_of(endpoint: str) -> str:
    """``tls/127.0.0.1:7447`` → ``127.0.0.1``."""
    address = endpoint.split("/", 1)[-1].split("#", 1)[0]
    return address.rsplit(":", 1)[0].strip("[]")


def _subscribe_all(session, prefix: str, secured) -> list:
    """Subscribers to everything the demo may see: ``prefix/**`` when open; with the access control,
    each key the evaluation side may read (a ``**`` subscription would be refused)."""
    import zenoh

    if secured is None:
        patterns = [f"{prefix}/**"]
    else:
        from ..secure import acl

        patterns = acl.readable(acl.ACTORS["evaluation"], next(iter(secured.hosts.values())))
    return [session.declare_subscriber(p, zenoh.handlers.FifoChannel(100_000)) for p in patterns]


def _run_task(args, mesh: Mesh, listen: str, secured, overrides, out: pathlib.Path, t_start: float, zenoh) -> int:
    prefix, robot = keys.DEFAULT_PREFIX, "youbot"
    say = (lambda *a: None) if args.quiet else print
    services = [*ALL_SERVICES, *(["ros2"] if args.ros2 else [])]
    view = (view_child(listen, out / "logs" / "view.log", args.view) if args.view is not None
            else contextlib.nullcontext())
    with mesh, view:
        mesh.start(["router", *services])
        conf = client_config(listen, certs=secured.certs if secured else None, identity=DEMO_IDENTITY)
        with zenoh.open(conf) as session, LivenessWatch(session, prefix) as live:
            rec = Recorder(prefix, robot)
            # samples go through channels to threads of our own: the Zenoh callback does no work
            subs = _subscribe_all(session, prefix, secured)
            workers = [threading.Thread(target=lambda s=s: [rec.on_sample(x) for x in s], daemon=True) for s in subs]
            for w in workers:
                w.start()
            problem = mesh.wait_ready(live, ["router", *services], args.start_timeout)
            if problem:
                missing = sorted(set(["router", *services]) - set(live.services()))
                print(f"rfcompass demo: the mesh did not start ({problem}); logs in {out / 'logs'}",
                      file=sys.stderr)
                for name in missing:
                    print(f"--- {name} ---\n{mesh.tail(name)}", file=sys.stderr)
                return 2
            t_ready = time.monotonic()
            how = (f"mutual TLS, access control from the key table, certificates in {secured.certs}" if secured
                   else "open on loopback: any Zenoh tool on this machine can watch")
            say(f"mesh up in {t_ready - t_start:.1f} s: router on {listen} ({how}), "
                f"{len(services)} services as separate processes (logs in {out / 'logs'})"
                + (f", view on ws://127.0.0.1:{args.view}" if args.view is not None else ""))
            world0 = statuses(session, prefix, service="world", timeout=5.0).get("world/main", {}).get("extra", {})
            for name, argv in mesh.commands.items():
                say(f"  {name}: replaced by {shlex.join(argv)}")
            task_id = f"fetch-{args.part}-{int(time.time())}"
            body = {"task_id": task_id, "action": "fetch", "part": args.part}
            if args.gripper:
                body["gripper"] = args.gripper
            replies = query(session, keys.TASK.key(prefix, robot=robot), schema="rfc.task", body=body,
                            expect="rfc.task.state", timeout=10.0)
            if not replies or not replies[0].ok:
                print(f"rfcompass demo: the planner refused the task: "
                      f"{replies[0].describe() if replies else 'no reply'}", file=sys.stderr)
                return 1
            say(f"task {task_id}: fetch {args.part}")
            say(f"{'step':>4}  {'phase':<11}  {'estimate (x, y, yaw) base':<27}  {'to go':>7}  {'error':>8}  "
                f"{'yaw err':>7}  next")
            steps: list[dict] = []
            final = None
            seen = 0
            deadline = time.monotonic() + args.timeout
            while final is None:
                with rec.cond:
                    rec.cond.wait_for(lambda n=seen: len(rec.states) > n,
                                      timeout=max(0.0, deadline - time.monotonic()))
                    new = rec.states[seen:]
                seen += len(new)
                for m in new:
                    b = m.body
                    if b["task_id"] != task_id:
                        continue
                    if b["event"] == "observation":
                        err, yerr = truth_error(rec, robot, args.part, b)
                        b = {**b, "error": err, "yaw_error": yerr}
                        steps.append(b)
                        d2g = "" if b["distance_to_go"] is None else f"{b['distance_to_go']:.2f} m"
                        es = "" if err is None else f"{err * 100:.1f} cm"
                        ys = "" if yerr is None else f"{math.degrees(yerr):.1f}°"
                        say(f"{b['step']:>4}  {b['state']:<11}  {_fmt_est(b['estimate'])}  {d2g:>7}  {es:>8}  "
                            f"{ys:>7}  {b['message']}")
                    elif b["event"] in ("grasp_plan", "grasp_result", "waiting", "resumed", "retry", "recovered"):
                        say(f"{'':>4}  {b['state']:<11}  {b['event']}: {b['message']}")
                    if b["event"] == "finished":
                        final = b
                if final is None and time.monotonic() > deadline:
                    break
            t_end = time.monotonic()
            stats = statuses(session, prefix, timeout=3.0)
            for s in subs:
                s.undeclare()
            for w in workers:
                w.join(5.0)
        codes = mesh.close()
    supervision = mesh.supervisor.summary() if mesh.supervisor is not None else {
        "restarts": mesh.restarts(), "given_up": {}, "events": []}
    grasped = final is not None and final["state"] == "done"
    base_path = [p for _, p in rec.truth.get(robot, [])]
    travelled = path_length(base_path)
    straight = math.hypot(base_path[-1].x - base_path[0].x, base_path[-1].y - base_path[0].y) if base_path else 0.0
    part0 = rec.truth.get(args.part, [(0, None)])[0][1]
    start_distance = (math.hypot(part0.x - base_path[0].x, part0.y - base_path[0].y)
                      if part0 is not None and base_path else None)
    last = steps[-1] if steps else None
    world1 = stats.get("world/main", {}).get("extra", {})
    costs = robot_costs(world0, world1)
    summary = {
        "grasped": grasped,
        "reason": final["message"] if final else f"no result within {args.timeout:.0f} s",
        "part": args.part, "room": args.room, "seed": args.seed, "profile": args.profile,
        "settings": {name: list(items) for name, items in overrides.items()},
        "replaced": {name: shlex.join(argv) for name, argv in mesh.commands.items()},
        "start_distance_m": start_distance,
        "steps": len(steps),
        "grasp_attempts": (final or last or {}).get("attempts"),
        "base_path_m": travelled, "straight_line_m": straight,
        "path_ratio": travelled / straight if straight > 0.05 else None,
        "final_error_m": last["error"] if last else None,
        "final_yaw_error_deg": math.degrees(last["yaw_error"]) if last and last["yaw_error"] is not None else None,
        **costs,
        "scans": costs["scans"] if costs["scans"] is not None else (final or last or {}).get("scans"),
        "mesh_start_s": t_ready - t_start, "task_s": t_end - t_ready, "total_s": time.monotonic() - t_start,
        "messages": rec.count, "invalid": rec.invalid[:50], "keys": rec.seen,
        "rejected": {k: v["counters"]["rejected"] for k, v in stats.items()},
        "errors": {k: v["counters"]["errors"] for k, v in stats.items()},
        # messages of recovered keys lost and no longer in the publisher's cache (rfc.status v3)
        "missed": {k: v["counters"].get("missed", 0) for k, v in stats.items()},
        "exit_codes": codes,
        "restarts": supervision["restarts"],
        "faults": fault_summary(supervision, rec.states, task_id, stats),
        "steps_detail": [{k: v for k, v in s.items() if k in ("step", "state", "estimate", "distance_to_go",
                                                              "error", "yaw_error", "message", "sweep_id")}
                         for s in steps],
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=_jsonable) + "\n")
    title = (f"fetch {args.part}, {args.room} seed {args.seed}: "
             f"{'grasped' if grasped else 'not grasped'} after {len(steps)} steps")
    room = stats.get("world/main", {}).get("extra", {}).get("room_size")
    note = plot(out / "path.png", rec, robot, args.part, steps, title, room)
    print()
    print(f"{'grasped' if grasped else 'NOT grasped'}: {summary['reason']}")
    if start_distance is not None:
        print(f"  start distance {start_distance:.2f} m; base path {travelled:.2f} m "
              f"(straight line start→end {straight:.2f} m)")
    print(f"  {len(steps)} steps, {summary['scans']} scans, {summary['grasp_attempts']} grasp attempt(s)")
    if last and last["error"] is not None:
        ye = "" if last["yaw_error"] is None else f", orientation {math.degrees(last['yaw_error']):.1f}°"
        print(f"  last estimate off by {last['error'] * 100:.1f} cm{ye}")
    if summary["robot_time_s"] is not None:
        print(f"  robot time {summary['robot_time_s']:.0f} s ({summary['robot_time_s'] / 60:.1f} min of the robots' "
              f"clock): {summary['scans']} scans, {summary['passes']} passes, reader robot drove "
              f"{summary['reader_path_m']:.1f} m")
        if summary.get("robot_time_by_s"):
            print(f"    spent on: {describe_robot_time(summary['robot_time_by_s'])}")
    print(f"  wall time: mesh start {summary['mesh_start_s']:.1f} s, task {summary['task_s']:.1f} s, "
          f"total {summary['total_s']:.1f} s")
    print(f"  {rec.count} messages checked against their schemas: {len(rec.invalid)} invalid")
    bad = {k: v for k, v in summary["rejected"].items() if v}
    if bad:
        print(f"  rejected inputs: {bad}")
    lost = {k: v for k, v in summary["missed"].items() if v}
    if lost:
        print(f"  messages lost and no longer cached: {lost}")
    again = {k: v for k, v in summary["restarts"].items() if v}
    if again or supervision["given_up"]:
        print(f"  restarts: {again or 'none'}" + (f"; given up: {sorted(supervision['given_up'])}"
                                                  if supervision["given_up"] else ""))
    print(f"  {out / 'summary.json'}" + ("" if note else f", {out / 'path.png'}"))
    if note:
        print(f"  {note}")
    return 0 if grasped else 1


def _jsonable(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(type(v).__name__)
