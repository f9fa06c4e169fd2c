"""Convex polygon kernels.

The polygons here have a handful of vertices; at that size numpy's per-call overhead dominates,
so the small ones are loops over Python floats and clipping by a chain of half-planes — most of
the region's time — is compiled (``_polygon.pyx``: :func:`clip_many`). Polygons are lists of
(x, y) tuples, counter-clockwise; an empty polygon is an empty list.
"""

from __future__ import annotations

import math

from ._kernels import arcs_inside, clip_many, minkowski_sum

__all__ = ["EPS", "TAU", "arcs_inside", "area", "box", "clip", "clip_many", "edges", "intersect_arcs",
           "intersect_halfplanes", "minkowski_sum", "moments", "normalize_arcs", "translate"]

TAU = 2.0 * math.pi
# Vertices within this distance (m, times the normal's length) of a line count as on it: clipping
# then never makes a new vertex a rounding error away from an old one, whose edge would have an
# arbitrary direction. (The compiled clip holds its own copy.)
EPS = 1e-12


def clip(poly: list, nx: float, ny: float, h: float) -> list:
    """Clip a convex polygon by the half-plane ``nx·x + ny·y ≤ h`` (Sutherland–Hodgman).

    A vertex within ``EPS·(|nx| + |ny|)`` of the line counts as inside; fewer than 3 vertices
    left is the empty polygon.
    """
    return clip_many(poly, ((nx, ny, h),))


def box(xlo: float, xhi: float, ylo: float, yhi: float) -> list:
    return [(xlo, ylo), (xhi, ylo), (xhi, yhi), (xlo, yhi)]


def intersect_halfplanes(poly: list, normals, offsets) -> list:
    """Clip ``poly`` by every half-plane ``normals[i]·p ≤ offsets[i]``; [] as soon as it is empty."""
    return clip_many(poly, [(nx, ny, h) for (nx, ny), h in zip(normals, offsets, strict=True)])


def edges(poly: list) -> list[tuple[float, float, float]]:
    """Outward normal and offset (nx, ny, h) of each edge of a counter-clockwise polygon."""
    out = []
    px, py = poly[-1]
    for qx, qy in poly:
        nx, ny = qy - py, px - qx
        if abs(nx) + abs(ny) > EPS:
            out.append((nx, ny, nx * px + ny * py))
        px, py = qx, qy
    return out


def translate(poly: list, dx: float, dy: float) -> list:
    return [(x + dx, y + dy) for x, y in poly]


def moments(poly: list) -> tuple[float, float, float, float, float, float]:
    """Area, ∫x, ∫y, ∫x², ∫y², ∫xy over a polygon (shoelace formulas)."""
    a = sx = sy = sxx = syy = sxy = 0.0
    px, py = poly[-1]
    for qx, qy in poly:
        c = px * qy - qx * py
        a += c
        sx += c * (px + qx)
        sy += c * (py + qy)
        sxx += c * (px * px + px * qx + qx * qx)
        syy += c * (py * py + py * qy + qy * qy)
        sxy += c * (px * qy + 2.0 * px * py + 2.0 * qx * qy + qx * py)
        px, py = qx, qy
    return a / 2.0, sx / 6.0, sy / 6.0, sxx / 12.0, syy / 12.0, sxy / 24.0


def area(poly: list) -> float:
    return moments(poly)[0] if poly else 0.0


def intersect_arcs(a, b):
    """Intersection of two sets of angle intervals (None = the whole circle)."""
    if a is None:
        return b
    if b is None:
        return a
    out = []
    for lo1, hi1 in a:
        for lo2, hi2 in b:
            for shift in (-TAU, 0.0, TAU):
                lo, hi = max(lo1, lo2 + shift), min(hi1, hi2 + shift)
                if hi > lo:
                    out.append((lo, hi))
    return out


def normalize_arcs(arcs, tol: float = 1e-12):
    """Merge angle intervals into maximal ones, lo in [-π, π); None if they cover the circle.

    One canonical form keeps later steps (where the θ slices fall) independent of where the
    intervals happened to be cut.
    """
    if arcs is None or not arcs:
        return arcs
    spans = sorted(((lo + math.pi) % TAU - math.pi, (lo + math.pi) % TAU - math.pi + (hi - lo)) for lo, hi in arcs)
    merged = [list(spans[0])]
    for lo, hi in spans[1:]:
        if lo <= merged[-1][1] + tol:
            merged[-1][1] = max(merged[-1][1], hi)
        else:
            merged.append([lo, hi])
    if len(merged) > 1 and merged[-1][1] >= merged[0][0] + TAU - tol:
        last = merged.pop()
        merged[0] = [last[0], max(last[1], merged[0][1] + TAU)]
    if any(hi - lo >= TAU - tol for lo, hi in merged):
        return None
    return [(lo, hi) for lo, hi in merged]
