"""localize(): frame invariance, the ε rule, the consensus search, the window, solvers, errors."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from rfcompass.core.errors import ConfigError, InfeasibleError, ProblemError
from rfcompass.core.frames import Rigid2, angle_diff, concat
from rfcompass.localization import LocalizeSettings, localize
from rfcompass.localization.problem import Bounds, Move, Problem


def _error(est, truth):
    return math.hypot(est.x - truth.x, est.y - truth.y)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), shift=st.tuples(st.floats(-50, 50), st.floats(-50, 50),
                                                     st.floats(-math.pi, math.pi)))
def test_result_does_not_depend_on_where_the_common_frame_is(seed, shift):
    from rfcompass.experiments.partition_sim import make_trial

    trial = make_trial(np.random.default_rng(seed), moves=3, robot_tags=6, part_tags=2, measured_noise=0.03)
    p = trial.problem
    common2other = Rigid2(*shift)
    moved = tuple(Move(concat(m.pose, common2other), m.proximity, m.comparisons) for m in p.moves)
    a = localize(p)
    b = localize(Problem(p.robot_tags, p.object_tags, moved, p.bounds))
    # A region split ~50/50 between two orientation ranges may pick either on rounding.
    assume(abs(a.share - 0.5) > 0.05)
    assert math.isclose(a.x, b.x, abs_tol=1e-6) and math.isclose(a.y, b.y, abs_tol=1e-6)
    assert abs(float(angle_diff(a.yaw, b.yaw))) < 1e-5
    assert a.epsilon == b.epsilon and a.used == b.used


def test_noise_free_measures_need_no_rejection(trial_factory):
    trial = trial_factory(1, moves=3, robot_tags=9, part_tags=4, measured_noise=0.0)
    est = localize(trial.problem)
    assert est.epsilon == 0.0 and est.dropped == 0 and est.method == "epsilon"
    assert _error(est, trial.part2last) < 0.03


def test_noisy_measures_raise_epsilon_until_feasible(trial_factory):
    eps = []
    for seed in range(20):
        trial = trial_factory(seed, moves=3, robot_tags=9, part_tags=4, measured_noise=0.08)
        est = localize(trial.problem)
        eps.append(est.epsilon)
        assert est.dropped > 0 or est.epsilon == 0.0
        assert est.used + est.dropped == est.moves * 4 * 36
        # ε is on the paper's grid of 0.05 steps.
        assert math.isclose(est.epsilon / 0.05, round(est.epsilon / 0.05), abs_tol=1e-9)
    assert max(eps) >= 0.05


def test_consensus_finds_the_flipped_comparisons(trial_factory):
    """With 10 % flipped, the dropped comparisons are mostly the flipped ones, and errors stay small."""
    found = flipped = dropped = 0
    errors = []
    for seed in range(12):
        trial = trial_factory(seed, moves=3, robot_tags=6, part_tags=2, flip=0.1)
        est = localize(trial.problem, LocalizeSettings(max_travel=100.0))
        assert est.method == "consensus"
        rejected = set(est.rejected)
        found += len(rejected & trial.flipped)
        flipped += len(trial.flipped)
        dropped += len(rejected)
        errors.append(_error(est, trial.part2last))
    assert found / dropped > 0.9  # what is dropped was wrong
    assert found / flipped > 0.75  # and most of what was wrong is dropped
    assert np.median(errors) < 0.08


def test_consistent_bare_comparisons_are_all_used(trial_factory):
    trial = trial_factory(2, moves=2)
    est = localize(trial.problem)
    assert est.method == "exact" and est.dropped == 0 and est.epsilon is None


def test_window_keeps_the_last_moves_within_the_travel(trial_factory):
    trial = trial_factory(4, moves=3, motion="step")
    p = trial.problem
    assert localize(p, LocalizeSettings(max_moves=3)).moves == 3
    assert localize(p, LocalizeSettings(max_moves=2)).moves == 2
    assert localize(p, LocalizeSettings(max_travel=1e-3)).moves == 1


@pytest.mark.parametrize("solver", ["analytic", "chebyshev", "chebyshev_piqp"])
def test_lifted_solvers_land_near_the_exact_centre(trial_factory, solver):
    errs = {"slices": [], solver: []}
    for seed in range(8):
        trial = trial_factory(seed, moves=3, robot_tags=9, part_tags=4, measured_noise=0.0)
        for name in errs:
            est = localize(trial.problem, LocalizeSettings(solver=name))
            errs[name].append(_error(est, trial.part2last))
    assert np.median(errs[solver]) < 0.05
    assert np.median(errs["slices"]) <= np.median(errs[solver]) + 1e-3


def test_estimate_reports_uncertainty_and_bounds_in_the_first_frame(trial_factory):
    trial = trial_factory(9, moves=3, robot_tags=9, part_tags=2, motion="step", measured_noise=0.0)
    p = trial.problem
    est = localize(p)
    sx, sy, syaw = est.std
    assert 0 < sx < 0.1 and 0 < sy < 0.1 and 0 < syaw < 1.0
    # The same box, expressed in the first move's frame, gives the same answer.
    first2last = concat(p.moves[0].pose, p.moves[-1].pose.inverse())
    corners = first2last.inverse().apply(np.array([[x, y] for x in p.bounds.x for y in p.bounds.y]))
    big = Bounds(x=(corners[:, 0].min() - 1, corners[:, 0].max() + 1),
                 y=(corners[:, 1].min() - 1, corners[:, 1].max() + 1), frame="first")
    wide = localize(Problem(p.robot_tags, p.object_tags, p.moves, big))
    # measured 1.6 cm (1.55 cm in the last frame's box); the box's own centre is 14 cm off, so an
    # engine that fell back to the bounds' centre (in either frame) fails here
    assert _error(wide, trial.part2last) < 0.03
    assert _error(est, trial.part2last) < 0.03
    for box, box2last in ((p.bounds, Rigid2.identity()), (big, first2last)):
        centre = box2last.apply(np.array([[np.mean(box.x), np.mean(box.y)]]))[0]
        assert math.hypot(centre[0] - trial.part2last.x, centre[1] - trial.part2last.y) > 0.1


def test_measures_that_contradict_at_every_epsilon_fall_back_to_consensus():
    robot = {"A": (0.0, 0.2), "B": (0.0, -0.2), "C": (-0.5, 0.0)}
    same = Rigid2.identity()
    moves = (Move(same, proximity={("P", "A"): 0.01, ("P", "B"): 1.0, ("P", "C"): 2.0}),
             Move(same, proximity={("P", "A"): 1.0, ("P", "B"): 0.01, ("P", "C"): 2.0}))
    est = localize(Problem(robot, {"P": (0.0, 0.0)}, moves, Bounds(x=(-1, 1), y=(-1, 1))))
    assert est.method == "consensus" and est.epsilon is None
    assert est.dropped >= 1 and est.rejected
    assert est.x > 0  # both moves agree that P is closer to A and B than to C (behind)


def test_no_measurement_at_all_is_infeasible():
    p = Problem({"A": (0.0, 0.0), "B": (1.0, 0.0)}, {"P": (0.0, 0.0)}, (Move(Rigid2.identity()),))
    with pytest.raises(InfeasibleError, match="neither proximity measurements nor comparisons"):
        localize(p)


def test_bad_settings_say_what_is_wrong():
    with pytest.raises(ConfigError, match="unknown solver 'cvx'"):
        LocalizeSettings(solver="cvx")
    with pytest.raises(ConfigError, match="epsilon_max must be in"):
        LocalizeSettings(epsilon_max=1.5)


@pytest.mark.parametrize("mutate,message", [
    (lambda d: d.update(moves=[]), "need at least one move"),
    (lambda d: d.update(robot_tags=d["robot_tags"][:1]), "at least two robot tags"),
    (lambda d: d["moves"][0]["proximity"].append({"object_tag": "P9", "robot_tag": "H1", "distance": 0.1}),
     "unknown object tag 'P9'"),
    (lambda d: d["moves"][0]["proximity"].append({"object_tag": "P1", "robot_tag": "Z7", "distance": 0.1}),
     "unknown robot tag 'Z7'"),
    (lambda d: d["moves"][0]["proximity"].__setitem__(0, {**d["moves"][0]["proximity"][0], "distance": float("nan")}),
     "must be finite"),
    (lambda d: d["moves"][0].update(pose=[0, 0]), "a pose is \\[x, y, yaw\\]"),
    (lambda d: d.update(bounds={"x": [1, 0], "y": [0, 1]}), "lo < hi"),
    (lambda d: d["object_tags"].append(dict(d["object_tags"][0])), "appears twice"),
    (lambda d: d["moves"][0].update(comparisons=5), "comparisons: expected a list"),
    (lambda d: d["moves"][0].update(comparisons=[{"object_tag": "P1", "closer": "H1"}]), "expected {'object_tag'"),
    (lambda d: d["moves"][0].update(comparisons=[{"object_tag": "P1", "closer": "H1", "farther": "Z7"}]),
     "unknown robot tag 'Z7'"),
    (lambda d: d["moves"][0].update(comparisons=[{"object_tag": "P1", "closer": "H1", "farther": "H1"}]),
     "comparison of 'H1' with itself"),
])
def test_malformed_problems_name_their_fault(trial_factory, mutate, message):
    d = trial_factory(0, moves=1, measured_noise=0.0).problem.to_json()
    mutate(d)
    with pytest.raises(ProblemError, match=message):
        Problem.from_json(d)


def test_consensus_search_stops_at_its_work_budget_and_says_so(trial_factory):
    """A budget too small to refine returns a cell all the same, marked as not proven best."""
    from rfcompass.localization.consensus import max_consensus
    from rfcompass.localization.engine import bounds_halfplanes
    from rfcompass.localization.rows import Layout

    trial = trial_factory(3, moves=3, robot_tags=6, part_tags=2, flip=0.1)
    window = trial.problem.window(3, 100.0)
    layout = Layout.from_problem(window)
    rows = layout.rows(None, reduce=False)
    box_n, box_h = bounds_halfplanes(window, LocalizeSettings())
    full = max_consensus(rows, layout.pP, box_n, box_h)
    cut = max_consensus(rows, layout.pP, box_n, box_h, max_work=1)
    assert full.complete and not cut.complete
    assert len(cut.keep) == len(rows.b) and cut.best <= full.best
