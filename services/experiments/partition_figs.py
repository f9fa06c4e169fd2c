"""Fig. 7 (error against moves combined) and Fig. 8 (10 % of comparisons flipped) of the paper.

Both run the localization engine on synthetic problems of :mod:`.partition_sim`. Two motion
models are reported side by side: ``reposition`` (each move places the robot anew around the
part) and ``active`` (each move brings the hand onto the current estimate with a random new
heading — the paper's "the robot moves towards the partition that contains the object").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..core.errors import InfeasibleError
from ..core.frames import Rigid2, angle_diff, concat
from ..localization import LocalizeSettings, localize
from ..localization.problem import Bounds, Comparison, Move, Problem
from .partition_sim import make_trial, part_layout, robot_layout

PAPER_FIG7 = "median ≈ 4 cm with 1 move, a fraction of a cm with more"
PAPER_FIG8 = {"centre_median_cm": 0.96, "centre_p90_cm": 2.5, "yaw_median_deg": 3.1, "yaw_p90_deg": 10.0}


@dataclass
class Errors:
    """Centre (m) and orientation (rad) errors of a set of runs, plus bookkeeping."""

    centre: list = field(default_factory=list)
    yaw: list = field(default_factory=list)
    solve_ms: list = field(default_factory=list)
    dropped: list = field(default_factory=list)
    flipped: list = field(default_factory=list)
    flipped_found: list = field(default_factory=list)
    failures: int = 0

    def add(self, est, truth: Rigid2, ms: float):
        self.centre.append(math.hypot(est.x - truth.x, est.y - truth.y))
        self.yaw.append(abs(float(angle_diff(est.yaw, truth.yaw))) if est.yaw is not None else math.nan)
        self.solve_ms.append(ms)
        self.dropped.append(est.dropped)

    def summary(self) -> dict:
        c = np.array(self.centre) * 100
        y = np.degrees(np.array(self.yaw))
        out = {
            "runs": len(c),
            "centre_median_cm": float(np.median(c)),
            "centre_p10_cm": float(np.percentile(c, 10)),
            "centre_p90_cm": float(np.percentile(c, 90)),
            "yaw_median_deg": float(np.nanmedian(y)) if np.isfinite(y).any() else None,
            "yaw_p10_deg": float(np.nanpercentile(y, 10)) if np.isfinite(y).any() else None,
            "yaw_p90_deg": float(np.nanpercentile(y, 90)) if np.isfinite(y).any() else None,
            "solve_ms_median": float(np.median(self.solve_ms)),
            "failures": self.failures,
        }
        if self.flipped:
            out["flipped"] = int(np.sum(self.flipped))
            out["flipped_dropped"] = int(np.sum(self.flipped_found))
            out["dropped"] = int(np.sum(self.dropped))
        return out


def _comparisons(d: np.ndarray, pid, rid, rng, flip: float) -> tuple[list, set]:
    comps = []
    for k in range(len(pid)):
        for i in range(len(rid)):
            for j in range(i + 1, len(rid)):
                comps.append((k, i, j) if d[k, i] < d[k, j] else (k, j, i))
    flipped = set()
    n_flip = round(flip * len(comps))
    if n_flip:
        for n in rng.choice(len(comps), n_flip, replace=False):
            k, c, f = comps[n]
            comps[n] = (k, f, c)
            flipped.add((k, f, c))
    return [Comparison(pid[k], rid[c], rid[f]) for k, c, f in comps], flipped


def active_runs(rng, *, moves: int, robot_tags: int, part_tags: int, flip: float, settings: LocalizeSettings,
                reach: float = 0.25):
    """One active trajectory: yields (number of moves, estimate, truth, ms, flipped, dropped comps)."""
    rtags, ptags = robot_layout(robot_tags), part_layout(part_tags)
    rid, pid = list(rtags), list(ptags)
    pR = np.array([rtags[r] for r in rid])
    pP = np.array([ptags[p] for p in pid])
    hand = pR[:2].mean(axis=0)
    r, a = reach * math.sqrt(rng.uniform()), rng.uniform(-math.pi, math.pi)
    part2world = Rigid2(hand[0] + r * math.cos(a), hand[1] + r * math.sin(a), rng.uniform(-math.pi, math.pi))
    pose = Rigid2.identity()
    done: list[Move] = []
    flips_per_move: list[set] = []
    bounds = Bounds(x=(hand[0] - reach, hand[0] + reach), y=(hand[1] - reach, hand[1] + reach), frame="last")
    for n in range(1, moves + 1):
        truth = concat(part2world, pose.inverse())
        d = np.linalg.norm(truth.apply(pP)[:, None] - pR[None], axis=2)
        comps, flipped = _comparisons(d, pid, rid, rng, flip)
        done.append(Move(pose=pose, comparisons=tuple(comps)))
        flips_per_move.append(flipped)
        problem = Problem(rtags, ptags, tuple(done), bounds)
        est = localize(problem, settings)
        first = max(0, len(done) - settings.max_moves)
        flipped_now = {(t, pid[k], rid[c], rid[f]) for t in range(first, len(done)) for k, c, f in flips_per_move[t]}
        yield n, est, truth, flipped_now
        # Next move: hand onto the estimate (world frame), new random heading.
        target = pose.apply(np.array([est.x, est.y]))
        yaw = rng.uniform(-math.pi, math.pi)
        c, s = math.cos(yaw), math.sin(yaw)
        pose = Rigid2(target[0] - (c * hand[0] - s * hand[1]), target[1] - (s * hand[0] + c * hand[1]), yaw)


def fig7(runs: int, max_moves: int, *, robot_tags=6, part_tags=2, motion="reposition", seed=7,
         settings: LocalizeSettings | None = None, progress=None) -> dict[int, Errors]:
    """Errors after 1..max_moves moves, noise-free comparisons, all moves combined."""
    base = settings or LocalizeSettings()
    settings = replace(base, max_moves=max_moves, max_travel=1e6)  # noise-free odometry, as the paper
    rng = np.random.default_rng(seed)
    out = {n: Errors() for n in range(1, max_moves + 1)}
    for run in range(runs):
        if motion == "active":
            for n, est, truth, _ in active_runs(rng, moves=max_moves, robot_tags=robot_tags, part_tags=part_tags,
                                                flip=0.0, settings=settings):
                out[n].add(est, truth, est.solve_ms)
        else:
            trial = make_trial(rng, robot_tags=robot_tags, part_tags=part_tags, moves=max_moves, motion=motion)
            for n in range(1, max_moves + 1):
                p = trial.problem
                sub = Problem(p.robot_tags, p.object_tags, p.moves[:n], p.bounds)
                truth = concat(trial.part2last, concat(p.moves[-1].pose, p.moves[n - 1].pose.inverse()))
                est = localize(sub, settings)
                out[n].add(est, truth, est.solve_ms)
        if progress:
            progress(run + 1, runs)
    return out


def fig8(runs: int, moves: int = 3, *, flip=0.1, robot_tags=6, part_tags=2, motion="reposition", seed=8,
         settings: LocalizeSettings | None = None, progress=None) -> Errors:
    """Errors with a share ``flip`` of the comparisons flipped, ``moves`` moves combined."""
    base = settings or LocalizeSettings()
    settings = replace(base, max_moves=moves, max_travel=1e6)
    rng = np.random.default_rng(seed)
    errs = Errors()
    for run in range(runs):
        if motion == "active":
            *_, last = active_runs(rng, moves=moves, robot_tags=robot_tags, part_tags=part_tags, flip=flip,
                                   settings=settings)
            _, est, truth, flipped = last
            errs.add(est, truth, est.solve_ms)
            errs.flipped.append(len(flipped))
            errs.flipped_found.append(len(flipped & set(est.rejected)))
        else:
            trial = make_trial(rng, robot_tags=robot_tags, part_tags=part_tags, moves=moves, motion=motion, flip=flip)
            try:
                est = localize(trial.problem, settings)
            except InfeasibleError:
                errs.failures += 1
                continue
            errs.add(est, trial.part2last, est.solve_ms)
            errs.flipped.append(len(trial.flipped))
            errs.flipped_found.append(len(trial.flipped & set(est.rejected)))
        if progress:
            progress(run + 1, runs)
    return errs
