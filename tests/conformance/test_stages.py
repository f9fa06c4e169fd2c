"""`rfcompass conformance` over Zenoh: every stage we ship passes, and each broken odometry fails
exactly the check of its flaw. Each test starts one stage alone on a loopback router."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import pytest

pytest.importorskip("zenoh")

from rfcompass.conformance import checks, local, recording
from rfcompass.conformance.driver import Options

pytestmark = [pytest.mark.mesh, pytest.mark.slow]
HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parents[1]
OPTS = Options(pause=1.0, timeout=60.0)


@pytest.fixture(scope="module")
def rec():
    return recording.load()


def _table(res) -> str:
    return f"{res.stage}:\n{checks.table(res.rows)}"


# The recording's first scan got no estimate (its proximity placed none of the part's tags), so the
# planner scans again after its estimate_timeout: the recording's 90 s (set for a busy machine making
# the demo) would be 90 s of waiting here. The checks feed every other estimate at once (1 s late at
# the pause), so 10 s keeps ten times the longest wait they need; the task it lives is the same.
OVERRIDES = {"planner": ["estimate_timeout=10"]}


@pytest.mark.parametrize("stage", checks.STAGES)
def test_our_stage_passes(rec, stage, tmp_path):
    res = local.check_alone(stage, rec, tmp_path, OPTS, overrides=OVERRIDES.get(stage, ()))
    assert res.ok, _table(res)
    assert {r.check for r in res.rows} >= {checks.TOKEN, checks.STATUS, checks.SCHEMAS, checks.FRAMES,
                                           checks.BAD_INPUT, checks.PAUSE}
    if stage in checks.ALGORITHMIC:
        ref = next(r for r in res.rows if r.check == checks.REFERENCE)
        assert ref.status == checks.PASS and "identical" in ref.detail


FLAWS = {"version": checks.SCHEMAS, "no_token": checks.TOKEN, "dies": checks.BAD_INPUT, "frame": checks.FRAMES}


@pytest.mark.parametrize("flaw", [f for f in FLAWS if f != "frame"])
def test_a_broken_odometry_fails_its_check_and_only_that(rec, flaw, tmp_path):
    cmd = [sys.executable, str(HERE / "broken_odometry.py"), flaw]
    opts = Options(pause=1.0, timeout=20.0, token_timeout=5.0)
    res = local.check_alone("odometry", rec, tmp_path, opts, command=cmd)
    failed = {r.check for r in res.rows if r.failed}
    assert failed == {FLAWS[flaw]}, _table(res)


def test_the_command_fails_a_wrong_frame_and_only_that_with_json_rows(rec, tmp_path):
    cmd = [sys.executable, str(HERE / "broken_odometry.py"), "frame"]
    with local.alone("odometry", rec, tmp_path, command=cmd) as (mesh, endpoint):
        local.wait_listening(endpoint, 60.0, mesh)
        p = subprocess.run([sys.executable, "-m", "rfcompass.cli", "conformance", "odometry", "--connect", endpoint,
                            "--json", "--pause", "0.5"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 1, p.stderr
    out = json.loads(p.stdout)
    assert out["ok"] is False
    assert {r["check"] for r in out["rows"] if r["status"] == "fail"} == {checks.FRAMES}, out


def test_minimal_odometry_passes(rec, tmp_path):
    schemas = tmp_path / "schemas"
    subprocess.run([sys.executable, "-m", "rfcompass.cli", "schemas", "export", str(schemas)], check=True,
                   timeout=60)
    cmd = [sys.executable, str(ROOT / "tools" / "minimal_odometry.py"), "--schemas", str(schemas)]
    res = local.check_alone("odometry", rec, tmp_path / "logs", OPTS, command=cmd)
    assert res.ok, _table(res)
