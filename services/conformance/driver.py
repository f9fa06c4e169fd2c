"""A conformance run: play the recording to a running stage and make the report's rows.

:func:`run` checks one stage already running on a mesh (alone: the checks play its inputs and
would confuse other services) and returns the rows and what the stage sent. Streaming stages
(tag_sensing, odometry, proximity, localization, mocap, grasp) run here: their inputs in three
phases (:mod:`rfcompass.conformance.scenario`), after an input that makes the stage answer a
wait for the answer (an event, with a timeout). The catalog, the world and the planner have
their own runs (:mod:`rfcompass.conformance.stages`).
"""

from __future__ import annotations

import dataclasses
import time
from collections import defaultdict
from collections.abc import Iterable

from ..core.errors import InputError
from ..mesh import keys
from . import checks, scenario, stages
from .checks import ALGORITHMIC, BEHAVIOUR, PASS, PAUSE, QUERIES, SKIP, Output, Row, row
from .harness import Harness, Options, Result, after_bad, bad_inputs, neighbours, prologue
from .recording import Recording

__all__ = ["Options", "Result", "run"]


def _expected(reference: list[Output] | None, stage: str, prefix: str) -> dict[tuple, set[tuple]] | None:
    if reference is None:
        return None
    out: dict[tuple, set[tuple]] = defaultdict(set)
    for o in reference:
        ident = checks.identity(stage, o, prefix)
        if ident is not None and o.kind in ("put", "reply"):
            for n in range(1, len(ident) + 1):
                out[ident[:n]].add(ident)
    return out


def _run_stream(h: Harness, reference: list[Output] | None) -> list[Row]:
    stage, prefix, opts = h.stage, h.prefix, h.opts
    rows, instance = prologue(h)
    had_token = rows[0].status == PASS
    steps = scenario.steps(stage, h.rec)
    h.prepare(s.key for s in steps if s.kind == "put")
    expected = _expected(reference, stage, prefix)
    answered: dict[str, list[bool]] = defaultdict(list)

    def idents_since(mark: int) -> set[tuple]:
        return {i for o in h.since(mark) if (i := checks.identity(stage, o, prefix)) is not None
                and o.kind in ("put", "reply")}

    other_keys: set[str] = set()  # keys put on since the stage last answered

    def play(phase: str) -> None:
        h.set_phase(phase)
        for s in steps:
            if s.phase != phase:
                continue
            mark = h.mark()
            if s.kind == "query":  # answered when the query returns
                got = h.query(s.key, s.payload, ident=s.expect)
                if s.expect is not None:
                    answered[phase].append(bool(got))
                continue
            if s.expect is not None and other_keys - {s.key}:
                # Zenoh runs each subscriber's callback on its own thread: messages on different keys
                # may reach a stage in another order than sent. The input that makes it answer goes
                # after a gap, so that it sees everything sent before it.
                time.sleep(opts.gap)
            h.put(s.key, s.payload)
            other_keys.add(s.key)
            if s.expect is None:
                continue
            other_keys.clear()
            n = len(s.expect)
            if expected is None:  # making the reference: wait for an answer, then let the rest come
                got = h.wait(lambda m=mark, n=n, e=s.expect: any(i[:n] == e for i in idents_since(m)), opts.timeout)
                if got:
                    time.sleep(opts.settle)
                answered[phase].append(got)
            else:
                want = expected.get(s.expect, set())
                if not want:
                    continue
                got = h.wait(lambda m=mark, w=want: w <= idents_since(m), opts.timeout)
                answered[phase].append(got)

    play("head")
    time.sleep(opts.pause)
    play("mid")
    mid_ok = all(answered["mid"]) and bool(answered["mid"])
    rows.append(row(PAUSE, mid_ok, f"after {opts.pause:g} s without input, {sum(answered['mid'])} of "
                    f"{len(answered['mid'])} inputs answered as before" + ("" if mid_ok else f" (waited "
                                                                                 f"{opts.timeout:.0f} s each)")))
    # bad input, then the tail
    h.set_phase("bad")
    t_bad = time.monotonic()
    r = checks.roles(stage)
    tail_first: dict[str, bytes] = {}
    for s in steps:
        if s.phase == "tail" and s.kind == "put":
            tail_first.setdefault(s.key, s.payload)
    put_keys = {s.key: tail_first.get(s.key, s.payload) for s in steps if s.kind == "put"}
    query_keys = _query_targets(h, r["serve"], steps)
    sent, problems = bad_inputs(h, put_keys, query_keys)
    time.sleep(min(1.0, opts.pause))
    _, status_problem = h.status(instance)
    if status_problem:
        problems.append(f"right after the bad input: {status_problem}")
        if not h.alive.get(h.token_key(instance)):
            opts = dataclasses.replace(opts, timeout=min(opts.timeout, 2.0))  # it is gone: no use waiting long
    tail_mark = h.mark()
    play("tail")
    if stage in ("localization", "mocap"):
        _estimate_queries(h, steps)
    tail_outputs = [o for o in h.since(tail_mark) if o.phase == "tail"]
    if reference is not None and stage in ALGORITHMIC:
        ref_tail = checks.by_identity(stage, [o for o in reference if o.phase == "tail"], prefix)
        got = checks.by_identity(stage, tail_outputs, prefix)
        cmp = checks.compare(stage, {i: m for i, m in got.items() if i in ref_tail}, ref_tail)
        tail_ok = (cmp.status == PASS and bool(answered["tail"]) and all(answered["tail"]),
                   f"valid input afterwards processed as the reference ({cmp.detail})" if cmp.status == PASS
                   else f"valid input afterwards: {cmp.detail}")
    else:
        ok = bool(answered["tail"]) and all(answered["tail"])
        tail_ok = (ok, f"valid input afterwards answered ({len(tail_outputs)} output(s))" if ok else
                   f"valid input afterwards not answered within {opts.timeout:.0f} s")
    rows.append(after_bad(h, instance, t_bad, had_token, sent, problems, tail_ok))
    rows.append(_queries_row(h, steps, reference))
    if reference is not None and stage in ALGORITHMIC:
        mine = checks.by_identity(stage, [o for o in h.snapshot() if o.phase in ("head", "mid")], prefix)
        ref = checks.by_identity(stage, [o for o in reference if o.phase in ("head", "mid")], prefix)
        rows.append(checks.compare(stage, mine, ref))
    return rows


