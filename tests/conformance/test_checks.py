"""The conformance checks as pure functions: each one fails on the flaw it is about, and only then."""

from __future__ import annotations

import math
import pathlib

import msgpack
import numpy as np
import pytest

from rfcompass.conformance import checks, recording, scenario
from rfcompass.conformance.checks import FAIL, PASS, Output
from rfcompass.mesh import codec

ROOT = pathlib.Path(__file__).resolve().parents[2]
KEY = "rfc/youbot/odom"


def odom(seq=3, *, frame="youbot/odom", stamp=1_000, version=None, x=1.0, cov=None):
    body = {"robot": "youbot", "seq": seq, "pose": {"x": x, "y": -2.0, "yaw": 0.5},
            "covariance": np.diag([1e-4, 2e-4, 3e-4]) if cov is None else cov, "travel": 1.5, "moving": False}
    if version is None:
        return codec.encode("rfc.odom", body, frame=frame, stamp_ns=stamp)
    return msgpack.packb(codec.envelope("rfc.odom", body, frame=frame, stamp_ns=stamp, version=version),
                         use_bin_type=True)


def outs(*payloads, key=KEY, kind="put"):
    return [Output(kind, key, p) for p in payloads]


def test_roles_come_from_the_key_table():
    r = checks.roles("odometry")
    assert [k.name for k in r["put"]] == ["odom"] and [k.name for k in r["sub"]] == ["wheel"]
    assert "estimate" in [k.name for k in checks.roles("localization")["serve"]]


def test_schema_check_fails_on_a_wrong_version_only():
    good = outs(odom(1, stamp=1), odom(2, stamp=2))
    assert checks.check_schemas(good, "rfc").status == PASS
    bad = outs(odom(1, stamp=1), odom(2, stamp=2, version=2))
    r = checks.check_schemas(bad, "rfc")
    assert r.status == FAIL and "version" in r.detail
    assert checks.check_frames(bad, "rfc", "youbot", "reader").status == PASS
    assert checks.check_stamps(bad).status == PASS


def test_schema_check_fails_on_a_schema_the_key_does_not_carry():
    truth = codec.encode("rfc.truth", {"body": "x", "kind": "part", "pose": {"x": 0, "y": 0, "yaw": 0}}, frame="world")
    r = checks.check_schemas(outs(truth), "rfc")
    assert r.status == FAIL and "rfc.truth" in r.detail


def test_frame_check_fails_on_a_wrong_frame_only():
    bad = outs(odom(frame="odom"))
    r = checks.check_frames(bad, "rfc", "youbot", "reader")
    assert r.status == FAIL and "'odom'" in r.detail and "'youbot/odom'" in r.detail
    assert checks.check_schemas(bad, "rfc").status == PASS
    # an error reply carries "" whatever the key
    err = codec.encode("rfc.error", codec.error_body("bad_request", "no"), frame="")
    assert checks.check_frames([Output("error", "rfc/youbot/estimate/x", err)], "rfc", "youbot", "r").status == PASS


def test_stamp_check_fails_when_a_key_goes_back():
    assert checks.check_stamps(outs(odom(stamp=5), odom(stamp=5), odom(stamp=9))).status == PASS
    r = checks.check_stamps(outs(odom(stamp=5), odom(stamp=4)))
    assert r.status == FAIL and KEY in r.detail
    # separate keys keep separate clocks
    mixed = outs(odom(stamp=9)) + outs(odom(stamp=1), key="rfc/other/odom")
    assert checks.check_stamps(mixed).status == PASS


def test_output_key_check_wants_every_put_key_and_only_its_own():
    assert checks.check_output_keys("odometry", outs(odom()), "rfc").status == PASS
    assert checks.check_output_keys("odometry", [], "rfc").status == FAIL
    wrong = outs(odom()) + outs(odom(), key="rfc/youbot/wheel")
    r = checks.check_output_keys("odometry", wrong, "rfc")
    assert r.status == FAIL and "wheel" in r.detail
    assert checks.check_output_keys("odometry", outs(odom()) + outs(b"x", key="rfc/not/a/key/at/all"),
                                    "rfc").status == FAIL
    # the catalog's change notice is sent on start and change only
    assert checks.check_output_keys("catalog", [], "rfc").status == PASS


def test_lenient_decoding_reads_a_wrong_version_and_refuses_garbage():
    m = checks.lenient(odom(version=7))
    assert m["version"] == 7 and m["covariance"].shape == (3, 3)
    assert checks.lenient(scenario.GARBAGE) is None


def test_bad_payloads_are_refused_by_our_codec_with_the_right_codes():
    from rfcompass.mesh import keys

    made = scenario.bad_payloads(keys.WHEEL, odom())
    codes = []
    for _what, p in made:
        with pytest.raises(codec.WireError) as e:
            codec.decode(p, "rfc.odom")
        codes.append(e.value.code)
    assert codes == ["msgpack", "unexpected", "version"]
    assert [w for w, _ in scenario.bad_payloads(keys.WHEEL, None)] == ["not msgpack"]


def _est(x=0.5, y=0.1, yaw=0.3, status="ok"):
    return {"status": status, "x": x, "y": y, "yaw": yaw}


