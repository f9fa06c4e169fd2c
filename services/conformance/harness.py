"""The Zenoh side of a conformance run: one session that watches a stage, feeds it and answers for
its neighbours (:class:`Harness`), and the steps every run shares (token, status, bad input).

The checks themselves are pure (:mod:`rfcompass.conformance.checks`); this module only moves
bytes and keeps time:

- one session observes every publication under the prefix that comes from another session;
- it publishes the recorded inputs (reliable, congestion control ``block``, one priority for
  all) and sends the recorded queries;
- it stands in for the stage's neighbours: liveliness tokens ``{prefix}/svc/{service}/conformance``
  and status replies for every service that produces what the stage reads, and answers, from the
  recording, the queries the stage makes (the catalog; for the planner, scans and grasps).
"""

from __future__ import annotations

import contextlib
import os
import queue
import socket
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import msgpack

from .. import __version__
from ..mesh import codec, keys
from . import checks, scenario
from .checks import ALONE, BAD_INPUT, STATUS, TOKEN, Output, Row, row
from .recording import Recording

INSTANCE = "conformance"  # instance name of the stand-ins' tokens


@dataclass
class Options:
    """How a run behaves.

    Attributes
    ----------
    instance : str, optional
        Instance of the stage to check; the first one seen by default.
    pause : float
        Seconds the inputs pause between the head and the middle of the run.
    timeout : float
        Seconds to wait for each answer to a triggering input, for a reply.
    token_timeout : float, optional
        Seconds to wait for the stage's token (``timeout`` by default).
    settle : float
        Seconds to keep listening after an answer (several messages may answer one input).
    gap : float
        Seconds between the inputs on other keys and an input that makes the stage answer (they
        may otherwise arrive after it: see ``docs/conformance.md``).
    task_timeout : float
        Seconds the planner's task may take.
    """

    instance: str | None = None
    pause: float = 2.0
    timeout: float = 30.0
    token_timeout: float | None = None
    settle: float = 0.3
    gap: float = 0.3
    task_timeout: float = 180.0


@dataclass
class Result:
    """Rows of the report and everything the stage sent (its reference, when made by ours)."""

    stage: str
    rows: list[Row]
    outputs: list[Output] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not any(r.failed for r in self.rows)


def _encoding(payload: bytes | None):
    import zenoh

    schema, version = codec.peek(payload) if payload else (None, None)
    enc = zenoh.Encoding(codec.ENCODING)
    return enc.with_schema(f"{schema}.v{version}") if schema else enc


def repack(payload: bytes, **fields) -> bytes:
    """The message with some body fields replaced (arrays left as they are)."""
    m = msgpack.unpackb(payload, raw=False)
    m.update(fields)
    return msgpack.packb(m, use_bin_type=True)


