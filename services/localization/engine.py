"""``localize``: a problem in, the part's pose relative to the robot out (paper §4.2–4.3)."""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass

import numpy as np

from ..core.errors import InfeasibleError
from ..core.frames import Rigid2, concat
from .consensus import max_consensus
from .problem import Problem
from .ranges import fit_ranges, inside
from .region import MIN_TAG_AREA, Region, tag_bounds
from .rows import Layout, RowSet
from .settings import LocalizeSettings
from .solvers import SOLVERS


@dataclass(frozen=True)
class Estimate:
    """The part's pose in the robot frame of the last move.

    Attributes
    ----------
    x, y : float
        Part centre, metres. ``phi = atan2(y, x)``, ``distance = hypot(x, y)``.
    yaw : float or None
        Part orientation, radians; None with a single part tag.
    cov : (3, 3) ndarray
        Covariance of (x, y, yaw) over the feasible region taken as uniform.
    extent : ((xlo, xhi), (ylo, yhi), (yawlo, yawhi) or None)
        Bounding box of the region (``slices`` solver; the lifted solvers give a ball's box).
    epsilon : float or None
        The ε at which the region became feasible; None when no ε was used (bare comparisons, or
        the consensus fallback).
    used, dropped : int
        Comparisons used (implied ones included) and left out (by ε or by the consensus search).
    rows : int
        Constraint rows the solver saw (implied comparisons removed).
    moves : int
        Moves combined (after the window of ``max_moves`` / ``max_travel``).
    method : str
        ``epsilon`` (measured proximity, §4.3.A), ``ranges`` (the ``ranges`` estimator's fit to
        distances in metres, started from the comparisons), ``consensus`` (most consistent comparisons),
        ``consensus_partial`` (the same search stopped at its work budget: the best cell found,
        not proven best) or ``exact`` (bare comparisons that were all consistent).
    solve_ms : float
        Wall time of ``localize``, milliseconds.
    rejected : tuple of (move, object_tag, closer, farther)
        The comparisons the consensus search dropped (move = index into the problem's moves).
    share : float
        Share of the region's volume in the orientation range described (1.0 unless the region
        falls apart, e.g. a part that could lie either way round).
    """

    x: float
    y: float
    yaw: float | None
    cov: np.ndarray
    extent: tuple
    epsilon: float | None
    used: int
    dropped: int
    rows: int
    moves: int
    method: str
    solve_ms: float
    id: str | None = None
    solver: str = "slices"
    rejected: tuple = ()
    share: float = 1.0

    @property
    def phi(self) -> float:
        return math.atan2(self.y, self.x)

    @property
    def distance(self) -> float:
        return math.hypot(self.x, self.y)

    @property
    def std(self) -> tuple[float, float, float | None]:
        sd = np.sqrt(np.maximum(np.diag(self.cov), 0.0))
        return float(sd[0]), float(sd[1]), (float(sd[2]) if self.yaw is not None else None)

    def to_json(self) -> dict:
        sx, sy, syaw = self.std
        (xlo, xhi), (ylo, yhi), yaw_ext = self.extent
        out = {
            "id": self.id,
            "x": self.x,
            "y": self.y,
            "yaw": self.yaw,
            "phi": self.phi,
            "distance": self.distance,
            "epsilon": self.epsilon,
            "used": self.used,
            "dropped": self.dropped,
            "solve_ms": round(self.solve_ms, 4),
            "std": {"x": sx, "y": sy, "yaw": syaw},
            "extent": {"x": [xlo, xhi], "y": [ylo, yhi], "yaw": None if yaw_ext is None else list(yaw_ext)},
            "rows": self.rows,
            "moves": self.moves,
            "method": self.method,
            "solver": self.solver,
            "share": round(self.share, 4),
        }
        if self.rejected:
            out["rejected"] = [
                {"move": m, "object_tag": o, "closer": c, "farther": f} for m, o, c, f in self.rejected
            ]
        return out


