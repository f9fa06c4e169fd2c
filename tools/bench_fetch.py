#!/usr/bin/env python3
"""The fetch task through the running services over a fixed scene set: success, first-attempt grasps,
robot time, wall time, error at the grasp, calibration of the uncertainty and "go" precision.

Scenes: seeds × rooms × line of sight or not (the paper's §6.1 board and chair), the robot 2–6 m
from ``table_leg_3`` (its two tags) as the room allows, the youBot's 7.5 cm gripper. Every task runs
through the services as separate processes (:class:`rfcompass.experiments.meshrun.ExperimentMesh`:
a fresh world, odometry, localization and planner per scene), with their defaults unless
``--profile`` / ``--set`` say otherwise. One line per scene on stderr, then a table per room and
setting and one over all, on stdout; ``--json FILE`` keeps every run.

    python tools/bench_fetch.py                         # the fixed set: seeds 0-9 x 3 rooms x LOS/NLOS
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
- **path ratio**: base path over the straight line from start to end, mean / max.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import itertools
import json
import math
import pathlib
import statistics
import sys
import tempfile
import threading
import time

import numpy as np

from rfcompass.core.frames import concat, wrap_angle
from rfcompass.experiments.calibration import coverage, mahalanobis2
from rfcompass.experiments.meshrun import ExperimentMesh, TaskRun
from rfcompass.experiments.tables import cpu_model

ROOMS = ("small_lab", "cluttered_office", "large_hall")
SETTINGS = ("los", "nlos")


def truth_at(run: TaskRun, body: str, stamp_ns: int):
    samples = run.truth.get(body, [])
    best = None
    for t, pose in samples:
        if t <= stamp_ns:
            best = pose
    return best or (samples[0][1] if samples else None)


def error_of(run: TaskRun, state: dict, part: str) -> tuple[float, float | None, float | None] | None:
    """(centre error m, orientation error rad, Mahalanobis d² of the centre) of one task state's estimate."""
    e = state.get("estimate")
    if not e or state.get("scan_stamp_ns") is None:
        return None
    base = truth_at(run, "youbot", state["scan_stamp_ns"])
    prt = truth_at(run, part, state["scan_stamp_ns"])
    if base is None or prt is None:
        return None
    true = concat(prt, base.inverse())
    d = np.array([e["x"] - true.x, e["y"] - true.y])
    yerr = None if e["yaw"] is None else abs(float(wrap_angle(2 * (e["yaw"] - true.yaw)) / 2))
    m2 = mahalanobis2(d, np.asarray(e["uncertainty"]["covariance"], float)[:2, :2])
    return float(np.hypot(*d)), yerr, m2


def summarise(run: TaskRun, part: str) -> dict:
    states = run.states
    final = run.final or {}
    # the estimate each grasp was planned on: the last observation before each grasp result
    grasp_errors, last_obs = [], None
    gos, go_ok, forced = 0, 0, 0
    pending_go = None
    for s in states:
        if s["event"] == "observation":
            last_obs = s
        elif s["event"] == "grasp_plan":
            pending_go = s["message"].startswith("go:")
            gos += pending_go
        elif s["event"] == "grasp_result":
            ok = s["message"] == "grasped"
            if pending_go:
                go_ok += ok
            else:
                forced += 1
            pending_go = None
            if last_obs is not None:
                grasp_errors.append(error_of(run, last_obs, part))
    near = [error_of(run, s, part) for s in run.observations if s["state"] in ("positioning", "grasping")]
    near = [x for x in near if x is not None and x[2] is not None]
    base = run.poses("youbot")
    path = sum(math.hypot(b.x - a.x, b.y - a.y) for a, b in itertools.pairwise(base))
    straight = math.hypot(base[-1].x - base[0].x, base[-1].y - base[0].y) if base else 0.0
    last = grasp_errors[-1] if grasp_errors and grasp_errors[-1] is not None else None
    return {
        "ok": run.ok, "reason": run.reason, "attempts": final.get("attempts", 0),
        "first": bool(run.ok and final.get("attempts") == 1),
        "robot_s": run.costs.get("robot_time_s"), "wall_s": run.seconds,
        "passes": run.costs.get("passes"), "scans": run.costs.get("scans"), "reader_m": run.costs.get("reader_path_m"),
        "err_m": last[0] if last else None, "yaw_err": last[1] if last else None,
        "m2": [x[2] for x in near], "gos": gos, "go_ok": go_ok, "forced": forced,
        "ratio": path / straight if straight > 0.05 else None,
    }


