"""The live view: the scene from our messages, `rfcompass view`'s Foxglove WebSocket server seen by a plain
websocket client, the scene inside MCAP recordings, and `rfcompass demo --view --ros2`."""

from __future__ import annotations

import io
import math
import subprocess
import sys
import threading

import numpy as np
import pytest

pytest.importorskip("foxglove", reason="the view is the optional 'view' extra")
pytest.importorskip("websockets.sync.client")

from rfcompass.mesh import codec, keys
from rfcompass.mesh.procs import free_port
from rfcompass.view.scene import LOG, SCENE, TF, McapScene, Scene, ellipse_points

CLI = [sys.executable, "-m", "rfcompass.cli"]


def estimate(x=1.2, y=-0.3, yaw=0.4, stamp=1_700_000_000_000_000_000):
    cov = np.array([[4e-4, 1e-4, 0.0], [1e-4, 9e-4, 0.0], [0.0, 0.0, 1e-2]])
    return codec.encode("rfc.estimate", {
        "robot": "youbot", "part": "table_leg_3", "sweep_id": "s1", "status": "ok", "message": "", "moves": 1,
        "window_travel": 0.0, "x": x, "y": y, "yaw": yaw, "phi": math.atan2(y, x), "distance": math.hypot(x, y),
        "uncertainty": {"sigma_x": 0.02, "sigma_y": 0.03, "sigma_yaw": 0.1, "radius": 0.05, "covariance": cov},
        "epsilon": 0.0, "used": 10, "dropped": 0, "solve_ms": 1.0}, frame="youbot/base", stamp_ns=stamp)


def odom(stamp=1_700_000_000_000_000_000):
    return codec.encode("rfc.odom", {"robot": "youbot", "seq": 1, "pose": {"x": 0.5, "y": 0.0, "yaw": 0.1},
                                     "covariance": np.eye(3) * 1e-4, "travel": 0.5, "moving": False},
                        frame="youbot/odom", stamp_ns=stamp)


def truth(body, kind, x, y, yaw, stamp=1_700_000_000_000_000_000):
    return codec.encode("rfc.truth", {"body": body, "kind": kind, "pose": {"x": x, "y": y, "yaw": yaw}},
                        frame="world", stamp_ns=stamp)


def test_ellipse_is_two_sigma_along_the_principal_axes():
    cov = np.array([[0.04, 0.0], [0.0, 0.01]])  # σ 0.2 m along x, 0.1 m along y
    pts = ellipse_points(cov, n=8)
    assert np.max(np.abs(pts[:, 0])) == pytest.approx(0.4) and np.max(np.abs(pts[:, 1])) == pytest.approx(0.2)
    rot = np.array([[math.cos(0.5), -math.sin(0.5)], [math.sin(0.5), math.cos(0.5)]])
    turned = ellipse_points(rot @ cov @ rot.T, n=64)
    assert np.max(np.linalg.norm(turned, axis=1)) == pytest.approx(0.4, rel=1e-2)


def test_scene_from_messages():
    from rfcompass.catalog.model import default_catalog, part_body, robot_body

    catalog = default_catalog()
    scene = Scene()
    # the bodies exactly as the catalog service sends them
    out = scene.set_catalog([robot_body(r) for r in catalog.robots.values()],
                            [part_body(p) for p in catalog.parts.values()])
    assert [t for t, _ in out] == [SCENE]
    assert scene.set_room((6.0, 5.0))[0][0] == SCENE
    topics = []
    for key, payload in (("rfc/youbot/odom", odom()), ("rfc/sim/truth/youbot", truth("youbot", "robot", 2, 1, 0.3)),
                         ("rfc/sim/truth/table_leg_3", truth("table_leg_3", "part", 3, 1, 0.0)),
                         ("rfc/youbot/estimate/table_leg_3", estimate())):
        topics += [t for t, _ in scene.update(key, codec.decode(payload))]
    assert TF in topics and SCENE in topics
    ((topic, snap),) = scene.snapshot()
    assert topic == SCENE
    blob = snap.encode()
    for ident in (b"room", b"robot/youbot", b"hand/youbot", b"truth/table_leg_3", b"estimate/table_leg_3"):
        assert ident in blob
    # the odometry frame is anchored on the true base: world -> youbot/odom
    tf = scene._anchor("youbot")[0].encode()
    assert b"world" in tf and b"youbot/odom" in tf
    bad = codec.decode(codec.encode("rfc.estimate", {"robot": "youbot", "part": "table_leg_3", "sweep_id": "s2",
                                                     "status": "infeasible", "message": "empty region", "moves": 1,
                                                     "window_travel": 0.0}, frame="youbot/base"))
    assert [t for t, _ in scene.update("rfc/youbot/estimate/table_leg_3", bad)] == [LOG]


