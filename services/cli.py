"""The ``rfcompass`` command.

Sub-commands are looked up in :data:`COMMANDS` and their module is imported only when used, so
that ``rfcompass localize`` starts without loading Zenoh or plotting. A command module provides
``configure(parser)`` to add its arguments and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from . import __version__

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "localize": ("rfcompass.localization.batch", "part poses from proximity (JSON lines in, JSON lines out)"),
    "proximity": ("rfcompass.proximity.batch", "proximity matrices from sweeps (JSON lines in, JSON lines out)"),
    "run": ("rfcompass.run", "run one service (catalog, world, tag_sensing, ...) over Zenoh"),
    "demo": ("rfcompass.demo.cli", "start every service on this machine and fetch a part in a simulated room"),
    "monitor": ("rfcompass.mesh.monitor", "live view of keys, schemas, rates and last values"),
    "record": ("rfcompass.view.record", "record everything under a key expression to a file"),
    "replay": ("rfcompass.mesh.replay", "publish a recording again, with its timing"),
    "view": ("rfcompass.view.cli", "live view of a deployment for Foxglove (WebSocket server)"),
    "catalog": ("rfcompass.catalog.cli", "import, export and list the tag catalog"),
    "certs": ("rfcompass.secure.cli", "a deployment's CA and one key + certificate per host, operator and monitor"),
    "acl": ("rfcompass.secure.cli", "print the router's access control generated from the key table"),
    "estop": ("rfcompass.mesh.estop", "stop a robot's base and arm at once (--release lets it move again)"),
    "report": ("rfcompass.experiments.report", "run the paper's experiments and write a report"),
    "schemas": ("rfcompass.mesh.wire", "export the JSON Schemas, or print the wire contract (docs/wire.md)"),
    "conformance": ("rfcompass.conformance.cli", "check that a running stage keeps the keys, schemas and behaviour"),
}


def build_parser(argv_command: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rfcompass", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"rfcompass {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        if name == argv_command:
            importlib.import_module(module).configure(p)
    return parser


# Every service is one of several processes sharing the host's cores, and its matrix products are
# small (13 x 200 by 200 x 91): a BLAS that starts a thread per core in every process only makes the
# processes wait for each other (multitrack's scan 3.6x slower with another mesh running). One
# thread each, unless the environment already says how many.
BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread() -> None:
    """Set one BLAS thread for this process and its children, before numpy loads, unless one of
    :data:`BLAS_THREADS` is set already."""
    if "numpy" not in sys.modules and not any(v in os.environ for v in BLAS_THREADS):
        os.environ.update(dict.fromkeys(BLAS_THREADS, "1"))


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    one_blas_thread()
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(command if command in COMMANDS else None)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    module = importlib.import_module(COMMANDS[args.command][0])
    try:
        return int(module.run(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
