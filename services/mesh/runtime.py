"""The service runtime: one Zenoh session, one inbox, one loop.

A :class:`Service` opens a session, answers its status query, declares subscriptions,
queryables and publishers, and runs one loop that takes every event (sample, query, reply,
liveliness change, timer) from a single inbox and calls the handler for it. Zenoh callbacks
only hand the sample to the inbox (they never block and never call Zenoh), so handlers run
one at a time in the service's own thread, in arrival order.

Every incoming payload is decoded and checked against its schema before a handler sees it.
Bad input (not msgpack, wrong schema or version, NaN, unknown ids, impossible geometry: any
:class:`~rfcompass.core.errors.InputError` a handler raises) is counted and logged; a bad
query gets an ``rfc.error`` reply; the loop goes on with the next event. A handler that fails
for another reason is counted under ``errors`` and logged with its traceback, and the loop also
goes on.

The liveliness token ``{prefix}/svc/{service}/{instance}`` is declared by :meth:`Service.ready`
once the service can do its work (catalog loaded, inputs declared): seeing the token means
"ready". SIGINT and SIGTERM stop the loop; leaving the ``with`` block undeclares everything and
closes the session.

Examples
--------
>>> with Service("odometry", settings, zconf) as svc:
...     svc.subscribe(keys.WHEEL.key(p, robot=r), on_wheel, expect="rfc.wheel")
...     svc.ready()
...     svc.run()
"""

from __future__ import annotations

import contextlib
import heapq
import itertools
import logging
import os
import queue
import signal
import socket
import threading
import time
import traceback
from collections import defaultdict
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from .. import __version__
from ..core.errors import ConfigError, InputError
from . import codec, keys, registry
from .codec import Message, WireError
from .settings import ServiceSettings

log = logging.getLogger("rfcompass.mesh")

# How often the loop looks at the stop flag when idle, seconds (signals only set a flag).
_POLL = 0.1
HEARTBEAT_S = 0.5  # an advanced publisher tells its last sequence number this often (when it changed)


def _encoding(schema: str):
    import zenoh

    return zenoh.Encoding(codec.ENCODING).with_schema(f"{schema}.v{registry.latest_version(schema)}")


def _every_reply() -> dict:
    """Query options: ask every matching queryable and keep every reply (wildcards name many entries)."""
    import zenoh

    return {"target": zenoh.QueryTarget.ALL,
            "consolidation": zenoh.QueryConsolidation(zenoh.ConsolidationMode.NONE)}


class Refused(InputError):
    """Raise from a handler to refuse an input with an ``rfc.error`` code (``unknown_part``, ...)."""

    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class _Route:
    kind: str  # "sub", "raw" or "query"
    keyexpr: str
    handler: Callable
    expect: str | Iterable[str] | None
    counted: bool = True


@dataclass
class Reply:
    """One reply to a query: a decoded message, a decoded ``rfc.error``, or unreadable bytes."""

    key: str
    msg: Message | None = None
    error: Message | None = None
    problem: str | None = None
    timed_out: bool = False

    @property
    def ok(self) -> bool:
        return self.msg is not None

    def describe(self) -> str:
        if self.msg is not None:
            return f"{self.key}: {self.msg.schema}"
        if self.error is not None:
            return f"{self.key}: error {self.error['code']}: {self.error['message']}"
        if self.timed_out:
            return str(self.problem)
        return f"{self.key}: unreadable reply ({self.problem})"


def reply_from_zenoh(reply, expect: str | Iterable[str] | None = None, selector: str = "",
                     timeout: float | None = None) -> Reply:
    """Decode a ``zenoh.Reply`` (an ok sample or an error) into a :class:`Reply`.

    Zenoh's own error when nobody answered in time (``Timeout`` as a string) becomes the
    problem "timed out after N s waiting for SELECTOR", not an unreadable payload.
    """
    if reply.ok is not None:
        sample = reply.ok
        key = str(sample.key_expr)
        try:
            return Reply(key, msg=codec.decode(sample.payload.to_bytes(), expect))
        except WireError as exc:
            return Reply(key, problem=str(exc))
    err = reply.err
    raw = err.payload.to_bytes()
    if raw.strip().lower() == b"timeout":
        after = f" after {timeout:g} s" if timeout is not None else ""
        return Reply(selector, problem=f"timed out{after} waiting for {selector or 'a reply'}", timed_out=True)
    try:
        return Reply(selector, error=codec.decode(raw, keys.ERROR_SCHEMA))
    except WireError as exc:
        return Reply(selector, problem=f"error reply that is not rfc.error: {exc}")