def bounds_halfplanes(problem: Problem, settings: LocalizeSettings) -> tuple[np.ndarray, np.ndarray]:
    """Half-planes ``n·c ≤ h`` on the part centre, in the robot frame of the last move."""
    n = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    b = problem.bounds
    if b is None:
        r = settings.max_range
        return n, np.array([r, r, r, r])
    h = np.array([b.x[1], -b.x[0], b.y[1], -b.y[0]])
    if b.frame == "last":
        return n, h
    # Box given in the first move's robot frame: carry its half-planes into the last frame.
    first2last = concat(problem.moves[0].pose, problem.moves[-1].pose.inverse())
    R = first2last.rotation
    n_last = n @ R.T
    return n_last, h + n_last @ first2last.translation


def _estimate(region: Region, *, eps, rows: RowSet, used, dropped, moves, method, t0, problem, settings,
              rejected=()):
    return Estimate(
        x=float(region.centre[0]),
        y=float(region.centre[1]),
        yaw=region.yaw,
        cov=region.cov,
        extent=region.extent,
        epsilon=eps,
        used=used,
        dropped=dropped,
        rows=len(rows),
        moves=moves,
        method=method,
        solve_ms=(time.perf_counter() - t0) * 1e3,
        id=problem.id,
        solver=settings.solver,
        rejected=rejected,
        share=region.share,
    )


def localize(problem: Problem, settings: LocalizeSettings | None = None) -> Estimate:
    """Estimate the part's centre and orientation relative to the robot.

    With ``settings.estimator == "ranges"`` and measured proximity, the comparisons' estimate
    below is refined by a fit to the distances (:mod:`rfcompass.localization.ranges`); a fit that
    fails or leaves the bounds keeps the comparisons' estimate.

    Measured proximity goes through the paper's outlier rejection: ε starts at 0 and rises by
    ``epsilon_step`` while the region is empty, keeping "i closer than j" only where
    m(k, i) ≤ (1 − ε)·m(k, j). Bare comparisons are all used if they agree; otherwise — and when
    even ``epsilon_max`` leaves no region — the region consistent with the most comparisons is
    found and the others are dropped (``method`` says which way the estimate was made).

    Raises
    ------
    InfeasibleError
        If no pose agrees with the measurements even after outlier rejection.
    """
    t0 = time.perf_counter()
    settings = settings or LocalizeSettings()
    window = problem.window(settings.max_moves, settings.max_travel)
    box_n, box_h = bounds_halfplanes(window, settings)
    est = _localize_comparisons(problem, window, box_n, box_h, settings, t0)
    if settings.estimator == "ranges":
        est = _refine_ranges(window, box_n, box_h, settings, est, t0)
    return est


def _refine_ranges(window: Problem, box_n, box_h, settings: LocalizeSettings, est: Estimate, t0: float) -> Estimate:
    if not any(m.proximity for m in window.moves):
        return est  # bare comparisons only: nothing metric to fit
    fit = fit_ranges(window, (est.x, est.y, est.yaw), settings.range_sigma)
    if fit is None or not inside(fit[0], box_n, box_h):
        return est
    pose, cov, _rms, n = fit
    sd = np.sqrt(np.diag(cov))
    yaw = None if est.yaw is None else float(pose[2])
    extent = ((pose[0] - 2 * sd[0], pose[0] + 2 * sd[0]), (pose[1] - 2 * sd[1], pose[1] + 2 * sd[1]),
              None if yaw is None else (yaw - 2 * sd[2], yaw + 2 * sd[2]))
    return dataclasses.replace(est, x=float(pose[0]), y=float(pose[1]), yaw=yaw, cov=cov, extent=extent,
                               used=n, method="ranges", solve_ms=(time.perf_counter() - t0) * 1e3)


@functools.lru_cache(maxsize=16)
def _epsilons(step: float, steps: int) -> list[float]:
    """The ε of outlier rejection in order: 0, step, 2·step, … (steps + 1 of them)."""
    return [round(n * step, 10) for n in range(steps + 1)]


