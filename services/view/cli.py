"""``rfcompass view [--connect E]``: a live view of a running deployment, for Foxglove.

Joins the deployment as a watcher (``--connect tcp/127.0.0.1:7447`` unless told otherwise),
draws what flows under the prefix (:class:`rfcompass.view.scene.Scene`: room, robot base and
hand with their tags, reader passes, each part's estimate with its tags and 2-σ ellipse, the
truth where the simulated world publishes it, the task's state) and serves it with the Foxglove
SDK's WebSocket server: in Foxglove, *Open connection* → *Foxglove WebSocket* →
``ws://127.0.0.1:8765``, then a 3D panel (fixed frame ``world`` in simulation, ``<robot>/odom``
otherwise) and a Log panel on ``/rfcompass/log``. Needs the ``view`` extra::

    rfcompass view                       # until Ctrl-C
    rfcompass view --port 0 --duration 60
"""

from __future__ import annotations

import argparse
import contextlib
import pathlib
import signal
import subprocess
import sys
import threading
import time

from ..mesh import codec, keys
from ..mesh.monitor import tool_config
from ..mesh.runtime import query, statuses
from ..mesh.settings import add_zenoh_arguments

DEFAULT_PORT = 8765


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--prefix", default=keys.DEFAULT_PREFIX, help="key prefix of the deployment")
    parser.add_argument("--host", default="127.0.0.1", help="address the WebSocket server listens on")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"its port (default {DEFAULT_PORT}; 0: any)")
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    parser.add_argument("--refresh", type=float, default=1.0,
                        help="seconds between two full redraws (for viewers that connect late)")
    add_zenoh_arguments(parser)


def fetch_context(scene, session, prefix: str, timeout: float = 2.0) -> list:
    """Catalog (robots, parts) and the simulated room's size into ``scene``; what to draw of them."""
    robots = [r.msg.body for r in query(session, keys.CATALOG_ROBOT.pattern(prefix), expect="rfc.catalog.robot",
                                        timeout=timeout) if r.msg is not None]
    parts = [r.msg.body for r in query(session, keys.CATALOG_PART.pattern(prefix), expect="rfc.catalog.part",
                                       timeout=timeout) if r.msg is not None]
    world = statuses(session, prefix, service="world", timeout=timeout)
    room = next((s.get("extra", {}).get("room_size") for s in world.values()), None)
    return [*scene.set_catalog(robots, parts), *scene.set_room(room)]


def run(args: argparse.Namespace) -> int:
    import zenoh

    try:
        import foxglove
        from foxglove.channels import FrameTransformsChannel, LogChannel, SceneUpdateChannel
    except ImportError:
        print("rfcompass view: needs the Foxglove SDK: pip install 'rf-compass[view]'", file=sys.stderr)
        return 2
    from .scene import LOG, SCENE, TF, Scene

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        server = foxglove.start_server(name="rfcompass", host=args.host, port=args.port)
    except Exception as exc:  # the SDK raises its own error type for a port in use
        print(f"rfcompass view: cannot listen on {args.host}:{args.port}: {exc}", file=sys.stderr)
        return 2
    channels = {SCENE: SceneUpdateChannel(SCENE), TF: FrameTransformsChannel(TF), LOG: LogChannel(LOG)}
    scene = Scene(args.prefix)
    lock = threading.Lock()
    counts = {"messages": 0, "invalid": 0, "errors": 0}

    def show(items) -> None:
        for topic, m in items:
            channels[topic].log(m)

    try:
        with zenoh.open(tool_config(args)) as session:
            sub = session.declare_subscriber(f"{args.prefix}/**", zenoh.handlers.FifoChannel(100_000))

            def draw_all() -> None:
                # our own thread: the Zenoh callback does no work
                for sample in sub:
                    try:
                        msg = codec.decode(sample.payload.to_bytes())
                    except codec.WireError:
                        counts["invalid"] += 1
                        continue
                    with lock:
                        counts["messages"] += 1
                        try:
                            show(scene.update(str(sample.key_expr), msg))
                        except Exception as exc:  # a message the scene cannot draw must not stop the view
                            counts["errors"] += 1
                            print(f"view: cannot draw {sample.key_expr}: {type(exc).__name__}: {exc}",
                                  file=sys.stderr)

            worker = threading.Thread(target=draw_all, daemon=True)
            worker.start()
            url = f"ws://{args.host}:{server.port}"
            print(f"view: {url} — in Foxglove: Open connection → Foxglove WebSocket → {url}", flush=True)
            t0 = time.monotonic()
            context_at = -1e9
            while not stop.wait(args.refresh):
                if time.monotonic() - context_at > 5.0:
                    context_at = time.monotonic()
                    items = fetch_context(scene, session, args.prefix)
                    with lock:
                        show(items)
                with lock:
                    show(scene.snapshot())
                if args.duration is not None and time.monotonic() - t0 >= args.duration:
                    break
            sub.undeclare()
            worker.join(2.0)
    finally:
        server.stop()
    print(f"view: drew {counts['messages']} messages ({counts['invalid']} invalid skipped, "
          f"{counts['errors']} not drawable)", file=sys.stderr)
    return 0


@contextlib.contextmanager
def child(endpoint: str, log_path, port: int = DEFAULT_PORT, prefix: str = keys.DEFAULT_PREFIX):
    """``rfcompass view`` as a child process joined to ``endpoint`` (the demo's ``--view``); stopped on exit."""
    pathlib.Path(log_path).parent.mkdir(parents=True, exist_ok=True)
    with open(log_path, "ab") as log:
        proc = subprocess.Popen([sys.executable, "-m", "rfcompass.cli", "view", "--connect", endpoint,
                                 "--port", str(port), "--prefix", prefix], stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
