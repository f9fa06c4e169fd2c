"""Fixtures of the mesh tests: a Zenoh router on a free loopback port, sessions, services in threads.

Nothing here sleeps to wait for discovery: services are waited for through their liveliness
tokens (:class:`rfcompass.mesh.runtime.LivenessWatch`) and messages through events.
"""

from __future__ import annotations

import json
import threading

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

    def __init__(self, name, endpoint, setup, settings=None):
        self.svc = Service(name, settings or ServiceSettings(), client_config(endpoint), handle_signals=False)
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
