"""What the demo and the evaluation see of a fetch: task states, the simulated truth, a schema check of every message.

:class:`Recorder` reads ``rfc/sim/truth/**``, which no service reads; ``rfcompass demo`` and the
experiments (:mod:`rfcompass.experiments.meshrun`) measure with it.
"""

from __future__ import annotations

import itertools
import math
import threading
from collections import defaultdict

from ..core.frames import Rigid2, concat, wrap_angle
from ..mesh import codec, keys


class Recorder:
    """Everything the demo sees: task states, truth, and a schema check of every message."""

    def __init__(self, prefix: str, robot: str):
        self.prefix = prefix
        self.robot = robot
        self.lock = threading.Lock()
        self.cond = threading.Condition(self.lock)
        self.states: list[codec.Message] = []
        self.truth: dict[str, list[tuple[int, Rigid2]]] = defaultdict(list)
        self.seen: dict[str, dict] = {}
        self.invalid: list[str] = []
        self.count = 0

    def on_sample(self, sample) -> None:
        key = str(sample.key_expr)
        payload = sample.payload.to_bytes()
        try:
            msg = codec.decode(payload)
        except codec.WireError as exc:
            with self.lock:
                self.invalid.append(f"{key}: {exc}")
            return
        hit = keys.identify(key, self.prefix)
        problem = None
        if hit is None:
            problem = f"{key}: not in the key table"
        elif msg.schema not in hit[0].schemas:
            problem = f"{key}: carries {msg.schema}, the key table says {hit[0].schemas}"
        with self.cond:
            self.count += 1
            if problem:
                self.invalid.append(problem)
            row = self.seen.setdefault(key, {"schema": msg.full_schema, "n": 0})
            row["n"] += 1
            if hit is not None and hit[0] is keys.TRUTH:
                p = msg["pose"]
                self.truth[msg["body"]].append((msg.stamp_ns, Rigid2(p["x"], p["y"], p["yaw"])))
            elif hit is not None and hit[0] is keys.TASK_STATE:
                self.states.append(msg)
                self.cond.notify_all()

    def truth_at(self, body: str, stamp_ns: int) -> Rigid2 | None:
        with self.lock:
            samples = list(self.truth.get(body, ()))
        best = None
        for t, pose in samples:
            if t <= stamp_ns:
                best = pose
        return best or (samples[0][1] if samples else None)


def truth_error(rec: Recorder, robot: str, part: str, b: dict) -> tuple[float | None, float | None]:
    """Centre error (m) and orientation error (rad, folded mod π) of a step's estimate."""
    e = b["estimate"]
    if e is None or b["scan_stamp_ns"] is None:
        return None, None
    base = rec.truth_at(robot, b["scan_stamp_ns"])
    prt = rec.truth_at(part, b["scan_stamp_ns"])
    if base is None or prt is None:
        return None, None
    true = concat(prt, base.inverse())
    err = math.hypot(e["x"] - true.x, e["y"] - true.y)
    yerr = None if e["yaw"] is None else abs(float(wrap_angle(2 * (e["yaw"] - true.yaw)) / 2))
    return err, yerr


def path_length(poses: list[Rigid2]) -> float:
    return float(sum(math.hypot(b.x - a.x, b.y - a.y) for a, b in itertools.pairwise(poses)))


def robot_costs(before: dict, after: dict) -> dict:
    """What the task cost the robots, from the world's status before and after it.

    ``robot_time_s`` is the world's clock from the task request to the task end (real time while
    the robots wait for the other stages, physical durations while they move and scan; see
    :class:`rfcompass.world.clock.SimClock`); ``reader_path_m`` what the reader robot drove,
    ``passes`` and ``scans`` what it made. ``robot_time_by_s`` splits the robot time by what it was
    spent on (the world's ``busy_s``: ``passes``, ``transit`` — the reader robot between passes —,
    ``base``, ``hand``, ``grasp``) and ``waiting``, the rest: the robots standing while the other
    stages computed or the messages travelled. None where the world did not say.
    """
    def diff(name, scale=1.0):
        if name not in before or name not in after:
            return None
        return (after[name] - before[name]) * scale

    robot = diff("clock_ns", 1e-9)
    by = None
    b0, b1 = before.get("busy_s"), after.get("busy_s")
    if isinstance(b0, dict) and isinstance(b1, dict) and robot is not None:
        by = {k: float(b1[k]) - float(b0.get(k, 0.0)) for k in b1}
        by["waiting"] = max(0.0, robot - sum(by.values()))
    return {"robot_time_s": robot, "reader_path_m": diff("reader_path_m"),
            "passes": diff("passes"), "scans": diff("scans"), "robot_time_by_s": by}


BUSY_WORDS = {"passes": "passes", "transit": "reader between passes", "base": "base moves", "hand": "hand moves",
              "grasp": "grasps", "waiting": "waiting for the other stages"}


def describe_robot_time(by: dict | None) -> str:
    """``robot_time_by_s`` in words: 'passes 250 s, reader between passes 80 s, ...' (largest first)."""
    if not by:
        return ""
    return ", ".join(f"{BUSY_WORDS.get(k, k)} {v:.0f} s" for k, v in sorted(by.items(), key=lambda kv: -kv[1]))


def fault_summary(supervision: dict, states: list, task_id: str, stats: dict) -> dict:
    """What went wrong on the way and what it cost: restarts, the task's waits and retries, lost passes.

    ``waits`` are the planner's ``waiting`` events (a service it needs was gone), ``retries`` its
    scans made again; ``sensing`` is what tag_sensing recovered or lost of the passes' reads.
    """
    mine = [m.body for m in states if m.body["task_id"] == task_id]
    sensing = {k: v for k, v in stats.get("tag_sensing/main", {}).get("extra", {}).items()
               if k in ("gaps", "stalls", "late", "abandoned_passes", "passes_incomplete", "passes_recovered",
                        "passes_lost")}
    return {
        "given_up": supervision["given_up"],
        "supervisor_events": supervision["events"],
        "waits": [b["message"] for b in mine if b["event"] == "waiting"],
        "resumes": [b["message"] for b in mine if b["event"] == "resumed"],
        "recovered": [b["message"] for b in mine if b["event"] == "recovered"],
        "retries": [b["message"] for b in mine if b["event"] == "retry"],
        "sensing": sensing,
    }
