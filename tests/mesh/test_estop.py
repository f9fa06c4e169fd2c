"""The e-stop and the dead man over the services (loopback): a motion cut short, the task paused, and
resumed (measuring first) only on release. The world paces its motions in real time here
(``motion_pace = 1``), so that a stop lands in the middle of one. Bounded; processes cleaned up."""

from __future__ import annotations

import json
import subprocess
import sys
import threading

import pytest

zenoh = pytest.importorskip("zenoh")

from rfcompass.mesh import codec, keys  # noqa: E402
from rfcompass.mesh.procs import ALL_SERVICES, Mesh, client_config, free_port  # noqa: E402
from rfcompass.mesh.runtime import LivenessWatch, query, statuses  # noqa: E402

pytestmark = [pytest.mark.mesh, pytest.mark.slow]


class Watch:
    """Every message on some keys, in arrival order, waited on with a condition."""

    def __init__(self, session, key_schemas: dict[str, str]):
        self.cond = threading.Condition()
        self.seen: list[tuple[str, dict]] = []
        self.stamps: list[int] = []
        self.subs = [session.declare_subscriber(k, lambda s, n=n: self._add(n, s)) for k, n in key_schemas.items()]

    def _add(self, schema, sample):
        msg = codec.decode(sample.payload.to_bytes(), schema)
        with self.cond:
            self.seen.append((schema, msg.body))
            self.stamps.append(msg.stamp_ns)
            self.cond.notify_all()

    def wait(self, pred, timeout, since: int = 0) -> dict | None:
        """The first message (from index ``since``) for which ``pred(schema, body)`` holds, or None."""
        with self.cond:
            ok = self.cond.wait_for(lambda: any(pred(s, b) for s, b in self.seen[since:]), timeout)
            return next((b for s, b in self.seen[since:] if pred(s, b)), None) if ok else None

    def after(self, index) -> list[tuple[int, str, dict]]:
        """Messages from ``index`` on, in the order their senders stamped them (the planner stamps
        both its task states and its commands; priorities may deliver them out of that order)."""
        with self.cond:
            return sorted(((t, s, b) for t, (s, b) in zip(self.stamps[index:], self.seen[index:], strict=True)),
                          key=lambda x: x[0])

    def __len__(self):
        with self.cond:
            return len(self.seen)

    def close(self):
        for s in self.subs:
            s.undeclare()


PACED = ["distance=2.0", "seed=1", "motion_pace=1.0"]


