#!/usr/bin/env python3
"""How often the grasp search after misses holds a part, close by close (docs/mesh.md §6).

True part poses are drawn from the estimate's Gaussian (no bumps); the search
(:func:`rfcompass.grasp.model.search_hand`) closes where the misses so far leave the part likeliest,
against closing again and again at the estimate. Prints one table.

    python tools/grasp_search_table.py                      # σ 3 cm, 6°, the youBot's 7.5 cm gripper
    python tools/grasp_search_table.py --sigma 0.02 --aperture 0.085 --draws 2000
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from rfcompass.core.frames import Rigid2
from rfcompass.grasp.model import GraspModel, search_hand


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sigma", type=float, default=0.03, help="centre σ per axis, m")
    ap.add_argument("--yaw-sigma", type=float, default=6.0, help="orientation σ, degrees")
    ap.add_argument("--aperture", type=float, default=0.075, help="gripper opening, m")
    ap.add_argument("--closes", type=int, default=5)
    ap.add_argument("--draws", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=11)
    a = ap.parse_args()
    m = GraspModel(0.05, 0.4, a.aperture)
    cov = np.diag([a.sigma ** 2, a.sigma ** 2, math.radians(a.yaw_sigma) ** 2])
    est = (0.5, 0.0, 0.3)
    first, _ = search_hand(m, *est, cov, [])
    rng = np.random.default_rng(a.seed)
    held_at = np.zeros(a.closes, int)
    again = 0
    for _ in range(a.draws):
        e = rng.multivariate_normal(np.zeros(3), cov)
        truth = Rigid2(est[0] + e[0], est[1] + e[1], est[2] + e[2])
        misses: list[Rigid2] = []
        for k in range(a.closes):
            hand, _p = search_hand(m, *est, cov, misses)
            if m.succeeds(hand, truth):
                held_at[k] += 1
                break
            misses.append(hand)
        again += m.succeeds(first, truth)
    print(f"σ {a.sigma * 100:g} cm, σ_θ {a.yaw_sigma:g}°, gripper {a.aperture * 100:g} cm, "
          f"{a.draws} draws (seed {a.seed})")
    print("| closes | search: held within | at the estimate every time |")
    print("|---|---|---|")
    for k, c in enumerate(np.cumsum(held_at), 1):
        print(f"| {k} | {100 * c / a.draws:.0f} % | {100 * again / a.draws:.0f} % |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