class Harness:
    """One session that watches a stage, feeds it and answers for its neighbours (a ``with`` block)."""

    def __init__(self, zconf, stage: str, rec: Recording, opts: Options):
        self.zconf = zconf
        self.stage = stage
        self.rec = rec
        self.opts = opts
        self.prefix = rec.prefix
        self.cond = threading.Condition()
        self.outputs: list[Output] = []
        self.phase = "head"
        self.alive: dict[str, bool] = {}
        self.token_events: list[tuple[float, str, bool]] = []
        self._jobs: queue.Queue = queue.Queue()
        self._publishers: dict[str, Any] = {}
        self._stack = contextlib.ExitStack()
        self._t0 = time.monotonic()
        self.session = None

    # -- context ---------------------------------------------------------------------------
    def __enter__(self) -> Harness:
        import zenoh

        self.session = self._stack.enter_context(zenoh.open(self.zconf))
        sub = self.session.declare_subscriber(f"{self.prefix}/**", self._on_sample,
                                              allowed_origin=zenoh.Locality.REMOTE)
        self._stack.callback(sub.undeclare)
        live = self.session.liveliness().declare_subscriber(keys.SVC_TOKEN.pattern(self.prefix), self._on_token,
                                                            history=True)
        self._stack.callback(live.undeclare)
        worker = threading.Thread(target=self._work, daemon=True)
        worker.start()
        self._stack.callback(lambda: (self._jobs.put(None), worker.join(5.0)))
        return self

    def __exit__(self, *exc) -> None:
        self._stack.close()

    # -- callbacks (no Zenoh calls in them: queries go to the worker thread) ----------------
    def _on_sample(self, sample) -> None:
        with self.cond:
            self.outputs.append(Output("put", str(sample.key_expr), sample.payload.to_bytes(), self.phase))
            self.cond.notify_all()

    def _on_token(self, sample) -> None:
        import zenoh

        up = sample.kind == zenoh.SampleKind.PUT
        with self.cond:
            self.alive[str(sample.key_expr)] = up
            self.token_events.append((time.monotonic(), str(sample.key_expr), up))
            self.cond.notify_all()

    def _work(self) -> None:
        while (job := self._jobs.get()) is not None:
            handler, query = job
            try:
                handler(query)
            except Exception as exc:  # a stand-in must not stop the run; the checks will show what is missing
                with contextlib.suppress(Exception):
                    self._error(query, "internal", f"conformance stand-in failed: {type(exc).__name__}: {exc}")
            finally:
                with contextlib.suppress(Exception):
                    query.drop()

    # -- waiting ---------------------------------------------------------------------------
    def wait(self, predicate: Callable[[], bool], timeout: float) -> bool:
        with self.cond:
            return self.cond.wait_for(predicate, timeout)

    def mark(self) -> int:
        """Index of the next output (to look at what came after this point)."""
        with self.cond:
            return len(self.outputs)

    def since(self, mark: int) -> list[Output]:
        with self.cond:
            return list(self.outputs[mark:])

    def snapshot(self) -> list[Output]:
        with self.cond:
            return list(self.outputs)

    def set_phase(self, phase: str) -> None:
        with self.cond:
            self.phase = phase

    def record(self, o: Output) -> None:
        with self.cond:
            self.outputs.append(o)
            self.cond.notify_all()

    # -- sending ---------------------------------------------------------------------------
    def publisher(self, key: str):
        """The declared publisher of ``key`` (one per key, reliable, blocking, one priority for all)."""
        import zenoh

        if key not in self._publishers:
            pub = self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                                 priority=zenoh.Priority.DATA,
                                                 reliability=zenoh.Reliability.RELIABLE)
            self._stack.callback(pub.undeclare)
            self._publishers[key] = pub
        return self._publishers[key]

    def prepare(self, put_keys: Iterable[str], timeout: float = 5.0) -> None:
        """Declare the publishers of the inputs and wait until each has the stage as subscriber.

        A put on a key the session has not published on yet can leave after later puts on
        known keys (Zenoh first learns who subscribes); declared and matched publishers keep the
        order the checks send in. A key the stage does not subscribe to stays unmatched (its
        messages reach nobody).
        """
        pubs = [self.publisher(k) for k in dict.fromkeys(put_keys)]
        end = time.monotonic() + timeout
        for pub in pubs:
            while not pub.matching_status.matching and time.monotonic() < end:
                time.sleep(0.05)

    def put(self, key: str, payload: bytes) -> None:
        self.publisher(key).put(payload, encoding=_encoding(payload))

    def query(self, key: str, payload: bytes | None = None, *, ident: tuple | None = None,
              timeout: float | None = None, keep: bool = True) -> list[Output]:
        """Send a query and collect the replies (``keep``: also as outputs of the stage)."""
        import zenoh

        kwargs = {"payload": payload, "encoding": _encoding(payload)} if payload is not None else {}
        got = []
        replies = self.session.get(key, target=zenoh.QueryTarget.ALL,
                                   consolidation=zenoh.QueryConsolidation(zenoh.ConsolidationMode.NONE),
                                   timeout=timeout or self.opts.timeout, **kwargs)
        for r in replies:
            if r.ok is not None:
                got.append(Output("reply", str(r.ok.key_expr), r.ok.payload.to_bytes(), self.phase, ident))
            else:
                p = r.err.payload.to_bytes()
                if p == b"Timeout" and codec.peek(p) == (None, None):
                    continue  # Zenoh's own: the queryable did not answer in time
                got.append(Output("error", key, p, self.phase, ident))
        if keep:
            for o in got:
                self.record(o)
        return got

    def _reply(self, query, key: str, payload: bytes) -> None:
        query.reply(key, payload, encoding=_encoding(payload))

    def _error(self, query, code: str, message: str) -> None:
        body = codec.error_body(code, message, service="conformance", key=str(query.key_expr))
        payload = codec.encode(keys.ERROR_SCHEMA, body, frame="")
        query.reply_err(payload, encoding=_encoding(payload))

    def decoded(self, query, schema: str) -> codec.Message | None:
        """The query's payload as a ``schema`` message, or None after an ``rfc.error`` reply saying why."""
        payload = query.payload.to_bytes() if query.payload is not None else b""
        try:
            return codec.decode(payload, schema)
        except codec.WireError as exc:
            self._error(query, exc.code, str(exc))
            return None

    def serve(self, keyexpr: str, handler: Callable, *, record: keys.KeySpec | None = None) -> None:
        """Answer queries on ``keyexpr`` with ``handler(query)`` in the worker thread.

        With ``record``, the queries (those that carry a payload, or should) are outputs of the stage.
        """
        import zenoh

        def cb(query):
            if record is not None:
                p = query.payload.to_bytes() if query.payload is not None else b""
                if p or record.schema is not None:
                    self.record(Output("query", str(query.key_expr), p, self.phase))
            self._jobs.put((handler, query))

        q = self.session.declare_queryable(keyexpr, cb, allowed_origin=zenoh.Locality.REMOTE)
        self._stack.callback(q.undeclare)

    # -- stand-ins -------------------------------------------------------------------------
    def stand_in(self, services: Iterable[str]) -> None:
        """Tokens and status replies for ``services`` (instance ``conformance``)."""
        for name in sorted(set(services)):
            token = self.session.liveliness().declare_token(
                keys.SVC_TOKEN.key(self.prefix, service=name, instance=INSTANCE))
            self._stack.callback(token.undeclare)
            status_key = keys.SVC_STATUS.key(self.prefix, service=name, instance=INSTANCE)
            self.serve(status_key, self._status_answer(name, status_key))

    def _status_answer(self, name: str, key: str):
        def answer(query) -> None:
            body = {"service": name, "instance": INSTANCE, "software": __version__, "pid": os.getpid(),
                    "host": socket.gethostname(), "started_ns": 0, "uptime_s": time.monotonic() - self._t0,
                    "restarts": 0, "ready": True, "state": "conformance stand-in", "counters": dict.fromkeys(
                        ("in", "out", "rejected", "errors", "dropped", "queries"), 0),
                    "keys": {}, "last_error": None, "last_error_ns": None, "extra": {}}
            self._reply(query, key, codec.encode("rfc.status", body, frame=""))
        return answer

    def answer_catalog(self) -> None:
        """Answer the catalog's queryables from the recording."""
        import zenoh

        def answer(query) -> None:
            asked = zenoh.KeyExpr(str(query.key_expr))
            hits = [r for r in self.rec.catalog if asked.intersects(zenoh.KeyExpr(r["key"]))]
            for r in hits:
                self._reply(query, r["key"], r["payload"])
            if not hits:
                self._error(query, "bad_request", f"the conformance recording has no catalog entry for {asked}")

        for spec in (keys.CATALOG_ROBOT, keys.CATALOG_PART, keys.CATALOG_GRIPPER):
            self.serve(spec.pattern(self.prefix), answer, record=spec)

    # -- the stage -------------------------------------------------------------------------
    def token_key(self, instance: str) -> str:
        return keys.SVC_TOKEN.key(self.prefix, service=self.stage, instance=instance)

    def find_stage(self) -> str | None:
        """Instance of the stage whose token is up (the asked one, or the first)."""
        with self.cond:
            for key, up in self.alive.items():
                f = keys.SVC_TOKEN.match(key, self.prefix)
                if up and f and f["service"] == self.stage and f["instance"] != INSTANCE and (
                        self.opts.instance in (None, f["instance"])):
                    return f["instance"]
        return None

    def others(self, instance: str) -> list[str]:
        """Services with a token besides the stage, the router and the stand-ins."""
        with self.cond:
            out = []
            for key, up in self.alive.items():
                f = keys.SVC_TOKEN.match(key, self.prefix)
                if up and f and f["instance"] != INSTANCE and f["service"] != "router" and not (
                        f["service"] == self.stage and f["instance"] == instance):
                    out.append(f"{f['service']}/{f['instance']}")
            return sorted(out)

    def token_dropped(self, instance: str, after: float) -> bool:
        key = self.token_key(instance)
        with self.cond:
            return any(t >= after and k == key and not up for t, k, up in self.token_events)

    def status(self, instance: str) -> tuple[dict | None, str]:
        """The stage's status body and a problem (empty when it answered well)."""
        key = keys.SVC_STATUS.key(self.prefix, service=self.stage, instance=instance)
        got = self.query(key, timeout=min(self.opts.timeout, 10.0))
        ok = [o for o in got if o.kind == "reply"]
        if not ok:
            return None, f"no reply on {key}" + (f" ({len(got)} error replies)" if got else "")
        try:
            msg = codec.decode(ok[0].payload, "rfc.status")
        except codec.WireError as exc:
            return None, f"reply on {key} is not a valid rfc.status: {exc}"
        b = msg.body
        if b["service"] != self.stage or b["instance"] != instance:
            return b, f"status says {b['service']}/{b['instance']}, asked {self.stage}/{instance}"
        if len(ok) > 1:
            return b, f"{len(ok)} replies to one status query"
        return b, ""


