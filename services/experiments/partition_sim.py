"""Synthetic problems in the setting of the paper's §4.4 simulation (Fig. 7 and Fig. 8).

The robot carries the default catalog's tags (six: the two at the hand, two at the front and two
at the end of the base; or all nine), its hand stretched forward. The part (a 40 cm table leg
with 1, 2 or 4 tags) lies within 25 cm of the hand at a uniformly random orientation. Each
further move either places the robot anew around the part (the part again within 25 cm of the
hand, any bearing and orientation: ``reposition``) or displaces it by 5–15 cm and turns it by up
to ±15° (``step``). Comparisons come from the true distances; a share of them can be
flipped. The bounds given to the solver are the prior of the setting: a box of ±25 cm around
the hand.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from importlib import resources

import numpy as np

from ..core.frames import Rigid2, concat
from ..localization.problem import Bounds, Comparison, Move, Problem

SIX_TAGS = ("H1", "H2", "F1", "F2", "B1", "B2")
PART_BY_TAGS = {1: "table_leg_5", 2: "table_leg_1", 4: "table_leg_6"}


def default_catalog() -> dict:
    return json.loads(resources.files("rfcompass.catalog").joinpath("default_catalog.json").read_text())


def robot_layout(n_tags: int = 6, robot: str = "youbot") -> dict[str, tuple[float, float]]:
    """Robot tag positions in the base frame with the hand at its default pose."""
    spec = default_catalog()["robots"][robot]
    hand2base = Rigid2.from_sequence(spec["arm"]["default_hand"])
    out = {}
    for tag in spec["tags"]:
        xy = np.array(tag["xy"], dtype=float)
        if tag["body"] == "hand":
            xy = hand2base.apply(xy)
        out[tag["id"]] = (float(xy[0]), float(xy[1]))
    if n_tags == 6:
        return {k: out[k] for k in SIX_TAGS}
    if n_tags == 9:
        return out
    raise ValueError(f"robot layouts have 6 or 9 tags, not {n_tags}")


def part_layout(n_tags: int) -> dict[str, tuple[float, float]]:
    spec = default_catalog()["parts"][PART_BY_TAGS[n_tags]]
    return {t["id"]: (float(t["xy"][0]), float(t["xy"][1])) for t in spec["tags"]}


@dataclass(frozen=True)
class Trial:
    problem: Problem
    part2last: Rigid2  # truth: the part frame in the robot frame of the last move
    flipped: frozenset  # the flipped comparisons as given: (move, object_tag, closer, farther)


def make_trial(
    rng: np.random.Generator,
    *,
    robot_tags: int = 6,
    part_tags: int = 2,
    moves: int = 3,
    flip: float = 0.0,
    reach: float = 0.25,
    measured_noise: float | None = None,
    motion: str = "reposition",
) -> Trial:
    """One random trial.

    Parameters
    ----------
    flip : float
        Share of all comparisons of the trial that are flipped (rounded to a whole number).
    motion : str
        ``reposition``: every move places the robot anew with the part within ``reach`` of the
        hand at a uniformly random bearing and orientation (the robot walks around the part);
        ``step``: every move displaces the base by 5–15 cm and turns it by up to ±15°.
    measured_noise : float or None
        If given, the trial carries measured proximity ``d·exp(σ·N(0, 1))`` with this σ instead
        of bare comparisons (used to exercise the ε rule).
    """
    rtags = robot_layout(robot_tags)
    ptags = part_layout(part_tags)
    hand = np.array([rtags["H1"], rtags["H2"]]).mean(axis=0)
    rid, pid = list(rtags), list(ptags)
    pR = np.array([rtags[r] for r in rid])
    pP = np.array([ptags[p] for p in pid])

    def near_hand(base2world: Rigid2, part2world: Rigid2) -> bool:
        part_in_base = base2world.inverse().apply(part2world.translation)
        return float(np.hypot(*(part_in_base - hand))) <= reach

    r = reach * math.sqrt(rng.uniform())
    a = rng.uniform(-math.pi, math.pi)
    part2world = Rigid2(hand[0] + r * math.cos(a), hand[1] + r * math.sin(a), rng.uniform(-math.pi, math.pi))
    poses = [Rigid2.identity()]
    while len(poses) < moves and motion == "reposition":
        r = reach * math.sqrt(rng.uniform())
        a = rng.uniform(-math.pi, math.pi)
        part2base = Rigid2(hand[0] + r * math.cos(a), hand[1] + r * math.sin(a), rng.uniform(-math.pi, math.pi))
        poses.append(concat(part2base.inverse(), part2world))
    while len(poses) < moves:
        step, head, turn = rng.uniform(0.05, 0.15), rng.uniform(-math.pi, math.pi), rng.uniform(-0.26, 0.26)
        prev = poses[-1]
        cand = concat(Rigid2(step * math.cos(head), step * math.sin(head), turn), prev)
        if near_hand(cand, part2world):
            poses.append(cand)

    per_move = []
    for pose in poses:
        part2base = concat(part2world, pose.inverse())
        tags_in_base = part2base.apply(pP)
        d = np.linalg.norm(tags_in_base[:, None, :] - pR[None, :, :], axis=2)  # (K, N)
        per_move.append(d)

    flipped: frozenset = frozenset()
    move_objs = []
    if measured_noise is None:
        comps = []
        for t, d in enumerate(per_move):
            for k in range(len(pid)):
                for i in range(len(rid)):
                    for j in range(i + 1, len(rid)):
                        c, f = (i, j) if d[k, i] < d[k, j] else (j, i)
                        comps.append([t, k, c, f])
        comps = np.array(comps)
        n_flip = round(flip * len(comps))
        if n_flip:
            idx = rng.choice(len(comps), n_flip, replace=False)
            comps[idx, 2], comps[idx, 3] = comps[idx, 3].copy(), comps[idx, 2].copy()
            flipped = frozenset((int(t), pid[k], rid[c], rid[f]) for t, k, c, f in comps[idx])
        for t, pose in enumerate(poses):
            sel = comps[comps[:, 0] == t]
            move_objs.append(Move(pose=pose, comparisons=tuple(
                Comparison(pid[k], rid[c], rid[f]) for _, k, c, f in sel)))
    else:
        for pose, d in zip(poses, per_move, strict=True):
            m = d * np.exp(measured_noise * rng.standard_normal(d.shape))
            move_objs.append(Move(pose=pose, proximity={
                (pid[k], rid[i]): float(m[k, i]) for k in range(len(pid)) for i in range(len(rid))}))

    bounds = Bounds(x=(hand[0] - reach, hand[0] + reach), y=(hand[1] - reach, hand[1] + reach), frame="last")
    problem = Problem(rtags, ptags, tuple(move_objs), bounds)
    part2last = concat(part2world, poses[-1].inverse())
    return Trial(problem, part2last, flipped)
