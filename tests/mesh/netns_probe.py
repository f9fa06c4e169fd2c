"""What an outsider or a restricted identity can do against a secured deployment (run inside a namespace).

    python netns_probe.py connect ENDPOINT CA [CERTS IDENTITY]   # can a session be opened at all?
    python netns_probe.py intrude ENDPOINT CERTS IDENTITY        # puts on cmd and estop, asks for a task
    python netns_probe.py status ENDPOINT CERTS IDENTITY [S1,S2]  # every service's restarts and extra status
                                                                 # (once services S1, S2, ... are up)

Prints one JSON object. ``intrude`` waits for the world and the planner, reads the world's status,
puts a well-formed command (next in the planner's sequence as far as anyone can tell), an e-stop,
asks the planner for a task, watches the world's and planner's counters for 2 s and reads them again.
Bounded: every wait has a timeout.
"""

from __future__ import annotations

import json
import sys
import time

import zenoh

from rfcompass.mesh import codec, keys
from rfcompass.mesh.procs import client_config
from rfcompass.mesh.runtime import LivenessWatch, query, statuses


def connect(endpoint: str, ca: str, certs: str | None = None, identity: str | None = None) -> dict:
    if certs:
        conf = client_config(endpoint, certs=certs, identity=identity)
    else:
        conf = zenoh.Config()  # the deployment's CA to check the router, but no certificate of its own
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(ca))
        conf.insert_json5("transport/link/tls/enable_mtls", "true")
        conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/timeout_ms", json.dumps({"router": 5000, "peer": 5000, "client": 5000}))
    try:
        with zenoh.open(conf) as s:
            seen = [str(r.ok.key_expr) for r in s.liveliness().get("rfc/svc/**", timeout=3) if r.ok]
            return {"connected": True, "tokens": seen}
    except zenoh.ZError as exc:
        return {"connected": False, "error": str(exc)[:300]}


def _world(session) -> dict:
    st = statuses(session, service="world", timeout=3.0).get("world/main", {}).get("extra", {})
    return {"executed": st.get("executed"), "guard": st.get("guard")}


def intrude(endpoint: str, certs: str, identity: str) -> dict:
    out: dict = {}
    with zenoh.open(client_config(endpoint, certs=certs, identity=identity)) as s, LivenessWatch(s) as live:
        out["services_seen"] = live.wait_for(["world", "planner"], 60)
        out["before"] = _world(s)
        now = time.time_ns()
        cmd = codec.encode("rfc.cmd", {"cmd_id": "intruder-1", "robot": "youbot", "task_id": "intruder", "seq": 1,
                                       "action": "move_base", "target": {"x": 0.3, "y": 0.0, "yaw": 0.0}},
                           frame="youbot/base", stamp_ns=now)
        stop = codec.encode("rfc.estop", {"estop_id": "intruder", "robot": "youbot", "action": "stop",
                                          "reason": "not allowed"}, frame="", stamp_ns=now)
        s.put(keys.CMD.key(robot="youbot"), cmd)
        s.put(keys.ESTOP.key(robot="youbot"), stop)
        task = query(s, keys.TASK.key(robot="youbot"), schema="rfc.task",
                     body={"task_id": "intruder", "action": "fetch", "part": "table_leg_3"}, timeout=3)
        out["task_replies"] = [r.describe() for r in task]
        time.sleep(2.0)
        out["after"] = _world(s)
        planner = statuses(s, service="planner", timeout=3.0).get("planner/main", {}).get("extra", {})
        out["planner_task"] = planner.get("task")
    return out


def status(endpoint: str, certs: str, identity: str, wait: str = "") -> dict:
    with zenoh.open(client_config(endpoint, certs=certs, identity=identity)) as s, LivenessWatch(s) as live:
        if wait:
            live.wait_for(wait.split(","), 90)
        return {name: {"restarts": st["restarts"], "extra": st["extra"], "counters": st["counters"]}
                for name, st in statuses(s, timeout=5.0).items()}


def main(argv: list[str]) -> int:
    what, *rest = argv
    result = {"connect": connect, "intrude": intrude, "status": status}[what](*rest)
    print(json.dumps(result, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
