"""``rfcompass run router``: a Zenoh router in a Python process, as a service like the others.

It listens where ``--listen`` says (``tcp/127.0.0.1:7447`` when nothing is given) and routes
between the clients and peers that connect to it. It holds a liveliness token and answers its
status query, so a deployment can see that its router is up. It keeps the latest message of the
key table's kept keys (task state, odometry, arm, e-stop: :mod:`rfcompass.mesh.keeper`) and answers
queries with it, so that a restarted service recovers its state from the wire. Any Zenoh router
(``zenohd``, with a memory storage on those keys) can take its place.
"""

from __future__ import annotations

import json
import pathlib
from dataclasses import dataclass

import zenoh

from ..core.errors import ConfigError
from . import keys
from .keeper import Keeper
from .runtime import Service
from .settings import ServiceSettings

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


@dataclass
class Settings(ServiceSettings):
    """Router settings (the endpoints are Zenoh options: ``--listen``).

    Attributes
    ----------
    acl : str
        File holding the ``access_control`` block (JSON or JSON5, as ``rfcompass acl --certs DIR``
        prints it); empty: no access control (every session may do anything).
    """

    acl: str = ""


def load_acl(path: str) -> str:
    """The access-control block of a file, checked to be a default-deny block (its text)."""
    try:
        text = pathlib.Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read the access control {path}: {exc.strerror}") from exc
    try:
        block = json.loads(text)
    except json.JSONDecodeError:
        block = None  # JSON5 with comments: Zenoh reads it, we cannot check it here
    if isinstance(block, dict) and not (block.get("enabled") and block.get("default_permission") == "deny"):
        raise ConfigError(f"{path} is not an enabled default-deny access control; regenerate it with rfcompass acl")
    return text


def main(settings: Settings, zconf) -> int:
    zconf.insert_json5("mode", json.dumps("router"))
    if settings.acl:
        try:
            zconf.insert_json5("access_control", load_acl(settings.acl))
        except zenoh.ZError as exc:
            raise ConfigError(f"Zenoh refused the access control in {settings.acl}: {exc}") from exc
    # Zenoh's default is a table per mode (all interfaces); a list means endpoints were given.
    listen = json.loads(zconf.get_json("listen/endpoints"))
    if not isinstance(listen, list) or not listen:
        protocols = json.loads(zconf.get_json("transport/link/protocols"))
        tls_only = isinstance(protocols, list) and "tcp" not in protocols and "tls" in protocols
        zconf.insert_json5("listen/endpoints", json.dumps([DEFAULT_LISTEN.replace("tcp/", "tls/") if tls_only
                                                           else DEFAULT_LISTEN]))
    endpoints = json.loads(zconf.get_json("listen/endpoints"))
    with Service("router", settings, zconf) as svc:
        keeper = Keeper(keys.KEPT, settings.prefix)
        keeper.install(svc)
        svc.extra = lambda: {"listen": endpoints, "access_control": settings.acl or None, **keeper.status()}
        if not settings.acl:
            svc.log.warning("no access control (settings acl): every session that connects may put, "
                            "subscribe, query and answer anything")
        svc.ready()
        svc.run()
    return 0
