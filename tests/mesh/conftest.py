"""Fixtures of the mesh tests: a Zenoh router on a free loopback port, sessions, services in threads,
one run of the demo shared by the tests that read it.

Nothing here sleeps to wait for discovery: services are waited for through their liveliness
tokens (:class:`rfcompass.mesh.runtime.LivenessWatch`) and messages through events.
"""

from __future__ import annotations

import importlib.util
import json
import struct
import subprocess
import sys
import threading
import time
from types import SimpleNamespace

import pytest

zenoh = pytest.importorskip("zenoh")

from rfcompass.mesh.procs import client_config, free_port  # noqa: E402
from rfcompass.mesh.runtime import LivenessWatch, Service  # noqa: E402
from rfcompass.mesh.settings import ServiceSettings  # noqa: E402


@pytest.fixture
def endpoint():
    """A router (a Python session in router mode) on a free loopback port, multicast off."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("router"))
    conf.insert_json5("listen/endpoints", json.dumps([ep]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf):
        yield ep


@pytest.fixture
def session(endpoint):
    with zenoh.open(client_config(endpoint)) as s:
        yield s


@pytest.fixture
def live(session):
    with LivenessWatch(session) as w:
        yield w


class ThreadedService:
    """A :class:`Service` whose loop runs in a thread; ``setup(svc)`` declares what it does."""

    def __init__(self, name, endpoint, setup, settings=None, zconf=None):
        """``zconf``: the session's configuration, when not a peer of the router at ``endpoint``."""
        self.svc = Service(name, settings or ServiceSettings(), zconf or client_config(endpoint),
                           handle_signals=False)
        self.setup = setup
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.error = None
        self.started = threading.Event()

    def _run(self):
        try:
            with self.svc:
                self.setup(self.svc)
                self.started.set()
                self.svc.run()
        except BaseException as exc:
            self.error = exc
            self.started.set()

    def __enter__(self):
        self.thread.start()
        assert self.started.wait(10), "service did not start"
        if self.error:
            raise self.error
        return self.svc

    def __exit__(self, *exc):
        self.svc.stop()
        self.thread.join(10)
        assert not self.thread.is_alive(), "service loop did not stop"


@pytest.fixture
def threaded(endpoint):
    def make(name, setup, settings=None):
        return ThreadedService(name, endpoint, setup, settings)
    return make


# -- the live view's websocket, as a Foxglove client sees it ----------------------------------------

SUBPROTOCOL = "foxglove.sdk.v1"


def receive_channels(url: str, want: dict[str, bytes], timeout: float = 30.0) -> tuple[dict, dict[str, bytes]]:
    """Connect as a Foxglove client, subscribe to the topics of ``want`` and return (advertised topics, per topic
    the first message that holds the bytes ``want`` names, b"" for any)."""
    from websockets.sync import client as ws_client

    end = time.monotonic() + timeout
    while True:
        try:
            ws = ws_client.connect(url, subprotocols=[SUBPROTOCOL], open_timeout=5, max_size=None)
            break
        except OSError:
            if time.monotonic() > end:
                raise
            time.sleep(0.2)
    advertised: dict[str, int] = {}
    first: dict[str, bytes] = {}
    with ws:
        subs: dict[int, str] = {}
        while set(first) < set(want) and time.monotonic() < end:
            try:
                frame = ws.recv(timeout=max(0.1, end - time.monotonic()))
            except TimeoutError:
                break
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get("op") == "advertise":
                    for ch in msg["channels"]:
                        advertised[ch["topic"]] = ch["id"]
                        if ch["topic"] in want and ch["id"] not in subs.values():
                            sid = len(subs) + 1
                            subs[sid] = ch["topic"]
                            ws.send(json.dumps({"op": "subscribe",
                                                "subscriptions": [{"id": sid, "channelId": ch["id"]}]}))
            elif frame[0] == 0x01:  # message data: opcode, subscription id, log time, payload
                sid, _t = struct.unpack_from("<IQ", frame, 1)
                topic, data = subs.get(sid, "?"), bytes(frame[13:])
                if topic in want and want[topic] in data:
                    first.setdefault(topic, data)
    return advertised, first


@pytest.fixture(scope="session")
def foxglove_client():
    """:func:`receive_channels`: what a Foxglove client connected to ``rfcompass view`` receives."""
    return receive_channels


# -- one demo, read by several tests --------------------------------------------------------------

def _installed(*modules: str) -> bool:
    return all(importlib.util.find_spec(m) is not None for m in modules)


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory):
    """One ``rfcompass demo`` to its end, with the live view and the ROS 2 output when their extras are
    installed, and a Foxglove client on the view while it runs.

    Read by tests/mesh/test_e2e.py (the part grasped, every message valid) and tests/mesh/test_view.py
    (the view and ROS 2 beside the demo): one demo costs a minute of two cores, and the view and the
    ROS 2 output only read the mesh. The ideal world (the wire is under test, not the estimators) and
    ``estimate_timeout`` 15 s: the estimates took 3-6 s after the scan's last pass with the machine
    loaded (load 3.6). The demo's first scan, 2.2 m off, places none of the part's tags: its
    proximity is ``unplaced`` and the planner scans again at once.

    Returns
    -------
    SimpleNamespace
        ``out`` (the demo's folder), ``summary`` (its summary.json, None when it wrote none),
        ``returncode``, ``stdout``, ``stderr``; ``view`` (whether it ran with ``--view`` and
        ``--ros2``) and ``channels``: (advertised topics, first messages) from :func:`receive_channels`,
        or the exception that client raised.
    """
    from rfcompass.mesh.procs import free_port
    from rfcompass.view.scene import SCENE, TF

    out = tmp_path_factory.mktemp("demo") / "demo"
    view = _installed("foxglove", "websockets", "rosbags", "xxhash")
    port = free_port()
    cmd = [sys.executable, "-m", "rfcompass.cli", "demo", "--listen", f"tcp/127.0.0.1:{free_port()}",
           "--out", str(out), "--quiet", "--timeout", "400", "--start-timeout", "120",
           "--set", 'planner.fetch={"max_scans": 40}', "--set", "world.ideal=true",
           "--set", "planner.estimate_timeout=15", *(["--view", str(port), "--ros2"] if view else [])]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    channels = None
    try:
        if view:
            try:
                channels = receive_channels(f"ws://127.0.0.1:{port}", {SCENE: b"robot/youbot", TF: b"youbot/base"},
                                            timeout=90)
            except Exception as exc:  # the view test reports it; the demo's own tests go on
                channels = exc
        stdout, stderr = p.communicate(timeout=600)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    path = out / "summary.json"
    return SimpleNamespace(out=out, summary=json.loads(path.read_text()) if path.exists() else None,
                           returncode=p.returncode, stdout=stdout, stderr=stderr, view=view, channels=channels)
