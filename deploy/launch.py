#!/usr/bin/env python3
"""Start the services a launch profile lists for this host, and stop them together.

    python deploy/launch.py deploy/profiles/workstation.toml
    python deploy/launch.py deploy/profiles/robot.toml --connect tls/192.0.2.10:7447
    python deploy/launch.py deploy/profiles/robot.toml --certs DIR    # identities from DIR, not /etc

Each service runs as ``rfcompass run NAME --settings PROFILE --config ZENOH`` (the profile's
``[deploy]`` table names the services and the Zenoh configuration files, relative to the
profile). Zenoh options given here (``--connect``, ``--listen``, ``--cfg``) are passed to
every service and override the file; ``--certs DIR`` gives every service the host's identity of
that certificates folder (the profile's ``[deploy] host``, default the file's name).

A service that exits or is killed is started again (:mod:`rfcompass.mesh.supervise`, the demo's
supervisor: after 0.5 s, then longer up to 5 s, at most ``--restart-budget`` times a minute, every
restart logged; ``--no-restart`` turns it off). A service that refused its settings (exit code 2)
or spent its budget is given up: the launcher then stops the others and exits with 1, so that what
runs it (systemd, an operator) sees the host failed. SIGINT/SIGTERM stop every service (SIGTERM,
then SIGKILL after 10 s).
"""

from __future__ import annotations

import argparse
import pathlib
import signal
import sys
import threading
import tomllib

from rfcompass.mesh.procs import Mesh
from rfcompass.mesh.supervise import RestartPolicy


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("profile", help="launch profile (TOML with a [deploy] table)")
    ap.add_argument("--connect", action="append", default=[], help="router endpoint (overrides the file)")
    ap.add_argument("--listen", action="append", default=[], help="endpoint the services listen on")
    ap.add_argument("--router-listen", action="append", default=[], help="endpoint the router listens on")
    ap.add_argument("--cfg", action="append", default=[], help="Zenoh KEY:VALUE for every service")
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    help="SERVICE.KEY=VALUE setting override")
    ap.add_argument("--certs", metavar="DIR", help="certificates folder: every service presents this host's identity")
    ap.add_argument("--python", default=sys.executable, help="interpreter that has rfcompass installed")
    ap.add_argument("--no-restart", action="store_true", help="do not restart a service that exits or is killed")
    ap.add_argument("--restart-budget", type=int, default=RestartPolicy.budget, metavar="N",
                    help="restarts of one service allowed per minute before it is given up (default 10)")
    args = ap.parse_args(argv)
    profile = pathlib.Path(args.profile).resolve()
    with open(profile, "rb") as f:
        deploy = tomllib.load(f).get("deploy", {})
    services = deploy.get("services")
    if not services:
        print(f"{profile}: no [deploy] services = [...]", file=sys.stderr)
        return 2
    argvs = {name: command(name, profile, deploy, args) for name in services}
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    failed: list[str] = []
    policy = None if args.no_restart else RestartPolicy(budget=args.restart_budget)

    def log(line: str) -> None:
        print(f"launch: {line}", file=sys.stderr, flush=True)

    # the services write to the launcher's output (a journal, a terminal)
    with Mesh("", None, argvs=argvs, supervise=policy, log=log) as mesh:
        if mesh.supervisor is not None:
            mesh.supervisor.on_give_up = lambda name, why: (failed.append(f"{name}: {why}"), stop.set())
        mesh.start(services)
        while not stop.wait(0.2):
            if policy is None:
                dead = {n: c for n, c in mesh.exit_codes().items() if c is not None}
                if dead:
                    failed.append(f"exited: {dead}")
                    break
        mesh.close()
    if failed:
        log("; ".join(failed))
        return 1
    return 0


def command(name: str, profile: pathlib.Path, deploy: dict, args: argparse.Namespace) -> list[str]:
    """``rfcompass run NAME`` with the profile, its Zenoh file and the options given to the launcher."""
    cmd = [args.python, "-m", "rfcompass.cli", "run", name, "--settings", str(profile)]
    conf = deploy.get("router" if name == "router" else "zenoh")
    if conf:
        cmd += ["--config", str((profile.parent / conf).resolve())]
    if name == "router":
        for ep in args.router_listen:
            cmd += ["--listen", ep]
    else:
        for ep in args.connect:
            cmd += ["--connect", ep]
        for ep in args.listen:
            cmd += ["--listen", ep]
    for c in args.cfg:
        cmd += ["--cfg", c]
    if args.certs:
        cmd += ["--certs", str(pathlib.Path(args.certs).resolve()), "--identity", deploy.get("host", profile.stem)]
    for o in args.overrides:
        svc, _, kv = o.partition(".")
        if svc == name:
            cmd += ["--set", kv]
    return cmd


if __name__ == "__main__":
    raise SystemExit(main())