def _localize_comparisons(problem: Problem, window: Problem, box_n, box_h, settings: LocalizeSettings,
                          t0: float) -> Estimate:
    solve = SOLVERS[settings.solver]
    layout = Layout.from_problem(window)
    pP = layout.pP
    common = dict(moves=len(window.moves), t0=t0, problem=problem, settings=settings)

    if layout.has_measure:
        steps = math.floor(settings.epsilon_max / settings.epsilon_step + 1e-9)
        epsilons = _epsilons(settings.epsilon_step, steps)
        # The exact solver's region is empty wherever a tag's polygon is: those ε are skipped
        # without building their rows (the same ε is found, faster).
        start = tag_bounds(pP, box_n, box_h) if settings.solver == "slices" and not len(layout.bare) else None
        n = 0
        while n < len(epsilons):
            if start is not None:
                skip = layout.first_feasible(epsilons[n:], start, MIN_TAG_AREA)
                if skip < 0:
                    break
                n += skip
            eps = epsilons[n]
            rows = layout.rows(eps)
            region = None if rows.cyclic else solve(rows, pP, box_n, box_h, settings)
            if region is not None:
                return _estimate(region, eps=eps, rows=rows, used=rows.pairs_kept,
                                 dropped=rows.pairs_total - rows.pairs_kept, method="epsilon", **common)
            n += 1
        # Not even the most confident comparisons agree: fall back to the region consistent with
        # the most of all of them (every measured pair at ε = 0, and the bare comparisons).
        rows = layout.rows(0.0, reduce=False)
    else:
        if not len(layout.bare):
            raise InfeasibleError("the problem has neither proximity measurements nor comparisons")
        rows = layout.rows(None)
        region = None if rows.cyclic else solve(rows, pP, box_n, box_h, settings)
        if region is not None:
            return _estimate(region, eps=None, rows=rows, used=rows.pairs_kept, dropped=0,
                             method="exact", **common)
        if not rows.cyclic:  # (cyclic rows come unreduced already)
            rows = layout.rows(None, reduce=False)

    # Comparisons that disagree: keep those of the cell consistent with the most of them.
    found = max_consensus(rows, pP, box_n, box_h, resolution=settings.consensus_resolution)
    region = None
    for keep in found.keeps:
        chosen = rows.subset(keep)
        kept = layout.rows_of(layout.relation_of(chosen), rows.pairs_total)
        region = None if kept.cyclic else solve(kept, pP, box_n, box_h, settings)
        if region is not None:
            break
    else:
        # Every best cell is thinner than the solvers resolve: describe the sampled points.
        keep, points = found.keeps[0], found.points[0]
        chosen = rows.subset(keep)
        kept = layout.rows_of(layout.relation_of(chosen), rows.pairs_total)
        region = _region_of_points(points, settings.consensus_resolution, single=len(pP) == 1)
    out = rows.subset(~keep)
    first = len(problem.moves) - len(window.moves)
    rejected = tuple(
        (first + int(t), layout.object_ids[k], layout.robot_ids[i], layout.robot_ids[j])
        for t, k, i, j in zip(out.move, out.tag, out.closer, out.farther, strict=True)
    )
    return _estimate(region, eps=None, rows=kept, used=kept.pairs_kept,
                     dropped=rows.pairs_total - kept.pairs_kept, rejected=rejected,
                     method="consensus" if found.complete else "consensus_partial", **common)


def _region_of_points(points: np.ndarray, resolution: float, single: bool) -> Region:
    """A region summary from sampled points of a cell too thin for the exact solvers."""
    centre = points[:, :2].mean(axis=0)
    cov = np.zeros((3, 3))
    cov[:2, :2] = np.eye(2) * resolution**2
    if len(points) > 1:
        cov[:2, :2] += np.cov(points[:, :2].T)
    yaw, ext_t = None, None
    if not single:
        yaw = float(np.arctan2(np.sin(points[:, 2]).mean(), np.cos(points[:, 2]).mean()))
        d = (points[:, 2] - yaw + np.pi) % (2 * np.pi) - np.pi
        cov[2, 2] = float((d**2).mean()) + 1e-6
        ext_t = (yaw + float(d.min()), yaw + float(d.max()))
    extent = ((float(points[:, 0].min()), float(points[:, 0].max())),
              (float(points[:, 1].min()), float(points[:, 1].max())), ext_t)
    return Region(centre, yaw, cov, extent, 0.0, [])


def pose_of(estimate: Estimate) -> Rigid2:
    """The part frame in the robot frame of the last move (``part2robot``); yaw 0 if unknown."""
    return Rigid2(estimate.x, estimate.y, estimate.yaw or 0.0)
