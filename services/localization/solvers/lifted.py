"""Centres of the lifted region of Eq. 8: z′ = [x0, y0, cos θ, sin θ] with ‖(cos θ, sin θ)‖ ≤ 1.

``analytic_centre`` is the paper's solver: the minimiser of the logarithmic barrier
−Σ log(b − A′z′) − log(1 − cos²θ − sin²θ) (an interior-point centre), started from the
Chebyshev centre. ``chebyshev_centre`` is the centre of the largest ball in the lifted
polytope, solved as a linear programme by a generic solver (HiGHS through scipy, or PIQP through
qpsolvers) with the disk replaced by an inscribed 32-gon. Both relax the unit circle to the
disk, so a "shrunk" part (‖·‖ < 1) is admitted; they are kept as the paper's baseline and as
the generic peer of the benchmark.
"""

from __future__ import annotations

import math

import numpy as np

from ...core.errors import BackendUnavailable, SolverError
from ..region import Region
from ..rows import RowSet

_FACETS = 32


def _lifted_system(rows: RowSet, pP: np.ndarray, box_n: np.ndarray, box_h: np.ndarray):
    """Inequalities G w ≤ h on w = [x, y, ρc, ρs] (ρ = the part's radius, so all are metres)."""
    rho = float(np.linalg.norm(pP, axis=1).max())
    rho = rho if rho > 1e-9 else 1.0
    A = rows.A.copy()
    A[:, 2:] /= rho
    Gbox = np.zeros((len(box_h), 4))
    Gbox[:, :2] = box_n
    ang = 2 * np.pi * np.arange(_FACETS) / _FACETS
    Gdisk = np.zeros((_FACETS, 4))
    Gdisk[:, 2], Gdisk[:, 3] = np.cos(ang), np.sin(ang)
    G = np.vstack([A, Gbox, Gdisk])
    h = np.concatenate([rows.b, box_h, np.full(_FACETS, rho * math.cos(math.pi / _FACETS))])
    return G, h, rho


def _chebyshev_lp(G: np.ndarray, h: np.ndarray, lp: str) -> tuple[np.ndarray, float] | None:
    """max r s.t. G w + r‖G_i‖ ≤ h; returns (w, r) or None when the solver finds no optimum."""
    norms = np.linalg.norm(G, axis=1)
    Gr = np.hstack([G, norms[:, None]])
    c = np.zeros(5)
    c[4] = -1.0
    if lp == "highs":
        from scipy.optimize import linprog

        res = linprog(c, A_ub=Gr, b_ub=h, bounds=[(None, None)] * 4 + [(None, 10.0)], method="highs")
        if res.status != 0:
            return None
        return res.x[:4], float(res.x[4])
    if lp == "piqp":
        try:
            import qpsolvers
        except ImportError as exc:  # pragma: no cover - qpsolvers is a core dependency
            raise BackendUnavailable("the chebyshev_piqp solver needs qpsolvers and piqp") from exc
        P = 1e-9 * np.eye(5)
        x = qpsolvers.solve_qp(P, c, Gr, h, lb=np.array([-1e3] * 4 + [-1e3]), ub=np.array([1e3] * 4 + [10.0]),
                               solver="piqp")
        if x is None:
            return None
        return x[:4], float(x[4])
    raise SolverError(f"unknown LP backend {lp!r}")


def _region_from_point(w, rho, cov_w, single: bool) -> Region:
    x, y, c, s = w[0], w[1], w[2] / rho, w[3] / rho
    r2 = c * c + s * s
    # Jacobian of (x, y, atan2(s, c)) with respect to w.
    J = np.zeros((3, 4))
    J[0, 0] = J[1, 1] = 1.0
    if r2 > 1e-12:
        J[2, 2], J[2, 3] = -s / r2 / rho, c / r2 / rho
    cov = J @ cov_w @ J.T
    yaw = None if single else float(math.atan2(s, c))
    if single:
        cov[2, :] = cov[:, 2] = 0.0
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    extent = ((x - sd[0], x + sd[0]), (y - sd[1], y + sd[1]), None if single else (yaw - sd[2], yaw + sd[2]))
    return Region(np.array([x, y]), yaw, cov, extent, 0.0, [])


def chebyshev_centre(rows: RowSet, pP, box_n, box_h, lp: str = "highs") -> Region | None:
    G, h, rho = _lifted_system(rows, pP, box_n, box_h)
    found = _chebyshev_lp(G, h, lp)
    if found is None or found[1] <= 0.0:
        return None
    w, r = found
    return _region_from_point(w, rho, r * r * np.eye(4), single=len(pP) == 1)


def analytic_centre(rows: RowSet, pP, box_n, box_h, max_iter: int = 100) -> Region | None:
    """Analytic centre of the lifted region (exact disk in the barrier), by damped Newton."""
    G, h, rho = _lifted_system(rows, pP, box_n, box_h)
    found = _chebyshev_lp(G, h, "highs")
    if found is None or found[1] <= 0.0:
        return None
    w = found[0]
    # The polygonal disk facets were only for the LP start; the barrier uses the exact disk.
    G, h = G[:-_FACETS], h[:-_FACETS]
    scale = np.linalg.norm(G, axis=1)
    G, h = G / scale[:, None], h / scale
    r2 = rho * rho

    def barrier(v):
        slack = h - G @ v
        disk = r2 - v[2] ** 2 - v[3] ** 2
        if (slack <= 0).any() or disk <= 0:
            return math.inf
        return -np.log(slack).sum() - math.log(disk)

    for _ in range(max_iter):
        slack = h - G @ w
        disk = r2 - w[2] ** 2 - w[3] ** 2
        inv = 1.0 / slack
        grad = G.T @ inv
        H = (G * (inv * inv)[:, None]).T @ G
        q = np.array([0.0, 0.0, w[2], w[3]])
        grad += 2 * q / disk
        H += np.diag([0.0, 0.0, 2.0, 2.0]) / disk + 4 * np.outer(q, q) / disk**2
        try:
            step = -np.linalg.solve(H, grad)
        except np.linalg.LinAlgError as exc:
            raise SolverError("singular barrier Hessian: the lifted region is degenerate") from exc
        decrement = float(-grad @ step)
        if decrement < 1e-12:
            break
        f0, t = barrier(w), 1.0
        while barrier(w + t * step) > f0 - 0.25 * t * decrement:
            t *= 0.5
            if t < 1e-10:
                break
        w = w + t * step
    cov_w = np.linalg.inv(H)  # Dikin ellipsoid at the centre: a conservative inscribed ellipse
    return _region_from_point(w, rho, cov_w, single=len(pP) == 1)
