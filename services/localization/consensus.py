"""The region consistent with the most comparisons (bare comparisons, §4.3.A).

Branch and bound over boxes of (x, y, θ): a box's upper bound is the number of comparisons
that hold *somewhere* in it (each row n·(c + R(θ)u) ≤ h minimised over the box in closed
form), its lower bound the number that hold at its centre. Boxes whose upper bound falls below
the best count found are discarded; the rest are split until their edges reach the resolution.
A box carries the rows still undecided in it (a row that holds everywhere or nowhere in a box
does so in its children), so small boxes evaluate a handful of rows; the loop runs in the
compiled kernel ``_consensus.pyx``. The comparisons violated by the best boxes are the ones
dropped — they are found, not relaxed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import polygon as pg
from ._kernels import consensus as _kernel
from .rows import RowSet

MAX_BOXES = 60_000
# The first cut of the domain along x, y and θ; later levels halve every axis still above the resolution.
GRID = (4, 4, 8)
# (box, undecided row) evaluations of a whole search before it stops refining and returns the
# best cells found so far: a bound on the worst case (many comparisons disagreeing over a large
# bound). Fig. 8 problems (10 % flipped) need a median of 22k (6/2 tags) and 81k (9/4), p99
# 128k and 134k, at most 0.33M in 2000 problems (and 9/4 ones without their ±25 cm bound, over
# ±10 m, complete too); the budget is of the order of 0.1 s of the kernel.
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
    max_work : cap on (box, undecided row) evaluations over the whole search (see :data:`MAX_WORK`).

    A box is split until its edges reach the resolution unless no comparison's boundary crosses
    it (it then lies in one cell) or it cannot beat the best count found so far.
    """
    far = float(np.abs(box_h).max()) * 4.0 + 10.0
    C = pg.intersect_halfplanes(pg.box(-far, far, -far, far), box_n.tolist(), box_h.tolist())
    lo, hi = np.min(C, axis=0), np.max(C, axis=0)
    # Rows as the kernel takes them: nx, ny, h, a2, a3.
    terms = np.ascontiguousarray(np.column_stack([rows.A[:, :2], rows.b, rows.A[:, 2:]]), dtype=float)
    radius = float(np.linalg.norm(pP, axis=1).max())
    use_theta = radius > 1e-9
    res = np.array([resolution, resolution, resolution / radius if use_theta else np.inf])
    best, complete, hashes, volumes, points, _ = _kernel.search(
        terms, np.ascontiguousarray(box_n, dtype=float), np.ascontiguousarray(box_h, dtype=float),
        np.array([lo[0], lo[1], -np.pi]), np.array([hi[0] - lo[0], hi[1] - lo[1], 2 * np.pi]),
        np.array(GRID, dtype=np.int64), res, use_theta, max_boxes, max_work)
    if best < 0:
        # No box centre fell inside the bounds (a sliver of a domain): the centre of the bounds
        # stands for the search.
        cx, cy = (np.array(pg.moments(C)[1:3]) / pg.area(C)).tolist()
        points = np.array([[cx, cy, 0.0]])
        own = _kernel.holding(terms, points)[0]
        best, volumes = int(own.sum()), np.zeros(1)
        hashes = np.array([_kernel.row_hashes(len(own))[own].sum(dtype=np.uint64)], dtype=np.uint64)
    # Cells reaching the best count, the one sampled over the largest volume first (ties: in
    # the order of their rows, as a sort of the cells' masks gives).
    _, first, inverse = np.unique(hashes, return_index=True, return_inverse=True)
    inverse = np.asarray(inverse).ravel()
    weight = np.bincount(inverse, weights=volumes + 1e-30)
    masks = _kernel.holding(terms, points[first])
    order = np.lexsort((*masks.T[::-1], -weight))
    return Consensus(keeps=[masks[c] for c in order], best=int(best),
                     points=[points[inverse == c] for c in order], complete=complete)
