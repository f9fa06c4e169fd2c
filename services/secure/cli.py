"""``rfcompass certs init/add/list`` and ``rfcompass acl``: a deployment's identities and its router's access control.

::

    rfcompass certs init --out tls --hosts workstation,robot,reader --operators alice --monitors wall
    rfcompass certs init --out tls --hosts workstation,robot,reader --san workstation=192.0.2.10
    rfcompass certs add tls --monitors bob
    rfcompass certs list tls
    rfcompass acl --certs tls > acl.json5            # the router's access_control block

Keys are written with mode 0600 and never printed. ``acl`` reads the identities of the folder
and which service runs on which host from the launch profiles (the installed
``deploy/profiles`` unless ``--profiles DIR``).
"""

from __future__ import annotations

import argparse
import json
import sys

from ..core.errors import ConfigError, InputError
from ..core.text import write_text
from . import acl as _acl
from . import certs, deployment


def _names(text: str) -> list[str]:
    return [n.strip() for n in text.split(",") if n.strip()]


def _add_identity_options(p: argparse.ArgumentParser, hosts_required: bool) -> None:
    p.add_argument("--hosts", type=_names, default=[], required=hosts_required, metavar="NAME,...",
                   help="hosts that run services (names of the launch profiles: workstation,robot,reader)")
    p.add_argument("--operators", type=_names, default=[], metavar="NAME,...",
                   help="people or tools that give tasks and the e-stop")
    p.add_argument("--monitors", type=_names, default=[], metavar="NAME,...", help="read-only watchers")
    p.add_argument("--evaluation", type=_names, default=[], metavar="NAME,...",
                   help="simulation evaluation sides (read the truth)")
    p.add_argument("--san", action="append", default=[], metavar="HOST=ADDR[,ADDR]",
                   help="more DNS names or IP addresses of a host's certificate (what clients connect to)")
    p.add_argument("--days", type=int, default=365, help="validity of the identities, days (default 365)")


def configure(parser: argparse.ArgumentParser) -> None:
    if parser.prog.endswith(" acl"):
        parser.add_argument("--certs", required=True, metavar="DIR", help="certificates folder (rfcompass certs init)")
        parser.add_argument("--profiles", metavar="DIR",
                            help="launch profiles (default: the installed deploy/profiles)")
        parser.add_argument("-o", "--output", default="-", help="file to write, '-' for stdout (default)")
        return
    sub = parser.add_subparsers(dest="certs_command", metavar="ACTION", required=True)
    i = sub.add_parser("init", help="a new CA and one key + certificate per identity")
    i.add_argument("--out", required=True, metavar="DIR", help="folder to create (must not hold a CA yet)")
    i.add_argument("--deployment", default="rfc", help="deployment name in the certificates (default rfc)")
    _add_identity_options(i, hosts_required=True)
    a = sub.add_parser("add", help="issue more identities with an existing folder's CA")
    a.add_argument("dir", metavar="DIR")
    _add_identity_options(a, hosts_required=False)
    ls = sub.add_parser("list", help="who is who, and when each certificate expires")
    ls.add_argument("dir", metavar="DIR")


def _sans(items: list[str]) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for item in items:
        host, eq, addrs = item.partition("=")
        if not eq or not host or not addrs:
            raise InputError(f"--san expects HOST=ADDR[,ADDR], got {item!r}")
        out.setdefault(host, []).extend(_names(addrs))
    return out


def list_lines(folder) -> list[str]:
    ids = certs.list_identities(folder)
    lines = [f"{'name':<16} {'role':<11} {'expires (UTC)':<17} names (hosts) / sha256"]
    for i in ids:
        extra = ", ".join(i.sans) if i.sans else i.fingerprint[:16]
        lines.append(f"{i.name:<16} {i.role:<11} {i.not_after:%Y-%m-%d %H:%M} {extra}")
    return lines


def _run_certs(args) -> int:
    if args.certs_command == "list":
        print("\n".join(list_lines(args.dir)))
        return 0
    sans = _sans(args.san)
    if args.certs_command == "init":
        made = certs.init(args.out, args.hosts, args.operators, args.monitors, sans, args.deployment, args.days,
                          args.evaluation)
        folder = args.out
    else:
        import pathlib

        folder = pathlib.Path(args.dir)
        unknown = sorted(set(sans) - set(args.hosts))
        if unknown:
            raise InputError(f"--san names {unknown}, which are not among --hosts {args.hosts}")
        made = [certs.issue(folder, h, "host", sans.get(h, ()), args.days) for h in args.hosts]
        for role, names in (("operator", args.operators), ("monitor", args.monitors),
                            ("evaluation", args.evaluation)):
            made += [certs.issue(folder, n, role, (), args.days) for n in names]
    print(f"{len(made)} identities in {folder} (keys mode 0600; copy each host its own folder):", file=sys.stderr)
    print("\n".join(list_lines(folder)))
    return 0


def generate(certs_dir, profiles=None) -> dict:
    """The router's ``access_control`` block for the identities of ``certs_dir``."""
    ids = {i.name: i.role for i in certs.list_identities(certs_dir)}
    return _acl.access_control(ids, deployment.hosts(profiles))


def _run_acl(args) -> int:
    write_text(args.output, json.dumps(generate(args.certs, args.profiles), indent=1) + "\n")
    return 0


def run(args: argparse.Namespace) -> int:
    try:
        return _run_acl(args) if args.command == "acl" else _run_certs(args)
    except (InputError, ConfigError) as exc:
        print(f"rfcompass {args.command}: {exc}", file=sys.stderr)
        return 2
