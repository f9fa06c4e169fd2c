#!/usr/bin/env python3
"""How often the grasp search after misses holds a part, close by close (docs/mesh.md §6).

True part poses are drawn from a Gaussian about the estimate (``--sigma``); the search is given the
estimate's covariance (``--stated``, by default the same σ: a calibrated estimate; less: an
overconfident one, as the fetches' estimates are at their tail). Each close is decided by the
world's contact model (:func:`rfcompass.world.contact.grasp`: the pads come down, a pad landing on
the part pushes it by 0.3–2 cm, the fingers close), as in a fetch. Four ways to choose the next
close after a miss, the estimate never re-measured:

- **mix**: the search (:func:`rfcompass.grasp.model.search_hand`) with what the robot sensed of
  each close — the descent stopped on the part (``contact``), the fingers closed fully (``empty``),
  it slipped out (``rfc.grasp.request`` v3 ``outcomes``) — on the grasp service's error mix
  (``error_mix``: the covariance times 1, 2 and 4, weighing 0.6 / 0.35 / 0.05): the default chain;
- **outcomes**: the same search on the covariance as it comes;
- **held or not**: that search knowing only that each close held nothing (v2);
- **at the estimate**: closing at the estimate every time.

``--far LO HI`` draws the part LO–HI m across it from the estimate instead (either side, plus a
quarter of the ``--sigma`` draw in position; the estimate claiming ``--sigma``): an estimate far off
its covariance, as a tag placed through the robot's multipath leaves it. ``--search-range`` and
``--miss-trust`` set the search's (:func:`rfcompass.grasp.model.search_hand`; the grasp service's
defaults otherwise).

Prints one table.

    python tools/grasp_search_table.py                      # σ 4 cm, 5°, the youBot's 7.5 cm gripper
    python tools/grasp_search_table.py --stated 0.02        # the estimate claims half its true σ
    python tools/grasp_search_table.py --sigma 0.02 --aperture 0.085 --draws 2000
    python tools/grasp_search_table.py --sigma 0.03 --far 0.10 0.25 --closes 20 --search-range 0.075 --miss-trust 0.8
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

import numpy as np

from rfcompass.core.frames import Rigid2
from rfcompass.experiments.grasping import closes_to_hold
from rfcompass.grasp.model import GAUSSIAN, GraspModel, hand_yaw_for, search_hand
from rfcompass.grasp.service import Settings as GraspSettings
from rfcompass.world import contact


def chooser(m: GraspModel, est, cov, how: str, mix,
            search: GraspSettings) -> Callable[[list[Rigid2], list[str]], Rigid2]:
    """The next hand after the misses so far, one of the four ways (see the module)."""
    at_estimate = Rigid2(est[0], est[1], hand_yaw_for(est[2]))

    def choose(misses: list[Rigid2], outcomes: list[str]) -> Rigid2:
        if not misses or how == "estimate":
            return at_estimate
        return search_hand(m, *est, cov, misses, outcomes=outcomes if how in ("mix", "outcomes") else (),
                           mix=mix if how == "mix" else GAUSSIAN, miss_trust=search.miss_trust,
                           search_range=search.search_range)[0]
    return choose


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sigma", type=float, default=0.04, help="centre σ per axis of the true error, m")
    ap.add_argument("--stated", type=float, default=None, help="centre σ per axis the estimate claims, m "
                    "(default: --sigma; the orientation's is scaled alike)")
    ap.add_argument("--yaw-sigma", type=float, default=5.0, help="orientation σ, degrees")
    ap.add_argument("--aperture", type=float, default=0.075, help="gripper opening, m")
    ap.add_argument("--closes", type=int, default=10)
    ap.add_argument("--draws", type=int, default=400)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--no-push", action="store_true", help="a pad landing on the part does not move it")
    ap.add_argument("--far", type=float, nargs=2, metavar=("LO", "HI"),
                    help="the part LO-HI m across it from the estimate (either side, a quarter of the --sigma draw "
                         "about that), not drawn from --sigma")
    ap.add_argument("--search-range", type=float, default=GraspSettings().search_range)
    ap.add_argument("--miss-trust", type=float, default=GraspSettings().miss_trust)
    ap.add_argument("--hows", nargs="+", default=["mix", "outcomes", "held_or_not", "estimate"],
                    choices=["mix", "outcomes", "held_or_not", "estimate"])
    a = ap.parse_args()
    search = GraspSettings(search_range=a.search_range, miss_trust=a.miss_trust)
    search.check()
    m = GraspModel(0.05, 0.4, a.aperture, pad=0.02, max_misalign=math.radians(20.0))
    grip = contact.Gripper(a.aperture)
    push = contact.Push(0.0, 0.0, 0.0) if a.no_push else contact.Push()
    cov = np.diag([a.sigma ** 2, a.sigma ** 2, math.radians(a.yaw_sigma) ** 2])
    stated = cov * ((a.stated if a.stated is not None else a.sigma) / a.sigma) ** 2
    est = (0.55, 0.0, 0.3)
    hows = tuple(a.hows)
    mix = GraspSettings().error_mix
    held = {h: np.zeros(a.closes, int) for h in hows}
    for i in range(a.draws):
        rng = np.random.default_rng([a.seed, i])
        e = rng.multivariate_normal(np.zeros(3), cov)
        if a.far:
            across = np.array([-math.sin(hand_yaw_for(est[2])), math.cos(hand_yaw_for(est[2]))])
            e[:2] = rng.choice([-1.0, 1.0]) * rng.uniform(*a.far) * across + e[:2] * 0.25
        truth = Rigid2(est[0] + e[0], est[1] + e[1], est[2] + e[2])
        for h in hows:
            n = closes_to_hold(chooser(m, est, stated, h, mix, search), truth, (m.length, m.width), grip,
                               np.random.default_rng([a.seed, i, 1]), a.closes, push)
            if n is not None:
                held[h][n - 1] += 1
    claim = "" if a.stated is None else f" (the estimate claims σ {a.stated * 100:g} cm)"
    if a.far:
        claim += f", the part {a.far[0] * 100:g}-{a.far[1] * 100:g} cm across from the estimate"
    reach = "six slacks" if a.search_range is None else f"{a.search_range * 100:g} cm"
    claim += f"; search range {reach}, miss trust {a.miss_trust:g}"
    print(f"σ {a.sigma * 100:g} cm, σ_θ {a.yaw_sigma:g}°{claim}, gripper {a.aperture * 100:g} cm, {a.draws} draws "
          f"(seed {a.seed}), the world's contact model{' without pushes' if a.no_push else ''}")
    names = {"mix": "search on the error mix, outcomes sensed", "outcomes": "search, outcomes sensed",
             "held_or_not": "search, held or not", "estimate": "at the estimate every time"}
    print("| closes | held within: " + " | ".join(names[h] for h in hows) + " |")
    print("|---|" + "---|" * len(hows))
    cum = {h: np.cumsum(held[h]) for h in hows}
    for k in range(a.closes):
        print(f"| {k + 1} | " + " | ".join(f"{100 * cum[h][k] / a.draws:.0f} %" for h in hows) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
