#!/usr/bin/env python3
"""Which way to search when one pass alone read the part: the bearing from the robot to the focus
of that pass against the bearing to where the pass came nearest the focus (``multitrack``'s
``one_pass_focus``, what the proximity service sends as ``rfc.proximity`` v4 ``one_pass``).

Each scene is a fetch scene (``rfcompass.world.service.fetch_scene``: the robot 2–6 m from the
part ``table_leg_3`` as the room allows, the hand at rest); the informed planner's coarse scans
from the start, two passes and four (1.2 m out, 2 m long, 0.5 m/s), with the service's
``multitrack`` (the robot's references, ``parallel="one_sided"``). For every part tag that one
pass alone read well (left out, beyond the ghost radius) it prints the bearing error of the
focus and of the pass's nearest place, and their distance from the part's centre.

    python tools/one_pass_bearing.py                                   # small_lab, large_hall, seeds 101-116
    python tools/one_pass_bearing.py --rooms cluttered_office --seeds 101 131
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time

import numpy as np

from rfcompass.catalog.model import default_catalog
from rfcompass.core.errors import ConfigError, InputError
from rfcompass.proximity.methods.multitrack import MultiTrack, footprint_keep_out, robot_references
from rfcompass.tag_sensing import assemble_sweep
from rfcompass.world import World, load_catalog
from rfcompass.world.service import fetch_scene
from rfcompass.world.tracks import scan_plan

PART = "table_leg_3"


def _off(a: float) -> float:
    return abs(math.degrees(math.remainder(a, 2 * math.pi)))


def scene_rows(room: str, seed: int, catalog, robot, part) -> list[dict]:
    """One row per part tag that one pass alone read, for both coarse scans of the scene."""
    try:
        world = World(fetch_scene(room, seed, PART), catalog)
    except ConfigError:
        return []
    b2w = world.robot.base2world
    w2b = b2w.inverse()
    truth = {t.epc: w2b.apply(t.xyz[:2]) for t in world.tags()}
    pe = [t.epc for t in part.tags]
    centre = np.mean([truth[e] for e in pe], axis=0)
    to_part = math.atan2(centre[1], centre[0])
    rows = []
    for n in (2, 4):
        tracks = scan_plan(b2w, world.scene.room.size, n, 1.2, 2.0, speed=0.5)
        sweeps = [assemble_sweep(world.sar_pass(t, pass_id=f"p{i}")[0]) for i, t in enumerate(tracks)]
        refs = robot_references(robot, world.robot.hand_commanded)
        mt = MultiTrack(keep_out=footprint_keep_out(robot.footprint), parallel="one_sided", references=refs,
                        one_pass_bearing=math.radians(30.0))  # keeps the focus itself beside the nearest place
        read = [e for e in [*pe, *(t.epc for t in robot.tags)] if any(e in sw.epcs for sw in sweeps)]
        if not any(e in read for e in pe):
            continue
        try:
            mt.locate(sweeps, read, refs)
        except InputError:
            continue
        for e in pe:
            if e not in mt.one_pass_focus:
                continue
            focus, near = mt.one_pass[e][0], mt.one_pass_focus[e]
            rows.append({"room": room, "seed": seed, "passes": n, "distance": float(np.hypot(*centre)),
                         "focus_deg": _off(math.atan2(focus[1], focus[0]) - to_part),
                         "near_deg": _off(math.atan2(near[1], near[0]) - to_part),
                         "focus_m": float(np.linalg.norm(focus - centre)),
                         "near_m": float(np.linalg.norm(near - centre))})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rooms", nargs="+", default=["small_lab", "large_hall"])
    ap.add_argument("--seeds", nargs=2, type=int, default=[101, 117], metavar=("FIRST", "END"),
                    help="scene seeds FIRST..END-1 (default 101 117: tuning seeds)")
    a = ap.parse_args(argv)
    catalog = load_catalog()
    cat = default_catalog()
    robot, part = cat.robot("youbot"), cat.part(PART)
    t0 = time.monotonic()
    print(f"command: python tools/one_pass_bearing.py {' '.join(argv if argv is not None else sys.argv[1:])}")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    print()
    print("| room | tags read by one pass alone | bearing error to the focus median / p75 | "
          "to the pass's nearest place median / p75 | focus / nearest place from the part, median |")
    print("|---|---|---|---|---|")
    every = []
    for room in a.rooms:
        rows = [r for seed in range(*a.seeds) for r in scene_rows(room, seed, catalog, robot, part)]
        every += rows
        print(_row(room, rows), flush=True)
    if len(a.rooms) > 1:
        print(_row("all", every))
    print(f"\n{time.monotonic() - t0:.0f} s wall")
    return 0


def _row(label: str, rows: list[dict]) -> str:
    if not rows:
        return f"| {label} | 0 | — | — | — |"

    def q(k, p):
        return float(np.percentile([r[k] for r in rows], p))

    return (f"| {label} | {len(rows)} | {q('focus_deg', 50):.0f}° / {q('focus_deg', 75):.0f}° | "
            f"{q('near_deg', 50):.0f}° / {q('near_deg', 75):.0f}° | {q('focus_m', 50):.2f} / {q('near_m', 50):.2f} m |")


if __name__ == "__main__":
    raise SystemExit(main())
