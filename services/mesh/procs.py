"""Start, stop and restart services as child processes (for the demo, the benchmarks and tests).

:class:`Mesh` is a ``with`` block: every process it started is stopped when it ends (SIGTERM,
then SIGKILL after a grace period), whatever happened inside. Each service's output goes to
``<log_dir>/<name>.log``. Readiness is the service's liveliness token (see
:class:`~rfcompass.mesh.runtime.LivenessWatch`), never a sleep.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from .supervise import RestartPolicy, Supervisor

# how long a tool's client session waits for the router, ms
TOOL_WAIT_MS = 30_000

ALL_SERVICES = ("catalog", "world", "tag_sensing", "odometry", "proximity", "localization", "grasp", "planner")


@dataclass
class ServiceProcess:
    """One service's process: its command, log, the running ``Popen``.

    ``restarts`` counts how often it was started again; ``stopping`` is set while (and after) the
    mesh stops it on purpose, so that a supervisor leaves it alone.
    """

    name: str
    argv: list[str]
    log_path: pathlib.Path | None
    popen: subprocess.Popen | None = None
    restarts: int = 0
    stopping: bool = False
    started_at: float = 0.0

    @property
    def pid(self) -> int | None:
        return self.popen.pid if self.popen else None

    def running(self) -> bool:
        return self.popen is not None and self.popen.poll() is None


@dataclass
class Mesh:
    """A set of service processes joined to one Zenoh router.

    Parameters
    ----------
    endpoint : str
        The router's endpoint, e.g. ``tcp/127.0.0.1:7447``; services connect to it.
    log_dir : path
        Where each process writes ``<name>.log``.
    settings_file : path, optional
        Passed to every service as ``--settings``.
    overrides : mapping name -> list of "KEY=VALUE"
        ``--set`` arguments per service.
    listen : str
        Endpoint each peer listens on (loopback, any port by default).
    prefix_cmd : mapping name -> list of str
        Command prefix per service (e.g. ``ip netns exec NS``), for network-namespace tests.
    connect : mapping name -> str
        Router endpoint per service when it differs from ``endpoint``.
    profile : str, optional
        Settings profile of every service (``rfcompass run --profile``).
    commands : mapping name -> list of str
        A command to run in place of ``rfcompass run NAME`` (another implementation of the
        stage); it is given ``--connect ENDPOINT`` (the router) as its last arguments.
    certs : path, optional
        Certificates folder: every process uses mutual TLS with the identity ``identities`` gives
        it (the services as clients of the router, where the access control is).
    identities : mapping name -> str
        Identity (certificate name) of each process, ``router`` included.
    mode : str
        ``peer`` (the services also talk to each other directly) or ``client`` (only through the
        router); with ``certs`` always ``client``.
    argvs : mapping name -> list of str
        The whole command of a service (``deploy/launch.py`` builds its own), instead of the one
        made from the fields above; ``--restarts N`` is appended when it is started again.
    supervise : RestartPolicy, optional
        Supervise the processes: restart one that exits or is killed
        (:class:`~rfcompass.mesh.supervise.Supervisor`, from ``with`` to the end of the block).
    log : callable(str), optional
        Where the supervisor's lines go.

    ``log_dir`` None: the processes write to this process's standard output.
    """

    endpoint: str
    log_dir: pathlib.Path | None
    settings_file: str | None = None
    overrides: Mapping[str, Sequence[str]] = field(default_factory=dict)
    listen: str = "tcp/127.0.0.1:0"
    prefix_cmd: Mapping[str, Sequence[str]] = field(default_factory=dict)
    connect: Mapping[str, str] = field(default_factory=dict)
    router_listen: Sequence[str] = ()
    profile: str | None = None
    commands: Mapping[str, Sequence[str]] = field(default_factory=dict)
    python: str = sys.executable
    certs: str | None = None
    identities: Mapping[str, str] = field(default_factory=dict)
    mode: str = "peer"
    argvs: Mapping[str, Sequence[str]] = field(default_factory=dict)
    supervise: RestartPolicy | None = None
    log: Callable[[str], None] | None = None
    procs: dict[str, ServiceProcess] = field(default_factory=dict)
    supervisor: Supervisor | None = None

    def argv(self, name: str, restarts: int = 0) -> list[str]:
        """The command of service ``name``; a service started again is told how often (``--restarts``)."""
        again = ["--restarts", str(restarts)] if restarts else []
        if name in self.argvs:
            return [*self.argvs[name], *again]
        if name in self.commands:
            return [*self.prefix_cmd.get(name, ()), *self.commands[name], "--connect",
                    self.connect.get(name, self.endpoint)]
        cmd = [*self.prefix_cmd.get(name, ()), self.python, "-m", "rfcompass.cli", "run", name]
        if name == "router":
            for ep in (self.router_listen or [self.endpoint]):
                cmd += ["--listen", ep]
        elif self.certs or self.mode == "client":
            cmd += ["--mode", "client", "--connect", self.connect.get(name, self.endpoint)]
        else:
            cmd += ["--mode", "peer", "--connect", self.connect.get(name, self.endpoint), "--listen", self.listen]
        if self.profile and name != "router":
            cmd += ["--profile", self.profile]
        if self.certs:
            cmd += ["--certs", str(self.certs), "--identity", self.identities[name]]
        if self.settings_file:
            cmd += ["--settings", str(self.settings_file)]
        for kv in self.overrides.get(name, ()):
            cmd += ["--set", kv]
        return cmd + again

    def start(self, names: Iterable[str]) -> None:
        if self.log_dir is not None:
            self.log_dir = pathlib.Path(self.log_dir)
            self.log_dir.mkdir(parents=True, exist_ok=True)
        for name in names:
            proc = self.procs.get(name) or ServiceProcess(
                name, [], None if self.log_dir is None else self.log_dir / f"{name}.log")
            if proc.running():
                continue
            proc.argv = self.argv(name, proc.restarts)
            proc.stopping = False
            proc.started_at = time.monotonic()
            with contextlib.ExitStack() as stack:
                out = (None if proc.log_path is None  # the launcher's own output
                       else stack.enter_context(open(proc.log_path, "ab")))  # handed to the child, closed here
                proc.popen = subprocess.Popen(proc.argv, stdout=out, stderr=subprocess.STDOUT if out else None,
                                              stdin=subprocess.DEVNULL, start_new_session=True,
                                              env={**os.environ, "PYTHONUNBUFFERED": "1"})
            self.procs[name] = proc

    def stop(self, name: str, *, kill: bool = False, grace: float = 5.0, signalled: bool = False) -> int | None:
        """Stop one service (SIGTERM, or SIGKILL with ``kill``); returns its exit code.

        After ``grace`` seconds a process still running is killed.
        """
        proc = self.procs.get(name)
        if proc is None or proc.popen is None:
            return None
        with self._supervisor_lock():
            proc.stopping = True  # on purpose: no supervisor brings it back
        p = proc.popen
        if p.poll() is None:
            if not signalled:
                with contextlib.suppress(ProcessLookupError):
                    p.send_signal(signal.SIGKILL if kill else signal.SIGTERM)
            try:
                p.wait(grace)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    p.kill()
                p.wait(grace)
        return p.returncode

    def _supervisor_lock(self):
        return self.supervisor._lock if self.supervisor is not None else contextlib.nullcontext()

    def kill(self, name: str, sig: int = signal.SIGKILL) -> int | None:
        """Send ``sig`` to a service as a fault would (a supervisor restarts it); returns its pid."""
        proc = self.procs.get(name)
        if proc is None or not proc.running():
            return None
        with contextlib.suppress(ProcessLookupError):
            proc.popen.send_signal(sig)
        return proc.pid

    def restart(self, name: str) -> None:
        self.stop(name)
        self.procs[name].restarts += 1
        self.start([name])

    def wait_ready(self, live, names: Iterable[str], timeout: float) -> str | None:
        """Wait for the liveliness tokens of ``names``; the reason when they did not all come.

        Gives up early when one of the processes exits (its settings were refused, say).
        """
        names = set(names)
        end = time.monotonic() + timeout
        while True:
            # the condition wait returns as soon as the tokens are there; the short slices only
            # serve to notice a child that died
            if live.wait(lambda s: names <= set(s), min(0.5, max(0.0, end - time.monotonic()))):
                return None
            dead = {n: p.popen.returncode for n, p in self.procs.items()
                    if n in names and p.popen is not None and p.popen.poll() is not None}
            if dead:
                return f"exited: {dead}"
            if time.monotonic() >= end:
                return f"not up within {timeout:.0f} s: {sorted(names - set(live.services()))}"

    def exit_codes(self) -> dict[str, int | None]:
        return {n: (p.popen.poll() if p.popen else None) for n, p in self.procs.items()}

    def close(self) -> dict[str, int | None]:
        """Stop everything: the supervisor, then the services, the router last."""
        if self.supervisor is not None:
            self.supervisor.stop()
        order = [n for n in self.procs if n != "router"] + (["router"] if "router" in self.procs else [])
        for name in order:
            self.procs[name].stopping = True
        for name in order:
            p = self.procs[name].popen
            if p is not None and p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    p.send_signal(signal.SIGTERM)
        return {name: self.stop(name, signalled=True) for name in order}

    def __enter__(self) -> Mesh:
        if self.supervise is not None and self.supervisor is None:
            self.supervisor = Supervisor(self, self.supervise, self.log).start()
        return self

    def restarts(self) -> dict[str, int]:
        """Restarts per service so far (by the supervisor or :meth:`restart`)."""
        return {n: p.restarts for n, p in self.procs.items()}

    def __exit__(self, *exc) -> None:
        self.close()

    def tail(self, name: str, lines: int = 20) -> str:
        if self.log_dir is None:
            return ""
        path = self.procs[name].log_path if name in self.procs else pathlib.Path(self.log_dir) / f"{name}.log"
        try:
            return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


def client_config(endpoint: str, listen: str = "tcp/127.0.0.1:0", certs: str | None = None,
                  identity: str | None = None):
    """A ``zenoh.Config`` for a tool or test joining the mesh as a peer of the router at ``endpoint``
    (with ``certs``: a client presenting ``identity``'s certificate)."""
    from .settings import ZenohOptions

    if certs:
        return ZenohOptions(mode="client", connect=(endpoint,), certs=str(certs), identity=identity,
                            client_timeout_ms=TOOL_WAIT_MS).config_object()
    return ZenohOptions(mode="peer", connect=(endpoint,), listen=(listen,)).config_object()


def free_port() -> int:
    """A TCP port free on the loopback right now (for tests and benchmarks; never 7447)."""
    import socket

    while True:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port != 7447:
            return port