def neighbours(stage: str) -> set[str]:
    """Services that produce what ``stage`` reads or answer what it asks (the stand-ins)."""
    r = checks.roles(stage)
    names = {s for k in r["get"] for s in k.serve} | {s for k in r["sub"] for s in k.put}
    return (names & set(keys.SERVICES)) - {stage}


def prologue(h: Harness) -> tuple[list[Row], str]:
    """Token, alone, status: the first rows, and the instance to talk to."""
    rows = []
    wait = h.opts.timeout if h.opts.token_timeout is None else h.opts.token_timeout
    found = h.wait(lambda: h.find_stage() is not None, wait) and h.find_stage()
    instance = found or h.opts.instance or "main"
    if found:
        rows.append(row(TOKEN, True, f"{h.token_key(instance)} is declared"))
    else:
        asked = keys.SVC_TOKEN.pattern(h.prefix, service=h.stage, instance=h.opts.instance or "*")
        rows.append(row(TOKEN, False, f"no token {asked} within {wait:.0f} s"))
    others = h.others(instance)
    rows.append(row(ALONE, not others, "only the stage, the router and the checks' stand-ins" if not others else
                    f"also running: {', '.join(others)} (their traffic would mix with the checks')"))
    body, problem = h.status(instance)
    end = time.monotonic() + h.opts.timeout
    while body is None and time.monotonic() < end:  # no token seen: the stage may still be starting
        time.sleep(0.5)
        body, problem = h.status(instance)
    if not problem and not body.get("ready"):
        problem = "status says it is not ready"
    rows.append(row(STATUS, not problem, problem or f"rfc.status of {h.stage}/{instance}: state "
                    f"{body['state']!r}, up {body['uptime_s']:.1f} s, software {body['software']}"))
    return rows, instance


