"""``rfcompass run catalog``: serve the tag catalog (SQLite) over Zenoh.

Queryables ``{prefix}/catalog/robot/{robot}``, ``.../part/{part}``, ``.../gripper/{gripper}``
(wildcards give one reply per entry); ``{prefix}/catalog/changed`` is published at start and
whenever the database file changes (``rfcompass catalog import`` into the file the service
uses), so that caches reload.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from ..mesh import keys
from ..mesh.runtime import Refused, Request, Service
from ..mesh.settings import ServiceSettings
from .model import Catalog, gripper_body, part_body, robot_body
from .store import open_store


@dataclass
class Settings(ServiceSettings):
    """Catalog service settings.

    Attributes
    ----------
    db : str
        SQLite file; empty for the embedded default (the packaged catalog, in memory).
    seed : bool
        Fill an empty database with the packaged catalog.
    watch_period : float
        How often to look for changes of the database file, seconds.
    """

    db: str = ""
    seed: bool = True
    watch_period: float = 2.0

    def check(self) -> None:
        self.positive("watch_period")


class CatalogServer:
    """The queryables over a loaded :class:`Catalog`."""

    def __init__(self, svc: Service, catalog: Catalog):
        self.svc = svc
        self.catalog = catalog
        self.prefix = svc.prefix

    def _answer(self, request: Request, spec: keys.KeySpec, field: str, entries: dict, schema: str, body_of) -> None:
        import zenoh

        asked = zenoh.KeyExpr(request.key)
        hits = 0
        for name, entry in entries.items():
            key = spec.key(self.prefix, **{field: name})
            if asked.intersects(zenoh.KeyExpr(key)):
                request.reply(schema, body_of(entry), frame="", key=key)
                hits += 1
        if hits == 0:
            raise Refused(f"unknown_{field}", f"the catalog has no {field} matching {request.key} "
                          f"(known: {sorted(entries)})")

    def robot(self, request: Request) -> None:
        self._answer(request, keys.CATALOG_ROBOT, "robot", self.catalog.robots, "rfc.catalog.robot", robot_body)

    def part(self, request: Request) -> None:
        self._answer(request, keys.CATALOG_PART, "part", self.catalog.parts, "rfc.catalog.part", part_body)

    def gripper(self, request: Request) -> None:
        self._answer(request, keys.CATALOG_GRIPPER, "gripper", self.catalog.grippers, "rfc.catalog.gripper",
                     gripper_body)

    def announce(self) -> None:
        c = self.catalog
        self.svc.publish(keys.CATALOG_CHANGED.key(self.prefix), "rfc.catalog.changed",
                         {"revision": c.revision, "robots": sorted(c.robots), "parts": sorted(c.parts),
                          "grippers": sorted(c.grippers)}, frame="")


def _mtime(path: str) -> float | None:
    try:
        return os.stat(path).st_mtime_ns
    except OSError:
        return None


def main(settings: Settings, zconf) -> int:
    with open_store(settings.db, seed=settings.seed) as store:
        catalog = store.load()
    with Service("catalog", settings, zconf) as svc:
        server = CatalogServer(svc, catalog)
        p = settings.prefix
        svc.serve(keys.CATALOG_ROBOT.pattern(p), server.robot, expect=None)
        svc.serve(keys.CATALOG_PART.pattern(p), server.part, expect=None)
        svc.serve(keys.CATALOG_GRIPPER.pattern(p), server.gripper, expect=None)
        svc.extra = lambda: {"revision": server.catalog.revision, "robots": len(server.catalog.robots),
                             "parts": len(server.catalog.parts), "grippers": len(server.catalog.grippers),
                             "db": settings.db or ":memory: (default)"}
        svc.ready()
        server.announce()

        if settings.db:
            seen = {"mtime": _mtime(settings.db)}

            def look() -> None:
                m = _mtime(settings.db)
                if m == seen["mtime"]:
                    return
                seen["mtime"] = m
                with open_store(settings.db, seed=False, create=False) as s:
                    server.catalog = s.load()
                svc.log.info("catalog changed on disk: revision %d", server.catalog.revision)
                server.announce()

            svc.call_every(settings.watch_period, look)
        svc.run()
    return 0
