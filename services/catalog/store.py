"""The catalog in SQLite: one file (or memory), tables for robots, parts, their tags and grippers.

:func:`open_store` gives a :class:`Store` to use in a ``with`` block. ``":memory:"`` (or an
empty path) is the embedded default: an in-memory database seeded with the packaged
``default_catalog.json``. A file path creates the file on first use (seeded with the default
unless ``seed=False``).
"""

from __future__ import annotations

import contextlib
import pathlib
import sqlite3

from ..core.errors import ConfigError
from ..core.frames import Rigid2
from .model import Catalog, CatalogError, Gripper, Part, PartTag, Robot, RobotTag, default_catalog

SCHEMA_VERSION = 1

DDL = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS grippers (
    name TEXT PRIMARY KEY, aperture REAL NOT NULL CHECK (aperture > 0), description TEXT NOT NULL DEFAULT '');
CREATE TABLE IF NOT EXISTS robots (
    name TEXT PRIMARY KEY, description TEXT NOT NULL DEFAULT '',
    length REAL NOT NULL, width REAL NOT NULL,
    mount_x REAL NOT NULL, mount_y REAL NOT NULL, reach REAL NOT NULL,
    hand_x REAL NOT NULL, hand_y REAL NOT NULL, hand_yaw REAL NOT NULL,
    gripper TEXT NOT NULL DEFAULT '');
CREATE TABLE IF NOT EXISTS robot_tags (
    robot TEXT NOT NULL REFERENCES robots(name) ON DELETE CASCADE,
    id TEXT NOT NULL, epc TEXT NOT NULL UNIQUE,
    body TEXT NOT NULL CHECK (body IN ('base', 'hand')), role TEXT NOT NULL,
    x REAL NOT NULL, y REAL NOT NULL, seq INTEGER NOT NULL,
    PRIMARY KEY (robot, id));
CREATE TABLE IF NOT EXISTS parts (
    name TEXT PRIMARY KEY, description TEXT NOT NULL DEFAULT '',
    length REAL NOT NULL CHECK (length > 0), width REAL NOT NULL CHECK (width > 0));
CREATE TABLE IF NOT EXISTS part_tags (
    part TEXT NOT NULL REFERENCES parts(name) ON DELETE CASCADE,
    id TEXT NOT NULL, epc TEXT NOT NULL UNIQUE, x REAL NOT NULL, y REAL NOT NULL, seq INTEGER NOT NULL,
    PRIMARY KEY (part, id));
