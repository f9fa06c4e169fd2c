"""Constraint rows: comparisons → Eq. 2 / Eq. 6 rows, fused into one frame by Eq. 9–12.

A comparison "object tag k is closer to robot tag i than to robot tag j" is, with the part pose
z′ = [x0, y0, cos θ, sin θ] (Eq. 6),

    [α, β, α·u + β·v, β·u − α·v] · z′ ≤ xj² + yj² − xi² − yi²,   α = 2(xj − xi), β = 2(yj − yi),

where (u, v) is the tag in the part frame. With u = v = 0 it is Eq. 2. A row made at an earlier
robot position is carried into the reference frame (the robot frame of the last move) by Eq. 12,
A′ᵣ = A′ U⁻¹, b′ᵣ = b + A′ U⁻¹ V, with U, V of Eq. 10–11.

Geometrically each row is a half-plane n·p_k ≤ h on the tag's position p_k = c + R(θ)(u, v) in
the reference frame, with n = A′ᵣ[:, :2] and h = b′ᵣ; the solvers use that form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ._kernels import first_feasible, fused_rows, proximity_ratios
from .problem import Problem


def eq6_rows(pR_i: np.ndarray, pR_j: np.ndarray, pP_k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of Eq. 6 for "part tag k is closer to robot tag i than to j".

    Parameters
    ----------
    pR_i, pR_j : ndarray, shape (..., 2)
        Robot tags i (closer) and j (farther), robot frame, metres.
    pP_k : ndarray, shape (..., 2), broadcastable against them
        Part tag k in the part frame, metres. Zeros give Eq. 2 (the tag at the part centre).

    Returns
    -------
    A : ndarray, shape (..., 4)
        Rows multiplying z′ = [x0, y0, cos θ, sin θ].
    b : ndarray, shape (...)
    """
    alpha = 2.0 * (pR_j[..., 0] - pR_i[..., 0])
    beta = 2.0 * (pR_j[..., 1] - pR_i[..., 1])
    u, v = pP_k[..., 0], pP_k[..., 1]
    A = np.stack(np.broadcast_arrays(alpha, beta, alpha * u + beta * v, beta * u - alpha * v), axis=-1)
    b = np.broadcast_to((pR_j**2).sum(axis=-1) - (pR_i**2).sum(axis=-1), A.shape[:-1])
    return A, b


def eq10_U(theta_m: np.ndarray) -> np.ndarray:
    """U of Eq. 10 for each move, shape (R, 4, 4)."""
    c, s = np.cos(theta_m), np.sin(theta_m)
    U = np.zeros((len(c), 4, 4))
    U[:, 0, 0] = U[:, 1, 1] = U[:, 2, 2] = U[:, 3, 3] = c
    U[:, 0, 1] = U[:, 2, 3] = -s
    U[:, 1, 0] = U[:, 3, 2] = s
    return U