class Request:
    """A query as a handler sees it: key, parameters, decoded payload and ways to answer.

    The handler answers with :meth:`reply` (any number of times) or raises
    :class:`~rfcompass.core.errors.InputError`, which becomes an ``rfc.error`` reply. The query
    is finalised when the handler returns, unless it called :meth:`defer`; then it must call
    :meth:`finish` later (from the loop).
    """

    def __init__(self, service: Service, query, msg: Message | None, route: str):
        self._service = service
        self._query = query
        self.msg = msg
        self.route = route
        self.key = str(query.key_expr)
        self.parameters = str(query.parameters)
        self.deferred = False
        self.finished = False

    def reply(self, schema: str, body: dict, *, frame: str = "", stamp_ns: int | None = None,
              key: str | None = None) -> None:
        payload = codec.encode(schema, body, frame=frame, stamp_ns=stamp_ns)
        if key is None:
            # answer on the concrete key this queryable serves, not on a caller's wildcard: the
            # router's access control checks a reply's key against what the answerer may serve
            key = self.key if any(c in self.route for c in "*$") else self.route
        self._query.reply(key, payload, encoding=_encoding(schema))
        self._service._count(self.route, "out")

    def error(self, code: str, message: str) -> None:
        body = codec.error_body(code, message, service=self._service.name, key=self.key)
        self._query.reply_err(codec.encode(keys.ERROR_SCHEMA, body, frame=""), encoding=_encoding(keys.ERROR_SCHEMA))

    def defer(self) -> None:
        self.deferred = True

    def finish(self) -> None:
        if not self.finished:
            self.finished = True
            self._query.drop()


@dataclass(order=True)
class _Timer:
    due: float
    seq: int
    period: float | None = field(compare=False)
    fn: Callable[[], Any] = field(compare=False)
    cancelled: bool = field(default=False, compare=False)

    def cancel(self) -> None:
        self.cancelled = True