def _query_targets(h: Harness, serves: Iterable[keys.KeySpec], steps: list[scenario.Step]
                   ) -> dict[str, tuple[keys.KeySpec, bytes | None]]:
    """A concrete key per queryable of the stage, with a valid payload to spoil."""
    out = {}
    any_payload = next((s.payload for s in steps if s.payload), None)
    for spec in serves:
        step = next((s for s in steps if s.kind == "query" and scenario.spec_of(s.key, h.prefix) is spec), None)
        if step is not None:
            out[step.key] = (spec, step.payload or any_payload)
        else:
            names = {f: {"robot": h.rec.robot, "reader": h.rec.reader}.get(f, h.rec.header.get(f, "x"))
                     for f in spec.fields}
            out[spec.key(h.prefix, **names)] = (spec, any_payload)
    return out


def _estimate_queries(h: Harness, steps: list[scenario.Step]) -> None:
    last = next((s for s in reversed(steps) if s.expect), None)
    part = last.expect[1] if last else h.rec.header.get("part", "x")
    h.query(keys.ESTIMATE.key(h.prefix, robot=h.rec.robot, part=part), ident=("query", part))
    h.query(keys.ESTIMATE.key(h.prefix, robot=h.rec.robot, part="no_such_part"), ident=("query", "no_such_part"))


