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
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

# how long a tool's client session waits for the router, ms
TOOL_WAIT_MS = 30_000

ALL_SERVICES = ("catalog", "world", "tag_sensing", "odometry", "proximity", "localization", "grasp", "planner")


@dataclass
class ServiceProcess:
    name: str
    argv: list[str]
    log_path: pathlib.Path
    popen: subprocess.Popen | None = None
    restarts: int = 0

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
    """

    endpoint: str
    log_dir: pathlib.Path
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
    procs: dict[str, ServiceProcess] = field(default_factory=dict)

    def argv(self, name: str) -> list[str]:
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
        return cmd

    def start(self, names: Iterable[str]) -> None:
        self.log_dir = pathlib.Path(self.log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        for name in names:
            proc = self.procs.get(name) or ServiceProcess(name, self.argv(name), self.log_dir / f"{name}.log")
            if proc.running():
                continue
            log = open(proc.log_path, "ab")  # noqa: SIM115 - handed to the child, closed below
            with log:
                proc.popen = subprocess.Popen(proc.argv, stdout=log, stderr=subprocess.STDOUT,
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
        """Stop everything: services first, the router last."""
        order = [n for n in self.procs if n != "router"] + (["router"] if "router" in self.procs else [])
        for name in order:
            p = self.procs[name].popen
            if p is not None and p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    p.send_signal(signal.SIGTERM)
        return {name: self.stop(name, signalled=True) for name in order}

    def __enter__(self) -> Mesh:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def tail(self, name: str, lines: int = 20) -> str:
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