class Service:
    """A running service: session, status queryable, liveliness token, inbox and loop.

    Parameters
    ----------
    name : str
        Service name (``catalog``, ``proximity``, ...): the token is
        ``{prefix}/svc/{name}/{instance}``.
    settings : ServiceSettings
        Prefix, instance name, log level, inbox size.
    zconf : zenoh.Config
        Session configuration (from :func:`~rfcompass.mesh.settings.zenoh_config`).
    handle_signals : bool
        Stop the loop on SIGINT/SIGTERM (only possible in the main thread).
    """

    def __init__(self, name: str, settings: ServiceSettings, zconf, *, handle_signals: bool = True):
        self.name = keys.check_name(name, "service")
        self.settings = settings
        self.prefix = settings.prefix
        self.instance = settings.instance
        self.log = logging.getLogger(f"rfcompass.{name}")
        self._zconf = zconf
        self._handle_signals = handle_signals
        self._inbox: queue.Queue = queue.Queue(maxsize=settings.inbox)
        self._stop = threading.Event()
        self._timers: list[_Timer] = []
        self._seq = itertools.count()
        self._stack = contextlib.ExitStack()
        self._publishers: dict[str, Any] = {}
        self._token = None
        self._old_signals: dict[int, Any] = {}
        self.session = None
        self.started_ns = time.time_ns()
        self._t0 = time.monotonic()
        self.counters = {"in": 0, "out": 0, "rejected": 0, "errors": 0, "dropped": 0, "queries": 0, "missed": 0}
        self.key_counters: dict[str, dict[str, int]] = defaultdict(lambda: {"in": 0, "out": 0, "rejected": 0,
                                                                            "missed": 0})
        self.last_error: str | None = None
        self.last_error_ns: int | None = None
        self.state = "starting"
        self.is_ready = False
        self.extra: Callable[[], dict] | None = None
        self._log_gate: dict[str, tuple[float, int]] = {}

    # -- context ---------------------------------------------------------------------------
    def __enter__(self) -> Service:
        import zenoh

        try:
            self.session = self._stack.enter_context(zenoh.open(self._zconf))
        except zenoh.ZError as exc:
            raise ConfigError(f"cannot open a Zenoh session ({exc}); check --connect/--listen/--config") from exc
        self.status_key = keys.SVC_STATUS.key(self.prefix, service=self.name, instance=self.instance)
        self.token_key = keys.SVC_TOKEN.key(self.prefix, service=self.name, instance=self.instance)
        self.serve(self.status_key, self._on_status, expect=None, count=False)
        if self._handle_signals and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old_signals[sig] = signal.signal(sig, self._on_signal)
        self.log.info("session %s open; status on %s", self.session.zid(), self.status_key)
        return self

    def __exit__(self, *exc) -> None:
        self.is_ready = False
        try:
            self._stack.close()
        finally:
            # restored only now: a second SIGTERM while closing must not cut the shutdown short
            for sig, old in self._old_signals.items():
                signal.signal(sig, old)
            self._old_signals.clear()
            self.log.info("stopped: in %(in)d out %(out)d rejected %(rejected)d errors %(errors)d", self.counters)

    def _on_signal(self, signum, _frame) -> None:
        self._stop.set()  # the loop sees it within _POLL; nothing else is safe in a signal handler

    # -- declarations ----------------------------------------------------------------------
    def _put(self, event: tuple) -> None:
        """Called from Zenoh threads: hand the event over, never block."""
        try:
            self._inbox.put_nowait(event)
        except queue.Full:
            self.counters["dropped"] += 1

    def subscribe(self, keyexpr: str, handler: Callable[[Message, str], Any], *,
                  expect: str | Iterable[str] | None) -> None:
        """Call ``handler(msg, key)`` in the loop for every valid message on ``keyexpr``.

        ``expect`` names the schema(s) accepted here; ``None`` accepts any known schema.
        """
        route = _Route("sub", keyexpr, handler, expect)
        sub = self._declare_subscriber(keyexpr, lambda sample: self._put(("sample", route, sample)))
        self._stack.callback(sub.undeclare)
        self.key_counters[keyexpr]

    def _declare_subscriber(self, keyexpr: str, cb):
        """A plain subscriber, or an advanced one where the key table asks for recovery.

        The advanced subscriber (``zenoh.ext``) follows each advanced publisher's heartbeat, detects
        a gap in its sequence and queries its cache for the missing samples, which then arrive in
        order through ``cb``; samples no longer cached are counted ``missed`` on ``keyexpr``.
        """
        if not keys.qos_of(keyexpr, self.prefix).recover:
            return self.session.declare_subscriber(keyexpr, cb)
        import zenoh.ext as zx

        sub = zx.declare_advanced_subscriber(self.session, keyexpr, cb, recovery=zx.RecoveryConfig(heartbeat=True))
        listener = sub.sample_miss_listener(lambda miss: self._put(("miss", keyexpr, int(miss.nb))))
        self._stack.callback(listener.undeclare)
        return sub

    def subscribe_raw(self, keyexpr: str, handler: Callable[[Any], Any]) -> None:
        """Call ``handler(sample)`` in the loop with the undecoded Zenoh sample (monitors, recorders)."""
        route = _Route("raw", keyexpr, handler, None)
        sub = self.session.declare_subscriber(keyexpr, lambda sample: self._put(("sample", route, sample)))
        self._stack.callback(sub.undeclare)

    def serve(self, keyexpr: str, handler: Callable[[Request], Any], *, expect: str | None,
              complete: bool = False, count: bool = True) -> None:
        """Answer queries on ``keyexpr`` with ``handler(request)`` in the loop.

        ``expect`` is the schema of the query payload, or ``None`` when queries carry none
        (a payload is then refused).
        """
        route = _Route("query", keyexpr, handler, expect, counted=count)
        qbl = self.session.declare_queryable(keyexpr, lambda q: self._put(("query", route, q)), complete=complete)
        self._stack.callback(qbl.undeclare)
        if count:
            self.key_counters[keyexpr]

    def watch(self, keyexpr: str, handler: Callable[[str, bool], Any]) -> None:
        """Call ``handler(key, alive)`` in the loop when a liveliness token appears or goes.

        Tokens already present are reported first (``history``).
        """
        import zenoh

        def cb(sample):
            self._put(("live", handler, str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

        sub = self.session.liveliness().declare_subscriber(keyexpr, cb, history=True)
        self._stack.callback(sub.undeclare)

    def on_close(self, fn: Callable[[], Any]) -> None:
        """Call ``fn()`` when the service closes, before its session does (undeclare what it declared)."""
        self._stack.callback(fn)

    def publisher(self, key: str, schema: str) -> Publisher:
        """A publisher of ``schema`` messages on ``key`` (declared once, reused)."""
        if key not in self._publishers:
            # the key table's QoS: BLOCK where a lost message costs a pass or a command (Zenoh's
            # default DROP lost reads batches, and so whole passes, under load), priorities, express
            qos = keys.qos_of(key, self.prefix)
            if qos.recover:
                # kept for subscribers that miss some (a router restart, a link down): they ask
                import zenoh.ext as zx

                pub = zx.declare_advanced_publisher(
                    self.session, key, encoding=_encoding(schema), **qos.zenoh_options(),
                    cache=zx.CacheConfig(qos.recover),
                    sample_miss_detection=zx.MissDetectionConfig(sporadic_heartbeat=HEARTBEAT_S))
            else:
                pub = self.session.declare_publisher(key, encoding=_encoding(schema), **qos.zenoh_options())
            self._stack.callback(pub.undeclare)
            self._publishers[key] = Publisher(self, key, schema, pub)
        return self._publishers[key]

    def publish(self, key: str, schema: str, body: dict, *, frame: str, stamp_ns: int | None = None) -> None:
        """Encode, check and publish one message on ``key``."""
        self.publisher(key, schema).put(body, frame=frame, stamp_ns=stamp_ns)

    def request(self, selector: str, on_reply: Callable[[Reply], Any], *, schema: str | None = None,
                body: dict | None = None, frame: str = "", expect: str | Iterable[str] | None = None,
                timeout: float = 5.0, on_done: Callable[[], Any] | None = None) -> None:
        """Send a query without waiting: ``on_reply(reply)`` per reply, then ``on_done()``, in the loop."""
        import zenoh

        payload = None if schema is None else codec.encode(schema, body or {}, frame=frame)
        handler = zenoh.handlers.Callback(
            lambda r: self._put(("reply", on_reply, r, expect, selector, timeout)),
            lambda: self._put(("call", on_done)) if on_done else None,
        )
        kwargs = {"payload": payload, "encoding": _encoding(schema)} if payload is not None else {}
        self.session.get(selector, handler, timeout=timeout, **_every_reply(), **kwargs)

    def query(self, selector: str, *, schema: str | None = None, body: dict | None = None, frame: str = "",
              expect: str | Iterable[str] | None = None, timeout: float = 5.0) -> list[Reply]:
        """Send a query and wait for every reply (use from start-up code or tools, not from handlers
        that must stay responsive)."""
        return query(self.session, selector, schema=schema, body=body, frame=frame, expect=expect,
                     timeout=timeout)

    def post(self, fn: Callable[[], Any]) -> None:
        """Run ``fn()`` in the loop soon; safe to call from any thread (a worker handing a result back).

        Unlike samples, posted calls are never dropped: a full inbox makes the caller wait.
        """
        self._inbox.put(("call", fn))

    # -- timers ----------------------------------------------------------------------------
    def call_later(self, delay: float, fn: Callable[[], Any]) -> _Timer:
        t = _Timer(time.monotonic() + delay, next(self._seq), None, fn)
        heapq.heappush(self._timers, t)
        return t

    def call_every(self, period: float, fn: Callable[[], Any]) -> _Timer:
        t = _Timer(time.monotonic() + period, next(self._seq), period, fn)
        heapq.heappush(self._timers, t)
        return t

    # -- state -----------------------------------------------------------------------------
    def ready(self, state: str = "ok") -> None:
        """Declare the liveliness token: from now on others may rely on this service."""
        self.state = state
        if self._token is None:
            self._token = self.session.liveliness().declare_token(self.token_key)
            self._stack.callback(self._token.undeclare)
        self.is_ready = True
        self.log.info("ready (%s)", self.token_key)

    def set_state(self, state: str) -> None:
        self.state = state

    def stop(self) -> None:
        self._stop.set()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def uptime(self) -> float:
        return time.monotonic() - self._t0

    def _count(self, route: str, what: str, n: int = 1) -> None:
        self.counters[what] += n
        self.key_counters[route][what] += n

    def reject(self, route: str, key: str, exc: Exception) -> None:
        """Count and log a bad input (``route`` is the declared key expression)."""
        self._count(route, "rejected")
        self._remember(f"rejected on {key}: {exc}")
        self._log_throttled(route, logging.WARNING, "rejected on %s: %s", key, exc)

    def _remember(self, text: str) -> None:
        self.last_error = text[:500]
        self.last_error_ns = time.time_ns()

    def _log_throttled(self, gate: str, level: int, fmt: str, *args) -> None:
        # A flood of garbage must not flood the log: one line per second per key, with the count.
        now = time.monotonic()
        last, suppressed = self._log_gate.get(gate, (0.0, 0))
        if now - last >= 1.0:
            if suppressed:
                self.log.log(level, "(%d more like this on %s)", suppressed, gate)
            self.log.log(level, fmt, *args)
            self._log_gate[gate] = (now, 0)
        else:
            self._log_gate[gate] = (last, suppressed + 1)

    def status_body(self) -> dict:
        extra = {}
        if self.extra is not None:
            try:
                extra = self.extra()
            except Exception as exc:
                extra = {"error": str(exc)}
        return {
            "service": self.name,
            "instance": self.instance,
            "software": __version__,
            "schemas": sorted(f"{n}.v{v}" for n in keys.all_schemas() for v in registry.versions(n)),
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started_ns": self.started_ns,
            "uptime_s": round(self.uptime(), 3),
            "restarts": self.settings.restarts,
            "ready": self.is_ready,
            "state": self.state,
            "counters": dict(self.counters),
            "keys": {k: dict(v) for k, v in self.key_counters.items()},
            "last_error": self.last_error,
            "last_error_ns": self.last_error_ns,
            "extra": extra,
        }

    def _on_status(self, request: Request) -> None:
        request.reply("rfc.status", self.status_body(), frame="")

    # -- loop ------------------------------------------------------------------------------
    def run(self, until: Callable[[], bool] | None = None, timeout: float | None = None) -> None:
        """Take events from the inbox until stopped (signal, :meth:`stop`, ``until()`` or ``timeout``)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._stop.is_set():
            if until is not None and until():
                return
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                return
            wait = _POLL
            while self._timers and self._timers[0].cancelled:
                heapq.heappop(self._timers)
            if self._timers:
                wait = max(0.0, min(wait, self._timers[0].due - now))
            if deadline is not None:
                wait = max(0.0, min(wait, deadline - now))
            try:
                event = self._inbox.get(timeout=wait) if wait > 0 else self._inbox.get_nowait()
            except queue.Empty:
                event = None
            if event is not None:
                self._dispatch(event)
            self._run_timers()

    def pump(self, timeout: float = 0.0) -> int:
        """Handle what is in the inbox now (waiting up to ``timeout`` for the first event)."""
        n = 0
        end = time.monotonic() + timeout
        while True:
            remaining = end - time.monotonic()
            try:
                event = self._inbox.get(timeout=remaining) if remaining > 0 and n == 0 else self._inbox.get_nowait()
            except queue.Empty:
                break
            self._dispatch(event)
            n += 1
        self._run_timers()
        return n

    def _run_timers(self) -> None:
        now = time.monotonic()
        while self._timers and self._timers[0].due <= now:
            t = heapq.heappop(self._timers)
            if t.cancelled:
                continue
            if t.period is not None:
                t.due = max(t.due + t.period, now)
                heapq.heappush(self._timers, t)
            self._guard("timer", t.fn)

    def _guard(self, where: str, fn: Callable, *args) -> Any:
        try:
            return fn(*args)
        except ConfigError:
            raise  # settings that cannot work (found once the catalog is in, say): stop the service
        except InputError as exc:
            self.counters["rejected"] += 1
            self._remember(f"{where}: {exc}")
            self._log_throttled(where, logging.WARNING, "%s: %s", where, exc)
        except Exception as exc:
            self.counters["errors"] += 1
            self._remember(f"{where}: {type(exc).__name__}: {exc}")
            self.log.error("%s failed: %s\n%s", where, exc, traceback.format_exc())
        return None

    def _dispatch(self, event: tuple) -> None:
        kind = event[0]
        if kind == "sample":
            self._on_sample(*event[1:])
        elif kind == "query":
            self._on_query(*event[1:])
        elif kind == "reply":
            _, on_reply, zreply, expect, selector, timeout = event
            self._guard("reply", lambda: on_reply(reply_from_zenoh(zreply, expect, selector, timeout)))
        elif kind == "live":
            _, handler, key, alive = event
            self._guard(f"liveliness {key}", handler, key, alive)
        elif kind == "call" and event[1] is not None:
            self._guard("call", event[1])
        elif kind == "miss":
            _, keyexpr, n = event
            self._count(keyexpr, "missed", n)
            self._remember(f"{n} message(s) on {keyexpr} missed: no longer in the publisher's cache")
            self.log.warning("%d message(s) on %s missed and no longer in the publisher's cache", n, keyexpr)

    def _on_sample(self, route: _Route, sample) -> None:
        keyexpr, handler, expect = route.keyexpr, route.handler, route.expect
        key = str(sample.key_expr)
        if route.kind == "raw":
            self._guard(f"sample {key}", handler, sample)
            return
        self._count(keyexpr, "in")
        try:
            msg = codec.decode(sample.payload.to_bytes(), expect)
            handler(msg, key)
        except InputError as exc:
            self.reject(keyexpr, key, exc)
        except Exception as exc:
            self.counters["errors"] += 1
            self._remember(f"handling {key}: {type(exc).__name__}: {exc}")
            self.log.error("handling %s failed: %s\n%s", key, exc, traceback.format_exc())

    def _on_query(self, route: _Route, query) -> None:
        keyexpr, handler, expect, counted = route.keyexpr, route.handler, route.expect, route.counted
        key = str(query.key_expr)
        self.counters["queries"] += 1
        if counted:
            self._count(keyexpr, "in")
        request = None
        try:
            payload = query.payload
            if expect is None:
                if payload is not None and len(payload.to_bytes()) > 0:
                    raise WireError("bad_request", f"{key} takes no payload; send the query without one")
                msg = None
            else:
                if payload is None:
                    raise WireError("bad_request", f"{key} needs a {expect} payload")
                msg = codec.decode(payload.to_bytes(), expect)
            request = Request(self, query, msg, keyexpr)
            handler(request)
        except InputError as exc:
            self.reject(keyexpr, key, exc)
            code = getattr(exc, "code", None) or "bad_request"
            with contextlib.suppress(Exception):
                Request(self, query, None, keyexpr).error(code, str(exc))
            request = None
        except Exception as exc:
            self.counters["errors"] += 1
            self._remember(f"query {key}: {type(exc).__name__}: {exc}")
            self.log.error("query %s failed: %s\n%s", key, exc, traceback.format_exc())
            with contextlib.suppress(Exception):
                Request(self, query, None, keyexpr).error("internal", f"{type(exc).__name__}: {exc}")
            request = None
        finally:
            if request is None or not request.deferred:
                query.drop()


class Publisher:
    """A declared publisher of one schema on one key; counts what it sends."""

    def __init__(self, service: Service, key: str, schema: str, pub):
        self.service = service
        self.key = key
        self.schema = schema
        self._pub = pub

    def put(self, body: dict, *, frame: str, stamp_ns: int | None = None) -> None:
        payload = codec.encode(self.schema, body, frame=frame, stamp_ns=stamp_ns)
        self._pub.put(payload)
        self.service._count(self.key, "out")


# -- client side -------------------------------------------------------------------------------

def query(session, selector: str, *, schema: str | None = None, body: dict | None = None, frame: str = "",
          expect: str | Iterable[str] | None = None, timeout: float = 5.0) -> list[Reply]:
    """Send a query and collect every reply (blocks until the last reply or ``timeout``)."""
    payload = None if schema is None else codec.encode(schema, body or {}, frame=frame)
    kwargs = {"payload": payload, "encoding": _encoding(schema)} if payload is not None else {}
    replies = session.get(selector, timeout=timeout, **_every_reply(), **kwargs)
    return [reply_from_zenoh(r, expect, selector, timeout) for r in replies]


class LivenessWatch:
    """Which service tokens are alive, kept up to date by a liveliness subscriber.

    For tools and tests that wait on services (no sleeps): :meth:`wait` blocks on a condition
    until a predicate over the alive set holds.
    """

    def __init__(self, session, prefix: str = keys.DEFAULT_PREFIX):
        import zenoh

        self.prefix = prefix
        self.alive: set[str] = set()
        self.history: list[tuple[float, str, bool]] = []
        self._cond = threading.Condition()
        pattern = keys.SVC_TOKEN.pattern(prefix)

        def cb(sample):
            key = str(sample.key_expr)
            up = sample.kind == zenoh.SampleKind.PUT
            with self._cond:
                (self.alive.add if up else self.alive.discard)(key)
                self.history.append((time.monotonic(), key, up))
                self._cond.notify_all()

        self._sub = session.liveliness().declare_subscriber(pattern, cb, history=True)

    def services(self) -> dict[str, set[str]]:
        """service name → alive instance names."""
        out: dict[str, set[str]] = defaultdict(set)
        with self._cond:
            for key in self.alive:
                fields = keys.SVC_TOKEN.match(key, self.prefix)
                if fields:
                    out[fields["service"]].add(fields["instance"])
        return dict(out)

    def wait(self, predicate: Callable[[dict[str, set[str]]], bool], timeout: float) -> bool:
        """Wait until ``predicate(services())`` is true; False on timeout."""
        end = time.monotonic() + timeout
        with self._cond:
            while True:
                if predicate(self._services_locked()):
                    return True
                remaining = end - time.monotonic()
                if remaining <= 0:
                    return False
                self._cond.wait(remaining)

    def _services_locked(self) -> dict[str, set[str]]:
        out: dict[str, set[str]] = defaultdict(set)
        for key in self.alive:
            fields = keys.SVC_TOKEN.match(key, self.prefix)
            if fields:
                out[fields["service"]].add(fields["instance"])
        return out

    def wait_for(self, names: Iterable[str], timeout: float) -> bool:
        names = set(names)
        return self.wait(lambda s: names <= set(s), timeout)

    def wait_gone(self, name: str, timeout: float) -> bool:
        return self.wait(lambda s: name not in s, timeout)

    def close(self) -> None:
        self._sub.undeclare()

    def __enter__(self) -> LivenessWatch:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def statuses(session, prefix: str = keys.DEFAULT_PREFIX, service: str = "*", timeout: float = 3.0) -> dict[str, dict]:
    """Status of every running service (or of one), keyed ``service/instance``."""
    out = {}
    for r in query(session, keys.SVC_STATUS.pattern(prefix, service=service), expect="rfc.status", timeout=timeout):
        if r.msg is not None:
            out[f"{r.msg['service']}/{r.msg['instance']}"] = r.msg.body
    return out
