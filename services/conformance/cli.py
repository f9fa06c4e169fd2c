"""``rfcompass conformance STAGE``: check a stage running alone on a mesh against the wire contract.

Plays the packaged recording of the demo's traffic to the stage (which must have been started
fresh, with the settings the recording lists: ``--print-settings`` shows them), answers for its
neighbours, and prints one row per check; exits 1 when a check failed, 2 when the check could
not run::

    rfcompass run router --listen tcp/127.0.0.1:7600 &
    rfcompass run odometry --connect tcp/127.0.0.1:7600 &
    rfcompass conformance odometry --connect tcp/127.0.0.1:7600
"""

from __future__ import annotations

import argparse
import json
import sys

from ..core.errors import InputError
from ..mesh.monitor import DEFAULT_CONNECT
from ..mesh.settings import ZenohOptions, add_zenoh_arguments
from . import checks, driver, recording


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("stage", choices=checks.STAGES, help="the stage to check")
    parser.add_argument("--instance", help="instance of the stage (default: the first one seen)")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    parser.add_argument("--recording", metavar="FILE", help="a conformance recording (default: the packaged one)")
    parser.add_argument("--pause", type=float, default=2.0, help="seconds the inputs pause mid-run (default 2)")
    parser.add_argument("--timeout", type=float, default=30.0,
                        help="seconds to wait for the stage's token and for each answer (default 30)")
    parser.add_argument("--print-settings", action="store_true",
                        help="print the settings the recording's reference ran the stage with, and exit")
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    try:
        rec = recording.load(args.recording)
    except InputError as exc:
        print(f"rfcompass conformance: {exc}", file=sys.stderr)
        return 2
    if args.print_settings:
        items = stage_settings(args.stage, rec)
        print(" ".join(f"--set {kv}" for kv in items) if items else f"({args.stage}: its defaults)")
        return 0
    stale = rec.problems()
    if stale:
        print(f"rfcompass conformance: the recording does not decode with the installed schemas ({stale[0]}); "
              "regenerate it with tools/make_conformance_recording.py", file=sys.stderr)
        return 2
    opts = driver.Options(instance=args.instance, pause=args.pause, timeout=args.timeout)
    try:
        result = driver.run(args.stage, rec, session_config(args), opts)
    except InputError as exc:
        print(f"rfcompass conformance: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({"stage": args.stage, "ok": result.ok, "rows": [r.as_dict() for r in result.rows]},
                         indent=1))
    else:
        print(f"conformance of {args.stage}: {'PASS' if result.ok else 'FAIL'}")
        print(checks.table(result.rows))
    return 0 if result.ok else 1


def session_config(args: argparse.Namespace):
    """The checks' Zenoh session: a client of the router unless told otherwise.

    A client talks to the router only; a peer could also open a direct link to the stage
    mid-run, and messages sent over the new link may overtake those still on the old one — the
    checks need them in the order they were sent.
    """
    opts = ZenohOptions.from_args(args)
    return ZenohOptions(opts.mode or "client", opts.connect or ((DEFAULT_CONNECT,) if not opts.config else ()),
                        opts.listen, opts.config, opts.multicast_scouting, opts.cfg).config_object()


def stage_settings(stage: str, rec: recording.Recording) -> list[str]:
    """``KEY=VALUE`` settings a stage under test runs with: those of the recording's reference.

    ``mocap`` takes the world's scene (it must see the same room); the others their own.
    """
    if stage == "mocap":
        scene = ("room", "seed", "part", "distance", "layout", "nlos", "hopping")
        return [kv for kv in rec.settings("world") if kv.split("=", 1)[0] in scene]
    return rec.settings(stage)
