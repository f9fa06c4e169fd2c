"""A catalog cache for services: loads the catalog over Zenoh and reloads it when it changes.

Event-driven, in the service loop: when the catalog service's liveliness token appears the
cache asks for every robot, part and gripper (three queries with wildcards); when all replies
are in it builds a :class:`~rfcompass.catalog.model.Catalog` and calls ``on_loaded`` (the
first time) or ``on_changed``. ``{prefix}/catalog/changed`` with a new revision triggers a
reload.
"""

from __future__ import annotations

from collections.abc import Callable

from ..mesh import keys
from ..mesh.codec import Message
from ..mesh.runtime import Reply, Service
from .model import Catalog, CatalogError, gripper_from_body, part_from_body, robot_from_body


class CatalogCache:
    """The latest catalog as seen over Zenoh.

    Parameters
    ----------
    svc : Service
        The service whose loop runs the queries.
    on_loaded : callable(Catalog)
        Called once, when the catalog is first complete.
    on_changed : callable(Catalog), optional
        Called on every later reload.
    """

    def __init__(self, svc: Service, on_loaded: Callable[[Catalog], None],
                 on_changed: Callable[[Catalog], None] | None = None, timeout: float = 5.0):
        self.svc = svc
        self.catalog: Catalog | None = None
        self._on_loaded = on_loaded
        self._on_changed = on_changed
        self._timeout = timeout
        self._pending: dict | None = None
        self._want_revision: int | None = None
        self._empty = 0  # answers without a robot in a row
        p = svc.prefix
        svc.watch(keys.SVC_TOKEN.pattern(p, service="catalog"), self._on_token)
        svc.subscribe(keys.CATALOG_CHANGED.key(p), self._on_changed_msg, expect="rfc.catalog.changed")

    def _on_token(self, key: str, alive: bool) -> None:
        if alive and (self.catalog is None or self._want_revision is not None):
            self.fetch()

    def _on_changed_msg(self, msg: Message, key: str) -> None:
        if self.catalog is None or msg["revision"] != self.catalog.revision:
            self._want_revision = msg["revision"]
            self.fetch()

    def _retry(self) -> None:
        if self.catalog is None and self._pending is None:
            self.fetch()

    def fetch(self) -> None:
        """Ask for everything; a fetch already under way is replaced."""
        p = self.svc.prefix
        token = object()
        self._pending = {"token": token, "robots": [], "parts": [], "grippers": [], "left": 3, "problems": []}
        for name, spec, schema in (("robots", keys.CATALOG_ROBOT, "rfc.catalog.robot"),
                                   ("parts", keys.CATALOG_PART, "rfc.catalog.part"),
                                   ("grippers", keys.CATALOG_GRIPPER, "rfc.catalog.gripper")):
            self.svc.request(spec.pattern(p), self._collector(token, name), expect=schema,
                             timeout=self._timeout, on_done=self._finisher(token))

    def _collector(self, token, name: str):
        def collect(reply: Reply) -> None:
            pending = self._pending
            if pending is None or pending["token"] is not token:
                return
            if reply.msg is not None:
                pending[name].append(reply.msg.body)
            elif reply.problem:
                pending["problems"].append(reply.problem)
        return collect

    def _finisher(self, token):
        def finish() -> None:
            pending = self._pending
            if pending is None or pending["token"] is not token:
                return
            pending["left"] -= 1
            if pending["left"] > 0:
                return
            self._pending = None
            if pending["problems"]:
                self.svc.log.warning("catalog replies not understood: %s", pending["problems"][:3])
            grippers = {b.get("name") for b in pending["grippers"]}
            lacking = sorted({str(b.get("gripper")) for b in pending["robots"]
                              if b.get("gripper") and b.get("gripper") not in grippers})
            if not pending["robots"] or lacking:
                # its token may come before its queryables answer (or a stand-in's before it is
                # filled), one query's replies before another's: ask again soon, as well as when
                # it changes
                self._empty += 1
                delay = min(5.0, 0.5 * 2 ** (self._empty - 1))
                what = "no robot" if not pending["robots"] else f"robots without their gripper(s) {lacking}"
                self.svc.log.warning("the catalog answered %s; asking again in %.1f s", what, delay)
                if self.catalog is None:
                    self.svc.call_later(delay, self._retry)
                return
            try:
                cat = Catalog(
                    {b["name"]: robot_from_body(b) for b in pending["robots"]},
                    {b["name"]: part_from_body(b) for b in pending["parts"]},
                    {b["name"]: gripper_from_body(b) for b in pending["grippers"]},
                    self._want_revision or 0,
                )
            except CatalogError as exc:
                self.svc.log.error("catalog is inconsistent, keeping the previous one: %s", exc)
                return
            first = self.catalog is None
            self.catalog = cat
            self._want_revision = None
            self._empty = 0
            self.svc.log.info("catalog loaded: %d robot(s), %d part(s), %d gripper(s)",
                              len(cat.robots), len(cat.parts), len(cat.grippers))
            if first:
                self._on_loaded(cat)
            elif self._on_changed is not None:
                self._on_changed(cat)
        return finish


def run_with_catalog(svc: Service, start: Callable[[Catalog], object]) -> None:
    """Run ``svc`` once the catalog is known.

    ``start(catalog)`` builds the service's node, declares its keys and returns the node; every
    later catalog goes to the node's ``set_catalog(catalog)`` if it has one, else to its
    ``catalog`` attribute. Returns when the service stops.
    """
    node: list = []

    def loaded(catalog: Catalog) -> None:
        node.append(start(catalog))

    def changed(catalog: Catalog) -> None:
        if not node:
            return
        setter = getattr(node[0], "set_catalog", None)
        if setter is not None:
            setter(catalog)
        else:
            node[0].catalog = catalog

    CatalogCache(svc, loaded, changed)
    svc.set_state("waiting for the catalog")
    svc.run()