def pct(vals, q):
    vals = [v for v in vals if v is not None]
    return float(np.percentile(vals, q)) if vals else float("nan")


def row(label: str, rs: list[dict]) -> str:
    n = len(rs)
    ok = sum(r["ok"] for r in rs)
    first = sum(r["first"] for r in rs)
    m2 = [v for r in rs for v in r["m2"]]
    cov1, cov2 = (100 * c for c in coverage(m2))
    gos = sum(r["gos"] for r in rs)
    prec = 100 * sum(r["go_ok"] for r in rs) / gos if gos else float("nan")
    ratios = [r["ratio"] for r in rs if r["ratio"] is not None]
    yaw = [math.degrees(r["yaw_err"]) for r in rs if r["yaw_err"] is not None]
    return (f"| {label} | {ok}/{n} ({100 * ok / n:.0f} %) | {first}/{n} ({100 * first / n:.0f} %) | "
            f"{pct([r['robot_s'] for r in rs], 50) / 60:.1f} / {pct([r['robot_s'] for r in rs], 90) / 60:.1f} min | "
            f"{pct([r['wall_s'] for r in rs], 50):.0f} s | {pct([r['passes'] for r in rs], 50):.0f} | "
            f"{pct([r['err_m'] for r in rs], 50) * 100:.2f} cm / {pct(yaw, 50):.1f}° | "
            f"{cov1:.0f} % / {cov2:.0f} % ({len(m2)}) | {prec:.0f} % ({gos}) | "
            f"{(statistics.mean(ratios) if ratios else float('nan')):.2f} / "
            f"{(max(ratios) if ratios else float('nan')):.2f} |")


HEADER = ("| scenes | grasped | first attempt | robot time median / p90 | wall median | passes median | "
          "error at the grasp | coverage 1σ / 2σ (estimates) | go precision (gos) | path ratio mean / max |\n"
          "|---|---|---|---|---|---|---|---|---|---|")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10, help="seeds per room and setting (default 10)")
    ap.add_argument("--first-seed", type=int, default=0, help="first seed (default 0: the fixed evaluation set)")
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
          f"{len(scenes)} scenes, part {args.part}, gripper {args.gripper}")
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
                world = {"room": room, "seed": seed, "part": args.part, "nlos": setting == "nlos", "distance": 0.0}
                t0 = time.monotonic()
                try:
                    run = em.run_task(world=world, part=args.part, gripper=args.gripper, timeout=args.timeout,
                                      label=f"{room}-{setting}-{seed}")
                    r = summarise(run, args.part)
                except Exception as exc:  # a scene that breaks the mesh is a failed fetch, reported
                    r = {"ok": False, "reason": f"{type(exc).__name__}: {exc}", "attempts": 0, "first": False,
                         "robot_s": None, "wall_s": time.monotonic() - t0, "passes": None, "scans": None,
                         "reader_m": None, "err_m": None, "yaw_err": None, "m2": [], "gos": 0, "go_ok": 0,
                         "forced": 0, "ratio": None}
                with lock:
                    results[(room, setting, seed)] = r
                    err = "" if r["err_m"] is None else f", error at grasp {r['err_m'] * 100:.1f} cm"
                    rt = "" if r["robot_s"] is None else f"robot {r['robot_s'] / 60:.1f} min, "
                    print(f"  {room} {setting} seed {seed}: {'grasped' if r['ok'] else 'NOT grasped'} after "
                          f"{r['attempts']} attempt(s), {rt}wall {r['wall_s']:.0f} s, {r['passes']} passes{err} "
                          f"({r['reason']})", file=sys.stderr, flush=True)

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
    if args.json:
        args.json.write_text(json.dumps({f"{a}/{b}/{c}": v for (a, b, c), v in results.items()}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
