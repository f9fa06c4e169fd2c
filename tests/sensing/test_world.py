"""World: scenes from dicts, the manipulator's kinematics and slip, reads as a reader reports them."""

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rfcompass.core.errors import InputError
from rfcompass.core.frames import Rigid2
from rfcompass.proximity import proximity_matrix
from rfcompass.tag_sensing import assemble_sweep
from rfcompass.tag_sensing.backends import get_source
from rfcompass.tag_sensing.backends.replay import read_recording, write_recording
from rfcompass.world import Manipulator, Scene, SlipModel, World, load_catalog, one_way, preset

ROOT = Path(__file__).resolve().parents[2]


def test_scene_round_trips_through_json_and_is_seeded():
    sc = preset("cluttered_office", nlos=True, seed=4, part="table_leg_1")
    again = Scene.from_dict(json.loads(json.dumps(sc.to_dict())))
    assert again.to_dict() == sc.to_dict()
    # a 3 s pass (about 900 reads) of the scene's track: the same reads from each, as from a whole one
    short = dataclasses.replace(sc.tracks[0], length=0.3)
    a, _ = World(sc).sar_pass(short)
    b, _ = World(again).sar_pass(short)
    assert len(a.reads) > 500 and a.reads.to_records() == b.reads.to_records()
    assert [p.name for p in sc.panels] == ["board", "chair_seat"]
    board = sc.panels[0]
    assert (board.width, board.height) == (1.5, 2.2)


def test_scene_errors_name_the_problem():
    with pytest.raises(InputError, match="room"):
        Scene.from_dict({"tracks": []})
    with pytest.raises(InputError, match="unknown material"):
        Scene.from_dict({"room": {"size": [5, 5, 3], "walls": {"x0": {"material": "cheese"}}}})
    with pytest.raises(InputError, match="unknown room"):
        preset("moon_base")


def test_reads_look_like_a_real_reader_and_truth_is_apart():
    w = World(preset("small_lab", seed=1, part="table_leg_6"))
    p, truth = w.sar_pass()
    r = p.reads
    assert len(r) > 2000  # 400 reads/s over a 12 s pass, minus unpowered slots
    assert all(len(e) == 24 for e in set(r.epc.tolist()))
    assert r.phase_raw.dtype == np.uint16 and r.phase_raw.max() < 4096
    assert np.all(np.mod(r.rssi_dbm * 2, 1) == 0)  # 0.5 dB steps
    assert np.all(np.diff(r.timestamp_us) >= 0)
    counts = np.unique(r.epc, return_counts=True)[1]
    assert len(counts) == 13 and counts.min() > 0.5 * counts.mean()  # reads shared among tags in view
    assert len(truth.antenna_xyz) == len(r)
    # odometry is the reader robot's belief, in its own frame: straight along x from the origin
    assert np.allclose(p.odometry.pose[:, 1:], 0) and p.odometry.pose[0, 0] == pytest.approx(0, abs=0.01)


def test_hopping_uses_the_fcc_channels():
    w = World(preset("small_lab", seed=2, hopping=True))
    p, _ = w.sar_pass()
    ch = np.unique(p.reads.channel_index)
    assert len(ch) > 40 and ch.min() >= 1 and ch.max() <= 50
    assert assemble_sweep(p).frequency_hz == pytest.approx(np.mean(p.plan.frequency(ch)), rel=0.01)


def test_board_attenuates_the_tags_behind_it():
    # the NLOS scene's channel to every tag along the track, with and without its board (multipath
    # and all): through 4 cm of wood the tags behind it are a fraction of a dB to a few dB weaker
    w = World(preset("small_lab", seed=3, nlos=True, ideal=True))
    g = w.geometry()
    bare = dataclasses.replace(g, panels=tuple(p for p in g.panels if p.name != "board"))
    tr = w.scene.tracks[0]
    s = np.linspace(0.0, tr.length, 60)
    ant = np.column_stack([tr.start[0] + s * np.cos(tr.heading), tr.start[1] + s * np.sin(tr.heading),
                           np.full_like(s, tr.height)])
    loss = [10 * np.log10(np.mean(np.abs(one_way(bare, ant, t.xyz[None, :], 920e6)) ** 2)
                          / np.mean(np.abs(one_way(g, ant, t.xyz[None, :], 920e6)) ** 2))
            for t in w.tags() if t.body in ("base", "hand")]
    assert 0.0 < np.mean(loss) < 6.0


