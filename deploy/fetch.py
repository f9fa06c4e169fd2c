#!/usr/bin/env python3
"""Ask a running deployment to fetch a part, print its steps, exit 0 when it was grasped.

    python deploy/fetch.py table_leg_3 --connect tcp/192.0.2.10:7447

Waits (on liveliness tokens) until the planner and the services it needs are up, sends the
task, and prints the planner's task states until the task ends (1: not grasped, 2: no mesh).
"""

from __future__ import annotations

import argparse
import sys
import threading

import zenoh

from rfcompass.mesh import codec, keys
from rfcompass.mesh.monitor import tool_config
from rfcompass.mesh.runtime import LivenessWatch, query
from rfcompass.mesh.settings import add_zenoh_arguments
from rfcompass.planner.service import DEFAULT_REQUIRES


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("part")
    ap.add_argument("--robot", default="youbot")
    ap.add_argument("--prefix", default=keys.DEFAULT_PREFIX)
    ap.add_argument("--task-id", default="fetch")
    ap.add_argument("--wait", type=float, default=120.0, help="seconds to wait for the services")
    ap.add_argument("--timeout", type=float, default=300.0, help="seconds the task may take")
    add_zenoh_arguments(ap)
    args = ap.parse_args(argv)
    done = threading.Event()
    final = {}
    with zenoh.open(tool_config(args)) as session, LivenessWatch(session, args.prefix) as live:
        if not live.wait_for(["planner", "catalog", *DEFAULT_REQUIRES], args.wait):
            print(f"fetch: services up: {sorted(live.services())}", file=sys.stderr)
            return 2

        def on_state(sample):
            b = codec.decode(sample.payload.to_bytes(), "rfc.task.state").body
            if b["task_id"] != args.task_id:
                return
            print(f"{b['step']:>3} {b['state']:<12} {b['event']:<12} {b['message']}", flush=True)
            if b["event"] == "finished":
                final.update(b)
                done.set()

        sub = session.declare_subscriber(keys.TASK_STATE.key(args.prefix, robot=args.robot),
                                         zenoh.handlers.FifoChannel(1000))
        reader = threading.Thread(target=lambda: [on_state(s) for s in sub], daemon=True)
        reader.start()
        r = query(session, keys.TASK.key(args.prefix, robot=args.robot), schema="rfc.task",
                  body={"task_id": args.task_id, "action": "fetch", "part": args.part}, timeout=10)
        if not r or not r[0].ok:
            print(f"fetch: refused: {r[0].describe() if r else 'no reply'}", file=sys.stderr)
            return 1
        done.wait(args.timeout)
        sub.undeclare()  # ends the channel: the reader's loop returns
        # a thread still inside Zenoh's receive when the interpreter exits aborts the process
        # ("FATAL: exception not rethrown", seen once in 15 runs of the fault matrix): wait for it
        reader.join(5.0)
    print(f"result: {final.get('state', 'timeout')}: {final.get('message', '')}")
    return 0 if final.get("state") == "done" else 1


if __name__ == "__main__":
    raise SystemExit(main())
