"""``rfcompass run proximity``: sweeps in, per part the proximity of its tags to the robot's tags out.

Subscribes ``{prefix}/{reader}/sweep`` (``rfc.sweep``). With the catalog (EPC → robot or part,
tag id) it computes, once per sweep, the distance of every part tag in view to every robot tag
in view (:func:`rfcompass.proximity.proximity_matrix`, method from the settings) and publishes
one ``rfc.proximity`` per (robot, part) on ``{prefix}/{robot}/proximity/{part}``, tag ids as in
the catalog. Tags the catalog does not know are counted and skipped; a part needs at least one
tag in view and a robot at least two.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from ..catalog.model import Catalog
from ..mesh import keys
from ..mesh.codec import Message
from ..mesh.convert import sweep_from_body
from ..mesh.runtime import Refused, Service
from ..mesh.settings import ServiceSettings
from . import REGISTRY, get_method, proximity_matrix


@dataclass
class Settings(ServiceSettings):
    """Proximity settings.

    Attributes
    ----------
    method : str
        Proximity method (``sar_dtw`` is the paper's; see ``rfcompass.proximity.REGISTRY``).
    options : dict
        Keyword options of the method.
    robots : list of str
        Robots to compute for; empty: every robot of the catalog with tags in view.
    """

    method: str = "sar_dtw"
    options: dict = field(default_factory=dict)
    robots: list[str] = field(default_factory=list)

    def check(self) -> None:
        from ..core.errors import ConfigError

        if self.method not in REGISTRY:
            raise ConfigError(f"unknown proximity method {self.method!r}; known: {', '.join(REGISTRY)}")
        try:
            get_method(self.method, **self.options)
        except ValueError as exc:
            raise ConfigError(f"proximity method {self.method}: {exc}") from exc


class ProximityNode:
    def __init__(self, svc: Service, s: Settings, catalog: Catalog):
        self.svc = svc
        self.s = s
        self.method = get_method(s.method, **s.options)
        self.set_catalog(catalog)
        self.unknown_epcs: set[str] = set()
        self.sweeps = 0

    def set_catalog(self, catalog: Catalog) -> None:
        self.catalog = catalog
        self.index = catalog.epc_index()

    def on_sweep(self, msg: Message, key: str) -> None:
        b = msg.body
        if b["reader"] != self.s.reader:
            raise Refused("unknown_robot", f"sweep of reader {b['reader']!r}; this service handles {self.s.reader!r}")
        sweep = sweep_from_body(b, msg.frame)  # checks shapes, finiteness, carrier
        robots: dict[str, list[tuple[str, str]]] = defaultdict(list)  # name -> [(epc, tag id)]
        parts: dict[str, list[tuple[str, str]]] = defaultdict(list)
        for epc in sweep.epcs:
            hit = self.index.get(epc)
            if hit is None:
                self.unknown_epcs.add(epc)
                continue
            kind, name, tag_id = hit
            (robots if kind == "robot" else parts)[name].append((epc, tag_id))
        if self.s.robots:
            robots = {n: v for n, v in robots.items() if n in self.s.robots}
        robots = {n: v for n, v in robots.items() if len(v) >= 2}
        if not robots or not parts:
            raise Refused("unknown_tag", f"sweep {sweep.sweep_id} has no robot with two tags and part with one tag "
                          f"in view (robots {sorted(robots)}, parts {sorted(parts)})")
        object_epcs = [e for tags in parts.values() for e, _ in tags]
        for robot, rtags in robots.items():
            pm = proximity_matrix(sweep, object_epcs, [e for e, _ in rtags], method=self.method)
            row = 0
            for part, ptags in parts.items():
                d = np.ascontiguousarray(pm.distance[row:row + len(ptags)], dtype="<f8")
                row += len(ptags)
                self.svc.publish(keys.PROXIMITY.key(self.s.prefix, robot=robot, part=part), "rfc.proximity", {
                    "sweep_id": sweep.sweep_id, "robot": robot, "part": part,
                    "object_tags": [t for _, t in ptags], "robot_tags": [t for _, t in rtags], "distance": d,
                }, frame=msg.frame, stamp_ns=msg.stamp_ns)
        self.sweeps += 1


def main(settings: Settings, zconf) -> int:
    from ..catalog.client import CatalogCache

    with Service("proximity", settings, zconf) as svc:
        node: dict = {}

        def start(catalog: Catalog) -> None:
            n = node["n"] = ProximityNode(svc, settings, catalog)
            svc.subscribe(keys.SWEEP.key(settings.prefix, reader=settings.reader), n.on_sweep, expect="rfc.sweep")
            svc.extra = lambda: {"method": settings.method, "sweeps": n.sweeps,
                                 "unknown_epcs": sorted(n.unknown_epcs)[:20]}
            svc.ready()

        CatalogCache(svc, start, lambda cat: node["n"].set_catalog(cat))
        svc.set_state("waiting for the catalog")
        svc.run()
    return 0
