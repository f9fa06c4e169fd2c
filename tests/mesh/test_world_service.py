"""The world as a process: it keeps answering while it simulates a scan, and says what a scan cost."""

from __future__ import annotations

import json
import threading

import pytest

zenoh = pytest.importorskip("zenoh")

from rfcompass.mesh import codec, keys  # noqa: E402
from rfcompass.mesh.procs import Mesh, client_config, free_port  # noqa: E402
from rfcompass.mesh.runtime import LivenessWatch, _every_reply, reply_from_zenoh, statuses  # noqa: E402

pytestmark = pytest.mark.mesh


def test_world_answers_its_status_while_it_simulates_a_scan(tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    mesh = Mesh(ep, tmp_path / "logs", overrides={"world": ["track_plan=scan", "tracks_per_scan=2", "seed=4",
                                                            "distance=2.5"]})
    with mesh:
        mesh.start(["router", "catalog", "world"])
        with zenoh.open(client_config(ep)) as session, LivenessWatch(session) as live:
            problem = mesh.wait_ready(live, ["router", "catalog", "world"], 60)
            assert problem is None, problem + mesh.tail("world")
            replies, done = [], threading.Event()

            def on_reply(r):
                replies.append(reply_from_zenoh(r, "rfc.scan.reply"))
                if replies[-1].msg is not None and replies[-1].msg["state"] != "accepted":
                    done.set()

            payload = codec.encode("rfc.scan.request", {"scan_id": "s1", "plan": {"passes": 2, "speed": 0.2}},
                                   frame="")
            session.get(keys.SCAN.key(reader="reader"), zenoh.handlers.Callback(on_reply, done.set),
                        payload=payload, timeout=180.0, **_every_reply())
            # while the passes are simulated, the status query is answered and says so
            seen_scanning = False
            while not done.is_set() and not seen_scanning:
                st = statuses(session, service="world", timeout=10.0).get("world/main")
                assert st is not None, "the world did not answer its status during the scan"
                seen_scanning = st["extra"]["scanning"] == "s1"
            assert done.wait(180), "no final scan reply"
            states = [r.msg["state"] for r in replies if r.msg is not None]
            assert states[0] == "accepted" and states[-1] == "done", [r.describe() for r in replies]
            assert seen_scanning, "never saw the world busy with the scan"
            final = replies[-1].msg
            st = statuses(session, service="world", timeout=10.0)["world/main"]["extra"]
            assert st["scanning"] is None and st["passes"] == 2
            assert st["reader_path_m"] == pytest.approx(final["reader_path_m"], abs=1e-3)
            # what the robots' clock went to: two passes of 2 m at 0.2 m/s and their stops; the drive between them
            busy = st["busy_s"]
            assert busy["passes"] == pytest.approx(2 * (2.0 / 0.2 + 1.0), abs=1e-3)
            assert busy["passes"] + busy["transit"] == pytest.approx(final["duration_s"], abs=1e-3)
            assert busy["base"] == busy["hand"] == busy["grasp"] == 0.0
            # the scan's robot time is its physical duration, not the simulation's compute time
            assert final["t_end_ns"] - final["t_start_ns"] == pytest.approx(final["duration_s"] * 1e9, abs=10)
            assert json.dumps(final.body, default=str)
