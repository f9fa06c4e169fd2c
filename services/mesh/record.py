"""``rfcompass record KEYEXPR -o FILE``: everything published under a key expression, to a file.

The file is a msgpack stream: a header ``{"format": "rfcompass.recording", "version": 1,
"keyexpr": ..., "started_ns": ...}`` then one record per sample ``{"t_ns": arrival time,
"key": ..., "payload": <bin>, "encoding": ..., "kind": "put" | "delete"}``. Payloads are kept as
they arrived (valid or not): ``rfcompass replay`` publishes them again with the same timing.
Stops on Ctrl-C/SIGTERM, after ``--duration`` seconds or ``--count`` samples::

    rfcompass record 'rfc/**' -o fetch.rfcrec --duration 60
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

import msgpack

from .monitor import tool_config
from .settings import add_zenoh_arguments

FORMAT = "rfcompass.recording"
VERSION = 1


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("keyexpr", help="what to record, e.g. 'rfc/**'")
    parser.add_argument("-o", "--output", required=True, help="recording file to write")
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    parser.add_argument("--count", type=int, help="stop after this many samples")
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    import zenoh

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    count = {"n": 0}
    with zenoh.open(tool_config(args)) as session, open(args.output, "wb") as f:
        packer = msgpack.Packer(use_bin_type=True)
        f.write(packer.pack({"format": FORMAT, "version": VERSION, "keyexpr": args.keyexpr,
                             "started_ns": time.time_ns()}))
        sub = session.declare_subscriber(args.keyexpr, zenoh.handlers.FifoChannel(100_000))

        def write_all() -> None:
            # our own thread drains the channel (the Zenoh callback does no work)
            for sample in sub:
                if stop.is_set():
                    break
                f.write(packer.pack({"t_ns": time.time_ns(), "key": str(sample.key_expr),
                                     "payload": sample.payload.to_bytes(), "encoding": str(sample.encoding),
                                     "kind": "delete" if sample.kind == zenoh.SampleKind.DELETE else "put"}))
                count["n"] += 1
                if args.count is not None and count["n"] >= args.count:
                    stop.set()

        writer = threading.Thread(target=write_all, daemon=True)
        writer.start()
        print(f"recording {args.keyexpr} to {args.output}", file=sys.stderr)
        stop.wait(args.duration)
        stop.set()
        sub.undeclare()
        writer.join(5.0)
    print(f"recorded {count['n']} samples", file=sys.stderr)
    return 0


def read(path: str):
    """Header and records of a recording (a generator of records after the header)."""
    f = open(path, "rb")  # noqa: SIM115 - closed when the generator ends
    unpacker = msgpack.Unpacker(f, raw=False)
    try:
        header = next(unpacker)
    except StopIteration:
        f.close()
        raise ValueError(f"{path} is empty") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        f.close()
        raise ValueError(f"{path} is not an rfcompass recording")

    def records():
        with f:
            yield from unpacker

    return header, records()
