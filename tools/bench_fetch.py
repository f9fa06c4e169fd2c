#!/usr/bin/env python3
"""The fetch task through the running services over a fixed scene set: success, first-attempt grasps,
robot time, wall time, error at the grasp, calibration of the uncertainty and "go" precision.

Scenes: seeds × rooms × line of sight or not (the paper's §6.1 board and chair), the robot 2–6 m
from ``table_leg_3`` (its two tags) as the room allows, the youBot's 7.5 cm gripper. Every task runs
through the services as separate processes (:class:`rfcompass.experiments.meshrun.ExperimentMesh`:
a fresh world, odometry, localization and planner per scene), with their defaults unless
``--profile`` / ``--set`` say otherwise. One line per scene on stderr, then a table per room and
setting and one over all, on stdout; ``--json FILE`` keeps every run.

    python tools/bench_fetch.py                         # the fixed set: seeds 2000-2009 x 3 rooms x LOS/NLOS
    python tools/bench_fetch.py --seeds 3 --rooms small_lab --settings los
    python tools/bench_fetch.py --profile paper         # the paper's chain, the baseline

Measures (each over the scenes of a row):

- **grasped**: the task ended with the part held; **first attempt**: held after one close of the gripper;
- **robot time**: the world's clock from the task request to its end (real time while the robots wait
  for the other stages, physical durations while they scan and move: :class:`rfcompass.world.clock.SimClock`),
  median and p90; **wall**: the task's wall time, median (meaningful with ``--jobs 1`` on a quiet machine);
- **error at the grasp**: centre (cm) and orientation (°) error of the estimate the last grasp used, median;
- **coverage 1σ / 2σ**: share of estimates near the part (planner positioning or grasping) whose true centre
  lies inside their 1σ / 2σ covariance ellipse (Gaussian: 39 % / 86 %);
- **go precision**: share of the grasp service's "go" decisions whose grasp held;
- **chance said / held**: over every close, the mean chance of holding that the grasp service gave its
  plan (``rfc.grasp`` ``probability``) and the share that held — the calibration of the grasp's own
  uncertainty, "go" or not;
- **path ratio**: base path over the straight line from start to end, mean / max;
- **where the robot time goes**: a second table, per setting, the median seconds per fetch spent on the
  reader robot's passes, its drives between them, the base's and the hand's moves, the grasps and waiting
  for the other stages, with each one's share of the robot time.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import pathlib
import sys
import tempfile
import threading

from rfcompass.experiments import seeds as scene_seeds
from rfcompass.experiments.fetching import HEADER, ROOMS, SETTINGS, TIME_HEADER, describe, row, run_scene, time_row
from rfcompass.experiments.meshrun import ExperimentMesh
from rfcompass.experiments.tables import cpu_model


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    scene_seeds.add_arguments(ap, "evaluation", 10)
    ap.add_argument("--rooms", nargs="+", default=list(ROOMS), choices=ROOMS)
    ap.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=SETTINGS)
    ap.add_argument("--part", default="table_leg_3")
    ap.add_argument("--gripper", default="youbot")
    ap.add_argument("--profile", default=None, help="settings profile of every service (default: the defaults)")
    ap.add_argument("--set", dest="overrides", metavar="SERVICE.KEY=VALUE", action="append", default=[])
    ap.add_argument("--timeout", type=float, default=600.0, help="wall seconds a task may take")
    ap.add_argument("--jobs", type=int, default=1, help="meshes run side by side (wall times then share the cores)")
    ap.add_argument("--json", type=pathlib.Path, help="write every run here")
    args = ap.parse_args()
    from rfcompass.experiments.report import _split

    overrides = _split(args.overrides)
    scenes = [(room, setting, seed) for room in args.rooms for setting in args.settings
              for seed in range(args.first_seed, args.first_seed + args.seeds)]
    print(f"command: python tools/bench_fetch.py {' '.join(sys.argv[1:])}".rstrip())
    print(f"machine: {cpu_model()}; {args.jobs} mesh(es) side by side; profile {args.profile or 'default'}; "
          f"{len(scenes)} scenes ({scene_seeds.describe(range(args.first_seed, args.first_seed + args.seeds))}), "
          f"part {args.part}, gripper {args.gripper}")
    results: dict[tuple, dict] = {}
    lock = threading.Lock()
    work = list(scenes)

    def worker(k: int) -> None:
        with tempfile.TemporaryDirectory(prefix="bench-fetch-") as tmp, \
                ExperimentMesh(pathlib.Path(tmp), overrides, log=lambda line: None, profile=args.profile) as em:
            while True:
                with lock:
                    if not work:
                        return
                    room, setting, seed = work.pop(0)
                r = run_scene(em, room, setting, seed, args.part, args.gripper, args.timeout)
                with lock:
                    results[(room, setting, seed)] = r
                    print(f"  {describe(r)}", file=sys.stderr, flush=True)

    with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
        for f in [pool.submit(worker, k) for k in range(args.jobs)]:
            f.result()
    print(HEADER)
    for room in args.rooms:
        for setting in args.settings:
            rs = [results[(room, setting, s)] for s in range(args.first_seed, args.first_seed + args.seeds)]
            print(row(f"{room} {setting.upper()}", rs))
    for setting in args.settings:
        rs = [results[k] for k in scenes if k[1] == setting]
        print(row(f"all {setting.upper()}", rs))
    print(row("all", [results[k] for k in scenes]))
    print()
    print("Where the robot time goes: median seconds per fetch (share of all the row's robot time)")
    print(TIME_HEADER)
    for setting in args.settings:
        print(time_row(f"all {setting.upper()}", [results[k] for k in scenes if k[1] == setting]))
    if args.json:
        args.json.write_text(json.dumps({f"{a}/{b}/{c}": v for (a, b, c), v in results.items()}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