def eq12_fuse(A_new: np.ndarray, b_new: np.ndarray, move2ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Carry rows made in a move's robot frame into the reference frame (Eq. 9–12).

    ``A = A_new U⁻¹`` and ``b = b_new + A_new U⁻¹ V`` with U, V of Eq. 10–11. U is block
    diagonal with two copies of the rotation R(θ_m), so ``A_new U⁻¹`` rotates the pairs
    (A₀, A₁) and (A₂, A₃) of each row by θ_m; that is what is computed (``eq10_U`` gives U itself).

    Parameters
    ----------
    A_new : ndarray, shape (..., 4)
    b_new : ndarray, shape (...)
    move2ref : ndarray, shape (..., 3), broadcastable against ``b_new``
        (x_m, y_m, θ_m): the move's robot frame in the reference frame.

    Returns
    -------
    A, b : rows in the reference frame, ``A @ z′ ≤ b`` with z′ in the reference frame.
    """
    c, s = np.cos(move2ref[..., 2]), np.sin(move2ref[..., 2])
    A = np.empty(np.broadcast_shapes(A_new.shape, (*c.shape, 4)))
    A[..., 0] = c * A_new[..., 0] - s * A_new[..., 1]
    A[..., 1] = s * A_new[..., 0] + c * A_new[..., 1]
    A[..., 2] = c * A_new[..., 2] - s * A_new[..., 3]
    A[..., 3] = s * A_new[..., 2] + c * A_new[..., 3]
    b = b_new + A[..., 0] * move2ref[..., 0] + A[..., 1] * move2ref[..., 1]
    return A, b


@dataclass(frozen=True)
class RowSet:
    """Constraint rows in the reference frame with their origin.

    Attributes
    ----------
    A : (R, 4) rows on z′; b : (R,) right-hand sides.
    tag : (R,) index of the part tag (into ``Problem.object_ids``).
    move, closer, farther : (R,) index of the move and of the two robot tags.
    bare : (R,) True for rows from bare comparisons (no measure).
    pairs_total : number of (move, part tag, robot pair) with a usable measure or comparison.
    pairs_kept : comparisons the rows stand for (implied ones included).
    cyclic : the comparisons contradict each other within one move and part tag (empty region).
    """

    A: np.ndarray
    b: np.ndarray
    tag: np.ndarray
    move: np.ndarray
    closer: np.ndarray
    farther: np.ndarray
    bare: np.ndarray
    pairs_total: int
    pairs_kept: int
    cyclic: bool = False

    @property
    def normals(self) -> np.ndarray:
        """(R, 2) half-plane normals on the tag position, reference frame."""
        return self.A[:, :2]

    def __len__(self) -> int:
        return len(self.b)

    def subset(self, keep: np.ndarray) -> RowSet:
        keep = np.asarray(keep)
        n_drop = len(self.b) - int(keep.sum()) if keep.dtype == bool else len(self.b) - len(keep)
        return RowSet(
            self.A[keep], self.b[keep], self.tag[keep], self.move[keep], self.closer[keep],
            self.farther[keep], self.bare[keep], self.pairs_total, self.pairs_kept - n_drop, self.cyclic,
        )


@dataclass(frozen=True)
class Layout:
    """A problem turned into arrays once, reused for every ε.

    Attributes
    ----------
    robot_ids, object_ids : ids in index order.
    pR : (T, N, 2) robot tag positions at each move (robot frame of that move).
    pP : (K, 2) part tag positions in the part frame.
    measure : (T, K, N) measured proximity, NaN where not measured.
    bare : (C, 4) int rows [move, tag, closer, farther] of bare comparisons.
    move2ref : (T, 3) each move's robot frame in the reference (last move) frame.
    """

    robot_ids: list[str]
    object_ids: list[str]
    pR: np.ndarray
    pP: np.ndarray
    measure: np.ndarray
    bare: np.ndarray
    move2ref: np.ndarray

    @classmethod
    def from_problem(cls, problem: Problem) -> Layout:
        robot_ids = list(problem.robot_tags)
        object_ids = list(problem.object_tags)
        r_index = {r: n for n, r in enumerate(robot_ids)}
        o_index = {o: n for n, o in enumerate(object_ids)}
        T, N, K = len(problem.moves), len(robot_ids), len(object_ids)
        positions = []
        measure = [math.nan] * (T * K * N)
        bare = []
        for t, move in enumerate(problem.moves):
            tags = problem.robot_tags_at(t)
            positions.append([tags[r] for r in robot_ids])
            base = t * K * N
            for (obj, rob), value in move.proximity.items():
                measure[base + o_index[obj] * N + r_index[rob]] = value
            for obj, closer, farther in move.comparisons:
                bare.append((t, o_index[obj], r_index[closer], r_index[farther]))
        pR = np.array(positions, dtype=float).reshape(T, N, 2)
        measure = np.array(measure, dtype=float).reshape(T, K, N)
        pP = np.array([problem.object_tags[o] for o in object_ids], dtype=float)
        move2ref = np.array([m.as_list() for m in problem.move2last()], dtype=float)
        bare_rows = np.array(bare, dtype=int) if bare else np.empty((0, 4), dtype=int)
        return cls(robot_ids, object_ids, pR, pP, measure, bare_rows, move2ref)

    @cached_property
    def has_measure(self) -> bool:
        return bool(np.isfinite(self.measure).any())

    def relation(self, epsilon: float | None) -> tuple[np.ndarray, int]:
        """Comparisons as a relation ``E[t, k, i, j]`` = "at move t, part tag k is closer to i than j".

        Measured pairs enter at confidence threshold ``epsilon``: i before j only if
        m(k, i) ≤ (1 − ε)·m(k, j) (and m(k, i) < m(k, j), so ε = 0 keeps each pair once); with
        ``epsilon=None`` only the bare comparisons are used. Returns the relation and the number
        of pairs that had a measure or a comparison.
        """
        T, K, N = self.measure.shape
        total = 0
        if epsilon is not None and self.has_measure:
            ratio, pairs = self._ratios
            E = ratio <= 1.0 - epsilon
            total += pairs
        else:
            E = np.zeros((T, K, N, N), dtype=bool)
        if len(self.bare):
            t, k, i, j = self.bare.T
            new = ~E[t, k, i, j]
            E[t, k, i, j] = True
            total += int(new.sum())
        return E, total

    @cached_property
    def _ratios(self) -> tuple[np.ndarray, int]:
        """m(k, i) / m(k, j) where m(k, i) < m(k, j) (both measured), +inf elsewhere; and the pair count."""
        return proximity_ratios(np.ascontiguousarray(self.measure))

    @cached_property
    def _all_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """Rows (Eq. 6, fused by Eq. 12) of every (move, part tag, closer, farther): (T, K, N, N, 4), (T, K, N, N).

        Compiled (``fused_rows``), the arithmetic of :func:`eq6_rows` and :func:`eq12_fuse` to the bit.
        """
        theta = self.move2ref[:, 2]
        return fused_rows(np.ascontiguousarray(self.pR), np.ascontiguousarray(self.pP), np.cos(theta),
                          np.sin(theta), np.ascontiguousarray(self.move2ref))

    def first_feasible(self, epsilons: list[float], start: list, min_area: float) -> int:
        """Index of the first ε in ``epsilons`` at which no part tag's polygon is empty (area at
        most ``min_area``), or -1.

        Measured proximity only (no bare comparisons): at each ε, tag k's polygon is ``start[k]``
        (:func:`rfcompass.localization.region.tag_bounds`) clipped by the rows that :meth:`rows`
        would give, so this is the first ε at which
        :func:`rfcompass.localization.region.tag_polygons` would not return None — found without
        building the row sets of the ε before it.
        """
        if len(self.bare):
            raise ValueError("first_feasible: bare comparisons need the rows' transitive closure")
        A, b = self._all_rows
        ratio, _ = self._ratios
        return first_feasible(ratio, A, b, start, [1.0 - e for e in epsilons], min_area)

    def rows(self, epsilon: float | None, reduce: bool = True) -> RowSet:
        """Constraint rows at confidence threshold ``epsilon`` plus every bare comparison.

        With ``reduce``, a comparison implied by others (i ≺ l and l ≺ ... ≺ j) is left out: it
        does not change the region. A relation with a cycle (i ≺ j ≺ ... ≺ i) has an empty
        region; it is returned unreduced with ``cyclic`` set.
        """
        E, total = self.relation(epsilon)
        return self.rows_of(E, total, reduce)

    def rows_of(self, E: np.ndarray, total: int, reduce: bool = True) -> RowSet:
        """Rows of a relation ``E[t, k, i, j]`` (see :meth:`relation` and :meth:`rows`)."""
        kept = int(E.sum())
        cyclic = False
        R = E
        if reduce and kept:
            Ef = E.astype(np.float32)
            if not len(self.bare):
                # Measured pairs at one ε form a semiorder: transitive and without cycles.
                R = E & ~((Ef @ Ef) > 0)
            else:
                closure = Ef
                for _ in range(int(np.ceil(np.log2(max(2, E.shape[-1]))))):
                    closure = np.minimum(closure + closure @ closure, 1.0)
                cyclic = bool(np.trace(closure, axis1=-2, axis2=-1).any())
                if not cyclic:
                    R = E & ~((Ef @ closure) > 0)
        idx = np.nonzero(R)
        idx_t, idx_k, idx_i, idx_j = idx
        A_all, b_all = self._all_rows
        A, b = A_all[idx], b_all[idx]
        if len(self.bare):
            bare_rel = np.zeros_like(E)
            bare_rel[tuple(self.bare.T)] = True
            bare = bare_rel[idx_t, idx_k, idx_i, idx_j]
        else:
            bare = np.zeros(len(idx_t), dtype=bool)
        return RowSet(A, b, idx_k, idx_t, idx_i, idx_j, bare, total, kept, cyclic)

    def relation_of(self, rows: RowSet) -> np.ndarray:
        """The relation ``E[t, k, i, j]`` that a row set stands for (without implied pairs)."""
        E = np.zeros((len(self.move2ref), len(self.pP), len(self.robot_ids), len(self.robot_ids)), dtype=bool)
        E[rows.move, rows.tag, rows.closer, rows.farther] = True
        return E
