#!/usr/bin/env python3
"""End to end in process: world → sweeps → proximity → localization, the paper's Fig. 12/13 setting.

Each trial: a scene with the part within 25 cm of the hand (1, 2 or 4 part tags: table_leg_5 /
table_leg_1 / table_leg_6; 9 robot tags), the hand put at ``--moves`` positions over the part
(one SAR pass each, the base does not move), the proximity of every part tag to every robot tag
per pass, and one ``rfcompass localize`` problem fusing the moves. The only prior given to the
solver is a box of ±0.35 m around the hand (the part is known to be in reach).

    python tools/sensing_e2e.py                 # 3 rooms x LOS/NLOS x 4 seeds x 3 parts
    python tools/sensing_e2e.py --quick         # 1 room, 2 seeds
    python tools/sensing_e2e.py --tracks 4 --methods oracle multitrack coherence

``multitrack`` is given the robot's tag positions as references: the base tags and, with
``--references robot`` (default), the hand tags at the hand's pose of each move (the arm knows
it); ``--references base`` gives it the base tags only.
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
from rfcompass.core.errors import InfeasibleError, InputError, ProblemError
from rfcompass.core.frames import wrap_angle
from rfcompass.experiments import seeds as scene_seeds
from rfcompass.localization import Problem, localize
from rfcompass.proximity import proximity_matrix
from rfcompass.proximity.methods.multitrack import robot_references
from rfcompass.tag_sensing import assemble_sweep
from rfcompass.world import World, load_catalog, preset

PARTS = {"table_leg_5": 1, "table_leg_1": 2, "table_leg_6": 4}
PAPER = {"table_leg_5": (4.03, None), "table_leg_1": (2.76, 6.0), "table_leg_6": (1.28, 3.3)}
HANDS = [(0.55, 0.0, 0.0), (0.48, 0.10, 0.3), (0.62, -0.10, -0.3)]


def method_options(m: str, world: World, references: str) -> dict:
    """Options of a proximity method for this move: ``multitrack`` gets the robot's reference tags."""
    if m != "multitrack":
        return {}
    robot = default_catalog().robot(world.scene.robot)
    return {"references": robot_references(robot, world.robot.hand_commanded if references == "robot" else None)}


