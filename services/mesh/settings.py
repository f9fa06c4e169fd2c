"""Settings: one typed object per service, from a file plus command-line overrides.

Every service has a dataclass deriving from :class:`ServiceSettings`. Values come, in order,
from the defaults, a settings file (TOML or JSON), and ``--set KEY=VALUE`` overrides; the
result is checked once at start-up and a :class:`~rfcompass.core.errors.ConfigError` says
what is wrong before anything runs.

A settings file holds common keys at the top and one table per service::

    prefix = "rfc"
    robot = "youbot"

    [localization]
    max_moves = 3

The Zenoh options (``--mode/--connect/--listen/--config/--cfg KEY:VALUE``) are added once by
:func:`add_zenoh_arguments` and turned into a ``zenoh.Config`` by :func:`zenoh_config`, as in
zenoh-python's ``examples/common/common.py``. Multicast scouting is off unless asked for:
discovery goes through the configured endpoints only.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import pathlib
import tomllib
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

from ..core.errors import ConfigError
from .keys import DEFAULT_PREFIX, RESERVED, check_name, check_prefix

T = TypeVar("T", bound="ServiceSettings")

LOG_LEVELS = ("debug", "info", "warning", "error")

# Connection retry when no Zenoh configuration file says otherwise, milliseconds.
CONNECT_RETRY = {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}


@dataclass
class ServiceSettings:
    """Settings every service has.

    Attributes
    ----------
    prefix : str
        First chunk(s) of every key (default ``rfc``).
    instance : str
        Instance name of this service (several may run side by side), part of its token key.
    robot : str
        Name of the manipulator robot (catalog entry, key chunk).
    reader : str
        Name of the reader (the reader robot making SAR passes), key chunk.
    log_level : str
        ``debug``, ``info``, ``warning`` or ``error``.
    inbox : int
        Capacity of the service loop's inbox; samples beyond it are dropped and counted.
    catalog_timeout : float
        How long to wait for the catalog at start-up before reporting "not ready", seconds
        (the service keeps waiting for it afterwards).
    restarts : int
        How often a supervisor started this service again before this run (``rfcompass run
        --restarts N``, given by :mod:`rfcompass.mesh.supervise`); shown in its status.
    """

    prefix: str = DEFAULT_PREFIX
    instance: str = "main"
    robot: str = "youbot"
    reader: str = "reader"
    log_level: str = "info"
    inbox: int = 10000
    catalog_timeout: float = 10.0
    restarts: int = 0

    def __post_init__(self):
        check_prefix(self.prefix)
        for field in ("instance", "robot", "reader"):
            try:
                check_name(getattr(self, field), field)
            except ValueError as exc:
                raise ConfigError(str(exc)) from exc
        for field in ("robot", "reader"):
            if getattr(self, field) in RESERVED:
                raise ConfigError(f"{field} name {getattr(self, field)!r} is reserved; choose another")
        if self.robot == self.reader:
            raise ConfigError("robot and reader need different names (their keys would clash)")
        if self.log_level not in LOG_LEVELS:
            raise ConfigError(f"log_level must be one of {LOG_LEVELS}, got {self.log_level!r}")
        if self.inbox < 1:
            raise ConfigError(f"inbox must be >= 1, got {self.inbox}")
        if self.restarts < 0:
            raise ConfigError(f"restarts must be >= 0, got {self.restarts}")
        self.check()

    def check(self) -> None:
        """Service-specific checks; raise :class:`ConfigError`. Subclasses override."""

    def positive(self, *names: str) -> None:
        """Raise :class:`ConfigError` unless every named field is a finite number > 0."""
        for name in names:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be a positive number, got {value!r}")

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _coerce(value: Any, annotation: Any, where: str) -> Any:
    """Convert a parsed value to a field's annotated type, or raise :class:`ConfigError`."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError("; ".join(errors))
    if origin in (list, tuple):
        if isinstance(value, str) or not isinstance(value, Sequence):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        item = args[0] if args else Any
        items = [_coerce(v, item, f"{where}[{i}]") for i, v in enumerate(value)]
        return items if origin is list else tuple(items)
    if annotation is dict or annotation is list:
        origin, args = annotation, ()
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a table, got {value!r}")
        return dict(value)
    if annotation is Any:
        return value
    if annotation is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{where}: expected true or false, got {value!r}")
    if annotation is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ConfigError(f"{where}: expected an integer, got {value!r}")
    if annotation is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        raise ConfigError(f"{where}: expected a number, got {value!r}")
    if annotation is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"{where}: expected a string, got {value!r}")
    raise ConfigError(f"{where}: cannot read a value of type {annotation}")


DEFAULT_PROFILE = "default"


def profiles() -> list[str]:
    """Names of the shipped profiles: ``default`` (the dataclass defaults) and the files under
    ``rfcompass/mesh/profiles/``."""
    from importlib import resources

    root = resources.files("rfcompass.mesh").joinpath("profiles")
    return [DEFAULT_PROFILE, *sorted(e.name[:-5] for e in root.iterdir() if e.name.endswith(".toml"))]