@pytest.fixture
def paced_mesh(tmp_path, request):
    """Every service on loopback, the world's motions in real time; its settings :data:`PACED`, or the
    test's (indirect parameter)."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    m = Mesh(ep, tmp_path / "logs", overrides={
        "world": getattr(request, "param", PACED),
        "planner": ["scan_timeout=90", "cmd_timeout=60"]})  # the fetch's own limits: the resumed one must grasp
    with m:
        m.start(["router", *ALL_SERVICES])
        with zenoh.open(client_config(ep)) as session, LivenessWatch(session) as live:
            problem = m.wait_ready(live, ["router", *ALL_SERVICES], 90)
            if problem:
                pytest.fail(f"mesh did not start ({problem}): " + json.dumps({n: m.tail(n, 5) for n in ALL_SERVICES}))
            watch = Watch(session, {keys.CMD_STATE.key(robot="youbot"): "rfc.cmd.state",
                                    keys.TASK_STATE.key(robot="youbot"): "rfc.task.state",
                                    keys.CMD.key(robot="youbot"): "rfc.cmd"})
            try:
                yield m, ep, session, live, watch
            finally:
                watch.close()


def _start(session, task_id):
    r = query(session, keys.TASK.key(robot="youbot"), schema="rfc.task",
              body={"task_id": task_id, "action": "fetch", "part": "table_leg_3"}, expect="rfc.task.state", timeout=10)
    assert r and r[0].ok, r[0].describe() if r else "no reply"


def _moving(s, b):
    return s == "rfc.cmd.state" and b["state"] == "accepted" and b["action"] == "move_base"


def _estop(ep, *extra):
    return subprocess.run([sys.executable, "-m", "rfcompass.cli", "estop", "--connect", ep, "--reason", "test",
                           *extra], capture_output=True, text=True, timeout=60)


# what is under test is that the task resumes whole after the release (measures first, then
# fetches and grasps), not the sensing's centimetres: on the realistic world a fetch misses within
# its attempts 3 times in 18 whatever the e-stop does (issue 11); on the ideal world's one fixed
# channel a tag of this scene's part went unplaced for six steps of its demo (2 of 13 runs failed);
# the ideal world with the reader hopping, as an FCC reader must, grasps this scene at once
@pytest.mark.full
@pytest.mark.parametrize("paced_mesh", [[*PACED, "ideal=true", 'realism={"hopping": true}']], indirect=True,
                         ids=["ideal world, hopping"])
def test_estop_mid_motion_pauses_the_task_and_only_a_release_resumes_it(paced_mesh):
    _m, ep, session, _live, watch = paced_mesh
    _start(session, "stop-me")
    since = 0
    for _attempt in range(4):  # a short move may end before the stop's command has started: the next one
        moving = watch.wait(_moving, 240, since=since)
        assert moving, "no base motion started"
        p = _estop(ep)
        assert p.returncode == 0, p.stdout + p.stderr
        stopped = watch.wait(lambda s, b, m=moving: s == "rfc.cmd.state" and b["cmd_id"] == m["cmd_id"]
                             and b["state"] in ("stopped", "done"), 30)
        assert stopped, "the moving command neither stopped nor ended"
        if stopped["state"] == "stopped":
            break
        since = len(watch)
        p = _estop(ep, "--release")
        assert p.returncode == 0, p.stdout + p.stderr
    assert stopped["state"] == "stopped" and stopped["code"] == "estop", stopped
    paused = watch.wait(lambda s, b: s == "rfc.task.state" and b["event"] == "estop", 30, since=since)
    assert paused and paused["state"] == "paused", paused
    world = statuses(session, service="world")["world/main"]["extra"]
    assert world["last_estop"]["cut_motion"] and world["last_estop"]["sim_latency_s"] <= 0.1, world["last_estop"]
    assert world["guard"]["estop"] and not world["moving"]
    # nothing moves while the stop holds: no command is sent
    mark = len(watch)
    assert watch.wait(lambda s, b: s == "rfc.cmd", 3, since=mark) is None, "a command was sent during the e-stop"
    p = _estop(ep, "--release")
    assert p.returncode == 0, p.stdout + p.stderr
    released = watch.wait(lambda s, b: s == "rfc.task.state" and b["event"] == "released", 30, since=mark)
    assert released, "no release in the task state"
    done = watch.wait(lambda s, b: s == "rfc.task.state" and b["event"] == "finished", 600)
    assert done, "the task did not end after the release"
    planner = [(s, b) for _t, s, b in watch.after(mark) if s in ("rfc.cmd", "rfc.task.state")]
    since = next(i for i, (s, b) in enumerate(planner) if s == "rfc.task.state" and b["event"] == "released")
    events = [b["event"] if s == "rfc.task.state" else "cmd" for s, b in planner[since:]]
    assert "cmd" in events, events
    assert "observation" in events[:events.index("cmd")], f"the task moved again before it measured: {events}"
    trail = [f"{b['event']}: {b.get('message', '')[:160]}" for s, b in planner[since:] if s == "rfc.task.state"]
    assert done["state"] == "done", f"the resumed fetch did not grasp: {done['message']}\n" + "\n".join(trail)


# the ideal world: the first motion comes after one scan of it, cheaper to simulate and to sense
# than the realistic world's, and the dead man does not depend on what the sensing saw
@pytest.mark.parametrize("paced_mesh", [[*PACED, "ideal=true"]], indirect=True, ids=["ideal world"])
def test_dead_man_stops_the_base_when_the_planner_goes(paced_mesh):
    m, _ep, session, live, watch = paced_mesh
    _start(session, "dead-man")
    moving = watch.wait(_moving, 240)
    assert moving, "no base motion started"
    m.stop("planner")
    assert live.wait_gone("planner", 30)
    stopped = watch.wait(lambda s, b: s == "rfc.cmd.state" and b["cmd_id"] == moving["cmd_id"]
                         and b["state"] in ("stopped", "done"), 30)
    assert stopped and stopped["state"] == "stopped" and stopped["code"] == "no_planner", stopped
    world = statuses(session, service="world")["world/main"]["extra"]
    assert not world["moving"] and world["guard"]["planners"] == 0