def test_compare_localization_tolerance_and_status():
    ref = {("s1", "p"): _est(), ("s2", "p"): _est(status="infeasible")}
    assert checks.compare("localization", dict(ref), ref).status == PASS
    near = {("s1", "p"): _est(x=0.515), ("s2", "p"): _est(status="infeasible")}
    assert checks.compare("localization", near, ref).status == PASS
    far = {("s1", "p"): _est(x=0.53), ("s2", "p"): _est(status="infeasible")}
    r = checks.compare("localization", far, ref)
    assert r.status == FAIL and "centre 3.00 cm" in r.detail
    flipped = {("s1", "p"): _est(yaw=0.3 + math.pi), ("s2", "p"): _est(status="infeasible")}
    assert checks.compare("localization", flipped, ref).status == PASS  # a part's orientation mod 180°
    status = {("s1", "p"): _est(), ("s2", "p"): _est()}
    assert checks.compare("localization", status, ref).status == FAIL
    assert "no output" in checks.compare("localization", {("s1", "p"): _est()}, ref).detail


def test_compare_odometry_and_grasp():
    base = checks.lenient(odom())
    assert checks.compare("odometry", {(1,): base}, {(1,): base}).status == PASS
    off = checks.lenient(odom(x=1.0 + 1e-5))
    assert checks.compare("odometry", {(1,): off}, {(1,): base}).status == FAIL
    cov = checks.lenient(odom(cov=np.diag([1e-4, 2e-4, 3e-4]) * 1.005))
    assert checks.compare("odometry", {(1,): cov}, {(1,): base}).status == PASS
    g = {"decision": "go", "hand": {"x": 0.3, "y": 0.0, "yaw": 0.1}, "margin": 0.01}
    assert checks.compare("grasp", {(1,): {**g, "hand": {"x": 0.304, "y": 0, "yaw": 0.1}}}, {(1,): g}).status == PASS
    assert checks.compare("grasp", {(1,): {**g, "decision": "remeasure"}}, {(1,): g}).status == FAIL


def test_compare_proximity_counts_comparisons():
    r = {"object_tags": ["a"], "robot_tags": ["1", "2", "3", "4"], "distance": np.array([[0.1, 0.2, 0.3, 0.4]])}
    same = {**r, "robot_tags": ["4", "3", "2", "1"], "distance": np.array([[0.4, 0.3, 0.2, 0.1]])}
    assert checks.compare("proximity", {(1,): same}, {(1,): r}).status == PASS  # order of the tags is free
    swapped = {**r, "distance": np.array([[0.2, 0.1, 0.3, 0.4]])}  # one of six comparisons flipped
    res = checks.compare("proximity", {(1,): swapped}, {(1,): r})
    assert res.status == FAIL and "5 of 6" in res.detail


def test_compare_sweeps_by_correlation():
    rng = np.random.default_rng(0)
    iq = rng.normal(size=(2, 50)) + 1j * rng.normal(size=(2, 50))
    ref = {"epcs": ["A", "B"], "antenna": np.zeros((50, 3)), "iq": iq}
    assert checks.compare("tag_sensing", {(1,): dict(ref)}, {(1,): ref}).status == PASS
    turned = {**ref, "iq": iq * np.exp(1j * 0.5)}  # 29° of phase
    assert checks.compare("tag_sensing", {(1,): turned}, {(1,): ref}).status == FAIL
    reordered = {"epcs": ["B", "A"], "antenna": np.zeros((50, 3)), "iq": iq[::-1]}
    assert checks.compare("tag_sensing", {(1,): reordered}, {(1,): ref}).status == PASS


def test_tolerances_in_the_docs_are_the_code_s():
    text = (ROOT / "docs" / "conformance.md").read_text(encoding="utf-8")
    assert checks.tolerance_table() in text, "docs/conformance.md tolerance table differs from checks.TOLERANCES"
    assert set(checks.TOLERANCES) == set(checks.ALGORITHMIC)


# -- the packaged recording --------------------------------------------------------------------

@pytest.fixture(scope="module")
def rec():
    return recording.load()


def test_packaged_recording_reads_with_the_installed_schemas(rec):
    assert rec.problems() == [], "regenerate it: python tools/make_conformance_recording.py"
    assert rec.header["task"]["state"] == "done"
    assert recording.Recording.from_bytes(rec.to_bytes()).traffic == rec.traffic


@pytest.mark.parametrize("stage", [s for s in checks.ALGORITHMIC])
def test_every_algorithmic_stage_has_three_phases_and_a_reference(rec, stage):
    steps = scenario.steps(stage, rec)
    phases = [s.phase for s in steps if s.expect]
    assert phases[-2:] == ["mid", "tail"] and phases.count("mid") == 1 and phases.count("tail") == 1
    assert rec.reference.get(stage), f"no reference for {stage}"
    ref = checks.by_identity(stage, [Output(r["kind"], r["key"], r["payload"], r["phase"],
                                            tuple(r["ident"]) if r.get("ident") else None)
                                     for r in rec.reference[stage]], rec.prefix)
    assert ref, f"the reference of {stage} has no output to compare"


def test_planner_script_has_scans_and_commands(rec):
    from rfcompass.conformance.scenario import planner_script

    s = planner_script(rec)
    assert s["task"] is not None and len(s["scans"]) >= 2 and s["cmds"]
    assert all(x["reply"] for x in s["scans"])


def test_every_row_is_explained_in_the_docs():
    text = " ".join((ROOT / "docs" / "conformance.md").read_text(encoding="utf-8").split())
    for name in [checks.TOKEN, checks.ALONE, checks.STATUS, checks.OUTPUT_KEYS, checks.SCHEMAS, checks.FRAMES,
                 checks.STAMPS, checks.QUERIES, checks.PAUSE, checks.BAD_INPUT, checks.REFERENCE,
                 *checks.BEHAVIOUR.values()]:
        assert f"| {name} |" in text or f"*{name}*" in text, f"docs/conformance.md does not explain {name!r}"
