"""The fetch task over a scene set, through the running services: what a user pays and gets.

Shared by ``tools/bench_fetch.py`` and ``rfcompass report``. Each scene is one task in a fresh world
(:meth:`rfcompass.experiments.meshrun.ExperimentMesh.run_task`); :func:`summarise` turns what the
evaluation side saw into the figures of one run, :func:`row` a set of runs into one table row:

- **grasped** / **first attempt**: the task ended with the part held / after one close of the gripper;
- **robot time**: the world's clock from the task request to its end (real time while the robots wait
  for the other stages, physical durations while they scan and move: :class:`rfcompass.world.clock.SimClock`),
  median and p90; **wall**: the task's wall time;
- **error at the grasp**: centre and orientation error of the estimate the last grasp was planned on;
- **coverage 1σ / 2σ**: share of the estimates near the part (planner positioning or grasping) whose true
  centre lies in their 1σ / 2σ ellipse (Gaussian: 39 % / 86 %, :mod:`rfcompass.experiments.calibration`);
- **go precision**: share of the grasp service's "go" decisions whose grasp held;
- **path ratio**: the base's path over the straight line from start to end;
- **where the robot time goes** (:func:`time_row`): the median seconds per fetch on the reader robot's
  passes, its drives between them, the base's moves, the hand's, the grasps, and waiting for the other
  stages (:func:`rfcompass.demo.watch.robot_costs`), each with its share of all the robot time of the row.
"""

from __future__ import annotations

import itertools
import math
import re
import statistics
import time
from collections.abc import Callable, Iterable

import numpy as np

from ..core.frames import concat, wrap_angle
from .calibration import coverage, mahalanobis2
from .meshrun import ExperimentMesh, TaskRun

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


_CHANCE = re.compile(r"holds with a chance of ([0-9.]+)%")


def said_chance(message: str) -> float | None:
    """The chance of holding a grasp plan's reason gave (``rfc.grasp`` ``probability``), or None."""
    m = _CHANCE.search(message)
    return float(m.group(1)) / 100.0 if m else None


def summarise(run: TaskRun, part: str) -> dict:
    states = run.states
    final = run.final or {}
    # the estimate each grasp was planned on: the last observation before each grasp result
    grasp_errors, last_obs = [], None
    gos, go_ok, forced = 0, 0, 0
    pending_go, chance, chances = None, None, []
    for s in states:
        if s["event"] == "observation":
            last_obs = s
        elif s["event"] == "grasp_plan":
            pending_go = s["message"].startswith("go:")
            gos += pending_go
            chance = said_chance(s["message"])
        elif s["event"] == "grasp_result":
            ok = s["message"] == "grasped"
            chances.append([chance, ok])  # the chance the plan of this close gave, and whether it held
            chance = None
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
        "robot_s": run.costs.get("robot_time_s"), "wall_s": run.seconds, "robot_by": run.costs.get("robot_time_by_s"),
        "passes": run.costs.get("passes"), "scans": run.costs.get("scans"), "reader_m": run.costs.get("reader_path_m"),
        "err_m": last[0] if last else None, "yaw_err": last[1] if last else None,
        "m2": [x[2] for x in near], "gos": gos, "go_ok": go_ok, "forced": forced,
        # every close: what the world said of it, and how far off the estimate it was planned on was
        "closes": [s["message"] for s in states if s["event"] == "grasp_result"],
        "close_errors_m": [None if x is None else x[0] for x in grasp_errors],
        "close_chances": chances,
        "ratio": path / straight if straight > 0.05 else None,
        # where the scans went: the phase each observation was made in (navigating: coarse scans)
        "scans_by_phase": {ph: sum(o["state"] == ph for o in run.observations)
                           for ph in ("navigating", "positioning", "grasping")},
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
    prec = f"{100 * sum(r['go_ok'] for r in rs) / gos:.0f} %" if gos else "—"  # no "go" said: nothing to count
    said = [(p, held) for r in rs for p, held in r.get("close_chances") or () if p is not None]
    chance = (f"{100 * statistics.mean(p for p, _ in said):.0f} % / {100 * statistics.mean(h for _, h in said):.0f} % "
              f"({len(said)})" if said else "—")
    ratios = [r["ratio"] for r in rs if r["ratio"] is not None]
    yaw = [math.degrees(r["yaw_err"]) for r in rs if r["yaw_err"] is not None]
    return (f"| {label} | {ok}/{n} ({100 * ok / n:.0f} %) | {first}/{n} ({100 * first / n:.0f} %) | "
            f"{pct([r['robot_s'] for r in rs], 50) / 60:.1f} / {pct([r['robot_s'] for r in rs], 90) / 60:.1f} min | "
            f"{pct([r['wall_s'] for r in rs], 50):.0f} s | {pct([r['passes'] for r in rs], 50):.0f} | "
            f"{pct([r['err_m'] for r in rs], 50) * 100:.2f} cm / {pct(yaw, 50):.1f}° | "
            f"{cov1:.0f} % / {cov2:.0f} % ({len(m2)}) | {prec} ({gos}) | {chance} | "
            f"{(statistics.mean(ratios) if ratios else float('nan')):.2f} / "
            f"{(max(ratios) if ratios else float('nan')):.2f} |")


