"""A secured deployment in a folder: certificates, the router's access control and who runs as whom.

Used by ``rfcompass demo --secure``, the tests and the benchmarks: the launch profiles say
which service runs on which host; every service presents its host's certificate; the router
(on the host whose profile runs it) listens with that host's certificate and applies the
access control generated from the key table.
"""

from __future__ import annotations

import json
import pathlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from . import acl, certs, deployment


@dataclass(frozen=True)
class Secured:
    """Files and identities of a secured deployment.

    Attributes
    ----------
    certs : pathlib.Path
        The certificates folder.
    acl : pathlib.Path
        The router's ``access_control`` block (JSON).
    identities : dict
        Process name (``router`` and every service of the profiles) → identity it presents.
    hosts : dict
        The launch profiles' hosts.
    """

    certs: pathlib.Path
    acl: pathlib.Path
    identities: dict[str, str]
    hosts: dict[str, deployment.Host]

    @property
    def router_host(self) -> str:
        return next(h.name for h in self.hosts.values() if h.runs_router)


def make(folder: str | pathlib.Path, router_addresses: Sequence[str] = ("127.0.0.1",),
         operators: Sequence[str] = ("operator",), monitors: Sequence[str] = ("monitor",),
         evaluation: Sequence[str] = ("evaluation",), profiles: str | pathlib.Path | None = None,
         sans: Mapping[str, Sequence[str]] | None = None) -> Secured:
    """Certificates for every host of the profiles and the given people and tools, and the ACL.

    Parameters
    ----------
    folder : path
        Where to write (``folder/certs``, ``folder/acl.json``).
    router_addresses : sequence of str
        Addresses clients use to reach the router (in its host's certificate).
    sans : mapping host -> addresses, optional
        More addresses per host.
    """
    folder = pathlib.Path(folder)
    hosts = deployment.hosts(profiles)
    router = [h.name for h in hosts.values() if h.runs_router]
    all_sans = {h: list(v) for h, v in (sans or {}).items()}
    for r in router:
        all_sans.setdefault(r, []).extend(router_addresses)
    certs.init(folder / "certs", list(hosts), operators, monitors, all_sans, evaluation=evaluation)
    ids = {i.name: i.role for i in certs.list_identities(folder / "certs")}
    path = folder / "acl.json"
    path.write_text(json.dumps(acl.access_control(ids, hosts), indent=1) + "\n")
    identities = {s: h.name for h in hosts.values() for s in h.services}
    return Secured(folder / "certs", path, identities, hosts)
