"""The runs of the stages that are not compared with a reference: catalog, world and planner.

Each decides what "behaves as ours" means for its stage (``docs/conformance.md``): the catalog
answers the recorded entries; the world answers scans with their reads and carries commands
out; the planner, fed the recorded world, runs the recorded task to its end.
"""

from __future__ import annotations

import threading
import time
from collections import defaultdict
from collections.abc import Callable

import msgpack

from ..mesh import codec, keys
from . import checks, scenario
from .checks import BEHAVIOUR, PASS, PAUSE, QUERIES, Output, Row, row
from .harness import Harness, after_bad, bad_inputs, prologue, repack

# -- catalog -----------------------------------------------------------------------------------

def run_catalog(h: Harness, reference: list[Output] | None) -> list[Row]:
    rows, instance = prologue(h)
    had_token = rows[0].status == PASS
    p = h.prefix
    specs = (keys.CATALOG_ROBOT, keys.CATALOG_PART, keys.CATALOG_GRIPPER)
    asked = [(spec, spec.pattern(p)) for spec in specs]
    got: list[Output] = []
    for _spec, k in asked:
        got += h.query(k, ident=(k,))
    unknown_key = keys.CATALOG_PART.key(p, part="no_such_part")
    unknown = h.query(unknown_key, ident=(unknown_key,))
    recorded = {r["key"]: checks.lenient(r["payload"]) for r in h.rec.catalog}
    answered = {o.key: checks.lenient(o.payload) for o in got if o.kind == "reply"}
    problems = []
    missing = sorted(set(recorded) - set(answered))
    extra = sorted(set(answered) - set(recorded))
    differ = sorted(k for k in set(recorded) & set(answered) if not checks._same(
        {x: v for x, v in answered[k].items() if x != "stamp_ns"}, {x: v for x, v in recorded[k].items()
                                                                    if x != "stamp_ns"}))
    if missing:
        problems.append(f"no entry for {', '.join(missing[:4])}")
    if extra:
        problems.append(f"entries the recording does not have: {', '.join(extra[:4])}")
    if differ:
        problems.append(f"entries that differ from the recording: {', '.join(differ[:4])}")
    if not any(o.kind == "error" for o in unknown) or any(o.kind == "reply" for o in unknown):
        problems.append(f"{unknown_key} got no rfc.error")
    rows.append(row(BEHAVIOUR["catalog"], not problems, "; ".join(problems) or
                    f"{len(answered)} entries as recorded (robots, parts, grippers); an rfc.error for an unknown part"))
    time.sleep(h.opts.pause)
    h.set_phase("mid")
    mid = [o for _s, k in asked for o in h.query(k, ident=(k,))]
    mid_ok = {o.key for o in mid if o.kind == "reply"} == set(answered) and bool(answered)
    rows.append(row(PAUSE, mid_ok, f"after {h.opts.pause:g} s, the same {len(answered)} entries" if mid_ok else
                    f"after {h.opts.pause:g} s: {len([o for o in mid if o.kind == 'reply'])} replies"))
    h.set_phase("bad")
    t_bad = time.monotonic()
    any_payload = h.rec.traffic[0]["payload"] if h.rec.traffic else None
    targets = {}
    for spec, _k in asked:  # one recorded entry per queryable, asked with a payload it does not take
        key = next((r["key"] for r in h.rec.catalog if scenario.spec_of(r["key"], p) is spec), None)
        if key is not None:
            targets[key] = (spec, any_payload)
    sent, problems = bad_inputs(h, {}, targets)
    h.set_phase("tail")
    tail = [o for _s, k in asked for o in h.query(k, ident=(k,))]
    tail_ok = {o.key for o in tail if o.kind == "reply"} == set(answered) and bool(answered)
    rows.append(after_bad(h, instance, t_bad, had_token, sent, problems,
                           (tail_ok, "valid queries afterwards answered as before" if tail_ok else
                            "valid queries afterwards not answered as before")))
    n_q = len(asked) * 3 + 1
    n_ans = sum(1 for o in h.snapshot() if o.kind in ("reply", "error") and o.ident)
    rows.append(row(QUERIES, n_ans > 0, f"{n_q} queries, {n_ans} replies"))
    return rows


# -- world -------------------------------------------------------------------------------------

