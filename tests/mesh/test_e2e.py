"""Every service as its own process on loopback: the demo, faults (kill and restart mid-task),
garbage on every input and malformed queries. Bounded in time; processes are always cleaned up."""

from __future__ import annotations

import json
import threading
import time

import msgpack
import numpy as np
import pytest

zenoh = pytest.importorskip("zenoh")

from rfcompass.mesh import codec, keys  # noqa: E402
from rfcompass.mesh.procs import ALL_SERVICES, Mesh, client_config, free_port  # noqa: E402
from rfcompass.mesh.runtime import LivenessWatch, query, statuses  # noqa: E402
from rfcompass.mesh.supervise import RestartPolicy  # noqa: E402

pytestmark = [pytest.mark.mesh, pytest.mark.slow]

# A bounded task: the planner gives up after this many scans (the fault tests are about the mesh
# surviving faults, not about how often the sensing chain gets the grasp).
QUICK = ['fetch={"max_scans": 14, "max_attempts": 3}']
# The garbage test's task: three scans, the last two after the garbage (each a scan, its reads,
# sweeps, proximity and estimate, and the commands that follow), then the task ends, grasped or given
# up; a longer task would only repeat those steps.
SHORT = ['fetch={"max_scans": 3, "max_attempts": 3}']


class TaskWatch:
    """Task states of the planner, collected from a subscriber (waited on with a condition)."""

    def __init__(self, session):
        self.cond = threading.Condition()
        self.states: list[dict] = []
        self.sub = session.declare_subscriber("rfc/youbot/task/state", zenoh.handlers.FifoChannel(10_000))
        self.thread = threading.Thread(target=self._drain, daemon=True)
        self.thread.start()

    def _drain(self):
        for s in self.sub:
            b = codec.decode(s.payload.to_bytes(), "rfc.task.state").body
            with self.cond:
                self.states.append(b)
                self.cond.notify_all()

    def wait(self, pred, timeout):
        with self.cond:
            return self.cond.wait_for(lambda: any(pred(b) for b in self.states), timeout)

    def wait_count(self, event, n, timeout):
        """Wait until ``event`` was seen more than ``n`` times."""
        with self.cond:
            return self.cond.wait_for(lambda: sum(b["event"] == event for b in self.states) > n, timeout)

    def count(self, event):
        with self.cond:
            return sum(b["event"] == event for b in self.states)

    def events(self, task_id):
        with self.cond:
            return [b["event"] for b in self.states if b["task_id"] == task_id]

    def close(self):
        self.sub.undeclare()
        self.thread.join(5)