def test_manipulator_reach_slip_and_hand_tags():
    robot = load_catalog()["robots"]["youbot"]
    m = Manipulator.from_catalog(robot, "youbot", Rigid2(1.0, 1.0, 0.0), rng=np.random.default_rng(0))
    with pytest.raises(InputError, match="reach"):
        m.set_hand(1.0, 0.0)
    m.set_hand(0.6, 0.1, 0.3)
    hand = {t.epc: t for t in m.tags if t.body == "hand"}
    pos = m.tag_positions()
    for e, t in hand.items():
        expect = Rigid2(1.6, 1.1, 0.3).apply(np.array(t.xyz[:2]))
        assert pos[e][:2] == pytest.approx(expect)
    errors = []
    for seed in range(200):
        r = Manipulator.from_catalog(robot, "youbot", Rigid2(0, 0, 0), slip=SlipModel(),
                                     rng=np.random.default_rng(seed))
        r.drive(2.0, 0.0)
        errors.append(r.base2world.x - r.odometry.x)
        assert r.odometry.as_list() == pytest.approx([2.0, 0.0, 0.0])  # encoders see the command
    assert np.std(errors) == pytest.approx(0.02 * 2.0, rel=0.25)  # 2 % of distance travelled


def test_sources_sim_and_replay_give_the_same_pass(tmp_path):
    w = World(preset("small_lab", seed=5))
    passes = list(get_source("sim", world=w, tracks=[0]).passes())
    f = tmp_path / "rec.jsonl"
    with open(f, "w") as out:
        write_recording(passes, out)
    back = list(get_source("replay", path=str(f)).passes())
    assert back[0].reads.to_records() == passes[0].reads.to_records()
    np.testing.assert_array_equal(back[0].odometry.pose, passes[0].odometry.pose)
    with pytest.raises(InputError, match="line 1"):
        list(read_recording(['{"kind": "odom", "timestamp_us": 1, "pose": [0, 0, 0]}']))
    with pytest.raises(InputError, match="line 2: an odom record"):
        list(read_recording(['{"kind": "pass", "plan": {"frequencies_hz": [920e6]}}', '{"kind": "odom"}']))


def test_hand_tags_come_out_closer_to_the_part_than_base_end_tags_in_free_space():
    """Sanity of the whole chain in the ideal world: nearfield orders clear-cut pairs right."""
    sc = preset("large_hall", seed=0, part="table_leg_5", part_offset=(0.05, 0.0, 0.0), ideal=True)
    w = World(sc)
    p, _ = w.sar_pass()
    sw = assemble_sweep(p)
    tags = {t.tag_id if t.body in ("hand", "base") else "P": t.epc for t in w.tags()}
    pm = proximity_matrix(sw, [tags["P"]], [tags["H1"], tags["B1"], tags["B2"]], "nearfield")
    assert pm.distance[0, 0] < min(pm.distance[0, 1], pm.distance[0, 2])
    assert math.isfinite(pm.distance.sum())


def test_accuracy_tool_quick_mode_runs_and_prints_tables():
    # the ideal world: the tool's methods are not yet robust to the world's non-ideal effects
    out = subprocess.run([sys.executable, str(ROOT / "tools" / "sensing_accuracy.py"), "--quick", "--ideal",
                          "--methods", "sar_dtw", "coherence"], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stdout.count("| sar_dtw |") == out.stdout.count("| shuffled |") == 3 and "gap >= 20 cm" in out.stdout

    def pooled(method):  # gap >= 5 cm, LOS and NLOS together: (share, comparisons)
        row = next(x for x in out.stdout.splitlines() if x.startswith(f"| {method} |")).split("|")[2:-3]
        counts = [int(c.split("(")[1].rstrip(") ")) for c in row]
        shares = [float(c.split("%")[0]) for c in row]
        return sum(s * n for s, n in zip(shares, counts, strict=True)) / sum(counts), sum(counts)

    (ours, n), (chance, _) = pooled("sar_dtw"), pooled("shuffled")
    # measured on seeds 2000-2001 (the quick run's): 64.0 % right (LOS 64.4, NLOS 63.7) against 50.0 %
    # for the shuffled distances (mean of 200 shuffles); seeds 1000-1001: 64.3 %, seeds 0-1: 70.5 %. A
    # method that carries no information scores 50 ± 3.8 % on such ~500 comparisons (they come in 8
    # correlated blocks, one per part tag and scene): 60 % or more in under 1 % of random draws (simulated)
    assert n > 300 and abs(chance - 50.0) < 3.0, (n, chance)
    assert ours >= 60.0 and ours - chance >= 8.0, (ours, chance)
