"""Supervision: restart a service process that exits or is killed, with back-off and a budget.

One supervisor for ``rfcompass demo`` and ``deploy/launch.py`` (both run their services through a
:class:`~rfcompass.mesh.procs.Mesh`); ``deploy/systemd/`` gives the same semantics to systemd with
``Restart=on-failure``, ``RestartSec``/``RestartSteps``/``RestartMaxDelaySec`` and
``StartLimitIntervalSec``/``StartLimitBurst`` (docs/mesh.md, "Supervision").

The policy (:class:`RestartPolicy`, pure) is systemd's: the ``k``-th restart within the budget
window waits ``initial · (longest / initial) ** (k / steps)``, capped at ``longest`` — 0.5, 0.9, 1.6,
2.8, then 5 s with the defaults —; more than ``budget`` restarts of one service within ``window``
seconds and the supervisor gives that service up (as systemd's start limit does). A service that
exits with code 2 refused its settings and is not restarted (systemd: ``RestartPreventExitStatus=2``):
they will not get better by themselves. A restart counts only restarts within the window, so a
service that ran quietly for a minute starts again from the shortest delay.

Every exit, restart and give-up is logged (``log``) and kept in :attr:`Supervisor.events`; the
counts per service are in :attr:`Supervisor.restarts` (the demo's ``summary.json``), and each
restarted service is told its count (``rfcompass run --restarts N``) so its status shows it
(``rfcompass monitor``).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from ..core.errors import ConfigError

# exit code of `rfcompass run` when its settings were refused (not worth restarting)
CONFIG_EXIT = 2


@dataclass(frozen=True)
class RestartPolicy:
    """How a supervisor restarts a service (systemd's semantics, see the module doc).

    Attributes
    ----------
    initial : float
        Delay before the first restart, seconds (systemd ``RestartSec``).
    longest : float
        Longest delay, seconds (``RestartMaxDelaySec``).
    steps : int
        Restarts to go from ``initial`` to ``longest`` (``RestartSteps``).
    budget : int
        Restarts of one service allowed within ``window`` (``StartLimitBurst``).
    window : float
        Seconds (``StartLimitIntervalSec``).
    """

    initial: float = 0.5
    longest: float = 5.0
    steps: int = 4
    budget: int = 10
    window: float = 60.0

    def __post_init__(self):
        if not (0 < self.initial <= self.longest):
            raise ConfigError(f"restart delays need 0 < initial <= longest, got {self.initial}, {self.longest}")
        if self.steps < 1 or self.budget < 1 or self.window <= 0:
            raise ConfigError("restart steps and budget must be >= 1 and the window > 0 s")

    def delay(self, k: int) -> float:
        """Seconds before the restart that follows ``k`` earlier restarts within the window."""
        if k >= self.steps:
            return self.longest
        return self.initial * (self.longest / self.initial) ** (k / self.steps)


@dataclass
class RestartBudget:
    """One service's recent restarts (times, seconds of any monotonic clock)."""

    policy: RestartPolicy
    times: deque = field(default_factory=deque)

    def next_delay(self, now: float) -> float | None:
        """The delay before restarting now, or None when the budget of the window is spent."""
        while self.times and now - self.times[0] > self.policy.window:
            self.times.popleft()
        if len(self.times) >= self.policy.budget:
            return None
        return self.policy.delay(len(self.times))

    def restarted(self, now: float) -> None:
        self.times.append(now)


@dataclass(frozen=True)
class Event:
    """What the supervisor did: ``exited``, ``restarted``, ``gave_up`` (``t`` in wall seconds)."""

    t: float
    service: str
    what: str
    code: int | None = None
    detail: str = ""

    def as_dict(self) -> dict:
        return {"t": self.t, "service": self.service, "what": self.what, "code": self.code, "detail": self.detail}


class Supervisor:
    """Watches the processes of a :class:`~rfcompass.mesh.procs.Mesh` and restarts those that end.

    A process the mesh was asked to stop (:meth:`Mesh.stop`, :meth:`Mesh.close`) is left alone.
    The supervisor's thread runs between :meth:`start` and :meth:`stop` (the mesh does both when it
    was given a policy).

    Parameters
    ----------
    mesh : Mesh
        The processes (``procs``) and how to start one (``start([name])``).
    policy : RestartPolicy
    log : callable(str), optional
        Where each line goes (default: nowhere; the events are kept anyway).
    period : float
        Seconds between two looks at the processes.
    """

    def __init__(self, mesh, policy: RestartPolicy, log: Callable[[str], None] | None = None, period: float = 0.1):
        self.mesh = mesh
        self.policy = policy
        self.log = log or (lambda line: None)
        self.period = period
        self.budgets: dict[str, RestartBudget] = {}
        self.due: dict[str, float] = {}
        self.given_up: dict[str, str] = {}
        self.events: list[Event] = []
        self.restarts: dict[str, int] = {}
        self._stop = threading.Event()
        self._lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self.on_give_up: Callable[[str, str], None] | None = None

    def start(self) -> Supervisor:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="supervisor", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(5.0)

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            self.check(time.monotonic())

    def _event(self, name: str, what: str, code: int | None = None, detail: str = "") -> None:
        self.events.append(Event(time.time(), name, what, code, detail))
        self.log(f"supervisor: {name} {what}" + (f" (exit code {code})" if code is not None else "")
                 + (f": {detail}" if detail else ""))

    def check(self, now: float) -> None:
        """One look at every process: note exits, restart those whose delay is over."""
        with self._lock:
            for name, proc in list(self.mesh.procs.items()):
                if proc.popen is None or proc.stopping or name in self.given_up:
                    continue
                code = proc.popen.poll()
                if code is None:
                    continue
                if name not in self.due:
                    self._exited(name, proc, code, now)
                elif now >= self.due[name]:
                    del self.due[name]
                    self.budgets[name].restarted(now)
                    self.restarts[name] = self.restarts.get(name, 0) + 1
                    proc.restarts = self.restarts[name]
                    self.mesh.start([name])
                    self._event(name, "restarted", detail=f"restart {proc.restarts}, pid {proc.pid}")

    def _exited(self, name: str, proc, code: int, now: float) -> None:
        ran = now - proc.started_at if proc.started_at else 0.0
        how = f"killed by signal {-code}" if code < 0 else f"exited with code {code}"
        if code == CONFIG_EXIT:
            self._give_up(name, code, f"{how} after {ran:.1f} s: its settings were refused; not restarted "
                                      f"(see {proc.log_path})")
            return
        budget = self.budgets.setdefault(name, RestartBudget(self.policy))
        delay = budget.next_delay(now)
        if delay is None:
            self._give_up(name, code, f"{how} after {ran:.1f} s; {self.policy.budget} restarts within "
                                      f"{self.policy.window:g} s already: given up")
            return
        self.due[name] = now + delay
        self._event(name, "exited", code, f"{how} after {ran:.1f} s; restarting in {delay:.2f} s")

    def _give_up(self, name: str, code: int, detail: str) -> None:
        self.given_up[name] = detail
        self._event(name, "gave_up", code, detail)
        if self.on_give_up is not None:
            self.on_give_up(name, detail)

    def summary(self) -> dict:
        """``restarts`` per service (every service, 0 when never restarted), those given up, the events."""
        with self._lock:
            return {"restarts": {n: self.restarts.get(n, 0) for n in self.mesh.procs},
                    "given_up": dict(self.given_up),
                    "events": [e.as_dict() for e in self.events]}
