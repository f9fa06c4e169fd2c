#!/usr/bin/env python3
"""Where the part tags land with ``multitrack``, against the scan's geometry and the part's distance
from the robot base.

Each trial: a preset scene (the youBot, the 2-tag part ``table_leg_3`` put ``--distances`` m in
front of the base centre, lateral offset within ±10 cm, any yaw; the hand over the part), one
scan of four passes round the robot (the world's ``scan`` plan, ``reader_stand`` m away,
``track_length`` m long), ``multitrack`` with the base tags and the hand tags as references. It
prints the error of the located part tags (the robot's own frame, against truth) and of the
part's centre and orientation taken from them, per scan geometry and distance.

    python tools/sensing_standoff.py                                  # 2 m / 1.2 m and 1.2 m / 2 m
    python tools/sensing_standoff.py --geometry 2.0x1.2 1.5x2.0 1.2x2.0 1.0x2.0 --distances 0.5
    python tools/sensing_standoff.py --no-body-scatterers             # without the base's own metal
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import platform
import sys
import time

import numpy as np

from rfcompass.catalog.model import default_catalog
from rfcompass.core.errors import InputError
from rfcompass.core.frames import Rigid2, wrap_angle
from rfcompass.experiments import seeds as scene_seeds
from rfcompass.proximity.methods.multitrack import MultiTrack, robot_references
from rfcompass.tag_sensing import assemble_sweep
from rfcompass.world import World, load_catalog, preset

PART = "table_leg_3"


def trial(room: str, seed: int, distance: float, stand: float, length: float, catalog: dict, robot,
          body_scatterers: bool = True) -> tuple[list[float], float, float] | str:
    """(tag errors m, centre error m, orientation error rad), or why the trial was left out."""
    try:
        scene = preset(room, seed=seed, part=PART, n_tracks=4, stand=stand, track_length=length)
    except InputError as exc:
        return str(exc)
    if not body_scatterers:
        scene = dataclasses.replace(scene, realism=dataclasses.replace(scene.realism, body_scatterers=False))
    world = World(scene, catalog)
    rng = np.random.default_rng([seed, int(distance * 1000), 5])
    b2w = world.robot.base2world
    lateral = float(rng.uniform(-0.1, 0.1))
    world.parts[PART] = Rigid2(*b2w.apply(np.array([distance, lateral])), b2w.yaw + float(rng.uniform(-np.pi, np.pi)))
    try:
        world.robot.set_hand(distance, lateral, 0.0)
    except InputError as exc:
        return str(exc)
    sweeps = [assemble_sweep(world.sar_pass(t)[0]) for t in range(len(scene.tracks))]
    epcs = [t["epc"] for t in catalog["parts"][PART]["tags"]]
    if not all(e in s.epcs for s in sweeps for e in epcs):
        return "a part tag was not read in every pass"
    pos, _ = MultiTrack().locate(sweeps, epcs, robot_references(robot, world.robot.hand_commanded))
    w2b = b2w.inverse()
    truth = {t.epc: w2b.apply(t.xyz[:2]) for t in world.tags()}
    errs = [float(np.linalg.norm(pos[e] - truth[e])) for e in epcs]
    d, td = pos[epcs[1]] - pos[epcs[0]], truth[epcs[1]] - truth[epcs[0]]
    centre = float(np.linalg.norm((pos[epcs[0]] + pos[epcs[1]] - truth[epcs[0]] - truth[epcs[1]]) / 2))
    yaw = abs(float(wrap_angle(2 * (math.atan2(d[1], d[0]) - math.atan2(td[1], td[0]))) / 2))
    return errs, centre, yaw


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--geometry", nargs="+", default=["2.0x1.2", "1.2x2.0"],
                    help="scan geometries STANDxLENGTH, metres (stand-off of the passes, their length)")
    ap.add_argument("--distances", type=float, nargs="+", default=[0.4, 0.5, 0.6, 0.7],
                    help="part centre in front of the base centre, metres")
    ap.add_argument("--rooms", nargs="+", default=["small_lab", "cluttered_office", "large_hall"])
    scene_seeds.add_arguments(ap, "tuning", 4)
    ap.add_argument("--no-body-scatterers", action="store_true", help="the robot base's own metal left out")
    args = ap.parse_args(argv)
    seeds = scene_seeds.seeds("tuning", args.seeds, args.first_seed)
    catalog = load_catalog()
    robot = default_catalog().robot("youbot")
    geoms = []
    for g in args.geometry:
        try:
            stand, length = (float(v) for v in g.lower().split("x"))
        except ValueError:
            ap.error(f"--geometry takes STANDxLENGTH in metres, e.g. 1.2x2.0, not {g!r}")
        geoms.append((stand, length))
    t0 = time.time()
    print(f"command: python tools/sensing_standoff.py {' '.join(sys.argv[1:] if argv is None else argv)}".rstrip())
    print(f"part {PART} (2 tags), rooms {', '.join(args.rooms)}, {scene_seeds.describe(seeds)}, four passes per scan"
          f"{', no body scatterers' if args.no_body_scatterers else ''}; "
          f"{platform.processor() or platform.machine()}, nproc {os.cpu_count()}, python {platform.python_version()}")
    print("| stand-off × length | part at | trials | tag error median / p75 (cm) | centre median (cm) "
          "| orientation median (°) | left out |")
    print("|---|---|---|---|---|---|---|")
    for stand, length in geoms:
        for dist in args.distances:
            tags, centres, yaws, out = [], [], [], 0
            for room in args.rooms:
                for seed in seeds:
                    r = trial(room, seed, dist, stand, length, catalog, robot, not args.no_body_scatterers)
                    if isinstance(r, str):
                        out += 1
                        print(f"  {room} seed {seed}: left out: {r}", file=sys.stderr)
                        continue
                    tags += r[0]
                    centres.append(r[1])
                    yaws.append(r[2])
            if not centres:
                print(f"| {stand:g} m × {length:g} m | {dist:g} m | 0 | – | – | – | {out} |")
                continue
            t = np.array(tags) * 100
            print(f"| {stand:g} m × {length:g} m | {dist:g} m | {len(centres)} | {np.median(t):.1f} / "
                  f"{np.percentile(t, 75):.1f} | {np.median(centres) * 100:.1f} | {np.degrees(np.median(yaws)):.1f} "
                  f"| {out} |", flush=True)
    print(f"({time.time() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
