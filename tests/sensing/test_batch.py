"""`rfcompass proximity`: happy path and error lines."""

import argparse
import io
import json

import numpy as np
import pytest

from rfcompass.proximity import batch

C = 299_792_458.0
H = "E28011600001000000000001"
B = "E28011600001000000000005"
P = "E28011600011000000000001"


def line(**over):
    k = 2 * np.pi * 920e6 / C
    s = np.linspace(-0.6, 0.6, 100)
    ant = np.column_stack([s, np.zeros_like(s), np.full_like(s, 0.3)])
    pos = {H: [0.1, 2.0, 0.1], B: [-0.5, 2.3, 0.1], P: [0.15, 1.95, 0.05]}
    tags = [{"epc": e, "iq": np.column_stack([np.cos(ph := -2 * k * np.linalg.norm(ant - p, axis=1)),
                                              np.sin(ph)]).tolist()} for e, p in pos.items()]
    d = {"id": "s1", "frequency_hz": 920e6, "antenna_xyz": ant.tolist(), "tags": tags,
         "object_tags": [P], "robot_tags": [H, B]}
    d.update(over)
    return json.dumps(d)


def run(text, method="sar_dtw"):
    parser = argparse.ArgumentParser()
    batch.configure(parser)
    args = parser.parse_args(["--method", method])
    out = io.StringIO()
    rc = batch.run(args, stdin=io.StringIO(text), stdout=out)
    return rc, [json.loads(x) for x in out.getvalue().splitlines()]


@pytest.mark.parametrize("method", ["sar_dtw", "sar_l1", "coherence", "nearfield", "phase_diff", "phase_along"])
def test_happy_path_gives_the_localize_proximity_list(method):
    rc, out = run(line() + "\n", method)
    assert rc == 0 and len(out) == 1 and out[0]["id"] == "s1"
    prox = out[0]["proximity"]
    assert {(p["object_tag"], p["robot_tag"]) for p in prox} == {(P, H), (P, B)}
    d = {p["robot_tag"]: p["distance"] for p in prox}
    assert d[H] < d[B]  # free space: the part tag is 5 cm from H, 70 cm from B


def test_bad_lines_get_error_lines_and_the_rest_is_processed():
    text = "\n".join([
        "not json",
        line(id="nan", frequency_hz=float("nan")).replace("NaN", "NaN"),
        line(id="short", antenna_xyz=[[0, 0, 0], [1, 0, 0]]),
        line(id="unknown", robot_tags=["E28011600001000000000077"]),
        line(id="ok"),
        json.dumps([1, 2]),
        line(id="method", method="bogus"),
    ])
    rc, out = run(text)
    assert rc == 0 and len(out) == 7
    assert "not JSON" in out[0]["error"]
    assert out[1]["id"] is None and "NaN" in out[1]["error"]
    assert out[2]["id"] == "short" and "samples" in out[2]["error"]
    assert out[3]["id"] == "unknown" and "unknown tag" in out[3]["error"]
    assert "proximity" in out[4]
    assert "object" in out[5]["error"]
    assert "unknown method" in out[6]["error"]


def test_unreadable_input_file_is_a_usage_error(tmp_path):
    parser = argparse.ArgumentParser()
    batch.configure(parser)
    assert batch.run(parser.parse_args(["--input", str(tmp_path / "missing.jsonl")])) == 2
