"""The service runtime over a real Zenoh router on loopback: tokens, status, rejection, error replies,
timers, catalog cache, clean shutdown on SIGTERM."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading

import numpy as np
import pytest

from rfcompass.catalog.client import CatalogCache
from rfcompass.catalog.model import default_catalog
from rfcompass.catalog.service import CatalogServer
from rfcompass.mesh import codec, keys
from rfcompass.mesh.runtime import Refused, query, statuses

pytestmark = pytest.mark.mesh


def wheel(seq=0):
    return {"robot": "youbot", "seq": seq, "t_ns": np.array([1, 2], dtype="<i8"), "delta": np.zeros((2, 3))}


def test_token_status_and_counters(threaded, session, live):
    got = []
    done = threading.Event()

    def setup(svc):
        def on(msg, key):
            got.append(msg["seq"])
            if len(got) == 2:
                done.set()
        svc.subscribe("rfc/youbot/wheel", on, expect="rfc.wheel")
        svc.ready()

    with threaded("odometry", setup):
        assert live.wait_for(["odometry"], 10)
        pub = session.declare_publisher("rfc/youbot/wheel")
        pub.put(codec.encode("rfc.wheel", wheel(1), frame="youbot/base"))
        pub.put(b"\x00not msgpack")
        pub.put(codec.encode("rfc.odom", {"robot": "youbot", "seq": 0, "pose": {"x": 0, "y": 0, "yaw": 0},
                                          "covariance": np.eye(3), "travel": 0.0, "moving": False}, frame="odom"))
        pub.put(codec.encode("rfc.wheel", wheel(2), frame="youbot/base"))
        assert done.wait(10)
        assert got == [1, 2], "valid messages around garbage must all arrive, in order"
        st = statuses(session)["odometry/main"]
        assert st["ready"] and st["service"] == "odometry" and st["software"]
        assert st["counters"]["in"] == 4 and st["counters"]["rejected"] == 2
        assert st["keys"]["rfc/youbot/wheel"] == {"in": 4, "out": 0, "rejected": 2, "missed": 0}
        assert "expected rfc.wheel, got rfc.odom" in st["last_error"] or "msgpack" in st["last_error"]
        pub.undeclare()
    assert live.wait_gone("odometry", 10), "the token must go with the service"


def test_queries_get_replies_or_rfc_errors(threaded, session, live):
    def setup(svc):
        def answer(req):
            if req.msg["scan_id"] == "refuse":
                raise Refused("unknown_part", "no such part")
            if req.msg["scan_id"] == "crash":
                raise RuntimeError("handler bug")
            req.reply("rfc.scan.reply", {"scan_id": req.msg["scan_id"], "pass_id": "p1", "reader": "reader",
                                         "state": "done", "reads": 3, "t_start_ns": 1, "t_end_ns": 2}, frame="")
        svc.serve("rfc/reader/scan", answer, expect="rfc.scan.request")
        svc.ready()

    with threaded("world", setup):
        assert live.wait_for(["world"], 10), "the queryable is declared before the token"
        sel = "rfc/reader/scan"
        ok = query(session, sel, schema="rfc.scan.request", body={"scan_id": "a"}, expect="rfc.scan.reply")
        assert len(ok) == 1 and ok[0].ok and ok[0].msg["pass_id"] == "p1"
        for body, code in (({"scan_id": "refuse"}, "unknown_part"), ({"scan_id": "crash"}, "internal")):
            r = query(session, sel, schema="rfc.scan.request", body=body)
            assert len(r) == 1 and r[0].error is not None and r[0].error["code"] == code
        r = query(session, sel)  # no payload where one is needed
        assert r[0].error["code"] == "bad_request"
        replies = session.get(sel, payload=b"\xff\xfe", timeout=5)
        errs = [x.err for x in replies]
        assert errs[0] is not None and codec.decode(errs[0].payload.to_bytes())["code"] == "msgpack"
        st = statuses(session)["world/main"]
        assert st["counters"]["rejected"] == 3 and st["counters"]["errors"] == 1
        # still answering after all of it
        assert query(session, sel, schema="rfc.scan.request", body={"scan_id": "b"})[0].ok


def test_timers_run_in_the_loop(threaded):
    ticks = []
    fired = threading.Event()

    def setup(svc):
        svc.call_every(0.02, lambda: ticks.append(threading.get_ident()) or (len(ticks) >= 3 and fired.set()))
        svc.ready()

    with threaded("odometry", setup):
        assert fired.wait(5)
        # every tick ran in the one service loop thread, not in the test's
        assert len(set(ticks)) == 1 and ticks[0] != threading.get_ident()


def _load_catalog(threaded, client_name: str, grippers_after: float = 0.0):
    """A catalog server and a CatalogCache on the mesh; the grippers' queryable declared
    ``grippers_after`` seconds after the others (0: with them). Returns what the cache loaded."""
    loaded = threading.Event()
    box = {}

    def serve(svc):
        server = CatalogServer(svc, default_catalog())
        svc.serve(keys.CATALOG_ROBOT.pattern("rfc"), server.robot, expect=None)
        svc.serve(keys.CATALOG_PART.pattern("rfc"), server.part, expect=None)

        def grippers():
            svc.serve(keys.CATALOG_GRIPPER.pattern("rfc"), server.gripper, expect=None)

        grippers() if grippers_after <= 0 else svc.call_later(grippers_after, grippers)
        svc.ready()

    def client(svc):
        CatalogCache(svc, lambda cat: (box.setdefault("cat", cat), loaded.set()))

    with threaded("catalog", serve), threaded(client_name, client):
        assert loaded.wait(20)
    return box["cat"]


def test_catalog_cache_loads_over_zenoh(threaded, live):
    cat = _load_catalog(threaded, "proximity")
    assert cat.robot("youbot").ids("hand") == ["H1", "H2"]
    assert set(cat.parts) == set(default_catalog().parts)
    assert cat.gripper("gripper_100").aperture == pytest.approx(0.10)


def test_catalog_cache_asks_again_when_the_grippers_answer_late(threaded, live):
    # the robots' and parts' queryables answer before the grippers' is declared: a catalog whose
    # robots name grippers it does not hold is not taken (a service would refuse every grasp)
    cat = _load_catalog(threaded, "grasp", grippers_after=1.5)
    assert cat.gripper(cat.robot("youbot").gripper).aperture > 0

def test_sigterm_stops_a_service_cleanly(endpoint, live):
    p = subprocess.Popen([sys.executable, "-m", "rfcompass.cli", "run", "odometry", "--mode", "peer",
                          "--connect", endpoint, "--listen", "tcp/127.0.0.1:0"],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert live.wait_for(["odometry"], 30)
        p.send_signal(signal.SIGTERM)
        assert p.wait(15) == 0
        assert live.wait_gone("odometry", 10)
        assert "stopped" in p.stdout.read()
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def test_the_commands_use_one_blas_thread_unless_the_environment_says_otherwise():
    import os

    code = ("import os; from rfcompass import cli; cli.one_blas_thread(); import numpy; "
            "print([os.environ.get(v) for v in cli.BLAS_THREADS])")
    blas = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
    env = {k: v for k, v in os.environ.items() if k not in blas}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "['1', '1', '1']"
    out = subprocess.run([sys.executable, "-c", code], env={**env, "OMP_NUM_THREADS": "4"}, capture_output=True,
                         text=True, timeout=60, check=True)
    assert out.stdout.strip() == "[None, '4', None]"  # the user's choice, left alone
