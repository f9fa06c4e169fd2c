"""The region consistent with the most comparisons (bare comparisons, §4.3.A).

Branch and bound over boxes of (x, y, θ): a box's upper bound is the number of comparisons
that hold *somewhere* in it (each row n·(c + R(θ)u) ≤ h minimised over the box in closed
form), its lower bound the number that hold at its centre. Boxes whose upper bound falls below
the best count found are discarded; the rest are split until their edges reach the resolution.
The comparisons violated by the best boxes are the ones dropped — they are found, not relaxed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import polygon as pg
from .rows import RowSet

MAX_BOXES = 60_000
# Work of a whole search (boxes evaluated × comparisons) before it stops refining and returns
# the best cells found so far. It bounds the worst case — many comparisons disagreeing over a
# large bound, which took up to 14 s — to 1–2 s on one core; Fig. 8 problems (10 % flipped) need
# a median of 0.2M (6/2 tags) and 0.9M (9/4), p99 5.7M and 18M, so about 1 % of the 9/4 ones stop early.
MAX_WORK = 15_000_000


@dataclass(frozen=True)
class Consensus:
    """Result of the search.

    Attributes
    ----------
    keeps : list of (R,) bool, the comparisons holding in each cell that reaches the best count,
        the cell sampled over the largest volume first.
    best : number of comparisons that hold there.
    points : list of (n, 3) arrays, the sampled (x, y, θ) of each of those cells.
    complete : False when the search stopped at its budget before reaching the resolution (the
        cells are then the best found so far, not proven best).
    """

    keeps: list
    best: int
    points: list
    complete: bool = True

    @property
    def keep(self) -> np.ndarray:
        return self.keeps[0]


def _row_terms(rows: RowSet, pP: np.ndarray):
    n = rows.A[:, :2]
    u = pP[rows.tag]
    amp = np.linalg.norm(n, axis=1) * np.linalg.norm(u, axis=1)
    psi = np.arctan2(u[:, 1], u[:, 0]) - np.arctan2(n[:, 1], n[:, 0])
    return n, amp, psi, rows.b


def max_consensus(
    rows: RowSet,
    pP: np.ndarray,
    box_n: np.ndarray,
    box_h: np.ndarray,
    resolution: float = 0.002,
    max_boxes: int = MAX_BOXES,
    max_work: int = MAX_WORK,
) -> Consensus:
    """Find the cell of (x, y, θ) where the most rows hold.

    Parameters
    ----------
    rows : RowSet (every comparison, not reduced).
    pP : (K, 2) part tags in the part frame.
    box_n, box_h : half-planes bounding the centre.
    resolution : smallest box edge in x and y, metres; in θ, this over the part's radius.
    max_boxes : cap on boxes kept per level (those with the highest upper bounds are kept).
    max_work : cap on boxes evaluated × comparisons over the whole search (see :data:`MAX_WORK`).

    A box is split until its edges reach the resolution unless no comparison's boundary crosses
    it (it then lies in one cell) or it cannot beat the best count found so far.
    """
    far = float(np.abs(box_h).max()) * 4.0 + 10.0
    C = np.array(pg.intersect_halfplanes(pg.box(-far, far, -far, far), box_n.tolist(), box_h.tolist()))
    lo, hi = C.min(axis=0), C.max(axis=0)
    n, amp, psi, h = _row_terms(rows, pP)
    radius = float(np.linalg.norm(pP, axis=1).max())
    use_theta = radius > 1e-9
    res = np.array([resolution, resolution, resolution / radius if use_theta else np.inf])

    # Start from a grid about 8 x 8 x 16 boxes.
    nx = ny = 8
    nt = 16 if use_theta else 1
    gx = lo[0] + (np.arange(nx) + 0.5) * (hi[0] - lo[0]) / nx
    gy = lo[1] + (np.arange(ny) + 0.5) * (hi[1] - lo[1]) / ny
    gt = -np.pi + (np.arange(nt) + 0.5) * 2 * np.pi / nt
    X, Y, Tt = np.meshgrid(gx, gy, gt, indexing="ij")
    centres = np.stack([X.ravel(), Y.ravel(), Tt.ravel()], axis=1)
    half = np.array([(hi[0] - lo[0]) / nx / 2, (hi[1] - lo[1]) / ny / 2, np.pi / nt if use_theta else 0.0])

    def evaluate(cen, hw):
        lin = cen[:, :2] @ n.T  # (B, R)
        spread = np.abs(n[:, 0]) * hw[0] + np.abs(n[:, 1]) * hw[1]
        phase = cen[:, 2:3] + psi[None, :]
        at_centre = lin + amp * np.cos(phase) - h < 0  # strict: a centre on a boundary is in no cell
        # Closed-form extremes of cos over the box's θ interval.
        to_pi = np.maximum(0.0, np.abs((phase - np.pi + np.pi) % (2 * np.pi) - np.pi) - hw[2])
        to_zero = np.maximum(0.0, np.abs((phase + np.pi) % (2 * np.pi) - np.pi) - hw[2])
        somewhere = lin - spread - amp * np.cos(to_pi) - h <= 0
        everywhere = lin + spread + amp * np.cos(to_zero) - h <= 0
        lin_c = cen[:, :2] @ box_n.T - box_h
        spread_c = np.abs(box_n) @ hw[:2]
        reach_c = (lin_c - spread_c <= 0).all(axis=1)
        inside_c = (lin_c + spread_c <= 0).all(axis=1)
        ub = np.where(reach_c, somewhere.sum(axis=1), -1)
        lb = np.where((lin_c <= 0).all(axis=1), at_centre.sum(axis=1), -1)
        pure = inside_c & (everywhere | ~somewhere).all(axis=1)
        return ub, lb, at_centre, pure

    # Boxes are kept only while they might hold a cell better than the best count found; the
    # centres that reach the best count are remembered (with their box volume) as candidates.
    best = -1
    cands: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def remember(cen, lb, sat, vol):
        nonlocal best, cands
        top = int(lb.max(initial=-1))
        if top > best:
            best, cands = top, []
        hit = lb == best
        if hit.any():
            cands.append((sat[hit], np.full(int(hit.sum()), vol), cen[hit]))

    def volume_of(hw):
        return float(np.prod(2 * hw[:2]) * (2 * hw[2] if use_theta else 1.0))

    seed = _elastic_seed(rows, box_n, box_h, radius)
    if seed is not None:
        _, lb0, sat0, _ = evaluate(seed[None, :], np.zeros(3))
        remember(seed[None, :], lb0, sat0, 0.0)
    ub, lb, sat, pure = evaluate(centres, half)
    remember(centres, lb, sat, volume_of(half))
    evaluated, complete = len(centres), True
    while True:
        keep = (ub > best) & ~pure
        centres, ub = centres[keep], ub[keep]
        if len(centres) > max_boxes:
            centres = centres[np.argsort(-ub, kind="stable")[:max_boxes]]
        split = half > res
        if not split.any() or not len(centres):
            break
        if (evaluated + 2 * len(centres)) * len(h) > max_work:
            complete = False
            break
        # Halve the boxes along the axis that is coarsest relative to its resolution.
        axis = int(np.argmax(np.where(split, half / res, -1.0)))
        offset = np.zeros(3)
        offset[axis] = half[axis] / 2
        centres = np.concatenate([centres - offset, centres + offset])
        half = half.copy()
        half[axis] /= 2
        ub, lb, sat, pure = evaluate(centres, half)
        remember(centres, lb, sat, volume_of(half))
        evaluated += len(centres)

    sig = np.concatenate([q for q, _, _ in cands])
    vol = np.concatenate([v for _, v, _ in cands])
    pts = np.concatenate([c for _, _, c in cands])
    # Cells reaching the best count, the one sampled over the largest volume first.
    uniq, inverse = np.unique(sig, axis=0, return_inverse=True)
    inverse = np.asarray(inverse).ravel()
    weight = np.bincount(inverse, weights=vol + 1e-30)
    order = np.argsort(-weight, kind="stable")
    return Consensus(keeps=[uniq[c].astype(bool) for c in order], best=best,
                     points=[pts[inverse == c] for c in order], complete=complete)


def _elastic_seed(rows: RowSet, box_n, box_h, radius: float) -> np.ndarray | None:
    """A pose that violates few rows: minimise the total violation of the lifted rows (an LP).

    Its count is a strong first lower bound, which lets the search discard most boxes early.
    """
    from scipy.optimize import linprog

    R = len(rows.b)
    scale = np.linalg.norm(rows.A, axis=1)
    scale[scale == 0] = 1.0
    A = rows.A / scale[:, None]
    G = np.zeros((R + len(box_h), 4 + R))
    G[:R, :4] = A
    G[:R, 4:] = -np.eye(R)
    G[R:, :2] = box_n
    h = np.concatenate([rows.b / scale, box_h])
    cost = np.concatenate([np.zeros(4), np.ones(R)])
    bounds = [(None, None)] * 2 + [(-1.0, 1.0)] * 2 + [(0.0, None)] * R
    res = linprog(cost, A_ub=G, b_ub=h, bounds=bounds, method="highs")
    if res.status != 0:
        return None
    x, y, c, s = res.x[:4]
    yaw = float(np.arctan2(s, c)) if radius > 1e-9 else 0.0
    return np.array([x, y, yaw])
