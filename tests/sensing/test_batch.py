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


def test_jobs_answer_in_the_inputs_order_and_the_same(tmp_path, monkeypatch):
    """``--jobs``: lines processed side by side come out in the input's order, the same answers as
    one at a time, an error line where it was; a line that fails unexpectedly is an error line too."""
    lines = [line(id=f"ok{i}", antenna_xyz=None) if i == 3 else line(id=f"ok{i}") for i in range(7)]
    path = tmp_path / "in.jsonl"
    path.write_text("\n".join(lines) + "\n\n")
    parser = argparse.ArgumentParser()
    batch.configure(parser)
    outs = []
    for jobs in ("1", "3"):
        out = io.StringIO()
        assert batch.run(parser.parse_args(["--input", str(path), "--jobs", jobs, "--method", "sar_dtw"]),
                         stdout=out) == 0
        outs.append([json.loads(x) for x in out.getvalue().splitlines()])
    assert outs[0] == outs[1] and [o["id"] for o in outs[1]] == [f"ok{i}" for i in range(7)]
    assert "error" in outs[1][3] and all("proximity" in o for k, o in enumerate(outs[1]) if k != 3)
    assert batch.run(parser.parse_args(["--input", str(path), "--jobs", "0"]), stdout=io.StringIO()) == 2

    def broken(*_a, **_k):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(batch, "proximity_matrix", broken)
    rc, out = run(line(id="x") + "\n" + line(id="y") + "\n")
    assert rc == 0 and [o["id"] for o in out] == ["x", "y"]
    assert all("ZeroDivisionError: a bug" in o["error"] for o in out)


def test_unreadable_input_file_is_a_usage_error(tmp_path):
    parser = argparse.ArgumentParser()
    batch.configure(parser)
    assert batch.run(parser.parse_args(["--input", str(tmp_path / "missing.jsonl")])) == 2


# -- robot_layout: multitrack on sweeps from any source ------------------------------------------
def _world_line(n_passes=1, rename=True):
    """Sweeps of the ideal world (part within 25 cm of the hand), EPCs renamed as another robot's would be
    (the ideal world: multitrack is built on its closed forms)."""
    from rfcompass.catalog.model import default_catalog
    from rfcompass.tag_sensing import SweepConfig, assemble_sweep
    from rfcompass.world import World, preset
    from rfcompass.world.tracks import scan_plan

    scene = preset("small_lab", seed=1003, part="table_leg_3", ideal=True)
    world = World(scene)
    tracks = scan_plan(world.robot.base2world, scene.room.size, n_passes, stand=1.2, length=2.0)
    sweeps = [assemble_sweep(world.sar_pass(t, pass_id=f"p{i}")[0], SweepConfig()) for i, t in enumerate(tracks)]
    robot = default_catalog().robot("youbot")
    pos = robot.tag_positions(world.robot.hand_commanded)
    new = {t.epc: (f"3000{t.epc[4:]}" if rename else t.epc) for t in robot.tags}
    part = [t["epc"] for t in world.catalog["parts"]["table_leg_3"]["tags"]]
    docs = []
    for sw in sweeps:
        d = sw.to_dict()
        for t in d["tags"]:
            t["epc"] = new.get(t["epc"], t["epc"])
        docs.append(d)
    layout = [{"epc": new[t.epc], "xy": list(pos[t.id]), "z": 0.1 if t.body == "hand" else 0.12}
              for t in robot.tags]
    robot_tags = [new[t.epc] for t in robot.tags]
    body = {"id": "w", "object_tags": part, "robot_tags": robot_tags, "robot_layout": layout}
    body.update(docs[0] if n_passes == 1 else {"sweeps": docs})
    return body, {new[t.epc]: t for t in robot.tags}


def test_multitrack_runs_on_any_robot_given_its_layout():
    body, _tags = _world_line(1)
    rc, out = run(json.dumps(body) + "\n", "multitrack")
    assert rc == 0 and "error" not in out[0], out[0]
    d = {(p["object_tag"], p["robot_tag"]): p["distance"] for p in out[0]["proximity"]}
    assert len(d) == 2 * 9 and all(np.isfinite(v) and v >= 0 for v in d.values())
    assert "covariance" not in out[0]  # one pass places no tag in 2-D: no covariance to give
    # without the layout, another robot's tags cannot be calibrated on: a clear error, not a crash
    del body["robot_layout"]
    rc, out = run(json.dumps(body) + "\n", "multitrack")
    assert "robot_layout" in out[0]["error"]