def run_world(h: Harness, reference: list[Output] | None) -> list[Row]:
    rows, instance = prologue(h)
    had_token = rows[0].status == PASS
    robot = h.rec.robot
    script = scenario.world_script(h.rec)
    results: dict[str, list[str]] = defaultdict(list)  # phase -> problems
    counts: dict[str, int] = defaultdict(int)

    def cmd_done(mark: int, cmd_id: str) -> Callable[[], bool]:
        def pred() -> bool:
            for o in h.since(mark):
                m = checks.lenient(o.payload) if o.kind == "put" and o.key.endswith("/cmd/state") else None
                if m and m.get("cmd_id") == cmd_id and m.get("state") in ("done", "failed", "rejected"):
                    return True
            return False
        return pred

    def play(phase: str) -> None:
        h.set_phase(phase)
        for a in script:
            if a["phase"] != phase:
                continue
            mark = h.mark()
            if a["spec"] is keys.SCAN:
                scan_id = f"conformance-{phase}-{len(h.outputs)}"
                payload = repack(a["payload"], scan_id=scan_id)
                got = h.query(a["key"], payload, ident=("scan", scan_id), timeout=max(h.opts.timeout, 120.0))
                results[phase] += _check_scan(h, mark, got, scan_id)
                counts["scans"] += 1
            else:
                # the robot's guard executes only the active task's commands, in sequence, stamped
                # within 2 s: the recorded command goes out as the next of the check's own task, now
                counts["seq"] += 1
                payload = repack(a["payload"], version=2, stamp_ns=time.time_ns(), task_id="conformance",
                                 seq=counts["seq"])
                m = msgpack.unpackb(payload, raw=False)
                h.put(a["key"], payload)
                counts["cmds"] += 1
                if not h.wait(cmd_done(mark, m["cmd_id"]), h.opts.timeout):
                    results[phase].append(f"command {m['cmd_id']} ({m['action']}) got no final cmd/state within "
                                          f"{h.opts.timeout:.0f} s")
                    continue
                results[phase] += _check_cmd_effects(h, mark, m, robot)

    # the world's dead man moves the robot only while a planner holds its token: the check plays one
    planner = h.session.liveliness().declare_token(keys.SVC_TOKEN.key(h.prefix, service="planner",
                                                                      instance="conformance"))
    play("head")
    time.sleep(h.opts.pause)
    play("mid")
    rows.append(row(PAUSE, not results["mid"], "; ".join(results["mid"]) or
                    f"after {h.opts.pause:g} s without input, the commands were carried out"))
    h.set_phase("bad")
    t_bad = time.monotonic()
    cmd = next(a for a in script if a["spec"] is keys.CMD)
    scan = script[0]
    sent, problems = bad_inputs(h, {cmd["key"]: cmd["payload"]}, {scan["key"]: (keys.SCAN, scan["payload"])})
    play("tail")
    planner.undeclare()
    rows.append(after_bad(h, instance, t_bad, had_token, sent, problems,
                           (not results["tail"], "; ".join(results["tail"]) or "a scan afterwards was made")))
    head = results["head"] + results["mid"]
    rows.append(row(BEHAVIOUR["world"], not head, "; ".join(head[:3]) or
                    f"{counts['scans']} scans answered, their reads complete; {counts['cmds']} commands carried out "
                    f"with their cmd/state, wheel and arm messages"))
    rows.append(row(QUERIES, bool(counts["scans"]), f"{counts['scans']} scan queries answered"))
    return rows


def _check_scan(h: Harness, mark: int, got: list[Output], scan_id: str) -> list[str]:
    replies = [checks.lenient(o.payload) or {} for o in got if o.kind == "reply"]
    wrong = [m for m in replies if m.get("schema") != "rfc.scan.reply" or m.get("scan_id") != scan_id]
    if wrong:
        return [f"scan {scan_id}: reply {wrong[0].get('schema')} for scan {wrong[0].get('scan_id')!r}"]
    final = [m for m in replies if m.get("state") in ("done", "failed")]
    if not final:  # "accepted" may come first; the last word is done or failed
        return [f"scan {scan_id}: no done or failed reply ({[m.get('state') for m in replies] or 'no reply'})"]
    m = final[-1]
    if m["state"] != "done":
        return []  # a failed scan is an answer; the reads below are only owed for a done one
    group, want = m["pass_id"], m["reads"]

    def reads() -> list[dict]:
        return [x for o in h.since(mark) if o.kind == "put" and o.key.endswith("/reads")
                and (x := checks.lenient(o.payload)) and x.get("group") == group]

    def complete() -> bool:
        rs = reads()
        return bool(rs) and len({r["pass_id"] for r in rs if r.get("last")}) >= rs[0].get("group_size", 1)

    if not h.wait(complete, h.opts.timeout):
        return [f"scan {scan_id}: the reads of {group} did not all come"]
    rs = reads()
    n = sum(len(r["tag_index"]) for r in rs)
    problems = [] if n == want else [f"scan {scan_id}: reply says {want} reads, the reads messages hold {n}"]
    by_pass: dict[str, list[int]] = defaultdict(list)
    for r in rs:
        by_pass[r["pass_id"]].append(r["seq"])
    for pid, seqs in by_pass.items():
        if seqs != list(range(len(seqs))):
            problems.append(f"pass {pid}: batches {seqs} not in sequence")
    return problems