"""


class Store:
    """A catalog database; every write is one transaction and bumps the revision."""

    def __init__(self, conn: sqlite3.Connection, path: str):
        self.conn = conn
        self.path = path
        conn.execute("PRAGMA foreign_keys = ON")
        conn.executescript(DDL)
        with conn:
            conn.execute("INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
            conn.execute("INSERT OR IGNORE INTO meta VALUES ('revision', '0')")
        version = int(conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0])
        if version != SCHEMA_VERSION:
            raise ConfigError(f"catalog database {path} has schema version {version}; "
                              f"this build reads {SCHEMA_VERSION}")

    @property
    def revision(self) -> int:
        return int(self.conn.execute("SELECT value FROM meta WHERE key = 'revision'").fetchone()[0])

    def is_empty(self) -> bool:
        return all(
            self.conn.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0] == 0 for t in ("robots", "parts", "grippers")
        )

    def load(self) -> Catalog:
        """Everything in the database as a checked :class:`Catalog`."""
        c = self.conn
        grippers = {n: Gripper(n, a, d) for n, a, d in c.execute("SELECT name, aperture, description FROM grippers")}
        robots = {}
        for row in c.execute("SELECT * FROM robots ORDER BY name").fetchall():
            name, desc, length, width, mx, my, reach, hx, hy, hyaw, gripper = row
            tags = tuple(
                RobotTag(i, e, b, r, (x, y))
                for i, e, b, r, x, y in c.execute(
                    "SELECT id, epc, body, role, x, y FROM robot_tags WHERE robot = ? ORDER BY seq", (name,)
                )
            )
            robots[name] = Robot(name, desc, (length, width), (mx, my), reach, Rigid2(hx, hy, hyaw), gripper, tags)
        parts = {}
        for name, desc, length, width in c.execute("SELECT * FROM parts ORDER BY name").fetchall():
            tags = tuple(
                PartTag(i, e, (x, y))
                for i, e, x, y in c.execute("SELECT id, epc, x, y FROM part_tags WHERE part = ? ORDER BY seq", (name,))
            )
            parts[name] = Part(name, desc, (length, width), tags)
        return Catalog(robots, parts, grippers, self.revision)

    def write(self, catalog: Catalog, *, replace: bool = False) -> int:
        """Add (or with ``replace`` wipe and set) entries; returns the new revision.

        The result is checked as a whole (unique EPCs) before anything is committed.
        """
        merged = catalog if replace else self.load().merged(catalog)
        Catalog(merged.robots, merged.parts, merged.grippers)  # raises CatalogError on clashes
        c = self.conn
        try:
            with c:
                if replace:
                    for t in ("robot_tags", "part_tags", "robots", "parts", "grippers"):
                        c.execute(f"DELETE FROM {t}")
                for g in catalog.grippers.values():
                    c.execute("INSERT OR REPLACE INTO grippers VALUES (?, ?, ?)", (g.name, g.aperture, g.description))
                for r in catalog.robots.values():
                    c.execute("DELETE FROM robot_tags WHERE robot = ?", (r.name,))
                    c.execute("DELETE FROM robots WHERE name = ?", (r.name,))
                    h = r.default_hand
                    c.execute("INSERT INTO robots VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                              (r.name, r.description, *r.footprint, *r.arm_mount, r.arm_reach, h.x, h.y, h.yaw,
                               r.gripper))
                    c.executemany("INSERT INTO robot_tags VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                                  [(r.name, t.id, t.epc, t.body, t.role, *t.xy, n) for n, t in enumerate(r.tags)])
                for p in catalog.parts.values():
                    c.execute("DELETE FROM part_tags WHERE part = ?", (p.name,))
                    c.execute("DELETE FROM parts WHERE name = ?", (p.name,))
                    c.execute("INSERT INTO parts VALUES (?, ?, ?, ?)", (p.name, p.description, *p.size))
                    c.executemany("INSERT INTO part_tags VALUES (?, ?, ?, ?, ?, ?)",
                                  [(p.name, t.id, t.epc, *t.xy, n) for n, t in enumerate(p.tags)])
                c.execute("UPDATE meta SET value = CAST(value AS INTEGER) + 1 WHERE key = 'revision'")
        except sqlite3.IntegrityError as exc:
            raise CatalogError(f"catalog entries clash: {exc}") from exc
        return self.revision

    def remove(self, kind: str, name: str) -> None:
        table = {"robot": "robots", "part": "parts", "gripper": "grippers"}[kind]
        with self.conn:
            if self.conn.execute(f"DELETE FROM {table} WHERE name = ?", (name,)).rowcount == 0:
                raise CatalogError(f"no {kind} {name!r} in the catalog")
            self.conn.execute("UPDATE meta SET value = CAST(value AS INTEGER) + 1 WHERE key = 'revision'")


@contextlib.contextmanager
def open_store(path: str | pathlib.Path | None = None, *, seed: bool = True, create: bool = True):
    """Open the catalog database at ``path`` (``None``/``""``/``":memory:"``: the embedded default).

    Parameters
    ----------
    seed : bool
        Fill an empty database with the packaged default catalog.
    create : bool
        Create the file if it does not exist (else :class:`ConfigError`).
    """
    target = str(path) if path else ":memory:"
    if target != ":memory:":
        p = pathlib.Path(target)
        if not p.exists() and not create:
            raise ConfigError(f"no catalog database at {target}; create one with "
                              f"'rfcompass catalog import FILE --db {target}'")
        if p.parent and not p.parent.exists():
            raise ConfigError(f"cannot create catalog database {target}: folder {p.parent} does not exist")
    try:
        conn = sqlite3.connect(target)
    except sqlite3.Error as exc:
        raise ConfigError(f"cannot open catalog database {target}: {exc}") from exc
    with contextlib.closing(conn):
        try:
            store = Store(conn, target)
        except sqlite3.DatabaseError as exc:
            raise ConfigError(f"{target} is not a catalog database: {exc}") from exc
        if seed and store.is_empty():
            store.write(default_catalog(), replace=True)
        yield store