def test_multitrack_scan_of_four_passes_on_one_line_locates_the_part_near_the_hand():
    body, tags = _world_line(4)
    _rc, out = run(json.dumps(body) + "\n", "multitrack")
    assert "error" not in out[0], out[0]
    hand = [e for e, t in tags.items() if t.body == "hand"]
    ends = [e for e, t in tags.items() if t.role == "base_end"]
    d = {(p["object_tag"], p["robot_tag"]): p["distance"] for p in out[0]["proximity"]}
    for part in body["object_tags"]:
        # the part lies within 25 cm of the hand, ~0.85 m from the base's far end
        assert max(d[(part, h)] for h in hand) < 0.45 < min(d[(part, e)] for e in ends)
        c = np.array(out[0]["covariance"][part])  # where multitrack placed it, and how well
        assert c.shape == (2, 2) and np.linalg.eigvalsh(c).min() > 0


@pytest.mark.parametrize("layout,match", [
    ("nope", "non-empty list"),
    ([{"epc": H}], "'epc' and 'xy'"),
    ([{"epc": H, "xy": [0.0]}], "two finite numbers"),
    ([{"epc": H, "xy": [0.0, "x"]}], "two finite numbers"),
    ([{"epc": H, "xy": [0.0, 0.0], "z": "high"}], "finite height"),
    ([{"epc": H, "xy": [0.0, 0.0]}, {"epc": H, "xy": [1.0, 0.0]}], "twice"),
    ([{"epc": H, "xy": [0.0, 0.0]}], "does not place"),
])
def test_bad_layouts_get_errors_and_the_next_line_still_runs(layout, match):
    bad = line(id="bad", robot_layout=layout)
    rc, out = run(bad + "\n" + line(id="ok") + "\n", "multitrack")
    assert rc == 0 and out[0]["id"] == "bad" and match in out[0]["error"], out[0]
    assert out[1]["id"] == "ok"  # the shipped catalog's robot tags: calibrated without a layout, or a clear error


def test_a_line_gives_the_robots_footprint_and_hand_tags_to_multitrack(monkeypatch):
    """``robot_footprint`` → ``keep_out``; layout entries ``"hand": true`` → ``hand_tags``; bad ones: errors."""
    from rfcompass.proximity import batch

    body, tags = _world_line(4)
    seen = {}
    real = batch.proximity_matrix

    def spy(sweeps, obj, rob, name, **options):
        seen.update(options)
        return real(sweeps, obj, rob, name, **options)

    monkeypatch.setattr(batch, "proximity_matrix", spy)
    for t in body["robot_layout"]:
        t["hand"] = tags[t["epc"]].body == "hand"
    body["robot_footprint"] = [0.58, 0.38]
    _rc, out = run(json.dumps(body) + "\n", "multitrack")
    assert "error" not in out[0], out[0]
    assert seen["keep_out"] == (-0.29, 0.29, -0.19, 0.19)
    assert set(seen["hand_tags"]) == {e for e, t in tags.items() if t.body == "hand"}
    for bad, match in (({"robot_footprint": [0.5]}, "robot_footprint"), ({"robot_footprint": [0.5, -1]}, "positive"),
                       ({"robot_layout": [{**body["robot_layout"][0], "hand": "yes"}, *body["robot_layout"][1:]]},
                        "hand must be true or false")):
        _rc, out = run(json.dumps({**body, **bad}) + "\n", "multitrack")
        assert match in out[0]["error"], out[0]


def test_without_a_layout_the_catalog_robots_footprint_is_kept_out():
    from rfcompass.catalog.model import default_catalog
    from rfcompass.proximity.batch import _body_options

    rob = default_catalog().robot("youbot")
    opts = _body_options({}, [t.epc for t in rob.tags])
    length, width = rob.footprint
    assert opts == {"keep_out": (-0.5 * length, 0.5 * length, -0.5 * width, 0.5 * width)}
    assert _body_options({}, ["3000DEADBEEF"]) == {}
