"""Constraint rows (Eq. 2, 6) and their fusion across moves (Eq. 9–12)."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from rfcompass.core.frames import Rigid2, concat
from rfcompass.localization.problem import Comparison, Move, Problem
from rfcompass.localization.rows import Layout, eq6_rows, eq10_U, eq12_fuse

coord = st.floats(-2.0, 2.0, allow_nan=False)
angle = st.floats(-math.pi, math.pi, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(ri=st.tuples(coord, coord), rj=st.tuples(coord, coord), uk=st.tuples(coord, coord),
       pose=st.tuples(coord, coord, angle))
def test_eq6_row_holds_exactly_when_tag_is_closer_to_i(ri, rj, uk, pose):
    """A z′ ≤ b ⇔ |p_k − r_i|² ≤ |p_k − r_j|², with p_k = c + R(θ) u_k."""
    ri, rj, uk = np.array(ri), np.array(rj), np.array(uk)
    x0, y0, th = pose
    A, b = eq6_rows(ri[None], rj[None], uk[None])
    z = np.array([x0, y0, math.cos(th), math.sin(th)])
    pk = Rigid2(x0, y0, th).apply(uk)
    lhs = float(A[0] @ z - b[0])
    rhs = float(((pk - ri) ** 2).sum() - ((pk - rj) ** 2).sum())
    assert math.isclose(lhs, rhs, rel_tol=1e-9, abs_tol=1e-9)


def test_eq2_is_eq6_with_the_tag_at_the_centre():
    ri, rj = np.array([[0.55, 0.04]]), np.array([[-0.29, 0.19]])
    A, b = eq6_rows(ri, rj, np.zeros((1, 2)))
    assert np.allclose(A[0, :2], [2 * (-0.29 - 0.55), 2 * (0.19 - 0.04)])
    assert np.allclose(A[0, 2:], 0.0)
    assert math.isclose(b[0], 0.29**2 + 0.19**2 - 0.55**2 - 0.04**2)


@settings(max_examples=200, deadline=None)
@given(ri=st.tuples(coord, coord), rj=st.tuples(coord, coord), uk=st.tuples(coord, coord),
       part=st.tuples(coord, coord, angle), move=st.tuples(coord, coord, angle))
def test_eq12_fusion_equals_the_row_in_the_move_frame(ri, rj, uk, part, move):
    """A row made at another robot position, fused by Eq. 12, gives the same value at the part pose."""
    ri, rj, uk = np.array(ri), np.array(rj), np.array(uk)
    part2ref = Rigid2(*part)
    move2ref = Rigid2(*move)
    part2move = concat(part2ref, move2ref.inverse())
    A_new, b_new = eq6_rows(ri[None], rj[None], uk[None])
    A, b = eq12_fuse(A_new, b_new, np.array([move2ref.as_list()]))
    z_ref = np.array([part2ref.x, part2ref.y, math.cos(part2ref.yaw), math.sin(part2ref.yaw)])
    z_new = np.array([part2move.x, part2move.y, math.cos(part2move.yaw), math.sin(part2move.yaw)])
    assert math.isclose(float(A[0] @ z_ref - b[0]), float(A_new[0] @ z_new - b_new[0]), rel_tol=1e-7, abs_tol=1e-7)


def _measured_problem(values):
    robot = {f"R{i}": (math.cos(i), math.sin(i)) for i in range(len(values))}
    move = Move(pose=Rigid2.identity(), proximity={("P", f"R{i}"): v for i, v in enumerate(values)})
    return Problem(robot, {"P": (0.0, 0.0)}, (move,))


def test_epsilon_rule_keeps_a_pair_only_with_enough_margin():
    layout = Layout.from_problem(_measured_problem([1.0, 1.04, 1.2, 2.0]))
    E0, total = layout.relation(0.0)
    assert total == 6 and E0.sum() == 6
    E5, _ = layout.relation(0.05)
    # 1.0 vs 1.04 is within 5 %: dropped. Every other pair differs by more.
    assert E5.sum() == 5 and not E5[0, 0, 0, 1]
    assert E5[0, 0, 0, 2] and E5[0, 0, 1, 3]


def test_implied_comparisons_are_left_out_and_change_nothing():
    layout = Layout.from_problem(_measured_problem([0.3, 0.5, 0.9, 1.4, 2.0]))
    full = layout.rows(0.0, reduce=False)
    reduced = layout.rows(0.0)
    assert len(full) == 10 and len(reduced) == 4  # a total order is a chain
    assert reduced.pairs_kept == full.pairs_kept == 10
    # Every dropped row is implied: wherever the reduced rows hold, the full ones do too.
    pts = np.random.default_rng(0).uniform(-3, 3, (20000, 2))
    inside_reduced = (pts @ reduced.A[:, :2].T <= reduced.b).all(axis=1)
    inside_full = (pts @ full.A[:, :2].T <= full.b).all(axis=1)
    assert inside_reduced.any()
    assert np.array_equal(inside_reduced, inside_full)


def test_contradicting_bare_comparisons_are_flagged_cyclic():
    robot = {"A": (0.0, 0.0), "B": (1.0, 0.0), "C": (0.0, 1.0)}
    comps = (Comparison("P", "A", "B"), Comparison("P", "B", "C"), Comparison("P", "C", "A"))
    layout = Layout.from_problem(Problem(robot, {"P": (0.0, 0.0)}, (Move(Rigid2.identity(), comparisons=comps),)))
    assert layout.rows(None).cyclic


def test_eq12_fast_form_is_a_times_u_inverse():
    rng = np.random.default_rng(0)
    A_new = rng.normal(size=(50, 4))
    b_new = rng.normal(size=50)
    move2ref = rng.uniform(-3, 3, size=(50, 3))
    A, b = eq12_fuse(A_new, b_new, move2ref)
    U = eq10_U(move2ref[:, 2])
    V = np.zeros((50, 4))
    V[:, :2] = move2ref[:, :2]
    A_ref = np.einsum("ri,rij->rj", A_new, np.linalg.inv(U))
    assert np.allclose(A, A_ref)
    assert np.allclose(b, b_new + np.einsum("ri,ri->r", A_ref, V))
