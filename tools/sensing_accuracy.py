#!/usr/bin/env python3
"""Share of right "is part tag k closer to robot tag i or j?" answers, per proximity method.

For every scene (room × LOS/NLOS × seed) the simulated reader makes its pass(es), the sweep is
assembled, each method gives its distance matrix, and every comparison (k, i, j) whose true
distance gap |d(k,i) - d(k,j)| is at least G counts as right when the method orders it the same
way. Prints one table per gap threshold (5, 10, 20 cm), rows = methods, columns = settings.

    python tools/sensing_accuracy.py                  # full run (3 rooms × LOS/NLOS × 6 seeds)
    python tools/sensing_accuracy.py --quick          # one room, 2 seeds (a minute)
"""

from __future__ import annotations

import argparse
import itertools
import platform
import sys
import time
from dataclasses import replace

import numpy as np

from rfcompass.proximity import proximity_matrix
from rfcompass.tag_sensing import SweepConfig, assemble_sweep
from rfcompass.world import World, preset

GAPS = (0.05, 0.10, 0.20)
METHODS = ("sar_dtw", "sar_l1", "coherence", "nearfield", "phase_diff", "phase_along")


def comparisons(dist_true: np.ndarray, dist_meas: np.ndarray, gap: float) -> tuple[int, int]:
    """(right, total) over all (k, i<j) with true gap >= ``gap``; ties in the measure count wrong."""
    right = total = 0
    n = dist_true.shape[1]
    for i, j in itertools.combinations(range(n), 2):
        dt = dist_true[:, i] - dist_true[:, j]
        dm = dist_meas[:, i] - dist_meas[:, j]
        sel = np.abs(dt) >= gap
        total += int(sel.sum())
        right += int((np.sign(dt[sel]) == np.sign(dm[sel])).sum())
    return right, total


def evaluate(room: str, nlos: bool, seed: int, methods, part: str, passes: int, hopping: bool,
             n_tracks: int, free_space: bool = False, stitch: str = "joint") -> dict:
    """Counts per (method, gap) for one scene."""
    scene = preset(room, nlos=nlos, seed=seed, part=part, hopping=hopping, n_tracks=n_tracks)
    if free_space:  # ablation: no reflections, no scatterers (panels stay)
        scene = replace(scene, room=replace(scene.room, max_order=0), scatterers=(), body_scatterers=False)
    world = World(scene)
    tags = world.tags()
    obj = [t for t in tags if t.body == part]
    rob = [t for t in tags if t.body in ("hand", "base")]
    sweeps = []
    for _ in range(passes):
        for tr in range(n_tracks):
            p, _ = world.sar_pass(tr)
            sweeps.append(assemble_sweep(p, SweepConfig(stitch=stitch)))
    dt = np.linalg.norm(np.array([t.xyz for t in obj])[:, None, :2] - np.array([t.xyz for t in rob])[None, :, :2],
                        axis=2)
    out = {}
    for m in methods:
        pm = proximity_matrix(sweeps, [t.epc for t in obj], [t.epc for t in rob], m)
        for g in GAPS:
            out[(m, g)] = comparisons(dt, pm.distance, g)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one room, two seeds (for tests)")
    ap.add_argument("--rooms", nargs="+", default=["small_lab", "cluttered_office", "large_hall"])
    ap.add_argument("--seeds", type=int, default=6, help="seeds per setting (0..N-1)")
    ap.add_argument("--methods", nargs="+", default=list(METHODS))
    ap.add_argument("--part", default="table_leg_6", help="catalog part (table_leg_6 has 4 tags)")
    ap.add_argument("--passes", type=int, default=1, help="passes per track, averaged")
    ap.add_argument("--tracks", type=int, default=1, choices=(1, 2), help="1 track or 2 at 90°")
    ap.add_argument("--hopping", action=argparse.BooleanOptionalAction, default=True,
                    help="FCC hopping, as the world by default; --no-hopping: fixed 920 MHz")
    ap.add_argument("--stitch", default="joint", choices=("joint", "per_tag"), help="hop stitching (with hopping)")
    ap.add_argument("--free-space", action="store_true",
                    help="ablation: drop wall reflections and scatterers (shows what multipath costs)")
    args = ap.parse_args(argv)
    rooms = ["small_lab"] if args.quick else args.rooms
    seeds = range(2 if args.quick else args.seeds)
    t0 = time.time()
    totals: dict = {}
    settings = [(r, nl) for r in rooms for nl in (False, True)]
    for room, nlos in settings:
        for seed in seeds:
            res = evaluate(room, nlos, seed, args.methods, args.part, args.passes, args.hopping, args.tracks,
                           args.free_space, args.stitch)
            for key, (r, n) in res.items():
                acc = totals.setdefault((room, nlos, *key), [0, 0])
                acc[0] += r
                acc[1] += n
    cols = [f"{r}/{'NLOS' if nl else 'LOS'}" for r, nl in settings] + ["all LOS", "all NLOS"]
    print(f"# right comparisons, part {args.part}, seeds 0..{len(seeds) - 1}, passes {args.passes}, "
          f"tracks {args.tracks}, {f'hopping ({args.stitch} stitching)' if args.hopping else '920 MHz'}"
          f"{', FREE SPACE (ablation)' if args.free_space else ''}")
    print(f"# {platform.node() and 'machine'}: {platform.processor() or platform.machine()}, "
          f"python {platform.python_version()}, {time.time() - t0:.0f} s")
    for g in GAPS:
        print(f"\ngap >= {g * 100:.0f} cm")
        print("| method | " + " | ".join(cols) + " |")
        print("|---" * (len(cols) + 1) + "|")
        for m in args.methods:
            cells = []
            for room, nlos in settings:
                r, n = totals[(room, nlos, m, g)]
                cells.append(f"{r / n:.0%} ({n})" if n else "–")
            for nl in (False, True):
                r = sum(totals[(room, nlos, m, g)][0] for room, nlos in settings if nlos == nl)
                n = sum(totals[(room, nlos, m, g)][1] for room, nlos in settings if nlos == nl)
                cells.append(f"{r / n:.1%}" if n else "–")
            print(f"| {m} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
