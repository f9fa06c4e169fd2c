"""What a conformance run plays to a stage, in what order, and what it waits for (pure).

The inputs of a stage are the recording's traffic on the keys the key table lists it under
``sub`` (publications) and ``serve`` (queries the demo sent it), in recorded order. Some inputs
*trigger* an output (the last reads batch of a pass → a sweep; a wheel message → an odometry
message; the last sweep of a scan → proximity; a proximity → an estimate; a grasp request → a
grasp); the run waits for those outputs before it goes on, so that every stage sees its inputs
in the same order as the reference did. The triggers cut the inputs into three phases:

``head``
    everything up to the last-but-two trigger; then the inputs pause;
``mid``
    up to the last-but-one trigger; then bad inputs are sent;
``tail``
    up to the last trigger: valid input after the bad.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

import msgpack

from ..core.errors import InputError
from ..mesh import keys, registry
from .checks import lenient, roles
from .recording import Recording

PHASES = ("head", "mid", "tail")


@dataclass(frozen=True)
class Step:
    """One input: a publication (``put``) or a query (``query``, payload may be None)."""

    kind: str
    key: str
    payload: bytes | None
    phase: str = "head"
    expect: tuple | None = None  # identity (prefix) of the outputs this input triggers


def spec_of(key: str, prefix: str) -> keys.KeySpec | None:
    hit = keys.identify(key, prefix)
    return hit[0] if hit else None


def _trigger(stage: str, spec: keys.KeySpec, m: dict, groups: dict) -> tuple | None:
    """The identity of the outputs input ``m`` on ``spec`` makes ``stage`` produce (None: none)."""
    if stage == "tag_sensing" and spec is keys.READS and m.get("last"):
        return (m["pass_id"],)
    if stage == "odometry" and spec is keys.WHEEL and len(m.get("t_ns", ())):
        return (int(m["t_ns"][-1]),)
    if stage == "proximity" and spec is keys.SWEEP:
        groups[m["group"]] += 1
        return (m["group"],) if groups[m["group"]] == m["group_size"] else None
    if stage in ("localization", "mocap") and spec is keys.PROXIMITY:
        return (m["sweep_id"], m["part"])
    if stage == "grasp" and spec is keys.GRASP:
        return (m.get("sweep_id"), m["part"])
    return None


def steps(stage: str, rec: Recording) -> list[Step]:
    """The inputs of ``stage`` from the recording, with their triggers and phases.

    Raises
    ------
    InputError
        When the recording has fewer than three triggering inputs for the stage.
    """
    r = roles(stage)
    subs, serves = set(r["sub"]), set(r["serve"])
    raw: list[tuple[str, str, bytes, tuple | None]] = []
    groups: dict[str, int] = defaultdict(int)
    for t in rec.traffic:
        spec = spec_of(t["key"], rec.prefix)
        if spec is None:
            continue
        if (t["kind"] == "put" and spec in subs) or (t["kind"] == "query" and spec in serves):
            m = lenient(t["payload"]) or {}
            raw.append((t["kind"], t["key"], t["payload"], _trigger(stage, spec, m, groups)))
    triggers = [i for i, x in enumerate(raw) if x[3] is not None]
    if len(triggers) < 3:
        raise InputError(f"the recording has {len(triggers)} input(s) that make {stage} answer; the checks need 3 "
                         "(regenerate it with tools/make_conformance_recording.py)")
    cut_head, cut_mid, end = triggers[-3], triggers[-2], triggers[-1]
    out = []
    for i, (kind, key, payload, expect) in enumerate(raw[:end + 1]):
        phase = "head" if i <= cut_head else "mid" if i <= cut_mid else "tail"
        out.append(Step(kind, key, payload, phase, expect))
    return out


# -- bad inputs --------------------------------------------------------------------------------

GARBAGE = b"\xc1 this is not msgpack \xff\x00"  # 0xc1 is never used by msgpack


def bad_payloads(spec: keys.KeySpec, valid: bytes | None) -> list[tuple[str, bytes]]:
    """Garbage, a wrong schema and a wrong version for ``spec``'s messages, each with its name.

    ``valid`` is a good message to start from (one the key takes, or any message when the key
    takes none); without it only the garbage is made.
    """
    out = [("not msgpack", GARBAGE)]
    m = msgpack.unpackb(valid, raw=False) if valid else None
    if not isinstance(m, dict):
        return out
    others = sorted(keys.all_schemas() - set(spec.schemas) - {keys.ERROR_SCHEMA, m.get("schema")})
    if others:
        out.append((f"schema {others[0]} on this key", msgpack.packb({**m, "schema": others[0]}, use_bin_type=True)))
    if isinstance(m.get("schema"), str) and registry.versions(m["schema"]):
        v = max(registry.versions(m["schema"])) + 1
        out.append((f"{m['schema']} version {v}", msgpack.packb({**m, "version": v}, use_bin_type=True)))
    return out


# -- the world's and the planner's runs ----------------------------------------------------------

def world_script(rec: Recording) -> list[dict]:
    """The recorded scans and commands the checks replay to a world: first scan, up to three
    commands, the next scan (phases head, mid, tail)."""
    acts = []
    for t in rec.traffic:
        spec = spec_of(t["key"], rec.prefix)
        if (t["kind"] == "query" and spec is keys.SCAN) or (t["kind"] == "put" and spec is keys.CMD):
            acts.append({**t, "spec": spec})
    first = next((i for i, a in enumerate(acts) if a["spec"] is keys.SCAN), None)
    if first is None:
        raise InputError("the recording has no scan for the world (regenerate it)")
    cmds = [a for a in acts[first + 1:] if a["spec"] is keys.CMD][:3]
    after = acts.index(cmds[-1]) + 1 if cmds else first + 1
    nxt = next((a for a in acts[after:] if a["spec"] is keys.SCAN), acts[first])
    if len(cmds) < 2:
        raise InputError("the recording has fewer than two commands after its first scan (regenerate it)")
    return ([{**acts[first], "phase": "head"}, {**cmds[0], "phase": "head"}]
            + [{**c, "phase": "mid"} for c in cmds[1:]] + [{**nxt, "phase": "tail"}])


def planner_script(rec: Recording) -> dict:
    """The demo's task as the planner lived it: what came back after each of its scans and commands.

    Returns ``task`` (the task query's payload), ``initial`` (inputs before the task),
    ``scans`` (per scan: its ``rfc.scan.reply`` and the planner's inputs that followed),
    ``cmds`` (per command: the inputs that followed, its ``cmd/state`` among them).
    """
    subs = set(roles("planner")["sub"])
    out: dict = {"task": None, "initial": [], "scans": [], "cmds": []}
    current = out["initial"]
    replies = list(rec.scan_replies)
    by_cmd: dict[str, list] = {}  # cmd_id -> the inputs after that command
    for t in rec.traffic:
        spec = spec_of(t["key"], rec.prefix)
        if t["kind"] == "query" and spec is keys.TASK and out["task"] is None:
            out["task"] = t
        elif t["kind"] == "query" and spec is keys.SCAN:
            out["scans"].append({"reply": replies.pop(0) if replies else None, "inputs": []})
            current = out["scans"][-1]["inputs"]
        elif t["kind"] == "put" and spec is keys.CMD:
            out["cmds"].append([])
            current = out["cmds"][-1]
            by_cmd[(lenient(t["payload"]) or {}).get("cmd_id")] = current
        elif t["kind"] == "put" and spec is keys.CMD_STATE and out["task"] is not None:
            # a command's states go with it: the planner may ask for a scan while its hand moves, and
            # the recorder (another session) sees keys in no guaranteed order
            by_cmd.get((lenient(t["payload"]) or {}).get("cmd_id"), current).append(t)
        elif t["kind"] == "put" and spec in subs and out["task"] is not None:
            current.append(t)
        elif t["kind"] == "put" and spec in subs:
            out["initial"].append(t)
    if out["task"] is None or not out["scans"]:
        raise InputError("the recording has no planner task with scans (regenerate it)")
    return out
