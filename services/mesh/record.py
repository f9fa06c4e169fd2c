"""``rfcompass record -o FILE.mcap [KEYEXPR]``: everything published under a key expression, to a file.

A name ending in ``.mcap`` (the default, ``rfcompass-<date>-<time>.mcap``) writes MCAP
(:mod:`rfcompass.mesh.mcapfile`, extra ``record``): one channel per key with its bundled JSON
Schema, messages in ``msgpack`` as on the wire or ``--encoding json``, and whatever the ``scene``
hook of :func:`run` draws beside them (the ``rfcompass record`` command passes the view's Foxglove
scene, so Foxglove plays the recording as a movie; this module knows no stage). Any other name writes our own
msgpack stream: a header ``{"format": "rfcompass.recording", "version": 1, "keyexpr": ...,
"started_ns": ...}`` then one record per sample ``{"t_ns": arrival time, "key": ...,
"payload": <bin>, "encoding": ..., "kind": "put" | "delete"}``. Payloads are kept as they
arrived (valid or not): ``rfcompass replay`` publishes them again with the same timing. Stops
on Ctrl-C/SIGTERM, after ``--duration`` seconds or ``--count`` samples::

    rfcompass record -o fetch.mcap --duration 60            # rfc/** to MCAP
    rfcompass record 'rfc/youbot/**' -o odom.rfcrec         # our own format
    rfcompass record -o fetch.mcap --certs tls --identity wall --connect tls/rfc-workstation:7447

Under mutual TLS (``--certs DIR --identity NAME``) ``rfc/**`` records what that identity may read.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import msgpack

from ..core.errors import BackendUnavailable, InputError
from . import keys
from .mcapfile import ENCODINGS, McapRecording, Record, is_mcap
from .mcapfile import read as read_mcap
from .monitor import subscription_keys, tool_config
from .settings import add_zenoh_arguments

FORMAT = "rfcompass.recording"
VERSION = 1

# (recording, session, prefix) -> what to call with every record, or None (see :func:`run`)
SceneHook = Callable[[McapRecording, Any, str], Callable[[Record], None] | None]


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("keyexpr", nargs="?", default="rfc/**", help="what to record (default rfc/**)")
    parser.add_argument("-o", "--output", default=None,
                        help="file to write: *.mcap is MCAP (default rfcompass-<date>-<time>.mcap), else our format")
    parser.add_argument("--encoding", choices=ENCODINGS, default="msgpack",
                        help="MCAP message encoding: msgpack as on the wire (default) or json")
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    parser.add_argument("--count", type=int, help="stop after this many samples")
    parser.add_argument("--prefix", default=keys.DEFAULT_PREFIX, help="key prefix of the deployment")
    add_zenoh_arguments(parser)


class _Legacy:
    """Our own msgpack stream (see the module's text)."""

    def __init__(self, f, keyexpr: str):
        self.f = f
        self.packer = msgpack.Packer(use_bin_type=True)
        f.write(self.packer.pack({"format": FORMAT, "version": VERSION, "keyexpr": keyexpr,
                                  "started_ns": time.time_ns()}))

    def add(self, rec: Record) -> None:
        self.f.write(self.packer.pack(rec.as_dict()))

    def finish(self) -> None:
        self.f.flush()


def _sink(f, args):
    if not args.output.endswith(".mcap"):
        return _Legacy(f, args.keyexpr)
    return McapRecording(f, args.encoding, args.keyexpr)


def _prefix_of(keyexpr: str) -> str:
    first = keyexpr.split("/", 1)[0]
    return first if first and not set(first) & set("*$?#") else keys.DEFAULT_PREFIX


def sample_record(sample, zenoh) -> Record:
    """A :class:`Record` of a Zenoh sample, arrival time now."""
    ts = sample.timestamp
    return Record(time.time_ns(), str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding),
                  "delete" if sample.kind == zenoh.SampleKind.DELETE else "put",
                  ts.get_time_as_ntp64().as_nanos() if ts is not None else None)


def run(args: argparse.Namespace, scene: SceneHook | None = None) -> int:
    """Record until stopped (see the module's text); 0 when done, 2 when the file cannot be written.

    Parameters
    ----------
    args : argparse.Namespace
        The options :func:`configure` adds.
    scene : callable(recording, session, prefix) -> (callable(Record) -> None) or None, optional
        For an MCAP file: called once the session is open with the :class:`McapRecording`, the
        session and the deployment's prefix; returns what to call with every record (to draw beside
        the wire channels), or None to draw nothing.
    """
    import zenoh

    if args.output is None:
        args.output = time.strftime("rfcompass-%Y%m%d-%H%M%S.mcap")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    count = {"n": 0}
    try:
        f = open(args.output, "wb")  # noqa: SIM115 - closed below, after the writer finished
    except OSError as exc:
        print(f"rfcompass record: {exc}", file=sys.stderr)
        return 2
    try:
        sink = _sink(f, args)
    except (BackendUnavailable, InputError) as exc:
        f.close()
        print(f"rfcompass record: {exc}", file=sys.stderr)
        return 2
    with f, zenoh.open(tool_config(args)) as session:
        # under mutual TLS, one subscription per key the identity may read (the default rfc/** would be refused)
        subs = [session.declare_subscriber(k, zenoh.handlers.FifoChannel(100_000))
                for k in subscription_keys(args, args.prefix)]
        lock = threading.Lock()
        draw = (scene(sink, session, _prefix_of(args.keyexpr))
                if scene is not None and isinstance(sink, McapRecording) else None)

        def write_all(sub) -> None:
            # our own threads drain the channels (the Zenoh callbacks do no work)
            for sample in sub:
                if stop.is_set():
                    break
                rec = sample_record(sample, zenoh)
                with lock:
                    sink.add(rec)
                    if draw is not None:
                        draw(rec)
                    count["n"] += 1
                    if args.count is not None and count["n"] >= args.count:
                        stop.set()

        writers = [threading.Thread(target=write_all, args=(s,), daemon=True) for s in subs]
        for w in writers:
            w.start()
        print(f"recording {args.keyexpr} to {args.output}", file=sys.stderr)
        stop.wait(args.duration)
        stop.set()
        for s in subs:
            s.undeclare()
        for w in writers:
            w.join(5.0)
        sink.finish()
    print(f"recorded {count['n']} samples", file=sys.stderr)
    return 0


def read(path: str):
    """Header and records of a recording, ours or MCAP (a generator of records after the header)."""
    if is_mcap(path):
        return read_mcap(path)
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