def _check_cmd_effects(h: Harness, mark: int, cmd: dict, robot: str) -> list[str]:
    outs = h.since(mark)
    state = next(m for o in outs if o.kind == "put" and o.key.endswith("/cmd/state")
                 and (m := checks.lenient(o.payload)) and m.get("cmd_id") == cmd["cmd_id"]
                 and m.get("state") in ("done", "failed", "rejected"))
    if state["state"] == "rejected":
        return [f"command {cmd['cmd_id']} ({cmd['action']}) refused: {state.get('code')}: {state.get('message')}"]
    if state["state"] != "done":
        return []
    need = {"move_base": "wheel", "move_hand": "arm", "grasp": "arm"}.get(cmd["action"])
    if not need:
        return []
    key = f"{h.prefix}/{robot}/{need}"
    # the effect comes on its own key: it may still be on its way when the cmd/state is here
    if not h.wait(lambda: any(o.kind == "put" and o.key == key for o in h.since(mark)), 5.0):
        return [f"command {cmd['cmd_id']} ({cmd['action']}) done without a {need} message (waited 5 s)"]
    return []


def run_planner(h: Harness, reference: list[Output] | None) -> list[Row]:
    script = scenario.planner_script(h.rec)
    p, robot = h.prefix, h.rec.robot
    state = {"scan": 0, "cmd": 0, "grasps": 0, "paused_at": None, "after_pause": None, "extra_scans": 0}
    grasp_replies = {}
    for r in h.rec.reference.get("grasp", []):
        if r["kind"] == "reply" and r.get("ident"):
            grasp_replies[tuple(r["ident"])] = r["payload"]
    lock = threading.Lock()

    def on_scan(query) -> None:
        asked = h.decoded(query, "rfc.scan.request")
        if asked is None:
            return
        with lock:
            i = state["scan"]
            state["scan"] += 1
        if i >= len(script["scans"]) or script["scans"][i]["reply"] is None:
            state["extra_scans"] += 1
            h._error(query, "timeout", f"the conformance recording has no scan {i + 1} (it has "
                     f"{len(script['scans'])})")
            return
        entry = script["scans"][i]
        h._reply(query, str(query.key_expr), repack(entry["reply"], scan_id=asked["scan_id"]))
        if i == 1:  # the inputs pause: the scan's measurements come late
            state["paused_at"] = h.mark()
            time.sleep(h.opts.pause)
        for t in entry["inputs"]:
            h.put(t["key"], t["payload"])
        if i == 1:
            state["after_pause"] = h.mark()

    def on_grasp(query) -> None:
        asked = h.decoded(query, "rfc.grasp.request")
        if asked is None:
            return
        state["grasps"] += 1
        ident = (asked.get("sweep_id"), asked["part"])
        if ident in grasp_replies:
            h._reply(query, str(query.key_expr), grasp_replies[ident])
        else:
            h._error(query, "no_estimate", f"the conformance recording has no grasp for sweep {ident[0]}")

    h.serve(keys.SCAN.pattern(p), on_scan, record=keys.SCAN)
    h.serve(keys.GRASP.pattern(p), on_grasp, record=keys.GRASP)
    rows, instance = prologue(h)
    had_token = rows[0].status == PASS
    for t in script["initial"]:
        h.put(t["key"], t["payload"])

    cmd_key = keys.CMD.key(p, robot=robot)
    answered_cmds: set[str] = set()

    def pending_cmds() -> list[dict]:
        out = []
        for o in h.snapshot():
            if o.kind == "put" and o.key == cmd_key:
                m = checks.lenient(o.payload)
                if m and m.get("cmd_id") not in answered_cmds:
                    out.append(m)
        return out

    def finished() -> dict | None:
        for o in h.snapshot():
            if o.kind == "put" and o.key.endswith("/task/state"):
                m = checks.lenient(o.payload)
                if m and m.get("event") == "finished":
                    return m
        return None

    task = script["task"]
    got = h.query(task["key"], task["payload"], ident=("task",))
    accepted = [o for o in got if o.kind == "reply"]
    deadline = time.monotonic() + h.opts.task_timeout
    end = None
    while accepted and time.monotonic() < deadline:
        h.wait(lambda: bool(pending_cmds()) or finished() is not None, min(1.0, deadline - time.monotonic()))
        for m in pending_cmds():
            answered_cmds.add(m["cmd_id"])
            j = state["cmd"]
            state["cmd"] += 1
            inputs = script["cmds"][j] if j < len(script["cmds"]) else []
            for t in inputs:
                payload = t["payload"]
                if t["key"].endswith("/cmd/state"):
                    payload = repack(payload, cmd_id=m["cmd_id"], action=m.get("action"))
                h.put(t["key"], payload)
            if j >= len(script["cmds"]):
                h.put(keys.CMD_STATE.key(p, robot=robot), codec.encode("rfc.cmd.state", {
                    "cmd_id": m["cmd_id"], "robot": robot, "action": m.get("action", "stop"), "state": "failed",
                    "message": "the conformance recording has no more commands", "hand": {"x": 0.0, "y": 0.0,
                                                                                          "yaw": 0.0},
                    "grasped": None, "code": "not_ready"}, frame=f"{robot}/base"))
        end = finished()
        if end is not None:
            break
    problems = []
    if not accepted:
        problems.append(f"the task query got no rfc.task.state ({[o.kind for o in got]})")
    if state["scan"] == 0:
        problems.append("it never asked for a scan")
    if end is None and accepted:
        problems.append(f"the task did not finish within {h.opts.task_timeout:.0f} s")
    elif end is not None and end.get("state") != "done":
        problems.append(f"the task ended {end.get('state')}: {end.get('message')}")
    recorded_cmds = [checks.lenient(t["payload"]) for t in h.rec.traffic if t["kind"] == "put"
                     and scenario.spec_of(t["key"], p) is keys.CMD]
    mine = [checks.lenient(o.payload) for o in h.snapshot() if o.kind == "put" and o.key == cmd_key]
    same = sum(1 for a, b in zip(mine, recorded_cmds, strict=False) if a and b and a.get("action") == b.get("action")
               and all(abs(a.get("target", {}).get(k, 0) - b.get("target", {}).get(k, 0)) < 1e-3
                       for k in ("x", "y", "yaw")))
    extra = f", {state['extra_scans']} asked beyond the recording" if state["extra_scans"] else ""
    rows.append(row(BEHAVIOUR["planner"], not problems, "; ".join(problems) or
                    f"task accepted, {state['scan']} scans{extra}, {state['grasps']} grasp queries, {len(mine)} "
                    f"commands ({same} as recorded of {len(recorded_cmds)}); finished {end.get('state')}: "
                    f"{end.get('message')}"))
    if state["after_pause"] is None:
        rows.append(row(PAUSE, False, "the task never reached its second scan"))
    else:
        after = [o for o in h.outputs[state["after_pause"]:] if o.kind in ("put", "query")]
        rows.append(row(PAUSE, bool(after), f"after its measurements came {h.opts.pause:g} s late, it went on "
                        f"({len(after)} outputs)" if after else "nothing after the measurements came late"))
    # bad input once the task is over
    h.set_phase("bad")
    t_bad = time.monotonic()
    put_keys: dict[str, bytes] = {}
    for t in h.rec.traffic:
        spec = scenario.spec_of(t["key"], p)
        if t["kind"] == "put" and spec in set(checks.roles("planner")["sub"]):
            put_keys.setdefault(t["key"], t["payload"])
    sent, problems = bad_inputs(h, put_keys, {task["key"]: (keys.TASK, task["payload"])})
    h.set_phase("tail")
    status_q = codec.encode("rfc.task", {"task_id": "conformance-status", "action": "status"}, frame="")
    tail = h.query(task["key"], status_q, ident=("status",))
    tail_ok = any(o.kind == "reply" for o in tail)
    rows.append(after_bad(h, instance, t_bad, had_token, sent, problems,
                           (tail_ok, "a status task afterwards answered" if tail_ok else
                            "a status task afterwards got no rfc.task.state")))
    rows.append(row(QUERIES, bool(accepted) and tail_ok, "the task and a status query answered"
                    if accepted and tail_ok else "task queries not answered"))
    return rows