@pytest.fixture
def mesh(tmp_path, request):
    """Every service on loopback; the planner's settings :data:`QUICK`, or the test's (indirect parameter)."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    planner = getattr(request, "param", QUICK)
    # the ideal world: these tests are about faults, and the chain is built on its closed forms
    m = Mesh(ep, tmp_path / "logs", overrides={"planner": planner, "world": ["distance=2.0", "seed=2", "ideal=true"]})
    with m:
        m.start(["router", *ALL_SERVICES])
        with zenoh.open(client_config(ep)) as session, LivenessWatch(session) as live:
            problem = m.wait_ready(live, ["router", *ALL_SERVICES], 60)
            if problem:
                pytest.fail(f"mesh did not start ({problem}): " + json.dumps({n: m.tail(n, 5) for n in ALL_SERVICES}))
            watch = TaskWatch(session)
            try:
                yield m, session, live, watch
            finally:
                watch.close()


def start_task(session, task_id, part="table_leg_3"):
    r = query(session, keys.TASK.key(robot="youbot"), schema="rfc.task",
              body={"task_id": task_id, "action": "fetch", "part": part}, expect="rfc.task.state", timeout=10)
    assert r and r[0].ok, r[0].describe() if r else "no reply"


def test_demo_grasps_the_part_and_everything_validates(demo_run):
    """The demo's traffic (tests/mesh/conftest.py ``demo_run``, with the view and ROS 2 beside it):
    the part is grasped, every key is in the key table, every message validates. The timeouts are
    generous waits on the task's end, not a time budget (its time is measured in
    tools/bench_mesh_fetch.py and docs/benchmarks.md)."""
    p, out, summary = demo_run, demo_run.out, demo_run.summary
    assert summary is not None, f"no summary (exit {p.returncode}):\n{p.stdout[-3000:]}{p.stderr[-3000:]}"
    # seed 1, the default (small_lab): grasped in every run measured with this chain
    assert summary["grasped"], f"the demo did not grasp the part: {summary['reason']}\n{p.stdout[-3000:]}"
    assert p.returncode == 0, p.stdout + p.stderr
    assert summary["messages"] > 100
    assert summary["invalid"] == [], summary["invalid"][:5]
    seen = {keys.identify(k)[0].name for k in summary["keys"]}
    assert {"reads", "sweep", "proximity", "estimate", "wheel", "odom", "arm", "cmd", "cmd_state", "task_state",
            "truth"} <= seen
    for key, row in summary["keys"].items():
        spec, _ = keys.identify(key)
        assert row["schema"].rsplit(".v", 1)[0] in spec.schemas
    assert all(c == 0 for c in summary["exit_codes"].values()), summary["exit_codes"]
    assert (out / "path.png").stat().st_size > 1000
    assert all(v == 0 for v in summary["errors"].values()), summary["errors"]


@pytest.mark.full
def test_kill_and_restart_proximity_then_localization_mid_task(mesh):
    m, session, live, watch = mesh
    start_task(session, "faults")
    assert watch.wait(lambda b: b["event"] == "observation", 60), "no first step"
    for name in ("proximity", "localization"):
        m.stop(name, kill=True)
        assert live.wait_gone(name, 15)
        assert watch.wait(lambda b, n=name: b["event"] == "waiting" and n in b["message"], 15), \
            f"planner did not notice {name} going"
        resumed, steps = watch.count("resumed"), watch.count("observation")
        m.start([name])
        assert live.wait_for([name], 30)
        assert watch.wait_count("resumed", resumed, 30), f"no resume after {name} came back"
        assert watch.wait_count("observation", steps, 60) or watch.count("finished"), \
            f"no step after {name} came back"
    assert watch.wait(lambda b: b["event"] == "finished" and b["task_id"] == "faults", 90), "task did not end"
    final = [b for b in watch.states if b["event"] == "finished"][-1]
    assert final["state"] in ("done", "failed")
    assert "did not finish a command" not in final["message"] and "timed out" not in final["message"]
    assert m.procs["proximity"].running() and m.procs["localization"].running()


@pytest.mark.full
def test_planner_then_proximity_killed_mid_task_come_back_and_the_task_grasps(tmp_path):
    """SIGKILL the planner while a command is under way, then proximity: the supervisor restarts
    both, the planner takes its task up from the router's kept state (same task, the guard's
    sequence continued: no command refused as out of sequence), and the part is grasped. The ideal
    world: this is about the wire, not the estimators."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    m = Mesh(ep, tmp_path / "logs", supervise=RestartPolicy(),
             overrides={"planner": ['fetch={"max_scans": 40}'], "world": ["distance=2.0", "seed=2", "ideal=true"]})
    with m, zenoh.open(client_config(ep)) as session, LivenessWatch(session) as live:
        m.start(["router", *ALL_SERVICES])
        assert m.wait_ready(live, ["router", *ALL_SERVICES], 60) is None
        watch = TaskWatch(session)
        try:
            start_task(session, "resume")
            assert watch.wait(lambda b: b["event"] == "command" and b["cmd_seq"] >= 1, 90), "no command sent"
            m.kill("planner")
            assert watch.wait(lambda b: b["event"] == "recovered" and b["task_id"] == "resume", 60), \
                "the restarted planner did not take its task up"
            steps = watch.count("observation")
            assert watch.wait_count("observation", steps, 90), "no step after the planner came back"
            m.kill("proximity")
            assert watch.wait(lambda b: b["event"] == "waiting" and "proximity" in b["message"], 30)
            assert watch.wait(lambda b: b["event"] == "finished" and b["task_id"] == "resume", 300), "task did not end"
            final = [b for b in watch.states if b["event"] == "finished"][-1]
            guard = statuses(session, service="world")["world/main"]["extra"]["guard"]
        finally:
            watch.close()
        restarts = m.restarts()
    assert final["state"] == "done", final["message"]
    assert restarts["planner"] == 1 and restarts["proximity"] == 1, restarts
    # the restarted planner's commands continued the task's sequence
    assert not set(guard["refused"]) & {"out_of_sequence", "replay", "not_active_task"}, guard
    assert guard["task_id"] == "resume"
    events = [b["event"] for b in watch.states]
    after = [b["cmd_seq"] for b in watch.states[events.index("recovered"):] if b["event"] == "command"]
    assert after and after == sorted(set(after)), after  # one sequence, rising, from the restart on