def bad_inputs(h: Harness, put_keys: dict[str, bytes | None], query_keys: dict[str, tuple[keys.KeySpec, bytes | None]]
                ) -> tuple[int, list[str]]:
    """Send garbage, a wrong schema and a wrong version on every input; (count, problems)."""
    n, problems = 0, []
    for key, valid in put_keys.items():
        for _what, payload in scenario.bad_payloads(scenario.spec_of(key, h.prefix), valid):
            h.put(key, payload)
            n += 1
    for key, (spec, valid) in query_keys.items():
        for what, payload in scenario.bad_payloads(spec, valid):
            n += 1
            got = h.query(key, payload, timeout=min(h.opts.timeout, 10.0))
            for o in got:
                if o.kind == "reply":
                    problems.append(f"query on {key} with {what} got an ok reply (it should be refused)")
                else:
                    try:
                        codec.decode(o.payload, keys.ERROR_SCHEMA)
                    except codec.WireError as exc:
                        problems.append(f"query on {key} with {what}: error reply is not an rfc.error ({exc})")
    return n, problems


def after_bad(h: Harness, instance: str, t_bad: float, had_token: bool, sent: int, problems: list[str],
               tail_ok: tuple[bool, str]) -> Row:
    body, status_problem = h.status(instance)
    if status_problem:
        problems.append(f"after the bad input: {status_problem}")
    if had_token and (h.token_dropped(instance, t_bad) or not h.alive.get(h.token_key(instance))):
        problems.append("its token went away")
    ok, detail = tail_ok
    if not ok:
        problems.append(detail)
    rejected = f", it counts {body['counters']['rejected']} rejected" if body else ""
    return row(BAD_INPUT, not problems, "; ".join(problems) if problems else
               f"{sent} bad inputs (garbage, wrong schema, wrong version) refused or dropped{rejected}; token "
               f"stayed, status answered; {detail}")
