"""Which service runs on which host: read from the launch profiles (``deploy/profiles/*.toml``).

A profile is one host: its ``[deploy]`` table lists the services it runs (``services``) and may
name the host (``host``; default: the file's stem, e.g. ``robot`` for ``robot.toml``), which is
also the common name of the host's certificate. Its top-level keys hold the settings every
host of a deployment shares (``prefix``, ``robot``, ``reader``). The profiles of this
repository are installed with the package (``rfcompass.launch_profiles``), so that the access control
and the secure demo use the same mapping as a deployment.
"""

from __future__ import annotations

import importlib.resources
import pathlib
import tomllib
from dataclasses import dataclass

from ..core.errors import ConfigError
from ..mesh.keys import DEFAULT_PREFIX, SERVICES, check_name

ROUTER = "router"


@dataclass(frozen=True)
class Host:
    """One host of a deployment.

    Attributes
    ----------
    name : str
        Host name, the common name of its certificate.
    services : tuple of str
        Services it runs (``router`` included when it runs the router).
    prefix, robot, reader : str
        The deployment's key prefix and the names that fill ``{robot}`` and ``{reader}``.
    profile : str
        Where it was read from.
    """

    name: str
    services: tuple[str, ...]
    prefix: str = DEFAULT_PREFIX
    robot: str = "youbot"
    reader: str = "reader"
    profile: str = ""

    @property
    def runs_router(self) -> bool:
        return ROUTER in self.services


def _profile_files(folder: str | pathlib.Path | None):
    if folder is None:
        root = importlib.resources.files("rfcompass.launch_profiles")
        return sorted((e for e in root.iterdir() if e.name.endswith(".toml")), key=lambda e: e.name)
    folder = pathlib.Path(folder)
    if not folder.is_dir():
        raise ConfigError(f"profiles folder {folder} does not exist")
    return sorted(folder.glob("*.toml"))


def read_host(name: str, text: str, where: str) -> Host:
    """One host from a profile's text; raises :class:`ConfigError` when its ``[deploy]`` is unusable."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"profile {where} is not valid TOML: {exc}") from exc
    deploy = data.get("deploy", {})
    services = deploy.get("services")
    if not isinstance(services, list) or not services:
        raise ConfigError(f"profile {where} has no [deploy] services = [...]")
    unknown = sorted(set(services) - set(SERVICES) - {ROUTER})
    if unknown:
        raise ConfigError(f"profile {where} runs unknown services {unknown}; known: {[*SERVICES, ROUTER]}")
    host = deploy.get("host", name)
    try:
        check_name(host, "host name")
    except ValueError as exc:
        raise ConfigError(f"profile {where}: {exc}") from exc
    return Host(host, tuple(services), data.get("prefix", DEFAULT_PREFIX), data.get("robot", "youbot"),
                data.get("reader", "reader"), where)


def hosts(folder: str | pathlib.Path | None = None) -> dict[str, Host]:
    """Every host of the profiles in ``folder`` (default: the installed ``deploy/profiles``).

    Raises :class:`ConfigError` when two profiles name the same host, a service runs on two
    hosts, or the hosts disagree on the prefix, robot or reader.
    """
    out: dict[str, Host] = {}
    where: dict[str, str] = {}
    for entry in _profile_files(folder):
        h = read_host(entry.name.removesuffix(".toml"), entry.read_text(encoding="utf-8"), str(entry))
        if h.name in out:
            raise ConfigError(f"profiles {out[h.name].profile} and {h.profile} both describe host {h.name!r}")
        for s in h.services:
            if s in where:
                raise ConfigError(f"service {s!r} runs on both {where[s]!r} and {h.name!r}: one host per service")
            where[s] = h.name
        out[h.name] = h
    if not out:
        raise ConfigError(f"no launch profiles (*.toml) in {folder}")
    shared = {(h.prefix, h.robot, h.reader) for h in out.values()}
    if len(shared) > 1:
        raise ConfigError(f"the profiles disagree on prefix/robot/reader: {sorted(shared)}; keep them equal")
    return out
