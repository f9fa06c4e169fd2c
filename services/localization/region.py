"""The feasible region of the part pose, sliced exactly along θ.

For a fixed orientation θ every row n·p_k ≤ h is linear in the centre c (p_k = c + R(θ)u_k), so
the region's slice P(θ) is a convex polygon. Better still, each part tag's position alone is
confined to a polygon Q_k that does not depend on θ at all, and

    P(θ) = ∩_k (Q_k − R(θ)·u_k) ∩ C,          C = the bounds on the centre.

:func:`solve_region` builds the Q_k once, finds the orientations where pairs of tags fit
(R(θ)(u_l − u_k) ∈ Q_l ⊕ (−Q_k), exact arcs), integrates the slices over those arcs and returns
the region's centre of mass in (x, y, θ) with its covariance. That is the centre of the feasible
region of Eq. 8 without the lifted relaxation ‖(cos θ, sin θ)‖ ≤ 1, which lets a shrunk part
(‖·‖ < 1) through and costs orientation accuracy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import polygon as pg
from ._kernels import clip_tags, region_summary, slice_moments
from .rows import RowSet

# Regions thinner than this are coincidences of rounding, not room for a part: a tag's region
# must exceed (10 µm)², the pose region (10 µm)² × 1 mrad, or the problem counts as infeasible.
MIN_TAG_AREA = 1e-10
MIN_VOLUME = 1e-13
_AXES = [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]  # an axis-aligned box, as the engine makes it


@dataclass(frozen=True)
class Region:
    """Summary of a non-empty feasible region in the reference frame.

    Attributes
    ----------
    centre : (2,) centre of mass of the region projected on (x, y), metres.
    yaw : float or None
        Centre of mass in θ (circular), radians; None when orientation is not observable
        (a single part tag).
    cov : (3, 3) covariance of (x, y, θ) over the region taken as uniform (θ row/column zero
        when yaw is None).
    extent : ((xlo, xhi), (ylo, yhi), (θlo, θhi) or None) bounding box of the region.
    volume : float, m²·rad (m² when yaw is None).
    tag_polygons : list of polygons (lists of (x, y)), the region of each part tag's position.
    share : float
        When the region falls apart into separate orientation ranges (e.g. a part that could
        lie either way round), the estimate describes the range holding the most volume; this is
        that range's share of the whole volume (1.0 when the region is in one piece).
    """

    centre: np.ndarray
    yaw: float | None
    cov: np.ndarray
    extent: tuple
    volume: float
    tag_polygons: list
    share: float = 1.0


def tag_bounds(pP: np.ndarray, box_n: np.ndarray, box_h: np.ndarray) -> list:
    """For each part tag, the polygon the centre bounds alone leave its position (before any row).

    The centre bounds C (half-planes ``box_n·c ≤ box_h``) give each tag the bound
    ``box_n·p_k ≤ box_h + |box_n|·|u_k|``, which keeps the tag's polygon bounded.
    """
    out = []
    if box_n.tolist() == _AXES:
        hx, lx, hy, ly = box_h.tolist()
        for x, y in pP.tolist():
            reach = math.hypot(x, y)
            out.append(pg.box(-lx - reach, hx + reach, -ly - reach, hy + reach))
        return out
    norms = np.hypot(box_n[:, 0], box_n[:, 1])
    far = float(np.abs(box_h).max() / norms.min()) * 4.0 + 10.0
    for x, y in pP.tolist():
        reach = math.hypot(x, y)
        poly = pg.box(-far, far, -far, far)
        for (nx, ny), h, nn in zip(box_n.tolist(), box_h.tolist(), norms.tolist(), strict=True):
            poly = pg.clip(poly, nx, ny, h + nn * reach)
        out.append(poly)
    return out


def tag_polygons(rows: RowSet, pP: np.ndarray, box_n: np.ndarray, box_h: np.ndarray) -> list | None:
    """Q_k: for each part tag, the polygon its position is confined to (θ-independent).

    Each tag's polygon of :func:`tag_bounds` clipped by the tag's rows, in their order. Returns
    None as soon as one Q_k is empty (area at most ``MIN_TAG_AREA``).
    """
    planes = np.empty((len(rows), 3))
    planes[:, :2] = rows.A[:, :2]
    planes[:, 2] = rows.b
    return clip_tags(tag_bounds(pP, box_n, box_h), planes, np.ascontiguousarray(rows.tag, dtype=np.int64),
                     MIN_TAG_AREA)


def orientation_support(Q: list, pP: np.ndarray):
    """Angles θ at which pairs of tag polygons admit the part's shape (exact for K = 2).

    Each tag is paired with the tag farthest from it (all pairs when K ≤ 3): a necessary
    condition, so the result may be wider than the region's θ range but never narrower.
    Returns a list of (lo, hi) intervals, [] if none, or None for the whole circle.
    """
    K = len(Q)
    pts = pP.tolist()
    if K <= 3:
        pairs = {(k, l) for k in range(K) for l in range(k + 1, K)}
    else:
        pairs = set()
        for k, (xk, yk) in enumerate(pts):
            d = [math.sqrt((x - xk) * (x - xk) + (y - yk) * (y - yk)) for x, y in pts]
            far = d.index(max(d))  # the first of equals, as argmax
            pairs.add((min(k, far), max(k, far)))
    support = None
    for k, l in sorted(pairs):
        wx, wy = pts[l][0] - pts[k][0], pts[l][1] - pts[k][1]
        if math.hypot(wx, wy) < 1e-9:
            continue
        minus_k = [(-x, -y) for x, y in Q[k]]
        arcs = pg.arcs_inside(pg.minkowski_sum(Q[l], minus_k), wx, wy)
        support = pg.normalize_arcs(pg.intersect_arcs(support, arcs))
        if support == []:
            return []
    return support


def _nodes(support, n: int) -> tuple[list, list, list]:
    """Midpoint-rule nodes, weights and interval index over a set of angle intervals."""
    if support is None:
        support = [(-math.pi, math.pi)]
    total = sum(hi - lo for lo, hi in support)
    thetas, weights, piece = [], [], []
    for j, (lo, hi) in enumerate(support):
        m = max(2, round(n * (hi - lo) / total))
        step = (hi - lo) / m
        thetas.extend(lo + (i + 0.5) * step for i in range(m))
        weights.extend([step] * m)
        piece.extend([j] * m)
    return thetas, weights, piece


def solve_region(
    rows: RowSet, pP: np.ndarray, box_n: np.ndarray, box_h: np.ndarray, nodes: int = 16
) -> Region | None:
    """Centre of mass and covariance of the feasible region, or None if it is empty.

    Parameters
    ----------
    rows : RowSet in the reference frame.
    pP : (K, 2) part tags in the part frame.
    box_n, box_h : (Bc, 2), (Bc,) half-planes bounding the centre, reference frame.
    nodes : number of θ slices integrated over the orientation support.
    """
    Q = tag_polygons(rows, pP, box_n, box_h)
    if Q is None:
        return None
    single = len(pP) == 1
    support = orientation_support(Q, pP)
    if support == []:
        return None
    C = list(zip(box_n[:, 0].tolist(), box_n[:, 1].tolist(), box_h.tolist(), strict=True))
    u = pP.tolist()
    if single and math.hypot(*u[0]) < 1e-9:
        thetas, weights, piece = [0.0], [1.0], [0]
    else:
        thetas, weights, piece = _nodes(support, nodes)
    m, bb = slice_moments(Q[0], [pg.edges(q) for q in Q[1:]], u, C, thetas)
    summary = region_summary(m, bb, np.asarray(weights, dtype=float), np.asarray(thetas, dtype=float),
                             np.asarray(piece, dtype=np.int64), single, MIN_TAG_AREA if single else MIN_VOLUME)
    if summary is None:
        return None
    centre, yaw, cov, extent, volume, total = summary
    # Separate orientation ranges are separate hypotheses: the summary describes the heaviest one.
    return Region(centre, yaw, cov, extent, volume, Q, share=volume / total)
