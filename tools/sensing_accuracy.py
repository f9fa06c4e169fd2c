#!/usr/bin/env python3
"""Share of right "is part tag k closer to robot tag i or j?" answers, per proximity method.

For every scene (room × LOS/NLOS × seed) the simulated reader makes its pass(es), the sweep is
assembled, each method gives its distance matrix, and every comparison (k, i, j) whose true
distance gap |d(k,i) - d(k,j)| is at least G counts as right when the method orders it the same
way. Prints one table per gap threshold (5, 10, 20 cm), rows = methods, columns = settings; the
last row, ``shuffled``, is chance on the same comparisons (the first method's distances shuffled
over the robot tags, the mean of 200 shuffles).

    python tools/sensing_accuracy.py                  # full run (3 rooms × LOS/NLOS × 6 seeds)
    python tools/sensing_accuracy.py --quick          # one room, 2 seeds (a minute)

Seeds: the evaluation seeds by default (2000 and up, ``rfcompass.experiments.seeds``); ``--first-seed 0``
for the tuning seeds.
"""

from __future__ import annotations

import argparse
import itertools
import platform
import sys
import time
from dataclasses import replace

import numpy as np

from rfcompass.core.errors import InputError
from rfcompass.experiments import seeds as scene_seeds
from rfcompass.proximity import proximity_matrix
from rfcompass.tag_sensing import SweepConfig, assemble_sweep
from rfcompass.world import World, preset

