"""``rfcompass replay FILE``: publish a recording again, with its timing.

The file is an MCAP recording (``rfcompass record -o FILE.mcap``: its wire channels, in log-time
order; ``json`` messages go out as msgpack again) or one in our own format.

Samples go out on their recorded keys (``--prefix NEW`` swaps the first chunk, ``--only``
keeps those matching a key expression), spaced as recorded divided by ``--rate`` (``0``: as
fast as possible). ``--wait-for a,b`` waits for those services' liveliness tokens first::

    rfcompass replay fetch.rfcrec --only 'rfc/reader/reads' --wait-for tag_sensing,proximity
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

from ..core.errors import BackendUnavailable
from . import keys
from .monitor import tool_config
from .record import read
from .runtime import LivenessWatch
from .settings import add_zenoh_arguments


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="a recording written by 'rfcompass record' (MCAP or our format)")
    parser.add_argument("--rate", type=float, default=1.0, help="speed-up of the recorded timing (0: no waiting)")
    parser.add_argument("--only", metavar="KEYEXPR", help="replay only keys matching this key expression")
    parser.add_argument("--prefix", help="replace the recorded keys' first chunk with this prefix")
    parser.add_argument("--wait-for", default="", help="comma-separated services whose tokens to wait for first")
    parser.add_argument("--wait-timeout", type=float, default=30.0, help="seconds to wait for them")
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    import zenoh

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        header, records = read(args.file)
    except (OSError, ValueError, BackendUnavailable) as exc:
        print(f"rfcompass replay: {exc}", file=sys.stderr)
        return 2
    only = zenoh.KeyExpr(args.only) if args.only else None
    n = 0
    with zenoh.open(tool_config(args)) as session:
        wanted = [w for w in args.wait_for.split(",") if w]
        if wanted:
            with LivenessWatch(session, args.prefix or keys.DEFAULT_PREFIX) as live:
                if not live.wait_for(wanted, args.wait_timeout):
                    print(f"rfcompass replay: {wanted} not all up within {args.wait_timeout:.0f} s", file=sys.stderr)
                    return 2
        t_first = None
        t0 = time.monotonic()
        for rec in records:
            if stop.is_set():
                break
            key = rec["key"]
            if only is not None and not only.intersects(zenoh.KeyExpr(key)):
                continue
            if args.prefix:
                key = args.prefix + "/" + key.split("/", 1)[1] if "/" in key else args.prefix
            if t_first is None:
                t_first = rec["t_ns"]
            if args.rate > 0:
                due = t0 + (rec["t_ns"] - t_first) / 1e9 / args.rate
                if stop.wait(max(0.0, due - time.monotonic())):
                    break
            if rec.get("kind") == "delete":
                session.delete(key)
            else:
                session.put(key, rec["payload"], encoding=zenoh.Encoding(rec.get("encoding") or "zenoh/bytes"),
                            congestion_control=zenoh.CongestionControl.BLOCK)
            n += 1
    print(f"replayed {n} samples from {args.file} (recorded {header.get('keyexpr')})", file=sys.stderr)
    return 0
