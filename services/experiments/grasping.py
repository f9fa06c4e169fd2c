"""Number of attempts to grasp the part, trace-driven as the paper's §6.3 (Fig. 14/15).

Pure code. Each run of the grasping task repeats attempts until one succeeds: an attempt puts
the hand over an estimate whose error is drawn anew — a centre error and an orientation error,
each drawn uniformly at random from a set of measured errors (the paper: "from the empirical
results of our experiments") — and
:meth:`rfcompass.grasp.model.GraspModel.succeeds` decides with the true pose.

Errors are kept in the part's own frame (x along the bar), because the gripper's tolerance is
across the bar (``a − w``) and along it (``L − 2 × finger``) and not the same both ways.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError
from ..core.frames import Rigid2
from ..grasp.model import GraspModel, hand_yaw_for

# Fig. 14 (2 part tags) and Fig. 15 (4 part tags), as the paper's text states them.
PAPER_GRASP = {
    (2, "youbot"): "mean 9 attempts",
    (2, "gripper_85"): "mean 5 attempts",
    (2, "gripper_100"): "> 80 % first try",
    (4, "youbot"): "≈ 90 % first try",
}
GRIPPERS = ("youbot", "gripper_85", "gripper_100")


@dataclass(frozen=True)
class ErrorSamples:
    """Estimate errors to draw from.

    Attributes
    ----------
    centre : (N, 2) ndarray
        Estimated minus true centre in the true part frame (along, across the bar), metres.
    yaw : (K,) ndarray
        Estimated minus true orientation, radians, folded into [−π/2, π/2).
    source : str
        Where they come from (for the report).
    """

    centre: np.ndarray
    yaw: np.ndarray
    source: str

    def __post_init__(self):
        c, y = np.asarray(self.centre, float), np.asarray(self.yaw, float)
        if c.ndim != 2 or c.shape[1] != 2 or len(c) == 0 or len(y) == 0:
            raise InputError(f"need (N, 2) centre errors and (K,) yaw errors, N, K >= 1; got {c.shape}, {y.shape}")
        if not (np.isfinite(c).all() and np.isfinite(y).all()):
            raise InputError("error samples must be finite")


def paper_samples(centre_median: float, yaw_median: float, n: int, rng: np.random.Generator) -> ErrorSamples:
    """Errors with the paper's medians (Fig. 12/13), for a check of the grasp model.

    The paper gives medians only: the centre error is taken as isotropic Gaussian in the plane
    (its norm is Rayleigh; median ``σ √(2 ln 2)`` = ``centre_median``), the orientation error as
    Gaussian (its magnitude's median ``0.6745 σ`` = ``yaw_median``).
    """
    s_xy = centre_median / math.sqrt(2.0 * math.log(2.0))
    s_yaw = yaw_median / 0.6744897501960817
    centre = rng.normal(0.0, s_xy, (n, 2))
    yaw = rng.normal(0.0, s_yaw, n)
    return ErrorSamples(centre, (yaw + np.pi / 2) % np.pi - np.pi / 2,
                        f"paper's medians ({centre_median * 100:.2f} cm, {math.degrees(yaw_median):.1f}°)")


def attempts_until_grasped(samples: ErrorSamples, model: GraspModel, runs: int, rng: np.random.Generator,
                           cap: int = 100) -> np.ndarray:
    """Attempts each run needed, ``(runs,)`` ints; ``cap + 1`` when ``cap`` attempts all failed.

    Every attempt draws a centre error and an orientation error (independently, uniformly from
    ``samples``); the hand goes over the estimated centre with the estimated orientation.
    """
    if runs < 1 or cap < 1:
        raise InputError(f"runs and cap must be >= 1, got {runs} and {cap}")
    part = Rigid2.identity()  # the true part, in its own frame
    out = np.full(runs, cap + 1, dtype=int)
    for r in range(runs):
        ic = rng.integers(0, len(samples.centre), cap)
        iy = rng.integers(0, len(samples.yaw), cap)
        for a in range(cap):
            ex, ey = samples.centre[ic[a]]
            hand = Rigid2(float(ex), float(ey), hand_yaw_for(float(samples.yaw[iy[a]])))
            if model.succeeds(hand, part):
                out[r] = a + 1
                break
    return out


def closes_to_hold(choose: Callable[[list[Rigid2], list[str]], Rigid2], truth: Rigid2, size: tuple[float, float],
                   gripper, rng: np.random.Generator, closes: int, push=None) -> int | None:
    """Closes of the gripper until a part truly at ``truth`` is held (None: not within ``closes``),
    each decided by the world's contact model (:func:`rfcompass.world.contact.grasp`: a pad that
    lands on the part pushes it, and the next close meets it where it went). ``choose(misses,
    outcomes)`` gives each close's hand from the closes that held nothing so far and what the robot
    sensed of each (``contact`` / ``empty`` / ``slipped``), the estimate never re-measured."""
    from ..world import contact

    misses: list[Rigid2] = []
    outcomes: list[str] = []
    for k in range(closes):
        hand = choose(misses, outcomes)
        c = contact.grasp(hand, truth, size, gripper, rng, push)
        if c.held:
            return k + 1
        truth = c.part2world  # pushed, or where it was
        misses.append(hand)
        outcomes.append(contact.SENSED[c.outcome])
    return None


def summarize(attempts: np.ndarray, cap: int) -> dict:
    """Mean (a lower bound when some runs hit the cap), median, share grasped first try, p90."""
    a = np.asarray(attempts)
    return {"runs": len(a), "mean": float(a.mean()), "median": float(np.median(a)),
            "first_try": float(np.mean(a == 1)), "p90": float(np.percentile(a, 90)),
            "not_grasped": int(np.sum(a > cap)), "cap": cap}


__all__ = ["GRIPPERS", "PAPER_GRASP", "ErrorSamples", "attempts_until_grasped", "closes_to_hold", "paper_samples",
           "summarize"]
