#!/usr/bin/env python3
"""Comparison accuracy during navigation: the part 2–6 m from the robot, the world runner's scans.

Each scene is the world runner's fetch scene (:func:`rfcompass.world.service.fetch_scene`: a
preset room, the robot at its place, the part ``distance`` m away, any heading) and one scan as
the runner makes it while the robot is still far: the reader robot's passes follow the
manipulator (``--plan follow``: :func:`rfcompass.world.service.follow_tracks`, 1 or 2 tracks;
``--plan scan``: :func:`rfcompass.world.tracks.scan_plan`, 1 to 4). Every comparison "part tag k
is closer to robot tag i than to j" whose true gap is at least G (10 / 20 / 40 cm) counts right
when the method orders it the same way. For ``multitrack``, which places the tags, also the
median error of the part centre's bearing and position seen from the robot (the planner drives by
the bearing).

    python tools/sensing_navigation.py --quick
    python tools/sensing_navigation.py --tracks 2 --plan follow
    python tools/sensing_navigation.py --tracks 4 --plan scan --methods multitrack phase_along
    python tools/sensing_navigation.py --tracks 4 --plan scan --no-body-scatterers   # ablation

``--no-body-scatterers`` removes the four point scatterers of the manipulator's metal base from
the simulation (an ablation: how much of the error the robot's own body causes).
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
from rfcompass.core.errors import ConfigError, InputError
from rfcompass.experiments.tables import cpu_model
from rfcompass.proximity import proximity_matrix
from rfcompass.proximity.methods.multitrack import MultiTrack, robot_references
from rfcompass.tag_sensing import assemble_sweep
from rfcompass.world import World, scan_plan
from rfcompass.world.service import fetch_scene, follow_tracks

GAPS = (0.10, 0.20, 0.40)
METHODS = ("sar_dtw", "coherence", "phase_along", "multitrack")


def comparisons(dist_true: np.ndarray, dist_meas: np.ndarray, gap: float) -> tuple[int, int]:
    """(right, total) over all (k, i<j) with true gap >= ``gap``; ties in the measure count wrong."""
    iu, ju = np.triu_indices(dist_true.shape[1], 1)
    dt = dist_true[:, iu] - dist_true[:, ju]
    dm = dist_meas[:, iu] - dist_meas[:, ju]
    sel = np.abs(dt) >= gap
    return int((np.sign(dt[sel]) == np.sign(dm[sel])).sum()), int(sel.sum())


def scene_sweeps(room: str, seed: int, distance: float, n_tracks: int, plan: str, part: str, hopping: bool,
                 body_scatterers: bool = True):
    """World, sweeps of one scan with their tracks, part and robot EPCs read in all of them, and a
    reason string when the scene cannot be used (else empty)."""
    cat = default_catalog()
    scene = fetch_scene(room, seed, part, distance, hopping=hopping)
    if not body_scatterers:
        scene = dataclasses.replace(scene, body_scatterers=False)
    world = World(scene, catalog=cat.to_file_dict())
    b2w = world.robot.base2world
    tracks = (follow_tracks(b2w, scene.room.size, n_tracks) if plan == "follow"
              else scan_plan(b2w, scene.room.size, n_tracks))
    sweeps, driven = [], []
    for i, tr in enumerate(tracks):
        try:
            sweeps.append(assemble_sweep(world.sar_pass(tr, pass_id=f"nav{i}")[0]))
            driven.append(tr)
        except InputError:
            continue
    if not sweeps:
        return world, [], [], [], [], "no pass read any tag often enough"
    common = set(sweeps[0].epcs).intersection(*(s.epcs for s in sweeps[1:]))
    obj = [t.epc for t in cat.part(part).tags if t.epc in common]
    rob = [t.epc for t in cat.robot(scene.robot).tags if t.epc in common]
    if not obj or len(rob) < 3:
        return world, sweeps, driven, obj, rob, f"part tags read in every pass: {len(obj)}, robot tags: {len(rob)}"
    return world, sweeps, driven, obj, rob, ""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small_lab, distances 2 and 3 m, 2 seeds")
    ap.add_argument("--rooms", nargs="+", default=["small_lab", "cluttered_office", "large_hall"])
    ap.add_argument("--distances", type=float, nargs="+", default=[2.0, 3.0, 4.0, 5.0, 6.0])
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--methods", nargs="+", default=list(METHODS))
    ap.add_argument("--tracks", type=int, default=2, choices=(1, 2, 3, 4))
    ap.add_argument("--plan", default="follow", choices=("follow", "scan"),
                    help="follow: the world runner's follow_tracks (1-2); scan: world.tracks.scan_plan (1-4)")
    ap.add_argument("--part", default="table_leg_3", help="the fetch task's part (2 tags)")
    ap.add_argument("--hopping", action=argparse.BooleanOptionalAction, default=True,
                    help="FCC hopping, as the world by default; --no-hopping: fixed 920 MHz")
    ap.add_argument("--no-body-scatterers", action="store_true",
                    help="ablation: the manipulator's metal base does not scatter")
    args = ap.parse_args(argv)
    if args.plan == "follow" and args.tracks > 2:
        ap.error("--plan follow makes 1 or 2 passes; use --plan scan for 3 or 4")
    rooms = ["small_lab"] if args.quick else args.rooms
    dists = [2.0, 3.0] if args.quick else args.distances
    seeds = range(2 if args.quick else args.seeds)
    cat = default_catalog()
    t0 = time.time()
    tot: dict = {}
    bearing: dict = {}
    calib: dict = {}
    skipped: dict = {}
    for dist in dists:
        for room in rooms:
            for seed in seeds:
                try:
                    world, sweeps, driven, obj, rob, why = scene_sweeps(
                        room, seed, dist, args.tracks, args.plan, args.part, args.hopping, not args.no_body_scatterers)
                except ConfigError:
                    skipped[dist] = skipped.get(dist, 0) + 1  # the room has no spot that far
                    continue
                if why:
                    skipped[dist] = skipped.get(dist, 0) + 1
                    continue
                truth = {t.epc: t.xyz[:2] for t in world.tags()}
                po, pr = np.array([truth[e] for e in obj]), np.array([truth[e] for e in rob])
                dt = np.linalg.norm(po[:, None] - pr[None], axis=2)
                robot = cat.robot(world.scene.robot)
                refs = robot_references(robot, world.robot.hand2base)
                for m in args.methods:
                    if m == "multitrack":
                        mt = MultiTrack(references=refs)
                        pos, poses = mt.locate(sweeps, obj + rob)
                        dm = mt.distances(pos, poses, obj, rob)
                    else:
                        dm = proximity_matrix(sweeps, obj, rob, m).distance
                    for g in GAPS:
                        r, n = comparisons(dt, dm, g)
                        acc = tot.setdefault((m, dist, g), [0, 0])
                        acc[0] += r
                        acc[1] += n
                    if m == "multitrack":
                        b2w = world.robot.base2world
                        for tr, pose in zip(driven, poses, strict=True):
                            calib.setdefault(dist, []).append(
                                abs(math.remainder(tr.heading - b2w.yaw - pose.heading, 2 * math.pi)))
                    if m == "multitrack" and len(sweeps) >= 2:
                        c_est = np.mean([pos[e] for e in obj], axis=0)
                        w2b = world.robot.base2world.inverse()
                        c_true = w2b.apply(np.mean([truth[e] for e in obj], axis=0))
                        err = abs(math.remainder(math.atan2(c_est[1], c_est[0]) - math.atan2(c_true[1], c_true[0]),
                                                 2 * math.pi))
                        bearing.setdefault(dist, []).append((err, float(np.linalg.norm(c_est - c_true))))
    print(f"# navigation: part {args.part} {', '.join(f'{d:g}' for d in dists)} m from the robot, rooms "
          f"{', '.join(rooms)}, seeds 0..{len(seeds) - 1}, {args.tracks} pass(es) ({args.plan}), "
          f"{'FCC hopping' if args.hopping else '920 MHz'}"
          f"{', no body scatterers (ablation)' if args.no_body_scatterers else ''}; {cpu_model()}, "
          f"nproc {os.cpu_count()}, python {platform.python_version()}, {time.time() - t0:.0f} s")
    if skipped:
        print("# scenes left out (room too small for the distance, or the part not read in every pass): "
              + ", ".join(f"{d:g} m: {n}" for d, n in sorted(skipped.items())))
    for g in GAPS:
        print(f"\ngap >= {g * 100:.0f} cm")
        print("| method | " + " | ".join(f"{d:g} m" for d in dists) + " | all |")
        print("|---" * (len(dists) + 2) + "|")
        for m in args.methods:
            cells = []
            for d in dists:
                r, n = tot.get((m, d, g), (0, 0))
                cells.append(f"{r / n:.0%} ({n})" if n else "–")
            r = sum(tot.get((m, d, g), (0, 0))[0] for d in dists)
            n = sum(tot.get((m, d, g), (0, 0))[1] for d in dists)
            cells.append(f"{r / n:.1%}" if n else "–")
            print(f"| {m} | " + " | ".join(cells) + " |")
    if bearing:
        print("\nmultitrack, part centre (mean of its tags) seen from the robot centre: median bearing error / "
              "median position error")
        print("| " + " | ".join(f"{d:g} m" for d in dists if d in bearing) + " |")
        print("|---" * len(bearing) + "|")
        print("| " + " | ".join(f"{np.degrees(np.median([b for b, _ in bearing[d]])):.1f}° / "
                                f"{np.median([p for _, p in bearing[d]]) * 100:.0f} cm" for d in dists if d in bearing)
              + " |")
        print("\nmultitrack, calibrated heading of each pass against the driven track: median / max error")
        print("| " + " | ".join(f"{d:g} m" for d in dists if d in calib) + " |")
        print("|---" * len(calib) + "|")
        print("| " + " | ".join(f"{np.degrees(np.median(calib[d])):.1f}° / {np.degrees(np.max(calib[d])):.1f}°"
                                for d in dists if d in calib) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
