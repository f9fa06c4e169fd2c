"""``tools/lossy_link.py``: the user-space stand-in for netem drops and delays what it relays, and a
secured Zenoh session over ``quic`` through it still gets every message across (QUIC retransmits)."""

from __future__ import annotations

import json
import pathlib
import socket
import subprocess
import sys
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
RELAY = ROOT / "tools" / "lossy_link.py"


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start(listen: int, to: int, *args: str) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, str(RELAY), "--listen", f"127.0.0.1:{listen}", "--to", f"127.0.0.1:{to}",
                          "--seconds", "120", *args], stdout=subprocess.PIPE, text=True)
    assert json.loads(p.stdout.readline())["listening"] == f"127.0.0.1:{listen}"
    return p


def stop(p: subprocess.Popen) -> dict:
    p.terminate()
    out, _ = p.communicate(timeout=20)
    return json.loads(out.strip().splitlines()[-1])


def test_drops_about_the_share_asked_and_delays_the_rest():
    target = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    target.bind(("127.0.0.1", 0))
    target.settimeout(0.2)
    port = free_udp_port()
    relay = start(port, target.getsockname()[1], "--loss", "0.3", "--delay", "0.08", "--jitter", "0.0", "--seed", "3")
    try:
        client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sent, got, first = 400, 0, None
        t0 = time.monotonic()
        for i in range(sent):
            client.sendto(str(i).encode(), ("127.0.0.1", port))
            time.sleep(0.001)  # paced: a burst would overflow the relay's socket buffer, not the link
        while True:
            try:
                target.recvfrom(100)
            except TimeoutError:
                break
            got += 1
            first = first or time.monotonic() - t0
        report = stop(relay)
    finally:
        if relay.poll() is None:
            relay.kill()
        target.close()
    assert report["to_target"]["forwarded"] + report["to_target"]["dropped"] == sent
    assert got == report["to_target"]["forwarded"]
    assert 0.2 < report["to_target"]["dropped"] / sent < 0.4  # 30 % asked; 400 draws
    assert first >= 0.08  # nothing arrives before the delay


def test_a_secured_session_over_quic_through_a_lossy_link_gets_everything_across(tmp_path):
    zenoh = pytest.importorskip("zenoh")
    pytest.importorskip("cryptography")
    from rfcompass.mesh.settings import ZenohOptions
    from rfcompass.secure import local

    secured = local.make(tmp_path)
    router_port, relay_port = free_udp_port(), free_udp_port()
    relay = start(relay_port, router_port, "--loss", "0.1", "--delay", "0.02", "--jitter", "0.01", "--seed", "1")
    got = []
    try:
        with zenoh.open(ZenohOptions(mode="router", listen=(f"quic/127.0.0.1:{router_port}",),
                                     certs=str(secured.certs), identity=secured.router_host).config_object()):
            ep = (f"quic/127.0.0.1:{relay_port}",)
            sub_conf, pub_conf = (ZenohOptions(mode="client", connect=ep, certs=str(secured.certs), identity=who,
                                               client_timeout_ms=30000).config_object() for who in ("reader", "robot"))
            with zenoh.open(sub_conf) as s, zenoh.open(pub_conf) as p:
                s.declare_subscriber("rfc/reader/reads", lambda sample: got.append(len(sample.payload.to_bytes())))
                pub = p.declare_publisher("rfc/reader/reads", congestion_control=zenoh.CongestionControl.BLOCK)
                end = time.monotonic() + 15
                while not pub.matching_status.matching and time.monotonic() < end:
                    time.sleep(0.05)
                for _ in range(40):
                    pub.put(b"x" * 20000)
                end = time.monotonic() + 30
                while len(got) < 40 and time.monotonic() < end:
                    time.sleep(0.05)
        report = stop(relay)
    finally:
        if relay.poll() is None:
            relay.kill()
    assert got == [20000] * 40
    assert report["clients"] >= 2 and report["to_target"]["dropped"] > 0  # it went through the lossy link


def test_quic_refuses_a_certificate_of_another_deployment(tmp_path):
    zenoh = pytest.importorskip("zenoh")
    pytest.importorskip("cryptography")
    from rfcompass.mesh.settings import ZenohOptions
    from rfcompass.secure import local

    ours, theirs = local.make(tmp_path / "ours"), local.make(tmp_path / "theirs")
    ep = f"quic/127.0.0.1:{free_udp_port()}"
    with zenoh.open(ZenohOptions(mode="router", listen=(ep,), certs=str(ours.certs),
                                 identity=ours.router_host).config_object()):
        with zenoh.open(ZenohOptions(mode="client", connect=(ep,), certs=str(ours.certs), identity="robot",
                                     client_timeout_ms=10000).config_object()):
            pass  # one of ours connects
        stranger = ZenohOptions(mode="client", connect=(ep,), certs=str(theirs.certs), identity="robot",
                                client_timeout_ms=3000).config_object()
        with pytest.raises(zenoh.ZError):
            zenoh.open(stranger)
