#!/usr/bin/env python3
"""What one scan near the hand tells about the part's tags, and how much a repeat adds: the error of
``multitrack``'s fixes, scan by scan, against the scan's plan and what changed between scans.

Each scene (tuning seeds by default): a preset room, the youBot with ``table_leg_3`` ``--distance`` m in
front of its base (lateral offset within ±10 cm, any yaw) and the hand over it, as the planner leaves
it before its fine scan. Then, for every ``--variants`` entry, one scan of ``--passes`` passes round the
robot (look directions from beside it, counter-clockwise), ``--stand`` m away, ``--length`` m long, at
``--speed`` m/s, and ``multitrack`` with the base and hand tags as references:

- ``same``: the plan again from the same spot;
- ``turned``: the passes turned by 45° (another multipath);
- ``hand``: the hand moved 5 cm along the part;
- ``base``: the base turned by 20° in place (the part seen past another side of the robot).

It prints, per variant, the fixes' error (median / p75, cm), the part centre's error from its two
tags, and the correlation of each tag's error with the first scan's — how much of the error a repeat
shares (multipath) and how much it averages out (noise). ``--json`` keeps every fix with the focusing
quality multitrack reports, for fitting the fixes' covariance.

    python tools/fine_scan_study.py --seeds 4 --rooms small_lab
    python tools/fine_scan_study.py --speed 0.1 0.25 0.5 --variants same
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import time

import numpy as np

from rfcompass.catalog.model import default_catalog
from rfcompass.core.errors import InputError
from rfcompass.core.frames import Rigid2
from rfcompass.experiments import seeds as scene_seeds
from rfcompass.proximity.methods.multitrack import MultiTrack, robot_references
from rfcompass.tag_sensing import assemble_sweep
from rfcompass.world import World, load_catalog, preset
from rfcompass.world.tracks import scan_plan

PART = "table_leg_3"
VARIANTS = ("same", "turned", "hand", "base")


def looks(n: int, turn: float = 0.0) -> list[float]:
    return [math.remainder(0.5 * math.pi + turn + k * 2 * math.pi / n, 2 * math.pi) for k in range(n)]


def scan(world: World, robot, n: int, stand: float, length: float, speed: float, turn: float = 0.0):
    tracks = scan_plan(world.robot.base2world, world.scene.room.size, n, stand, length, speed=speed,
                       looks=looks(n, turn))
    sweeps = []
    for i, t in enumerate(tracks):
        p, _ = world.sar_pass(t, pass_id=f"p{i}")
        sweeps.append(assemble_sweep(p))
    epcs = [t["epc"] for t in world.catalog["parts"][PART]["tags"]]
    if not all(e in s.epcs for s in sweeps for e in epcs):
        raise InputError("a part tag was not read in every pass")
    mt = MultiTrack()
    pos, _poses = mt.locate(sweeps, epcs, robot_references(robot, world.robot.hand_commanded))
    quality = getattr(mt, "last_quality", {})
    w2b = world.robot.base2world.inverse()
    truth = {t.epc: w2b.apply(t.xyz[:2]) for t in world.tags()}
    part = world.parts[PART]
    centre_true = w2b.apply(np.array([part.x, part.y]))
    err = {e: (pos[e] - truth[e]).tolist() for e in epcs}
    centre = (pos[epcs[0]] + pos[epcs[1]]) / 2 - centre_true
    return {"err": err, "centre": centre.tolist(), "quality": {e: quality.get(e) for e in epcs},
            "passes": len(tracks)}


def scene_trials(room, seed, distance, args, catalog, robot):
    scene = preset(room, seed=seed, part=PART)
    world = World(scene, catalog)
    rng = np.random.default_rng([seed, int(distance * 1000), 5])
    b2w = world.robot.base2world
    lateral = float(rng.uniform(-0.1, 0.1))
    world.parts[PART] = Rigid2(*b2w.apply(np.array([distance, lateral])), b2w.yaw + float(rng.uniform(-np.pi, np.pi)))
    world.robot.set_hand(distance, lateral, 0.0)
    out = {}
    for speed in args.speed:
        first = scan(world, robot, args.passes, args.stand, args.length, speed)
        out[(speed, "first")] = first
        for v in args.variants:
            if v == "same":
                r = scan(world, robot, args.passes, args.stand, args.length, speed)
            elif v == "turned":
                r = scan(world, robot, args.passes, args.stand, args.length, speed, math.radians(45))
            elif v == "hand":
                h = world.robot.hand_commanded
                world.robot.set_hand(h.x + 0.05, h.y, h.yaw)
                r = scan(world, robot, args.passes, args.stand, args.length, speed)
                world.robot.set_hand(h.x, h.y, h.yaw)
            else:  # base: turn in place, scan, turn back (the part stays; the truth follows the base)
                world.robot.rotate(math.radians(20))
                r = scan(world, robot, args.passes, args.stand, args.length, speed)
                world.robot.rotate(math.radians(-20))
            out[(speed, v)] = r
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rooms", nargs="+", default=["small_lab", "cluttered_office", "large_hall"])
    scene_seeds.add_arguments(ap, "tuning", 3, first=1000)
    ap.add_argument("--distance", type=float, default=0.65, help="part in front of the base centre, metres")
    ap.add_argument("--passes", type=int, default=4)
    ap.add_argument("--stand", type=float, default=1.2)
    ap.add_argument("--length", type=float, default=2.0)
    ap.add_argument("--speed", type=float, nargs="+", default=[0.25])
    ap.add_argument("--variants", nargs="*", default=list(VARIANTS), choices=VARIANTS)
    ap.add_argument("--json", type=pathlib.Path)
    args = ap.parse_args(argv)
    catalog, robot = load_catalog(), default_catalog().robot("youbot")
    print(f"command: python tools/fine_scan_study.py {' '.join(sys.argv[1:] if argv is None else argv)}".rstrip())
    t0 = time.time()
    runs = []
    for room in args.rooms:
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            t1 = time.time()
            try:
                r = scene_trials(room, seed, args.distance, args, catalog, robot)
            except InputError as exc:
                print(f"  {room} seed {seed}: left out: {exc}", file=sys.stderr)
                continue
            runs.append((room, seed, r))
            first = r[(args.speed[0], "first")]
            print(f"  {room} seed {seed}: first scan centre error "
                  f"{np.hypot(*first['centre']) * 100:.1f} cm ({time.time() - t1:.0f} s)", file=sys.stderr, flush=True)
    print("| speed | scan | trials | tag error median / p75 (cm) | centre median (cm) | correlation with the first |")
    print("|---|---|---|---|---|---|")
    for speed in args.speed:
        for v in ("first", *args.variants):
            tags, centres, a, b = [], [], [], []
            for _room, _seed, r in runs:
                x = r[(speed, v)]
                f = r[(speed, "first")]
                for e, d in x["err"].items():
                    tags.append(np.hypot(*d))
                    if v != "first":
                        a += list(f["err"][e])
                        b += list(d)
                centres.append(np.hypot(*x["centre"]))
            if not tags:
                continue
            corr = f"{np.corrcoef(a, b)[0, 1]:.2f}" if v != "first" and len(a) > 2 else "—"
            t = np.array(tags) * 100
            print(f"| {speed:g} m/s | {v} | {len(centres)} | {np.median(t):.1f} / {np.percentile(t, 75):.1f} | "
                  f"{np.median(centres) * 100:.1f} | {corr} |", flush=True)
    print(f"({time.time() - t0:.0f} s)")
    if args.json:
        rows = [{"room": room, "seed": seed, "runs": {f"{s}|{v}": x for (s, v), x in r.items()}}
                for room, seed, r in runs]
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
