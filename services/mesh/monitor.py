"""``rfcompass monitor [KEYEXPR]``: keys, schemas, rates and last values of any deployment, and its services.

Joins the deployment as a peer (``--connect tcp/127.0.0.1:7447`` unless told otherwise),
subscribes ``KEYEXPR`` (default ``rfc/**``) and shows per key the schema, message count, rate
over the last 5 s, age and a one-line summary of the last value, plus every service that holds
a liveliness token with its status (state, uptime, restarts, counters, last error). Restarts are
what the service's supervisor told it (``rfcompass demo``, ``deploy/launch.py``) and, after a
``+``, the times the monitor saw its token go and come back while it watched (the only count it
has of services that systemd restarts). Works in a plain
terminal (redraws in place on a TTY, prints blocks otherwise)::

    rfcompass monitor                      # live, until Ctrl-C
    rfcompass monitor 'rfc/youbot/**' --once --duration 3
    rfcompass monitor --once --json        # one snapshot as JSON (for scripts and tests)
    rfcompass monitor --certs tls --identity wall --connect tls/rfc-workstation:7447

With ``--certs DIR --identity NAME`` it joins a secured deployment as a client of its router
(mutual TLS) and sees what that identity may read.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import signal
import sys
import threading
import time

from . import codec, keys
from .procs import TOOL_WAIT_MS
from .runtime import LivenessWatch, statuses
from .settings import ZenohOptions, add_zenoh_arguments

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("keyexpr", nargs="?", default=f"{keys.DEFAULT_PREFIX}/**",
                        help="what to watch (default rfc/**)")
    parser.add_argument("--prefix", default=keys.DEFAULT_PREFIX, help="key prefix of the deployment (services)")
    parser.add_argument("--once", action="store_true", help="watch for --duration seconds, print once, exit")
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds to watch (--once: default 2; live: until Ctrl-C)")
    parser.add_argument("--interval", type=float, default=1.0, help="seconds between redraws (live)")
    parser.add_argument("--json", action="store_true", help="print the snapshot as JSON")
    add_zenoh_arguments(parser)


def tool_config(args: argparse.Namespace, default_connect: str = DEFAULT_CONNECT):
    """Zenoh configuration of a tool: a peer connected to the local router unless told otherwise."""
    opts = dataclasses.replace(ZenohOptions.from_args(args), client_timeout_ms=TOOL_WAIT_MS)
    if not opts.connect and not opts.config:
        if opts.certs:
            # mutual TLS: a client of the router (its access control decides what it may do)
            opts = dataclasses.replace(opts, mode=opts.mode or "client",
                                       connect=(default_connect.replace("tcp/", "tls/", 1),))
        else:
            opts = dataclasses.replace(opts, mode=opts.mode or "peer", connect=(default_connect,),
                                       listen=opts.listen or ("tcp/127.0.0.1:0",))
    return opts.config_object()


def subscription_keys(args: argparse.Namespace, prefix: str) -> list[str]:
    """``args.keyexpr``; under mutual TLS with the default ``{prefix}/**``, each key the identity may
    read (the router's access control refuses a subscription to everything)."""
    if getattr(args, "certs", None) and getattr(args, "identity", None) and args.keyexpr == f"{prefix}/**":
        from ..secure.acl import readable_for

        return readable_for(args.certs, args.identity)
    return [args.keyexpr]


class KeyStats:
    """Per key: schema, count, arrival times (for the rate), last summary.

    ``clock``: seconds, monotonic (default :func:`time.monotonic`; tests pass their own).
    """

    def __init__(self, clock=time.monotonic):
        self.clock = clock
        self.lock = threading.Lock()
        self.rows: dict[str, dict] = {}

    def add(self, sample) -> None:
        key = str(sample.key_expr)
        now = self.clock()
        payload = sample.payload.to_bytes()
        try:
            msg = codec.decode(payload)
            schema, summary, valid = msg.full_schema, codec.summarize(msg.body, 70), True
        except codec.WireError as exc:
            name, version = codec.peek(payload)
            schema = f"{name}.v{version}" if name else "?"
            summary, valid = f"INVALID ({exc.code}): {exc}"[:70], False
        with self.lock:
            row = self.rows.setdefault(key, {"schema": schema, "n": 0, "invalid": 0, "times": collections.deque(),
                                             "last": "", "bytes": 0})
            if valid or row["n"] == row["invalid"]:
                row["schema"] = schema  # an invalid payload does not hide what the key normally carries
            row["n"] += 1
            row["invalid"] += 0 if valid else 1
            row["times"].append(now)
            while row["times"] and now - row["times"][0] > 5.0:
                row["times"].popleft()
            row["last"] = summary
            row["bytes"] = len(payload)
            row["at"] = now

    def snapshot(self) -> dict[str, dict]:
        now = self.clock()
        with self.lock:
            out = {}
            for key, r in sorted(self.rows.items()):
                times = [t for t in r["times"] if now - t <= 5.0]
                span = max(min(5.0, now - times[0]) if times else 5.0, 1e-3)
                out[key] = {"schema": r["schema"], "n": r["n"], "invalid": r["invalid"],
                            "rate_hz": round(len(times) / span if len(times) > 1 else 0.0, 2),
                            "age_s": round(now - r["at"], 2), "bytes": r["bytes"], "last": r["last"]}
            return out


def returns_seen(history: list[tuple[float, str, bool]]) -> dict[str, int]:
    """Per token key: how often it came back after it had gone (a restart, or a partition healed)."""
    gone: set[str] = set()
    out: dict[str, int] = collections.Counter()
    for _t, key, up in history:
        if not up:
            gone.add(key)
        elif key in gone:
            gone.discard(key)
            out[key] += 1
    return dict(out)


def render(snapshot: dict, services: dict, status: dict, seen: dict[str, int] | None = None,
           prefix: str = keys.DEFAULT_PREFIX) -> str:
    lines = [f"{'key':<44} {'schema':<22} {'n':>6} {'Hz':>6} {'age':>6}  last value"]
    for key, r in snapshot.items():
        lines.append(f"{key:<44} {r['schema']:<22} {r['n']:>6} {r['rate_hz']:>6.1f} {r['age_s']:>5.1f}s  {r['last']}")
    if not snapshot:
        lines.append("(nothing received yet)")
    lines.append("")
    lines.append(f"{'service/instance':<26} {'state':<34} {'up s':>7} {'rst':>5} {'in':>7} {'out':>7} {'rej':>5} "
                 f"{'err':>4} {'miss':>4}  last error")
    seen = seen or {}
    for name in sorted(services):
        for inst in sorted(services[name]):
            st = status.get(f"{name}/{inst}")
            if st is None:
                lines.append(f"{name + '/' + inst:<26} (no status reply)")
                continue
            c = st["counters"]
            back = seen.get(keys.SVC_TOKEN.key(prefix, service=name, instance=inst), 0)
            rst = f"{st.get('restarts', 0)}" + (f"+{back}" if back else "")
            lines.append(f"{name + '/' + inst:<26} {st['state'][:34]:<34} {st['uptime_s']:>7.1f} {rst:>5} "
                         f"{c['in']:>7} {c['out']:>7} {c['rejected']:>5} {c['errors']:>4} {c.get('missed', 0):>4}  "
                         f"{(st['last_error'] or '')[:60]}")
    if not services:
        lines.append("(no service token seen)")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    import zenoh

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    duration = args.duration if args.duration is not None else (2.0 if args.once else None)
    stats = KeyStats()
    with zenoh.open(tool_config(args)) as session, LivenessWatch(session, args.prefix) as live:
        subs = [session.declare_subscriber(k, zenoh.handlers.FifoChannel(10_000))
                for k in subscription_keys(args, args.prefix)]
        workers = [threading.Thread(target=lambda s=s: [stats.add(x) for x in s], daemon=True) for s in subs]
        for w in workers:
            w.start()
        t0 = time.monotonic()
        tty = sys.stdout.isatty() and not args.json and not args.once
        while not stop.is_set():
            if args.once:
                stop.wait(max(0.0, duration - (time.monotonic() - t0)))
                break
            stop.wait(args.interval)
            text = render(stats.snapshot(), live.services(), statuses(session, args.prefix, timeout=1.0),
                          returns_seen(list(live.history)), args.prefix)
            if tty:
                sys.stdout.write("\x1b[H\x1b[2J" + text + "\n")
            else:
                print(text + "\n" + "-" * 40)
            sys.stdout.flush()
            if duration is not None and time.monotonic() - t0 >= duration:
                break
        snap = stats.snapshot()
        services = live.services()
        status = statuses(session, args.prefix, timeout=1.5)
        seen = returns_seen(list(live.history))
        for s in subs:
            s.undeclare()
        for w in workers:
            w.join(2.0)
    if args.json:
        print(json.dumps({"keys": snap, "services": {k: sorted(v) for k, v in services.items()},
                          "status": status, "returns_seen": seen}, indent=1, default=str))
    elif args.once or not sys.stdout.isatty():
        print(render(snap, services, status, seen, args.prefix))
    return 0