GAPS = (0.05, 0.10, 0.20)
SHUFFLED = "shuffled"  # the chance row of every table
SHUFFLES = 200
FAILED = "failed"  # key of the count of scenes a method could not measure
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
             n_tracks: int, free_space: bool = False, stitch: str = "joint", ideal: bool = False) -> dict:
    """Counts per (method, gap) for one scene."""
    scene = preset(room, nlos=nlos, seed=seed, part=part, hopping=hopping, n_tracks=n_tracks, ideal=ideal)
    if free_space:  # ablation: no reflections, no scatterers (panels stay)
        scene = replace(scene, room=replace(scene.room, max_order=0), scatterers=(),
                        realism=replace(scene.realism, body_scatterers=False))
    world = World(scene)
    tags = world.tags()
    obj = [t for t in tags if t.body == part]
    rob = [t for t in tags if t.body in ("hand", "base")]
    sweeps = []
    for _ in range(passes):
        for tr in range(n_tracks):
            p, _ = world.sar_pass(tr)
            sweeps.append(assemble_sweep(p, SweepConfig(stitch=stitch)))
    # a tag read too rarely in a sweep is not in it (the realistic world's dipole pattern, shadow and
    # collisions): its comparisons are left out of this scene, as the service leaves them out
    seen = set.intersection(*(set(sw.epcs) for sw in sweeps))
    obj, rob = [t for t in obj if t.epc in seen], [t for t in rob if t.epc in seen]
    dt = np.linalg.norm(np.array([t.xyz for t in obj]).reshape(-1, 3)[:, None, :2]
                        - np.array([t.xyz for t in rob]).reshape(-1, 3)[None, :, :2], axis=2)
    out = {(SHUFFLED, g): (0, 0) for g in GAPS}
    for m in methods:
        try:
            if not obj or len(rob) < 2:
                raise InputError("the part's tags or the robot's were not read in every pass")
            pm = proximity_matrix(sweeps, [t.epc for t in obj], [t.epc for t in rob], m)
        except InputError:  # the method cannot measure this scene (a pair never read together, say)
            out[(m, FAILED)] = (1, 1)
            out.update({(m, g): (0, 0) for g in GAPS})
            continue
        out[(m, FAILED)] = (0, 1)
        for g in GAPS:
            out[(m, g)] = comparisons(dt, pm.distance, g)
        if not out[(SHUFFLED, GAPS[0])][1]:
            # chance on the same comparisons: the first measuring method's distances of each part tag shuffled
            # over the robot tags (what a method that carries no information would score), averaged
            # over SHUFFLES shuffles so that the row is chance itself, not one lucky or unlucky draw
            rng = np.random.default_rng([seed, 17])
            for g in GAPS:
                counts = [comparisons(dt, np.array([rng.permutation(row) for row in pm.distance]), g)
                          for _ in range(SHUFFLES)]
                out[(SHUFFLED, g)] = (round(sum(r for r, _ in counts) / SHUFFLES), counts[0][1])
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one room, two seeds (for tests)")
    ap.add_argument("--rooms", nargs="+", default=["small_lab", "cluttered_office", "large_hall"])
    scene_seeds.add_arguments(ap, "evaluation", 6)
    ap.add_argument("--methods", nargs="+", default=list(METHODS))
    ap.add_argument("--part", default="table_leg_6", help="catalog part (table_leg_6 has 4 tags)")
    ap.add_argument("--passes", type=int, default=1, help="passes per track, averaged")
    ap.add_argument("--tracks", type=int, default=1, choices=(1, 2), help="1 track or 2 at 90°")
    ap.add_argument("--hopping", action=argparse.BooleanOptionalAction, default=True,
                    help="FCC hopping, as the world by default; --no-hopping: fixed 920 MHz")
    ap.add_argument("--stitch", default="joint", choices=("joint", "per_tag"), help="hop stitching (with hopping)")
    ap.add_argument("--free-space", action="store_true",
                    help="ablation: drop wall reflections and scatterers (shows what multipath costs)")
    ap.add_argument("--ideal", action="store_true",
                    help="the world without its non-ideal effects (Realism.ideal(): also no hopping)")
    args = ap.parse_args(argv)
    rooms = ["small_lab"] if args.quick else args.rooms
    seeds = scene_seeds.seeds("evaluation", 2 if args.quick else args.seeds, args.first_seed)
    t0 = time.time()
    totals: dict = {}
    settings = [(r, nl) for r in rooms for nl in (False, True)]
    for room, nlos in settings:
        for seed in seeds:
            res = evaluate(room, nlos, seed, args.methods, args.part, args.passes, args.hopping, args.tracks,
                           args.free_space, args.stitch, args.ideal)
            for key, (r, n) in res.items():
                acc = totals.setdefault((room, nlos, *key), [0, 0])
                acc[0] += r
                acc[1] += n
    cols = [f"{r}/{'NLOS' if nl else 'LOS'}" for r, nl in settings] + ["all LOS", "all NLOS"]
    print(f"# right comparisons, part {args.part}, {scene_seeds.describe(seeds)}, passes {args.passes}, "
          f"tracks {args.tracks}, {f'hopping ({args.stitch} stitching)' if args.hopping else '920 MHz'}"
          f"{', FREE SPACE (ablation)' if args.free_space else ''}{', IDEAL world' if args.ideal else ''}")
    print(f"# {platform.node() and 'machine'}: {platform.processor() or platform.machine()}, "
          f"python {platform.python_version()}, {time.time() - t0:.0f} s")
    for g in GAPS:
        print(f"\ngap >= {g * 100:.0f} cm")
        print("| method | " + " | ".join(cols) + " |")
        print("|---" * (len(cols) + 1) + "|")
        for m in [*args.methods, SHUFFLED]:
            cells = []
            for room, nlos in settings:
                r, n = totals[(room, nlos, m, g)]
                cells.append(f"{r / n:.0%} ({n})" if n else "–")
            for nl in (False, True):
                r = sum(totals[(room, nlos, m, g)][0] for room, nlos in settings if nlos == nl)
                n = sum(totals[(room, nlos, m, g)][1] for room, nlos in settings if nlos == nl)
                cells.append(f"{r / n:.1%}" if n else "–")
            print(f"| {m} | " + " | ".join(cells) + " |")
    print("\nscenes a method could not measure (a pair of tags never read together, or no part tag in "
          "every pass): " + ", ".join(
              f"{m} {sum(totals[(room, nlos, m, FAILED)][0] for room, nlos in settings)}"
              f"/{sum(totals[(room, nlos, m, FAILED)][1] for room, nlos in settings)}" for m in args.methods))
    return 0


if __name__ == "__main__":
    sys.exit(main())