def test_mcap_recording_carries_the_scene():
    mcap_reader = pytest.importorskip("mcap.reader")
    from rfcompass.mesh.mcapfile import McapRecording, Record

    buf = io.BytesIO()
    rec = McapRecording(buf)
    scene = McapScene(rec)
    for i, (key, payload) in enumerate((("rfc/youbot/odom", odom()), ("rfc/youbot/estimate/table_leg_3", estimate()))):
        r = Record(10 + i, key, payload, "application/msgpack")
        rec.add(r)
        scene.add(r)
    rec.finish()
    chans = {}
    for schema, channel, message in mcap_reader.make_reader(io.BytesIO(buf.getvalue())).iter_messages():
        chans.setdefault(channel.topic, []).append((schema.name, channel.message_encoding, message.data))
    assert {"/rfcompass/tf", "/rfcompass/scene", "rfc/youbot/odom", "rfc/youbot/estimate/table_leg_3"} <= set(chans)
    assert {s for s, *_ in chans["/rfcompass/scene"]} == {"foxglove.SceneUpdate"}
    assert {e for _, e, _ in chans["/rfcompass/tf"]} == {"protobuf"}
    assert any(b"estimate/table_leg_3" in d for *_, d in chans["/rfcompass/scene"])


@pytest.mark.mesh
def test_view_serves_the_channels_to_a_websocket_client(endpoint, session, foxglove_client):
    port = free_port()
    proc = subprocess.Popen([*CLI, "view", "--connect", endpoint, "--port", str(port), "--duration", "60",
                             "--refresh", "0.3"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stop = threading.Event()
    est = session.declare_publisher(keys.ESTIMATE.key(robot="youbot", part="table_leg_3"))
    od = session.declare_publisher(keys.ODOM.key(robot="youbot"))

    def feed():
        while not stop.wait(0.2):
            est.put(estimate())
            od.put(odom())

    t = threading.Thread(target=feed, daemon=True)
    t.start()
    try:
        advertised, first = foxglove_client(f"ws://127.0.0.1:{port}",
                                            {SCENE: b"estimate/table_leg_3", TF: b"youbot/base"})
    finally:
        stop.set()
        t.join(5)
        est.undeclare()
        od.undeclare()
        proc.terminate()
        out, err = proc.communicate(timeout=30)
    assert {SCENE, TF, LOG} <= set(advertised), advertised
    assert b"estimate/table_leg_3" in first[SCENE]
    assert b"youbot/base" in first[TF]
    assert proc.returncode == 0, err
    assert f"ws://127.0.0.1:{port}" in out


@pytest.mark.mesh
@pytest.mark.slow
def test_demo_runs_with_the_view_and_ros2(demo_run):
    """``rfcompass demo --view PORT --ros2`` (tests/mesh/conftest.py ``demo_run``, the demo the e2e test
    reads): a Foxglove client sees the robot drawn and its frames, and the ROS 2 output ran to the end."""
    if not demo_run.view:
        pytest.skip("the demo ran without --view --ros2: the 'view' and 'ros2' extras are not both installed")
    p = demo_run
    assert p.returncode in (0, 1), p.stdout + p.stderr  # 1: not grasped, which the e2e test reports
    if isinstance(p.channels, BaseException):
        raise p.channels
    advertised, first = p.channels
    summary = p.summary
    assert summary is not None, p.stdout + p.stderr
    assert summary["exit_codes"].get("ros2") == 0, summary["exit_codes"]
    assert SCENE in first and TF in first, advertised  # the robot drawn (from the catalog), its frames
    assert "drew" in (p.out / "logs" / "view.log").read_text()