TIME_PARTS = ("passes", "transit", "base", "hand", "grasp", "waiting")
TIME_HEADER = ("| scenes | passes | reader between passes | base moves | hand moves | grasps | waiting for the "
               "other stages |\n|---|---|---|---|---|---|---|")


def time_row(label: str, rs: list[dict]) -> str:
    """Where the robot time of ``rs`` went: per part, the median seconds per fetch and the share of
    all their robot time (fetches whose world did not say are left out)."""
    by = [r["robot_by"] for r in rs if r.get("robot_by")]
    total = sum(sum(b.values()) for b in by)
    cells = []
    for k in TIME_PARTS:
        v = [float(b.get(k, 0.0)) for b in by]
        cells.append(f"{np.median(v):.0f} s ({100 * sum(v) / total:.0f} %)" if by and total > 0 else "—")
    return f"| {label} ({len(by)}) | " + " | ".join(cells) + " |"


HEADER = ("| scenes | grasped | first attempt | robot time median / p90 | wall median | passes median | "
          "error at the grasp | coverage 1σ / 2σ (estimates) | go precision (gos) | chance said / held (closes) | "
          "path ratio mean / max |\n|---|---|---|---|---|---|---|---|---|---|---|")




def failed_run(reason: str, seconds: float) -> dict:
    """The figures of a scene whose task could not even run (the mesh broke, say)."""
    return {"ok": False, "reason": reason, "attempts": 0, "first": False, "robot_s": None, "wall_s": seconds,
            "passes": None, "scans": None, "reader_m": None, "err_m": None, "yaw_err": None, "m2": [], "gos": 0,
            "go_ok": 0, "forced": 0, "ratio": None, "robot_by": None, "close_chances": []}


def run_scene(em: ExperimentMesh, room: str, setting: str, seed: int, part: str = "table_leg_3",
              gripper: str = "youbot", timeout: float = 600.0, fetch: dict | None = None) -> dict:
    """One fetch in a fresh scene (the robot 2–6 m from the part as the room allows)."""
    world = {"room": room, "seed": seed, "part": part, "nlos": setting == "nlos", "distance": 0.0}
    t0 = time.monotonic()
    try:
        run = em.run_task(world=world, part=part, gripper=gripper, timeout=timeout, fetch=fetch,
                          label=f"{room}-{setting}-{seed}")
        return {"room": room, "setting": setting, "seed": seed, **summarise(run, part)}
    except Exception as exc:  # a scene that breaks the mesh is a failed fetch, reported
        return {"room": room, "setting": setting, "seed": seed,
                **failed_run(f"{type(exc).__name__}: {exc}", time.monotonic() - t0)}


def run_fetches(em: ExperimentMesh, scenes: Iterable[tuple[str, str, int]], progress: Callable[[str], None],
                **kw) -> list[dict]:
    out = []
    for room, setting, seed in scenes:
        r = run_scene(em, room, setting, seed, **kw)
        out.append(r)
        progress(describe(r))
    return out


def describe(r: dict) -> str:
    err = "" if r["err_m"] is None else f", error at grasp {r['err_m'] * 100:.1f} cm"
    rt = "" if r["robot_s"] is None else f"robot {r['robot_s'] / 60:.1f} min, "
    ph = r.get("scans_by_phase")
    where = "" if not ph else f" (navigating / positioning / grasping {'/'.join(str(v) for v in ph.values())})"
    return (f"{r['room']} {r['setting']} seed {r['seed']}: {'grasped' if r['ok'] else 'NOT grasped'} after "
            f"{r['attempts']} attempt(s), {rt}wall {r['wall_s']:.0f} s, {r['passes']} passes{where}{err} "
            f"({r['reason']})")