def profile(name: str | None) -> dict[str, Any]:
    """The settings of a profile (``default`` or None: none beyond the defaults)."""
    if name in (None, DEFAULT_PROFILE):
        return {}
    if name not in profiles():
        raise ConfigError(f"unknown profile {name!r}; known: {', '.join(profiles())}")
    from importlib import resources

    text = resources.files("rfcompass.mesh").joinpath("profiles", f"{name}.toml").read_text(encoding="utf-8")
    return tomllib.loads(text)


def merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """Settings ``over`` on top of ``base``: tables merged key by key (at every depth), the rest replaced."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) else v
    return out


def read_file(path: str | pathlib.Path) -> dict[str, Any]:
    """Read a TOML (``.toml``) or JSON settings file."""
    path = pathlib.Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read settings file {path}: {exc.strerror}") from exc
    try:
        data = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"settings file {path} is not valid {path.suffix.lstrip('.') or 'JSON'}: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"settings file {path} must hold a table of settings")
    return data


def parse_override(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` → (key, value); the value is read as JSON when it parses, else as text."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"--set expects KEY=VALUE, got {text!r}")
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return key.strip(), value


def build(cls: type[T], service: str, data: Mapping[str, Any] | None = None,
          overrides: Sequence[str] = (), known_sections: Sequence[str] = ()) -> T:
    """Settings of one service from a file's content and ``KEY=VALUE`` overrides.

    Parameters
    ----------
    cls : type
        The service's settings dataclass.
    service : str
        The service's name; its table in ``data`` applies on top of the common keys.
    data : mapping, optional
        Content of a settings file.
    overrides : sequence of str
        ``KEY=VALUE`` pairs; they win over the file.
    known_sections : sequence of str
        Names of every service (tables for other services are skipped, unknown ones refused).
    """
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    common = {f.name for f in dataclasses.fields(ServiceSettings)}
    values: dict[str, Any] = {}
    data = dict(data or {})
    for key, value in data.items():
        if isinstance(value, Mapping):
            if key == service:
                for k, v in value.items():
                    if k not in names:
                        raise ConfigError(f"[{service}] has unknown setting {k!r}; known: {sorted(names)}")
                    values[k] = v
            elif known_sections and key not in known_sections:
                raise ConfigError(f"settings file has a table [{key}] that is no service ({sorted(known_sections)})")
        elif key in common or key in names:
            values.setdefault(key, value)
        else:
            raise ConfigError(f"unknown common setting {key!r}; common settings are {sorted(common)}")
    for text in overrides:
        key, value = parse_override(text)
        if key not in names:
            raise ConfigError(f"--set {key}: {service} has no such setting; known: {sorted(names)}")
        # a table given on the command line refines the one of the profile or file, key by key
        values[key] = merge(values[key], value) if isinstance(value, Mapping) and isinstance(
            values.get(key), Mapping) else value
    typed = {k: _coerce(v, hints[k], f"{service}.{k}") for k, v in values.items()}
    try:
        return cls(**typed)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{service} settings: {exc}") from exc


# -- Zenoh -------------------------------------------------------------------------------------

def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the Zenoh session options (as zenoh-python's examples/common/common.py)."""
    g = parser.add_argument_group("zenoh")
    g.add_argument("--mode", "-m", dest="mode", choices=["peer", "client", "router"], help="the Zenoh session mode")
    g.add_argument("--connect", "-e", dest="connect", metavar="ENDPOINT", action="append",
                   help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    g.add_argument("--listen", "-l", dest="listen", metavar="ENDPOINT", action="append",
                   help="endpoint to listen on (repeatable)")
    g.add_argument("--config", "-c", dest="config", metavar="FILE", help="a Zenoh configuration file (JSON5)")
    g.add_argument("--multicast-scouting", dest="multicast_scouting", action="store_true",
                   help="enable multicast scouting (off by default: peers are found through --connect)")
    g.add_argument("--no-multicast-scouting", dest="multicast_scouting", action="store_false",
                   help="disable multicast scouting (the default)")
    g.add_argument("--cfg", dest="cfg", metavar="KEY:VALUE", action="append", default=[],
                   help="any Zenoh configuration change, VALUE in JSON5, e.g. --cfg='transport/unicast/max_links:2'")
    g.add_argument("--certs", dest="certs", metavar="DIR",
                   help="certificates folder (rfcompass certs init): mutual TLS with --identity's key and certificate")
    g.add_argument("--identity", dest="identity", metavar="NAME",
                   help="whose certificate this session presents (a host, operator or monitor of --certs)")


@dataclass(frozen=True)
class ZenohOptions:
    """The parsed Zenoh options, kept as plain values so they can be passed to child processes."""

    mode: str | None = None
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config: str | None = None
    multicast_scouting: bool = False
    cfg: tuple[str, ...] = ()
    certs: str | None = None
    identity: str | None = None
    # how long a client waits for its router at start-up, ms (-1: as long as it takes; services
    # may start before the router); peers start at once and connect when the router is up
    client_timeout_ms: int = -1

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> ZenohOptions:
        return cls(
            mode=getattr(args, "mode", None),
            connect=tuple(getattr(args, "connect", None) or ()),
            listen=tuple(getattr(args, "listen", None) or ()),
            config=getattr(args, "config", None),
            multicast_scouting=bool(getattr(args, "multicast_scouting", False)),
            cfg=tuple(getattr(args, "cfg", None) or ()),
            certs=getattr(args, "certs", None),
            identity=getattr(args, "identity", None),
        )

    def argv(self) -> list[str]:
        """The same options as command-line arguments."""
        out: list[str] = []
        if self.mode:
            out += ["--mode", self.mode]
        for e in self.connect:
            out += ["--connect", e]
        for e in self.listen:
            out += ["--listen", e]
        if self.config:
            out += ["--config", self.config]
        if self.multicast_scouting:
            out.append("--multicast-scouting")
        for c in self.cfg:
            out += ["--cfg", c]
        if self.certs:
            out += ["--certs", self.certs]
        if self.identity:
            out += ["--identity", self.identity]
        return out

    def config_object(self):
        """A ``zenoh.Config``; raises :class:`ConfigError` on a bad file or ``--cfg``."""
        import zenoh

        try:
            conf = zenoh.Config.from_file(self.config) if self.config else zenoh.Config()
        except (zenoh.ZError, OSError, ValueError) as exc:
            raise ConfigError(f"cannot read Zenoh configuration {self.config}: {exc}") from exc
        try:
            if self.certs or self.identity:
                apply_tls(conf, self.certs, self.identity)
            if self.mode is not None:
                conf.insert_json5("mode", json.dumps(self.mode))
            elif self.certs and not self.config:
                # through the router only, where the access control is: a client opens no listener
                conf.insert_json5("mode", json.dumps("client"))
            if self.connect:
                conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
            if self.listen:
                conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
            if not self.config or self.multicast_scouting:
                conf.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
            if not self.config:
                # Start even when the router is not up yet and keep trying, quickly at first:
                # processes may start in any order and the router may restart.
                conf.insert_json5("connect/exit_on_failure", json.dumps({"router": False, "peer": False,
                                                                         "client": True}))
                conf.insert_json5("connect/retry", json.dumps(CONNECT_RETRY))
                conf.insert_json5("connect/timeout_ms", json.dumps({"router": -1, "peer": -1,
                                                                    "client": self.client_timeout_ms}))
            # the advanced publishers of the recovered keys (the key table's QoS) stamp what they cache
            conf.insert_json5("timestamping/enabled", "true")
            for item in self.cfg:
                key, sep, value = item.partition(":")  # values such as tcp/1.2.3.4:7447 have colons
                if not sep:
                    raise ConfigError(f"--cfg expects KEY:VALUE, got {item!r}")
                conf.insert_json5(key, value)
        except zenoh.ZError as exc:
            raise ConfigError(f"Zenoh configuration rejected: {exc}") from exc
        return conf


def apply_tls(conf, certs: str | None, identity: str | None) -> None:
    """Mutual TLS with ``identity``'s key and certificate of the folder ``certs`` (Zenoh's
    ``transport/link/tls``): the CA of the folder is the only one trusted, a client certificate is
    required and sent, a server's name is checked against the address connected to, and only
    links under that TLS are opened or accepted: ``tls`` (over TCP) and ``quic`` (over UDP, the
    same certificates and checks; for links that lose packets, where one lost segment would stall
    a TCP stream). Raises :class:`ConfigError` when a file is missing."""
    from ..secure.certs import paths

    if not certs or not identity:
        raise ConfigError("mutual TLS needs both --certs DIR and --identity NAME")
    files = {k: str(pathlib.Path(v).resolve()) for k, v in paths(certs, identity).items()}
    tls = {"root_ca_certificate": files["ca"], "enable_mtls": True, "verify_name_on_connect": True,
           "listen_certificate": files["cert"], "listen_private_key": files["key"],
           "connect_certificate": files["cert"], "connect_private_key": files["key"]}
    for key, value in tls.items():
        conf.insert_json5(f"transport/link/tls/{key}", json.dumps(value))
    conf.insert_json5("transport/link/protocols", json.dumps(["tls", "quic"]))


def zenoh_config(args: argparse.Namespace):
    """``zenoh.Config`` from parsed :func:`add_zenoh_arguments` options."""
    return ZenohOptions.from_args(args).config_object()


def setup_logging(level: str, name: str) -> logging.Logger:
    """Log lines to stderr as ``time service level message``."""
    logging.basicConfig(
        level=getattr(logging, level.upper()),
        format=f"%(asctime)s {name} %(levelname)s %(message)s",
    )
    return logging.getLogger(f"rfcompass.{name}")
