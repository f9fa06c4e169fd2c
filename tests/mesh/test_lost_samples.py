"""Messages sent while the router is down: recovered from the publisher's cache, or counted missed.

Two services join a router as clients (everything they exchange goes through it); the router is
closed while one of them publishes a pass's reads batches and opened again on the same port. A
plain Zenoh publication sent meanwhile is gone; the recovered keys of the key table (its QoS
``recover``) come back in order, and what the cache no longer holds is counted in the status.
"""

from __future__ import annotations

import dataclasses
import time

import pytest

from rfcompass.mesh import codec, keys
from rfcompass.mesh.procs import free_port
from rfcompass.mesh.router import load_acl
from rfcompass.mesh.settings import ZenohOptions
from rfcompass.tag_sensing.convert import pass_batches

from .conftest import ThreadedService
from .test_reads_loss import make_pass
from .test_supervise import wait as wait_for

zenoh = pytest.importorskip("zenoh")

READS = keys.READS.key(keys.DEFAULT_PREFIX, reader="reader")


class Router:
    """A router session on a fixed loopback port that can be closed and opened again; with a
    secured deployment (:func:`rfcompass.secure.local.make`), mutual TLS and its access control."""

    def __init__(self, secured=None):
        self.secured = secured
        self.endpoint = f"{'tls' if secured else 'tcp'}/127.0.0.1:{free_port()}"
        self.session = None

    def open(self):
        if self.secured:
            conf = ZenohOptions(mode="router", listen=(self.endpoint,), certs=str(self.secured.certs),
                                identity=self.secured.router_host).config_object()
            conf.insert_json5("access_control", load_acl(str(self.secured.acl)))
        else:
            conf = ZenohOptions(mode="router", listen=(self.endpoint,)).config_object()
        self.session = zenoh.open(conf)

    def close(self):
        self.session.close()
        self.session = None


def client(name, router, setup) -> ThreadedService:
    """A service as a Zenoh client of the router (no peer links around it), its loop in a thread."""
    secured = router.secured
    conf = ZenohOptions(mode="client", connect=(router.endpoint,), certs=str(secured.certs) if secured else None,
                        identity=secured.identities[name] if secured else None).config_object()
    return ThreadedService(name, router.endpoint, setup, zconf=conf)


def run_outage(monkeypatch, recover: int, batches: int = 30, lost: range = range(10, 20), secured=None):
    """Publish ``batches`` reads batches with the router down while ``lost`` are sent; what arrived."""
    qos = dataclasses.replace(keys.READS.qos, recover=recover)
    table = keys.qos_of
    monkeypatch.setattr(keys, "qos_of", lambda key, prefix=keys.DEFAULT_PREFIX: qos if key == READS else
                        table(key, prefix))
    bodies = list(pass_batches(make_pass(n=3000), "reader", batch=100))[:batches]
    assert len(bodies) == batches
    router = Router(secured)
    router.open()
    got: list[int] = []
    try:
        with client("tag_sensing", router,
                    lambda s: s.subscribe(READS, lambda m, k: got.append(m.body["seq"]), expect="rfc.reads")) as sub, \
                client("world", router, lambda s: None) as pub:
            pub.publish(READS, "rfc.reads", bodies[0], frame="reader/odom")
            assert wait_for(lambda: got, 10), "nothing arrived with the router up"
            for i, body in enumerate(bodies[1:], start=1):
                if i == lost.start:
                    router.close()
                    time.sleep(0.5)
                if i == lost.stop:
                    router.open()
                    time.sleep(2.0)  # the clients reconnect within their retry period
                pub.publish(READS, "rfc.reads", body, frame="reader/odom")
                time.sleep(0.02)
            wait_for(lambda: batches - 1 in got, 15)
            wait_for(lambda: len(got) >= batches, 2.0)  # recovered batches, or a heartbeat that reports a miss
            time.sleep(0.5)
            status = sub.status_body()
    finally:
        if router.session is not None:
            router.close()
    return got, status


def test_reads_sent_while_the_router_is_down_are_recovered_in_order(monkeypatch):
    got, status = run_outage(monkeypatch, recover=64)
    assert got == list(range(30)), f"batches received: {got}"
    assert status["counters"]["missed"] == 0
    codec.encode("rfc.status", status, frame="")  # the status with its 'missed' counters is a valid rfc.status


def test_without_recovery_they_are_lost(monkeypatch):
    got, _ = run_outage(monkeypatch, recover=0)
    assert set(range(10)) <= set(got) and set(range(20, 30)) <= set(got)
    assert not set(range(10, 20)) <= set(got), "the outage lost nothing: the test does not test recovery"


def test_what_the_cache_no_longer_holds_is_counted_missed(monkeypatch):
    got, status = run_outage(monkeypatch, recover=4)
    assert set(range(10)) <= set(got) and set(range(20, 30)) <= set(got)
    missing = 30 - len(set(got))
    assert missing > 0
    assert status["counters"]["missed"] == missing
    assert status["keys"][READS]["missed"] == missing
    assert "missed" in (status["last_error"] or "")


def test_recovery_passes_the_access_control(monkeypatch, tmp_path):
    """Under mutual TLS and the ACL generated from the key table (default deny), the heartbeats and
    the recovery queries under ``{key}/@adv/**`` are allowed for the key's publisher and readers."""
    pytest.importorskip("cryptography")
    from rfcompass.secure import local

    got, status = run_outage(monkeypatch, recover=64, secured=local.make(tmp_path))
    assert got == list(range(30)), f"batches received: {got}"
    assert status["counters"]["missed"] == 0
