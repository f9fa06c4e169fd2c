#!/usr/bin/env python3
"""The fetch task without the transport: success rate, steps and path ratio over many seeds.

Runs the same pieces the services run — the simulated world (with the world runner's reader
placement and grasp outcome), sweeps, proximity, the localization window of moves, the grasp
decision and :class:`rfcompass.planner.fetch.FetchTask` — in one process, so that many scenes
can be tried in minutes. Prints one row per setting: grasped / tried, median steps and scans,
median path ratio (base path over the straight line, Fig. 10's measure), median error of the
last estimate.

    python tools/bench_mesh_fetch.py --seeds 10
    python tools/bench_mesh_fetch.py --methods sar_dtw phase_along --tracks 1 2 --distance 2 4
    python tools/bench_mesh_fetch.py --methods multitrack --plan scan --tracks 4

``--plan`` places the passes of a scan as the world runner's ``track_plan`` does: ``follow``
(:func:`rfcompass.world.service.follow_tracks`, 1–2 tracks) or ``scan``
(:func:`rfcompass.world.tracks.scan_plan`, 1–4 tracks round the robot). ``multitrack`` gets the
robot's references as the proximity service gives them: base tags and hand tags at the current
hand pose; a scan it cannot calibrate gives no observation, as in the services.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import math
import statistics
import sys
import time

import numpy as np

from rfcompass.catalog.model import default_catalog
from rfcompass.core.errors import InfeasibleError, InputError
from rfcompass.core.frames import Rigid2, concat
from rfcompass.experiments import seeds as scene_seeds
from rfcompass.grasp.model import GraspModel, plan_grasp
from rfcompass.localization import LocalizeSettings, Problem, localize
from rfcompass.localization.service import MoveRecord, problem_dict, window
from rfcompass.planner.fetch import (
    CloseGripper,
    Estimate,
    FetchTask,
    Finish,
    MoveBase,
    MoveHand,
    Observation,
    PlanGrasp,
    PlannerSettings,
    Scan,
)
from rfcompass.proximity import get_method, proximity_matrix
from rfcompass.proximity.methods.multitrack import robot_references
from rfcompass.tag_sensing import SweepConfig, assemble_sweep
from rfcompass.world import World
from rfcompass.world.service import MAX_TRACKS, fetch_scene, follow_tracks
from rfcompass.world.tracks import scan_plan


def run_one(seed, distance, method, tracks, gripper, room, max_scans, plan="follow", stand=2.0, length=1.2,
            estimator="comparisons"):
    cat = default_catalog()
    rob, part = cat.robot("youbot"), cat.part("table_leg_3")
    scene = fetch_scene(room, seed, part.name, distance)
    world = World(scene, catalog=cat.to_file_dict())
    rng = np.random.default_rng([seed, 31])
    grip = cat.gripper(gripper)
    model = GraspModel(part.width, part.length, grip.aperture)
    m = None if method == "multitrack" else get_method(method)
    task = FetchTask(rob, part, grip, PlannerSettings(max_scans=max_scans))
    engine = LocalizeSettings(estimator=estimator)
    moves: list[MoveRecord] = []
    start = world.robot.base2world
    base_path = 0.0
    last_err = None
    action = task.start()
    n_scan = 0
    n_uncal = 0
    while not isinstance(action, Finish):
        if isinstance(action, Scan):
            n_scan += 1
            if plan == "scan":
                trs = scan_plan(world.robot.base2world, scene.room.size, tracks, stand, length)
            else:
                trs = follow_tracks(world.robot.base2world, scene.room.size, tracks, stand, length)
            sweeps = []
            for i, tr in enumerate(trs):
                p, _ = world.sar_pass(tr, pass_id=f"s{n_scan}.{i}")
                with contextlib.suppress(InputError):
                    sweeps.append(assemble_sweep(p, SweepConfig()))
            est, prox = None, {}
            if sweeps:
                common = set(sweeps[0].epcs).intersection(*(s.epcs for s in sweeps[1:]))
                pe = [t.epc for t in part.tags if t.epc in common]
                re_ = [t.epc for t in rob.tags if t.epc in common]
                pm = None
                if pe and len(re_) >= 2:
                    mm = m or get_method("multitrack", references=robot_references(rob, world.robot.hand_commanded))
                    try:
                        pm = proximity_matrix(sweeps, pe, re_, method=mm)
                    except InputError:  # multitrack: a pass read < 3 references; the service refuses it
                        n_uncal += 1
                if pm is not None:
                    ids = {t.epc: t.id for t in (*part.tags, *rob.tags)}
                    plist = [{"object_tag": ids[o], "robot_tag": ids[r], "distance": float(pm.distance[i, j])}
                             for i, o in enumerate(pe) for j, r in enumerate(re_)]
                    prox = {(d["object_tag"], d["robot_tag"]): d["distance"] for d in plist}
                    moves.append(MoveRecord(f"s{n_scan}", n_scan, world.robot.odometry, world.robot.travelled,
                                            rob.tag_positions(world.robot.hand_commanded), plist))
                    moves[:] = window(moves, 3, 2.0)
                    try:
                        pd = problem_dict(moves[-1].robot_tags, part.tag_positions(), moves, "x")
                        e = localize(Problem.from_json(pd), engine)
                        est = Estimate(e.x, e.y, e.yaw, np.asarray(e.cov))
                        true = concat(world.parts[part.name], world.robot.base2world.inverse())
                        last_err = math.hypot(e.x - true.x, e.y - true.y)
                    except InfeasibleError:
                        est = None
            action = task.on_observation(Observation(est, prox, world.robot.hand_commanded))
        elif isinstance(action, MoveBase):
            t = action.target
            goal = concat(t, world.robot.base2world)
            half = 0.29
            size = scene.room.size
            if half <= goal.x <= size[0] - half and half <= goal.y <= size[1] - half:
                before = world.robot.base2world
                world.robot.move_relative(t.x, t.y, t.yaw)
                after = world.robot.base2world
                base_path += math.hypot(after.x - before.x, after.y - before.y)
                action = task.on_motion_done(True)
            else:
                action = task.on_motion_done(False, "would leave the room")
        elif isinstance(action, MoveHand):
            try:
                world.robot.set_hand(action.target.x, action.target.y, action.target.yaw)
                action = task.on_motion_done(True)
            except InputError as exc:
                action = task.on_motion_done(False, str(exc))
        elif isinstance(action, PlanGrasp):
            e = action.estimate
            g = plan_grasp(model, e.x, e.y, e.yaw, e.cov, arm_mount=rob.arm_mount, reach=rob.arm_reach)
            action = task.on_grasp_plan(g.decision, g.hand)
        elif isinstance(action, CloseGripper):
            try:
                world.robot.set_hand(action.hand.x, action.hand.y, action.hand.yaw)
            except InputError:
                action = task.on_grasp_result(False)
                continue
            ok = model.succeeds(world.robot.hand2base,
                                concat(world.parts[part.name], world.robot.base2world.inverse()))
            if not ok:
                p2w = world.parts[part.name]
                d = rng.normal(0, 1, 3) * [0.01, 0.01, math.radians(3)]
                world.parts[part.name] = Rigid2(p2w.x + d[0], p2w.y + d[1], p2w.yaw + d[2])
            action = task.on_grasp_result(ok)
    end = world.robot.base2world
    straight = math.hypot(end.x - start.x, end.y - start.y)
    return {"ok": action.success, "steps": task.step, "scans": task.scans, "attempts": task.attempts,
            "ratio": base_path / straight if straight > 0.05 else None, "err": last_err, "reason": action.reason,
            "uncalibrated": n_uncal}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    scene_seeds.add_arguments(ap, "evaluation", 6)
    ap.add_argument("--distance", type=float, nargs="+", default=[2.0])
    ap.add_argument("--methods", nargs="+", default=["sar_dtw", "phase_along"])
    ap.add_argument("--tracks", type=int, nargs="+", default=[2], help="passes per scan (follow 1-2, scan 1-4)")
    ap.add_argument("--plan", nargs="+", default=["follow"], choices=sorted(MAX_TRACKS),
                    help="where the passes go (the world runner's track_plan)")
    ap.add_argument("--grippers", nargs="+", default=["youbot", "gripper_100"])
    ap.add_argument("--room", default="small_lab")
    ap.add_argument("--max-scans", type=int, default=60)
    ap.add_argument("--stand", type=float, default=2.0, help="stand-off of the passes, m (world reader_stand)")
    ap.add_argument("--estimator", default="comparisons", choices=("comparisons", "ranges"),
                    help="localization estimator (engine setting)")
    ap.add_argument("--length", type=float, default=1.2, help="length of a pass, metres (world track_length)")
    args = ap.parse_args()
    seeds = scene_seeds.seeds("evaluation", args.seeds, args.first_seed)
    print(f"command: python tools/bench_mesh_fetch.py {' '.join(sys.argv[1:])}".rstrip())
    print(f"room {args.room}, part table_leg_3 (2 tags), {scene_seeds.describe(seeds)}, "
          f"passes {args.length:g} m long, {args.stand:g} m from the robot, estimator {args.estimator}")
    for plan, tracks in itertools.product(args.plan, args.tracks):
        if not 1 <= tracks <= MAX_TRACKS[plan]:
            ap.error(f"--plan {plan} takes 1 to {MAX_TRACKS[plan]} tracks, not {tracks}")
    print("| method | plan | tracks | gripper | start | grasped | steps | scans | attempts | path ratio | last error "
          "| uncalibrated scans |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for method, plan, tracks, gripper, dist in itertools.product(args.methods, args.plan, args.tracks, args.grippers,
                                                                 args.distance):
        rows = []
        t0 = time.perf_counter()
        for seed in seeds:
            t1 = time.perf_counter()
            rows.append(run_one(seed, dist, method, tracks, gripper, args.room, args.max_scans, plan, args.stand,
                                args.length, args.estimator))
            r = rows[-1]
            print(f"  seed {seed}: {'grasped' if r['ok'] else 'not grasped'}, {r['steps']} steps, "
                  f"{r['scans']} scans, path ratio {r['ratio'] or float('nan'):.2f}, last error "
                  f"{(r['err'] if r['err'] is not None else float('nan')) * 100:.1f} cm, "
                  f"{time.perf_counter() - t1:.0f} s ({r['reason']})", file=sys.stderr, flush=True)
        ok = sum(r["ok"] for r in rows)

        def med(key, rs=rows):
            vals = [r[key] for r in rs if r[key] is not None]
            return statistics.median(vals) if vals else float("nan")

        print(f"| {method} | {plan} | {tracks} | {gripper} | {dist:.1f} m | {ok}/{len(rows)} | {med('steps'):.0f} | "
              f"{med('scans'):.0f} | {med('attempts'):.0f} | {med('ratio'):.2f} | {med('err') * 100:.1f} cm | "
              f"{sum(r['uncalibrated'] for r in rows)} |  ({time.perf_counter() - t0:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
