"""`rfcompass localize` as a user runs it: JSON lines in, JSON lines out, errors per line."""

import json
import subprocess
import sys

import numpy as np

from rfcompass.experiments.partition_sim import make_trial


def _run(args, stdin: str):
    return subprocess.run([sys.executable, "-m", "rfcompass.cli", "localize", *args], input=stdin,
                          capture_output=True, text=True, timeout=120)


def test_good_and_bad_lines_each_get_an_answer(tmp_path):
    good = make_trial(np.random.default_rng(0), moves=2, measured_noise=0.02).problem.to_json()
    good["id"] = "ok1"
    unknown = json.loads(json.dumps(good))
    unknown["id"] = "bad-tag"
    unknown["moves"][0]["proximity"][0]["robot_tag"] = "nope"
    lines = [json.dumps(good), "this is not json", "", json.dumps(unknown), '[1, 2]',
             '{"id": "nan", "robot_tags": [{"id": "A", "xy": [0, 0]}, {"id": "B", "xy": [1, 0]}], '
             '"object_tags": [{"id": "P", "xy": [0, 0]}], '
             '"moves": [{"pose": [0, 0, 0], "proximity": [{"object_tag": "P", "robot_tag": "A", "distance": NaN}]}]}',
             json.dumps({**good, "id": "ok2"})]
    res = _run([], "\n".join(lines) + "\n")
    assert res.returncode == 0, res.stderr
    out = [json.loads(x) for x in res.stdout.splitlines()]
    assert [o.get("id") for o in out] == ["ok1", None, "bad-tag", None, "nan", "ok2"]
    assert "error" not in out[0] and "error" not in out[-1]
    assert out[0]["x"] == out[-1]["x"]
    assert out[1]["error"].startswith("not JSON")
    assert "unknown robot tag 'nope'" in out[2]["error"]
    assert "JSON object" in out[3]["error"]
    assert "finite" in out[4]["error"]
    for o in (out[0],):
        assert set(o) >= {"x", "y", "yaw", "phi", "distance", "epsilon", "used", "dropped", "solve_ms"}
        assert abs(o["phi"] - np.arctan2(o["y"], o["x"])) < 1e-12


def test_input_file_and_output_file(tmp_path):
    src = tmp_path / "in.jsonl"
    dst = tmp_path / "out.jsonl"
    rows = []
    for n in range(5):
        d = make_trial(np.random.default_rng(n), moves=1, part_tags=1, measured_noise=0.0).problem.to_json()
        d["id"] = f"p{n}"
        rows.append(json.dumps(d))
    src.write_text("\n".join(rows) + "\n")
    res = _run(["--input", str(src), "--output", str(dst)], "")
    assert res.returncode == 0, res.stderr
    out = [json.loads(x) for x in dst.read_text().splitlines()]
    assert [o["id"] for o in out] == [f"p{n}" for n in range(5)]
    assert all(o["yaw"] is None for o in out)  # one part tag: no orientation


def test_usage_errors_exit_2(tmp_path):
    assert _run(["--input", str(tmp_path / "missing.jsonl")], "").returncode == 2
    res = _run(["--solver", "cvx"], "")
    assert res.returncode == 2 and "unknown solver" in res.stderr
    assert _run(["--max-moves", "many"], "").returncode == 2


def test_jobs_answer_a_file_in_its_order_and_the_same(tmp_path):
    """``--jobs``: worker processes answer a file's problems, the answers (but for their solve
    times) the same as one process's and in the file's order, error lines where they were."""
    src = tmp_path / "in.jsonl"
    rows = []
    for n in range(40):
        d = make_trial(np.random.default_rng(n), moves=2, measured_noise=0.02).problem.to_json()
        d["id"] = f"p{n}"
        rows.append("not json" if n == 7 else json.dumps(d))
    src.write_text("\n".join(rows) + "\n")
    outs = []
    for jobs in ("1", "3"):
        res = _run(["--input", str(src), "--jobs", jobs], "")
        assert res.returncode == 0, res.stderr
        outs.append([{k: v for k, v in json.loads(x).items() if k != "solve_ms"} for x in res.stdout.splitlines()])
    assert outs[0] == outs[1] and len(outs[1]) == 40
    assert [o["id"] for o in outs[1]] == [None if n == 7 else f"p{n}" for n in range(40)]
    assert "not JSON" in outs[1][7]["error"]
    assert _run(["--input", str(src), "--jobs", "0"], "").returncode == 2
