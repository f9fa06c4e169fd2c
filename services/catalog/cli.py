"""``rfcompass catalog import/export/list``: the tag catalog from and to a plain JSON file.

Without ``--db`` the commands work on the embedded default (the packaged catalog); ``import``
needs a database file to write to::

    rfcompass catalog import my_parts.json --db catalog.sqlite
    rfcompass catalog list --db catalog.sqlite
    rfcompass catalog export --db catalog.sqlite -o catalog.json
"""

from __future__ import annotations

import argparse
import json
import sys

from ..core.errors import ConfigError, InputError
from ..core.text import write_text
from .model import Catalog
from .store import open_store


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="catalog_command", metavar="ACTION", required=True)
    imp = sub.add_parser("import", help="add (or replace) entries from a catalog JSON file")
    imp.add_argument("file", help="catalog file (format of default_catalog.json), '-' for stdin")
    imp.add_argument("--db", required=True, help="SQLite database to write (created if missing)")
    imp.add_argument("--replace", action="store_true", help="remove every entry first")
    imp.add_argument("--no-seed", dest="seed", action="store_false",
                     help="do not fill a new database with the default catalog first")
    exp = sub.add_parser("export", help="write the catalog as JSON")
    exp.add_argument("--db", help="SQLite database (default: the embedded default catalog)")
    exp.add_argument("-o", "--output", default="-", help="file to write, '-' for stdout (default)")
    lst = sub.add_parser("list", help="list robots, parts and grippers")
    lst.add_argument("--db", help="SQLite database (default: the embedded default catalog)")


def _read(path: str) -> Catalog:
    try:
        text = sys.stdin.read() if path == "-" else open(path, encoding="utf-8").read()  # noqa: SIM115
    except OSError as exc:
        raise ConfigError(f"cannot read {path}: {exc.strerror}") from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{path} is not JSON: {exc}") from exc
    return Catalog.from_file_dict(data)


def list_lines(cat: Catalog) -> list[str]:
    lines = [f"revision {cat.revision}"]
    for r in cat.robots.values():
        roles = ", ".join(f"{t.id}:{t.role}" for t in r.tags)
        lines.append(f"robot   {r.name:<14} {len(r.tags)} tags ({roles}); gripper {r.gripper}")
    for p in cat.parts.values():
        lines.append(f"part    {p.name:<14} {len(p.tags)} tag(s), {p.size[0]:.3g} x {p.size[1]:.3g} m")
    for g in cat.grippers.values():
        lines.append(f"gripper {g.name:<14} aperture {g.aperture * 100:.1f} cm")
    return lines


def run(args: argparse.Namespace) -> int:
    try:
        if args.catalog_command == "import":
            cat = _read(args.file)
            with open_store(args.db, seed=args.seed) as store:
                rev = store.write(cat, replace=args.replace)
            print(f"imported {len(cat.robots)} robot(s), {len(cat.parts)} part(s), {len(cat.grippers)} gripper(s) "
                  f"into {args.db} (revision {rev})")
            return 0
        with open_store(args.db, create=args.db is None) as store:
            cat = store.load()
        if args.catalog_command == "export":
            text = json.dumps(cat.to_file_dict(), indent=1) + "\n"
            write_text(args.output, text)
            return 0
        print("\n".join(list_lines(cat)))
        return 0
    except (ConfigError, InputError) as exc:
        print(f"rfcompass catalog: {exc}", file=sys.stderr)
        return 2