def trial(room: str, nlos: bool, seed: int, part: str, methods, n_moves: int, catalog: dict,
          n_tracks: int = 1, scene_tracks: int | None = None, hopping: bool = True, references: str = "robot",
          nlos_every_track: bool = False) -> dict:
    """Centre error (m) and orientation error (rad or None) per method, or an error string.

    The scene is built with ``scene_tracks`` tracks (default ``n_tracks``; the furniture is kept
    clear of all of them) and the first ``n_tracks`` are driven at every move.
    """
    world = World(preset(room, nlos=nlos, seed=seed, part=part, n_tracks=scene_tracks or n_tracks, hopping=hopping,
                         nlos_every_track=nlos_every_track), catalog)
    cat_part = catalog["parts"][part]
    obj_epc = [t["epc"] for t in cat_part["tags"]]
    ids = {t["epc"]: t["id"] for t in cat_part["tags"]}
    ids.update({t.epc: t.tag_id for t in world.robot.tags})
    rob_epc = [t.epc for t in world.robot.tags]
    moves = {m: [] for m in methods}
    for hx, hy, hyaw in HANDS[:n_moves]:
        world.robot.set_hand(hx, hy, hyaw)
        sw = [assemble_sweep(world.sar_pass(tr)[0]) for tr in range(n_tracks)]
        tags_base = world.robot.tag_positions_base()
        rt = [{"id": k, "xy": [float(v[0]), float(v[1])]} for k, v in tags_base.items()]
        truth = {t.epc: t.xyz[:2] for t in world.tags()}
        # a tag read too rarely in any sweep of this move is left out of the move (as in the service)
        seen = set.intersection(*(set(s.epcs) for s in sw))
        obj, rob = [e for e in obj_epc if e in seen], [e for e in rob_epc if e in seen]
        if not obj or len(rob) < 2:
            continue
        for m in methods:
            if m == "oracle":  # true distances: what the chain would give with perfect proximity
                prox = [{"object_tag": ids[o], "robot_tag": ids[r],
                         "distance": float(np.linalg.norm(truth[o] - truth[r]))} for o in obj_epc for r in rob_epc]
            else:
                try:
                    prox = proximity_matrix(sw, obj, rob, m, **method_options(m, world, references)).to_list(rename=ids)
                except InputError:  # the method cannot measure this move (a pair never read together, say)
                    continue
            moves[m].append({"pose": [0.0, 0.0, 0.0], "robot_tags": rt, "proximity": prox})
    # truth in the base frame (the base did not move)
    b2w = world.robot.base2world
    part_w = world.parts[part]
    w2b = b2w.inverse()
    true_xy = w2b.apply(part_w.translation)
    true_yaw = float(wrap_angle(part_w.yaw - b2w.yaw))
    hand = world.robot.hand_commanded  # what the robot knows of its hand
    out = {}
    if not moves[methods[0]]:
        return {m: "no move had the part's tags read often enough" for m in methods}
    for m in methods:
        if not moves[m]:
            out[m] = "no move this method could measure"
            continue
        line = {"id": f"{room}-{nlos}-{seed}-{part}", "robot_tags": moves[m][0]["robot_tags"],
                "object_tags": [{"id": t["id"], "xy": t["xy"]} for t in cat_part["tags"]],
                "bounds": {"frame": "last", "x": [hand.x - 0.35, hand.x + 0.35], "y": [hand.y - 0.35, hand.y + 0.35]},
                "moves": moves[m]}
        try:
            est = localize(Problem.from_json(line))
        except (InfeasibleError, ProblemError) as exc:
            out[m] = str(exc)
            continue
        err = math.hypot(est.x - true_xy[0], est.y - true_xy[1])
        yaw_err = None if est.yaw is None or len(cat_part["tags"]) < 2 else abs(float(wrap_angle(est.yaw - true_yaw)))
        out[m] = (err, yaw_err)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--rooms", nargs="+", default=["small_lab", "cluttered_office", "large_hall"])
    scene_seeds.add_arguments(ap, "evaluation", 4)
    ap.add_argument("--methods", nargs="+", default=["oracle", "sar_dtw", "coherence", "phase_along"],
                    help="proximity methods; 'oracle' uses the true distances (checks the rest of the chain)")
    ap.add_argument("--moves", type=int, default=3, choices=(1, 2, 3), help="hand positions fused (≤ 3)")
    ap.add_argument("--tracks", type=int, default=1, choices=(1, 2, 3, 4),
                    help="SAR tracks per move (2: at 90°; 3, 4: round the robot)")
    ap.add_argument("--scene-tracks", type=int, choices=(1, 2, 3, 4),
                    help="build the scenes with this many tracks (furniture clear of all), drive the first --tracks")
    ap.add_argument("--hopping", action=argparse.BooleanOptionalAction, default=True,
                    help="FCC hopping, as the world by default; --no-hopping: fixed 920 MHz")
    ap.add_argument("--references", default="robot", choices=("robot", "base"),
                    help="multitrack's references: base and hand tags (robot) or base tags only")
    ap.add_argument("--nlos-every-track", action="store_true", help="NLOS: a board before every track")
    args = ap.parse_args(argv)
    rooms = ["small_lab"] if args.quick else args.rooms
    seeds = scene_seeds.seeds("evaluation", 2 if args.quick else args.seeds, args.first_seed)
    catalog = load_catalog()
    t0 = time.time()
    res: dict = {}
    for nlos in (False, True):
        for part in PARTS:
            for room in rooms:
                for seed in seeds:
                    for m, r in trial(room, nlos, seed, part, args.methods, args.moves, catalog, args.tracks,
                                      args.scene_tracks, args.hopping, args.references,
                                      args.nlos_every_track).items():
                        res.setdefault((nlos, part, m), []).append(r)
    print(f"# end to end, rooms {', '.join(rooms)}, {scene_seeds.describe(seeds)}, {args.moves} hand positions fused, "
          f"{args.tracks} track(s) per move (scenes built with {args.scene_tracks or args.tracks}), "
          f"{'FCC hopping' if args.hopping else '920 MHz'}, references {args.references}"
          f"{', a board before every track' if args.nlos_every_track else ''}; "
          f"{platform.processor() or platform.machine()}, nproc {os.cpu_count()}, "
          f"python {platform.python_version()}, {time.time() - t0:.0f} s")
    print("| setting | part tags | method | centre median (cm) | paper | orientation median (°) | paper | failed |")
    print("|---|---|---|---|---|---|---|---|")
    for (nlos, part, m), rows in res.items():
        ok = [r for r in rows if not isinstance(r, str)]
        cen = np.median([r[0] for r in ok]) * 100 if ok else float("nan")
        yaws = [r[1] for r in ok if r[1] is not None]
        yaw = f"{np.degrees(np.median(yaws)):.1f}" if yaws else "–"
        pc, py = PAPER[part]
        print(f"| {'NLOS' if nlos else 'LOS'} | {PARTS[part]} ({part}) | {m} | {cen:.2f} | {pc} | {yaw} | "
              f"{py if py else '–'} | {len(rows) - len(ok)}/{len(rows)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
