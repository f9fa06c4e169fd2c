"""Typed settings, the Zenoh option helper, and the SQLite catalog with its CLI (no Zenoh traffic)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from rfcompass import run as run_cmd
from rfcompass.catalog.model import Catalog, CatalogError, default_catalog
from rfcompass.catalog.store import open_store
from rfcompass.core.errors import ConfigError
from rfcompass.mesh.settings import ZenohOptions, build


def test_settings_file_then_overrides(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('robot = "youbot"\nlog_level = "warning"\n'
                 '[localization]\nmax_moves = 2\n[planner]\nscan_timeout = 9.0\n')
    _, s = run_cmd.load("localization", str(f), ["max_travel=1.5"])
    assert (s.max_moves, s.max_travel, s.log_level) == (2, 1.5, "warning")


@pytest.mark.parametrize("content,override,match", [
    ("[localization]\nmax_move = 2\n", [], "unknown setting 'max_move'"),
    ("[nosuch]\nx = 1\n", [], "no service"),
    ("", ["max_moves=two"], "expected an integer"),
    ("", ["max_travel=-1"], "positive"),
    ("", ["robot=sim"], "reserved"),
    ("", ["nokey=1"], "no such setting"),
    ("", ["max_moves"], "KEY=VALUE"),
    ("colour = 1\n", [], "unknown common setting"),
])
def test_bad_settings_say_what_is_wrong(tmp_path, content, override, match):
    f = tmp_path / "s.toml"
    f.write_text(content)
    with pytest.raises(ConfigError, match=match):
        run_cmd.load("localization", str(f), override)


def test_every_service_builds_its_default_settings():
    for name in run_cmd.SERVICES:
        _, s = run_cmd.load(name)
        assert s.prefix == "rfc"


def test_run_refuses_bad_settings_before_starting():
    p = subprocess.run([sys.executable, "-m", "rfcompass.cli", "run", "odometry", "--set", "max_step=0"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "max_step must be a positive number" in p.stderr


def test_zenoh_options_round_trip_and_cfg_with_colons():
    o = ZenohOptions(mode="peer", connect=("tcp/127.0.0.1:7447",), cfg=('transport/unicast/max_links:2',))
    conf = o.config_object()
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("transport/unicast/max_links")) == 2
    assert o.argv() == ["--mode", "peer", "--connect", "tcp/127.0.0.1:7447", "--cfg", "transport/unicast/max_links:2"]
    with pytest.raises(ConfigError):
        ZenohOptions(cfg=("no-colon",)).config_object()


def test_build_coerces_types():
    from rfcompass.planner.service import Settings

    s = build(Settings, "planner", {}, ['requires=["world"]', "scan_timeout=3"])
    assert s.requires == ["world"] and s.scan_timeout == 3.0


def test_default_catalog_round_trips_through_sqlite(tmp_path):
    cat = default_catalog()
    db = tmp_path / "c.sqlite"
    with open_store(db, seed=False) as store:
        assert store.is_empty()
        rev = store.write(cat)
        back = store.load()
    assert rev == 1
    assert back.to_file_dict() == cat.to_file_dict()
    assert back.robot("youbot").ids("hand") == ["H1", "H2"]
    assert back.robot("youbot").ids("base_end") == ["B1", "B2"]


def test_catalog_refuses_clashing_epcs(tmp_path):
    d = default_catalog().to_file_dict()
    d["parts"]["table_leg_2"]["tags"][0]["epc"] = d["parts"]["table_leg_1"]["tags"][0]["epc"]
    with pytest.raises(CatalogError, match="EPC"):
        Catalog.from_file_dict(d)


def test_catalog_cli_import_export_list(tmp_path):
    extra = {"schema": "rfc.catalog.file", "version": 1, "robots": {}, "grippers": {},
             "parts": {"bracket_1": {"description": "a bracket", "size": [0.1, 0.03],
                                     "tags": [{"id": "P1", "epc": "E280116000990000000000AA", "xy": [0.0, 0.0]}]}}}
    f = tmp_path / "extra.json"
    f.write_text(json.dumps(extra))
    db = tmp_path / "cat.sqlite"
    cli = [sys.executable, "-m", "rfcompass.cli", "catalog"]
    p = subprocess.run([*cli, "import", str(f), "--db", str(db)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    p = subprocess.run([*cli, "list", "--db", str(db)], capture_output=True, text=True, timeout=60)
    assert "bracket_1" in p.stdout and "table_leg_3" in p.stdout
    out = tmp_path / "out.json"
    p = subprocess.run([*cli, "export", "--db", str(db), "-o", str(out)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0
    data = json.loads(out.read_text())
    assert "bracket_1" in data["parts"] and "youbot" in data["robots"]
    f.write_text("{not json")
    p = subprocess.run([*cli, "import", str(f), "--db", str(db)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "not JSON" in p.stderr
