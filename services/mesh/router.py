"""``rfcompass run router``: a Zenoh router in a Python process, as a service like the others.

It listens where ``--listen`` says (``tcp/127.0.0.1:7447`` when nothing is given) and routes
between the clients and peers that connect to it. It holds a liveliness token and answers its
status query, so a deployment can see that its router is up. Any Zenoh router (``zenohd``)
can take its place.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from .runtime import Service
from .settings import ServiceSettings

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


@dataclass
class Settings(ServiceSettings):
    """Router settings (the endpoints are Zenoh options: ``--listen``)."""


def main(settings: Settings, zconf) -> int:
    zconf.insert_json5("mode", json.dumps("router"))
    # Zenoh's default is a table per mode (all interfaces); a list means endpoints were given.
    listen = json.loads(zconf.get_json("listen/endpoints"))
    if not isinstance(listen, list) or not listen:
        zconf.insert_json5("listen/endpoints", json.dumps([DEFAULT_LISTEN]))
    endpoints = json.loads(zconf.get_json("listen/endpoints"))
    with Service("router", settings, zconf) as svc:
        svc.extra = lambda: {"listen": endpoints}
        svc.ready()
        svc.run()
    return 0
