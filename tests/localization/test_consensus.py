"""The maximum-consensus search (bare comparisons that disagree): the cells it settles on for
fixed problems, and what a best cell must satisfy."""

import json
import math
import pathlib

import numpy as np
import pytest

from rfcompass.experiments.partition_sim import make_trial
from rfcompass.localization import LocalizeSettings, localize
from rfcompass.localization.consensus import max_consensus
from rfcompass.localization.engine import bounds_halfplanes
from rfcompass.localization.rows import Layout

# Problems of Fig. 8's setting (10 % of the comparisons flipped, 3 moves) with the comparisons
# the search dropped and the estimate, as the search in numpy found them before it was compiled.
CASES = json.loads((pathlib.Path(__file__).parent / "data" / "consensus_cells.json").read_text())


def _trial(case):
    return make_trial(np.random.default_rng(case["seed"]), robot_tags=case["robot_tags"],
                      part_tags=case["part_tags"], moves=3, flip=0.1)


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c['robot_tags']}-{c['part_tags']}-seed{c['seed']}")
def test_the_search_settles_on_the_same_cell_as_before(case):
    est = localize(_trial(case).problem, LocalizeSettings(max_travel=100.0))
    assert est.method == case["method"]
    assert sorted(list(r) for r in est.rejected) == case["rejected"]
    assert est.used == case["used"]
    assert math.isclose(est.x, case["x"], abs_tol=1e-9) and math.isclose(est.y, case["y"], abs_tol=1e-9)
    assert math.isclose(est.yaw, case["yaw"], abs_tol=1e-9)


def _holding(rows, poses):
    """(n, R) which rows hold at each pose (x, y, θ)."""
    x, y, t = poses.T
    val = (np.outer(x, rows.A[:, 0]) + np.outer(y, rows.A[:, 1]) + np.outer(np.cos(t), rows.A[:, 2])
           + np.outer(np.sin(t), rows.A[:, 3]) - rows.b)
    return val < 0


@pytest.mark.parametrize("seed,robot_tags,part_tags", [(21, 6, 2), (22, 6, 2), (23, 9, 4)])
def test_no_sampled_pose_beats_the_best_cell_and_its_points_keep_its_rows(seed, robot_tags, part_tags):
    trial = make_trial(np.random.default_rng(seed), robot_tags=robot_tags, part_tags=part_tags, moves=3, flip=0.1)
    window = trial.problem.window(3, 100.0)
    layout = Layout.from_problem(window)
    rows = layout.rows(None, reduce=False)
    box_n, box_h = bounds_halfplanes(window, LocalizeSettings())
    found = max_consensus(rows, layout.pP, box_n, box_h)
    assert found.complete
    b = window.bounds
    rng = np.random.default_rng(seed)
    truth = trial.part2last
    poses = np.vstack([[truth.x, truth.y, truth.yaw],
                       np.column_stack([rng.uniform(*b.x, 4000), rng.uniform(*b.y, 4000),
                                        rng.uniform(-math.pi, math.pi, 4000)])])
    counts = _holding(rows, poses).sum(axis=1)
    assert counts.max() <= found.best
    assert counts[0] >= len(rows) - len(trial.flipped)  # the truth breaks only the flipped ones
    for keep, points in zip(found.keeps, found.points, strict=True):
        assert keep.sum() == found.best
        assert (_holding(rows, points) == keep).all()  # every sampled point of a cell keeps its rows