def _queries_row(h: Harness, steps: list[scenario.Step], reference: list[Output] | None) -> Row:
    stage = h.stage
    outs = h.snapshot()
    if stage in ("localization", "mocap"):
        known = [o for o in outs if o.ident and o.ident[0] == "query" and o.ident[1] != "no_such_part"]
        unknown = [o for o in outs if o.ident == ("query", "no_such_part")]
        problems = []
        good = [o for o in known if o.kind == "reply" and (checks.lenient(o.payload) or {}).get("schema") ==
                "rfc.estimate"]
        if not good:
            problems.append(f"the query for {known[0].key if known else 'the part'} got no rfc.estimate "
                            f"({[o.kind for o in known]})")
        if not any(o.kind == "error" for o in unknown) or any(o.kind == "reply" for o in unknown):
            problems.append("the query for an unknown part did not get an rfc.error")
        return row(QUERIES, not problems, "; ".join(problems) or
                   "the latest estimate on request; an rfc.error for an unknown part")
    qsteps = [s for s in steps if s.kind == "query"]
    if not qsteps:
        return Row(QUERIES, SKIP, f"{stage} answers no queries (its status aside)")
    kinds: dict[tuple, set[str]] = defaultdict(set)
    for o in outs:
        if o.kind in ("reply", "error") and o.ident is not None and o.phase in ("head", "mid", "tail"):
            kinds[o.ident].add(o.kind)
    ref_kinds: dict[tuple, set[str]] = defaultdict(set)
    for o in reference or ():
        if o.kind in ("reply", "error") and o.ident is not None:
            ref_kinds[o.ident].add(o.kind)
    unanswered = [s.expect for s in qsteps if not kinds.get(s.expect)]
    differ = [s.expect for s in qsteps if reference is not None and kinds.get(s.expect) and
              kinds[s.expect] != ref_kinds.get(s.expect, set())]
    problems = []
    if unanswered:
        problems.append(f"{len(unanswered)} of {len(qsteps)} queries got no reply (first {unanswered[0]})")
    if differ:
        problems.append(f"{len(differ)} answered otherwise than the reference (ok vs error; first {differ[0]})")
    return row(QUERIES, not problems, "; ".join(problems) or f"{len(qsteps)} queries answered")


# -- entry -------------------------------------------------------------------------------------

def run(stage: str, rec: Recording, zconf, opts: Options | None = None,
        reference: list[Output] | None = None, *, make_reference: bool = False) -> Result:
    """Check the running ``stage`` with the recording's inputs.

    Parameters
    ----------
    reference : list of Output, optional
        The reference stage's outputs (the recording's by default); ``make_reference`` runs
        without them, to make them (``tools/make_conformance_recording.py``).
    """
    if stage not in checks.STAGES:
        raise InputError(f"unknown stage {stage!r}; choose one of {', '.join(checks.STAGES)}")
    opts = opts or Options()
    if reference is None and not make_reference:
        reference = [Output(r["kind"], r["key"], r["payload"], r["phase"],
                            tuple(r["ident"]) if r.get("ident") else None)
                     for r in rec.reference.get(stage, [])] if stage in rec.reference else None
        if stage in ALGORITHMIC and not reference:
            raise InputError(f"the recording has no reference outputs for {stage}; regenerate it with "
                             "tools/make_conformance_recording.py")
    with Harness(zconf, stage, rec, opts) as h:
        h.stand_in(neighbours(stage))
        if stage != "catalog":
            h.answer_catalog()
        body = {"catalog": stages.run_catalog, "world": stages.run_world,
                "planner": stages.run_planner}.get(stage, _run_stream)
        rows = body(h, reference)
        outputs = h.snapshot()
    p, robot, reader = rec.prefix, rec.robot, rec.reader
    rows += [checks.check_output_keys(stage, outputs, p), checks.check_schemas(outputs, p),
             checks.check_frames(outputs, p, robot, reader), checks.check_stamps(outputs)]
    order = [checks.TOKEN, checks.ALONE, checks.STATUS, checks.OUTPUT_KEYS, checks.SCHEMAS, checks.FRAMES,
             checks.STAMPS, checks.QUERIES, checks.PAUSE, checks.BAD_INPUT, checks.REFERENCE, *BEHAVIOUR.values()]
    rows.sort(key=lambda r: order.index(r.check))
    return Result(stage, rows, outputs)