def garbage_inputs() -> dict[str, list[bytes]]:
    """Per key: payloads that must be refused (not msgpack, wrong schema/version, NaN, unknown ids, geometry)."""
    nan_odom = msgpack.unpackb(codec.encode("rfc.odom", {
        "robot": "youbot", "seq": 1, "pose": {"x": 0.0, "y": 0.0, "yaw": 0.0}, "covariance": np.eye(3),
        "travel": 0.0, "moving": False}, frame="odom"))
    nan_odom["pose"]["x"] = float("nan")
    v2 = dict(nan_odom, version=2)
    junk = [b"\x00\x01garbage", msgpack.packb([1, 2, 3]), msgpack.packb(nan_odom), msgpack.packb(v2)]
    far_wheel = codec.encode("rfc.wheel", {"robot": "youbot", "seq": 99, "t_ns": np.array([time.time_ns()]),
                                           "delta": np.array([[25.0, 0.0, 0.0]])}, frame="youbot/base")
    other_robot = codec.encode("rfc.cmd", {"cmd_id": "x", "robot": "r2d2", "task_id": "garbage", "seq": 1,
                                           "action": "stop"}, frame="r2d2/base")
    far_cmd = codec.encode("rfc.cmd", {"cmd_id": "bad", "robot": "youbot", "task_id": "garbage", "seq": 1,
                                       "action": "move_base", "target": {"x": 40.0, "y": 0.0, "yaw": 0.0}},
                           frame="youbot/base")
    untasked = codec.encode("rfc.cmd", {"cmd_id": "old", "robot": "youbot", "action": "move_base",
                                        "target": {"x": 0.1, "y": 0.0, "yaw": 0.0}}, frame="youbot/base", version=1)
    ghost_part = codec.encode("rfc.proximity", {
        "sweep_id": "g", "robot": "youbot", "part": "ghost", "status": "ok", "message": "", "object_tags": ["P1"],
        "robot_tags": ["H1", "H2"],
        "distance": np.array([[0.1, 0.2]])}, frame="reader/odom")
    ghost_tag = codec.encode("rfc.proximity", {
        "sweep_id": "g2", "robot": "youbot", "part": "table_leg_1", "status": "ok", "message": "",
        "object_tags": ["P9"], "robot_tags": ["H1", "H2"], "distance": np.array([[0.1, 0.2]])}, frame="reader/odom")
    return {
        "rfc/reader/reads": junk, "rfc/reader/sweep": junk, "rfc/youbot/wheel": [*junk, far_wheel],
        "rfc/youbot/odom": junk, "rfc/youbot/arm": junk, "rfc/youbot/cmd": [*junk, other_robot, far_cmd, untasked],
        "rfc/youbot/cmd/state": junk, "rfc/youbot/proximity/ghost": [*junk, ghost_part],
        "rfc/youbot/proximity/table_leg_1": [ghost_tag], "rfc/youbot/estimate/table_leg_3": junk,
        "rfc/catalog/changed": junk,
    }


@pytest.mark.parametrize("mesh", [SHORT], indirect=True, ids=["three scans"])
def test_garbage_everywhere_during_a_task(mesh):
    m, session, live, watch = mesh
    start_task(session, "garbage")
    assert watch.wait(lambda b: b["event"] == "observation", 60)
    for key, payloads in garbage_inputs().items():
        for payload in payloads:
            session.put(key, payload)
    bad_queries = [
        ("rfc/reader/scan", b"\xffnot msgpack"), ("rfc/reader/scan", None),
        ("rfc/youbot/grasp/table_leg_3", b"\x93\x01\x02\x03"), ("rfc/youbot/task", b"garbage"),
        ("rfc/youbot/estimate/table_leg_3", b"payload where none is taken"), ("rfc/youbot/estimate/ghost", None),
        ("rfc/catalog/part/ghost", None), ("rfc/catalog/robot/youbot", b"x"), ("rfc/svc/planner/main/status", b"x"),
    ]
    for sel, payload in bad_queries:
        replies = list(session.get(sel, payload=payload, timeout=10)) if payload is not None else \
            list(session.get(sel, timeout=10))
        assert replies, f"no reply to {sel}"
        for r in replies:
            assert r.err is not None, f"{sel}: a bad query got an ok reply"
            err = codec.decode(r.err.payload.to_bytes(), "rfc.error")
            assert err["code"] and err["message"]
    # everyone is still up, and counted what it refused
    st = statuses(session)
    for name in ("world", "tag_sensing", "odometry", "proximity", "localization", "grasp", "planner", "catalog"):
        s = st.get(f"{name}/main")
        assert s is not None, f"{name} does not answer its status any more"
        assert s["counters"]["rejected"] > 0, f"{name} rejected nothing: {s['counters']}"
        assert m.procs[name].running()
    assert watch.wait(lambda b: b["event"] == "finished" and b["task_id"] == "garbage", 90), "task did not end"
    final = [b for b in watch.states if b["event"] == "finished"][-1]
    assert "did not finish a command" not in final["message"]
    assert set(live.services()) >= {"router", *ALL_SERVICES}
