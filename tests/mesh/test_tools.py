"""`rfcompass monitor --once --json`, `rfcompass record` and `rfcompass replay` against a real router."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from types import SimpleNamespace

import numpy as np
import pytest

zenoh = pytest.importorskip("zenoh")

from rfcompass.catalog.model import default_catalog  # noqa: E402
from rfcompass.catalog.service import CatalogServer  # noqa: E402
from rfcompass.mesh import codec, keys  # noqa: E402
from rfcompass.mesh.record import read  # noqa: E402

pytestmark = pytest.mark.mesh
CLI = [sys.executable, "-m", "rfcompass.cli"]


def odom(seq):
    return codec.encode("rfc.odom", {"robot": "youbot", "seq": seq, "pose": {"x": 0.1 * seq, "y": 0.0, "yaw": 0.0},
                                     "covariance": np.eye(3) * 1e-4, "travel": 0.1 * seq, "moving": True},
                        frame="youbot/odom")


def wait_matching(pub, timeout=15.0) -> bool:
    """Until the publisher has a subscriber (Zenoh's matching status, an event, not a sleep)."""
    matched = threading.Event()
    listener = pub.declare_matching_listener(lambda status: status.matching and matched.set())
    try:
        return pub.matching_status.matching or matched.wait(timeout)
    finally:
        listener.undeclare()


def test_monitor_once_json_shows_keys_schemas_and_services(threaded, endpoint, session):
    def setup(svc):
        server = CatalogServer(svc, default_catalog())
        svc.serve(keys.CATALOG_PART.pattern("rfc"), server.part, expect=None)
        svc.call_every(0.05, server.announce)
        svc.ready()

    with threaded("catalog", setup):
        pub = session.declare_publisher("rfc/youbot/odom")
        stop = threading.Event()

        def feed():
            n = 0
            while not stop.wait(0.05):
                pub.put(odom(n) if n % 5 else b"\x00bad")
                n += 1

        t = threading.Thread(target=feed, daemon=True)
        t.start()
        try:
            p = subprocess.run([*CLI, "monitor", "rfc/**", "--once", "--duration", "2", "--json", "--connect",
                                endpoint], capture_output=True, text=True, timeout=60)
        finally:
            stop.set()
            t.join(5)
            pub.undeclare()
    assert p.returncode == 0, p.stderr
    snap = json.loads(p.stdout)
    changed = snap["keys"]["rfc/catalog/changed"]
    # how many arrive in the 2 s depends on the machine's speed: the rate itself is checked with a
    # clock of our own in test_monitor_rates_follow_the_arrival_times
    assert changed["schema"] == "rfc.catalog.changed.v1" and changed["n"] >= 2 and changed["rate_hz"] > 0
    od = snap["keys"]["rfc/youbot/odom"]
    assert od["schema"] == "rfc.odom.v1" and od["invalid"] > 0 and od["n"] > od["invalid"]
    assert "catalog" in snap["services"]
    st = snap["status"]["catalog/main"]
    assert st["ready"] and st["counters"]["out"] > 5


class FakeSample:
    """What :class:`KeyStats` reads of a Zenoh sample."""

    def __init__(self, key, payload):
        self.key_expr = key
        self.payload = SimpleNamespace(to_bytes=lambda: payload)


def test_monitor_rates_follow_the_arrival_times():
    from rfcompass.mesh.monitor import KeyStats

    now = [100.0]
    stats = KeyStats(clock=lambda: now[0])
    for i in range(40):  # 10 Hz for 4 s, one payload in five invalid
        stats.add(FakeSample("rfc/youbot/odom", odom(i) if i % 5 else b"\x00bad"))
        now[0] += 0.1
    row = stats.snapshot()["rfc/youbot/odom"]
    assert (row["n"], row["invalid"], row["schema"]) == (40, 8, "rfc.odom.v1")
    assert row["rate_hz"] == pytest.approx(10.0)
    assert row["age_s"] == pytest.approx(0.1)
    now[0] += 10.0  # silence: the 5 s window empties, the rate falls to 0
    assert stats.snapshot()["rfc/youbot/odom"]["rate_hz"] == 0.0


def check_mcap(path, encoding, payloads):
    """One channel for the key, in the asked encoding; publish time: the sample's Zenoh time stamp (near the
    log time) when it has one, else the message's stamp_ns."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        got = [(c, m) for _s, c, m in make_reader(f).iter_messages() if c.topic == "rfc/youbot/odom"]
    assert len(got) == len(payloads) and {c.message_encoding for c, _ in got} == {encoding}
    for (_c, m), p in zip(got, payloads, strict=True):
        assert m.publish_time == codec.decode(p).stamp_ns or abs(m.publish_time - m.log_time) < 10e9


@pytest.mark.parametrize("name, encoding", [("odom.rfcrec", "msgpack"), ("odom.mcap", "msgpack"),
                                            ("odom.mcap", "json")])
def test_record_then_replay(endpoint, session, tmp_path, name, encoding):
    if name.endswith(".mcap"):
        pytest.importorskip("mcap", reason="MCAP is the optional 'record' extra")
    rec_file = tmp_path / name
    rec = subprocess.Popen([*CLI, "record", "rfc/youbot/**", "-o", str(rec_file), "--count", "20",
                            "--encoding", encoding, "--connect", endpoint], stderr=subprocess.PIPE, text=True)
    try:
        pub = session.declare_publisher("rfc/youbot/odom")
        assert wait_matching(pub), "the recorder never subscribed"
        payloads = [odom(i) for i in range(20)]
        for pl in payloads:
            pub.put(pl)
        assert rec.wait(30) == 0, rec.stderr.read()
        pub.undeclare()
    finally:
        if rec.poll() is None:
            rec.kill()
            rec.wait()
    header, records = read(str(rec_file))
    got = list(records)
    assert header["keyexpr"] == "rfc/youbot/**"
    assert [r["payload"] for r in got] == payloads and all(r["key"] == "rfc/youbot/odom" for r in got)
    if name.endswith(".mcap"):
        check_mcap(rec_file, encoding, payloads)

    received: list[bytes] = []
    done = threading.Event()

    def on(sample):
        received.append(sample.payload.to_bytes())
        if len(received) == 20:
            done.set()

    sub = session.declare_subscriber("rfc/youbot/odom", on)
    # the token comes after the subscriber: once the replay sees it, the subscriber is known
    token = session.liveliness().declare_token(keys.SVC_TOKEN.key(service="replaytest", instance="main"))
    try:
        p = subprocess.run([*CLI, "replay", str(rec_file), "--rate", "0", "--wait-for", "replaytest",
                            "--connect", endpoint], capture_output=True, text=True, timeout=60)
        assert p.returncode == 0, p.stderr
        assert done.wait(15), f"received {len(received)} of 20"
    finally:
        token.undeclare()
        sub.undeclare()
    assert received == payloads
