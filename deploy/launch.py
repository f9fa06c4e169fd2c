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
SIGINT/SIGTERM stop every service (SIGTERM, then SIGKILL after 10 s); the launcher exits with 1
if a service died on its own.
"""

from __future__ import annotations

import argparse
import pathlib
import signal
import subprocess
import sys
import threading
import tomllib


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
    args = ap.parse_args(argv)
    profile = pathlib.Path(args.profile).resolve()
    with open(profile, "rb") as f:
        deploy = tomllib.load(f).get("deploy", {})
    services = deploy.get("services")
    if not services:
        print(f"{profile}: no [deploy] services = [...]", file=sys.stderr)
        return 2
    here = profile.parent
    procs: dict[str, subprocess.Popen] = {}
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    for name in services:
        cmd = [args.python, "-m", "rfcompass.cli", "run", name, "--settings", str(profile)]
        conf = deploy.get("router" if name == "router" else "zenoh")
        if conf:
            cmd += ["--config", str((here / conf).resolve())]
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
        procs[name] = subprocess.Popen(cmd)
    died = None

    def watch(name, p):
        nonlocal died
        p.wait()
        if not stop.is_set():
            died = f"{name} exited with {p.returncode}"
            stop.set()

    for name, p in procs.items():
        threading.Thread(target=watch, args=(name, p), daemon=True).start()
    stop.wait()
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs.values():
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    if died:
        print(f"launch: {died}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
