"""``rfcompass run NAME``: run one service over Zenoh.

Every service module provides a ``Settings`` dataclass (deriving from
:class:`~rfcompass.mesh.settings.ServiceSettings`) and ``main(settings, zconf) -> int``.
Settings come from the defaults (the chain that works best as measured), a named profile
(``--profile paper``: the paper's chain), ``--settings FILE`` (TOML or JSON: common keys at the top, one table per
service) and ``--set KEY=VALUE`` overrides; the Zenoh options are the usual
``--mode/--connect/--listen/--config/--cfg KEY:VALUE``. This module is where a service's name
becomes its module (:data:`SERVICES`), so it sits beside the command (:mod:`rfcompass.cli`), above
the stages, and the mesh layer below them names none::

    rfcompass run localization --connect tcp/127.0.0.1:7447 --set max_moves=3
    rfcompass run proximity --profile paper          # the paper's SAR + DTW instead of the default chain
    rfcompass run catalog --settings deploy/profiles/workstation.toml --config deploy/zenoh/workstation.json5
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

from .core.errors import ConfigError
from .mesh import settings as _settings

# service name -> module providing Settings and main(settings, zconf)
SERVICES: dict[str, str] = {
    "router": "rfcompass.mesh.router",
    "catalog": "rfcompass.catalog.service",
    "world": "rfcompass.world.service",
    "tag_sensing": "rfcompass.tag_sensing.service",
    "odometry": "rfcompass.odometry.service",
    "proximity": "rfcompass.proximity.service",
    "localization": "rfcompass.localization.service",
    "grasp": "rfcompass.grasp.service",
    "planner": "rfcompass.planner.service",
    "mocap": "rfcompass.mocap.service",
    "ros2": "rfcompass.ros2.service",
}


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("service", choices=sorted(SERVICES), help="which service to run")
    add_profile_argument(parser)
    parser.add_argument("--settings", metavar="FILE", help="settings file (TOML or JSON)")
    parser.add_argument("--set", dest="overrides", metavar="KEY=VALUE", action="append", default=[],
                        help="override one setting (VALUE as JSON, else text); repeatable")
    parser.add_argument("--print-settings", action="store_true", help="print the resulting settings and exit")
    parser.add_argument("--restarts", type=int, default=0, metavar="N",
                        help="how often a supervisor started this service again before (shown in its status)")
    _settings.add_zenoh_arguments(parser)


def add_profile_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--profile", default=_settings.DEFAULT_PROFILE, choices=_settings.profiles(),
                        help="set of defaults: 'default' is the chain that works best as measured, 'paper' the "
                             "paper's chain (the baseline), 'open' the default with closes again without scans "
                             "after a miss (faster for parts in line of sight, fewer grasps behind an "
                             "obstruction); a settings file and --set apply on top")


def load(name: str, settings_file: str | None = None, overrides=(), profile: str | None = None):
    """(module, settings) of service ``name`` from a profile, a settings file and overrides (in that order)."""
    if name not in SERVICES:
        raise ConfigError(f"unknown service {name!r}; choose one of {sorted(SERVICES)}")
    module = importlib.import_module(SERVICES[name])
    data = _settings.merge(_settings.profile(profile), _settings.read_file(settings_file) if settings_file else {})
    # a launch profile's [deploy] table says which services run where (deploy/launch.py)
    settings = _settings.build(module.Settings, name, data, overrides, known_sections=[*SERVICES, "deploy"])
    return module, settings


def run(args: argparse.Namespace) -> int:
    try:
        overrides = [*args.overrides, *([f"restarts={args.restarts}"] if args.restarts else [])]
        module, settings = load(args.service, args.settings, overrides, args.profile)
        if args.print_settings:
            print(json.dumps(settings.as_dict(), indent=1))
            return 0
        zconf = _settings.zenoh_config(args)
    except ConfigError as exc:
        print(f"rfcompass run {args.service}: {exc}", file=sys.stderr)
        return 2
    _settings.setup_logging(settings.log_level, args.service)
    import zenoh

    # Zenoh's own log (RUST_LOG=zenoh=debug, e.g. the access control's decisions); errors by default
    zenoh.init_log_from_env_or("error")
    try:
        return int(module.main(settings, zconf) or 0)
    except ConfigError as exc:
        print(f"rfcompass run {args.service}: {exc}", file=sys.stderr)
        return 2
