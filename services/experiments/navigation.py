"""Navigation through the running services, LOS and NLOS, RF-Compass beside a motion-capture oracle (§6.1).

Each run: a fetch scene in the room (the robot 2–6 m from ``table_leg_3``, 2 part tags, as the
paper), the planner in ``navigate`` mode (it ends once the part is in reach, §4.2.B), driven by
``localization`` (RF-Compass) or by ``mocap`` (the VICON baseline) on the same seeds, so both
start from the same places. The evaluation reads the base's true path from
``{prefix}/sim/truth/**`` and reports, as Fig. 10/11, the path length over the straight line from
the start to where the base stopped; it also checks, with the truth, that the part is then
really within the arm's reach (the planner's reach test uses measured proximity and can be
wrong).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass

import numpy as np

from ..catalog.model import Robot, default_catalog
from ..core.frames import Rigid2, concat
from ..demo.watch import path_length
from ..planner.fetch import PlannerSettings
from ..world.service import SceneSettings
from .meshrun import ExperimentMesh
from .tables import markdown_table, plot_cdfs

PART = "table_leg_3"
PAPER_NAV = {"los": {"mean": 1.06, "max": 1.16}, "nlos": {"mean": 1.05, "max": 1.12}}
SYSTEMS = {"rf-compass": "localization", "mocap": "mocap"}


@dataclass
class NavRun:
    """One navigation run.

    Attributes
    ----------
    setting, system : str
        ``los``/``nlos``; ``rf-compass``/``mocap``.
    seed : int
    ok : bool
        The planner ended the task saying the part is in reach.
    reason : str
    start_distance : float or None
        Base centre to part centre at the start, metres (truth).
    path, straight : float
        Base path and straight line from its start to its end, metres (truth).
    ratio : float or None
        ``path / straight`` (None when the base moved less than 5 cm).
    end_reach : float or None
        Arm mount to part centre where the base stopped, metres (truth).
    reached : bool
        ``end_reach`` within the arm's reach.
    steps, scans : int
    seconds : float
    """

    setting: str
    system: str
    seed: int
    ok: bool
    reason: str
    start_distance: float | None
    path: float
    straight: float
    ratio: float | None
    end_reach: float | None
    reached: bool
    steps: int
    scans: int
    seconds: float


def nav_metrics(base_poses: list[Rigid2], part2world: Rigid2 | None, robot: Robot) -> dict:
    """Path, straight line, ratio and the true reach test at the end, from the base's true poses."""
    if not base_poses:
        return {"start_distance": None, "path": 0.0, "straight": 0.0, "ratio": None, "end_reach": None,
                "reached": False}
    start, end = base_poses[0], base_poses[-1]
    path = path_length(base_poses)
    straight = math.hypot(end.x - start.x, end.y - start.y)
    out = {"path": path, "straight": straight, "ratio": path / straight if straight > 0.05 else None,
           "start_distance": None, "end_reach": None, "reached": False}
    if part2world is not None:
        out["start_distance"] = math.hypot(part2world.x - start.x, part2world.y - start.y)
        p2b = concat(part2world, end.inverse())
        reach = math.hypot(p2b.x - robot.arm_mount[0], p2b.y - robot.arm_mount[1])
        out["end_reach"] = reach
        out["reached"] = reach <= robot.arm_reach
    return out


def moves_to_reach(distance: float, fetch: Mapping[str, object] | None = None) -> int:
    """Base moves a planner that knows where the part is needs to drive ``distance`` m to its stand-off.

    Every move is at most ``max_step`` long (:class:`~rfcompass.planner.fetch.PlannerSettings`, with
    ``fetch`` on top), so a bound on a task's moves below this number fails the task whatever
    measures the part.
    """
    s = PlannerSettings(**(fetch or {}))
    return max(1, math.ceil(max(0.0, distance - s.standoff) / s.max_step))


def quick_nav_steps(fetch: Mapping[str, object] | None = None) -> int:
    """The moves a shortened (``--quick``) navigation task may make: what the farthest start of the
    scenes (``distance_max``, 6 m) needs, and one to correct the course."""
    return moves_to_reach(SceneSettings.distance_max, fetch) + 1


def run_navigation(em: ExperimentMesh, seeds: Iterable[int], *, room: str = "large_hall",
                   settings: Iterable[str] = ("los", "nlos"), systems: Iterable[str] = ("rf-compass", "mocap"),
                   fetch: dict | None = None, reader_placement: str = "between", timeout: float = 600.0,
                   progress: Callable[[str], None] | None = None, label: str | None = None) -> list[NavRun]:
    """Every (setting, system, seed) run through the services; see the module doc.

    ``label`` names the system in the results instead of ``systems``' names (e.g. the paper's chain
    run as ``rf-compass`` on a mesh of the ``paper`` profile).
    """
    robot = default_catalog().robot("youbot")
    seeds, settings, systems = list(seeds), list(settings), list(systems)
    total, done = len(seeds) * len(settings) * len(systems), 0
    runs: list[NavRun] = []
    for setting in settings:
        for system in systems:
            for seed in seeds:
                t0 = time.monotonic()
                world = {"room": room, "seed": seed, "part": PART, "layout": "fetch", "nlos": setting == "nlos",
                         "distance": 0.0, "reader_placement": reader_placement}
                r = em.run_task(world=world, part=PART, mode="navigate", localizer=SYSTEMS[system], fetch=fetch,
                                timeout=timeout, label=f"nav-{setting}-{system}-{seed}")
                parts = r.poses(PART)
                m = nav_metrics(r.poses("youbot"), parts[0] if parts else None, robot)
                final = r.final or {}
                run = NavRun(setting, label or system, seed, r.ok, r.reason, m["start_distance"], m["path"],
                             m["straight"],
                             m["ratio"], m["end_reach"], m["reached"], int(final.get("step", 0)),
                             int(final.get("scans", 0)), time.monotonic() - t0)
                runs.append(run)
                done += 1
                if progress:
                    ratio = "—" if run.ratio is None else f"{run.ratio:.2f}"
                    truth = "reached" if run.reached else "not reached"
                    progress(f"[navigation] {done}/{total} {setting} {system} seed {seed}: "
                             f"{'in reach' if run.ok else 'failed'} (truth: {truth}), path ratio {ratio}, "
                             f"{run.seconds:.0f} s — {run.reason}")
    return runs


def _stats(vals: list[float]) -> tuple[float | None, float | None]:
    return (float(np.mean(vals)), float(np.max(vals))) if vals else (None, None)


def summary_rows(runs: list[NavRun]) -> list[list]:
    """One row per (setting, system): runs, navigated, reached (truth), ratio mean / max beside the paper."""
    rows = []
    keys = sorted({(r.setting, r.system) for r in runs}, key=lambda k: (k[0] != "los", k[1] != "rf-compass", k))
    for setting, system in keys:
        rs = [r for r in runs if r.setting == setting and r.system == system]
        good = [r.ratio for r in rs if r.ok and r.reached and r.ratio is not None]
        mean, mx = _stats(good)
        all_mean, _ = _stats([r.ratio for r in rs if r.ratio is not None])
        paper = PAPER_NAV[setting] if system.startswith("rf-compass") else (
            {"mean": 1.0, "max": 1.0} if setting == "los" else None)
        rows.append([setting.upper(), system, len(rs), sum(r.ok for r in rs), sum(r.ok and r.reached for r in rs),
                     mean, mx, all_mean,
                     "cannot locate the part" if paper is None else f"{paper['mean']:.2f} / {paper['max']:.2f}"])
    return rows


HEADER = ["setting", "system", "runs", "planner: in reach", "truly in reach", "ratio mean (reached)",
          "ratio max (reached)", "ratio mean (all that moved)", "paper mean / max"]


def table(runs: list[NavRun]) -> str:
    return markdown_table(HEADER, summary_rows(runs))


def plots(runs: list[NavRun], out) -> list[str]:
    """Fig. 10 (LOS) and Fig. 11 (NLOS): CDF of path / straight line of the runs that reached the part."""
    names = []
    for setting, fig in (("los", "fig10"), ("nlos", "fig11")):
        series = {}
        for system in sorted({r.system for r in runs}, key=lambda x: (x != "rf-compass", x)):
            vals = [r.ratio for r in runs if r.setting == setting and r.system == system and r.ok and r.reached
                    and r.ratio is not None]
            n = sum(1 for r in runs if r.setting == setting and r.system == system)
            if n:
                series[f"{system} ({len(vals)}/{n} reached)"] = vals
        if series and plot_cdfs(out / f"{fig}_path_ratio.png", series, "path length / straight line",
                                f"{'Fig. 10 (LOS)' if setting == 'los' else 'Fig. 11 (NLOS)'}: navigation, "
                                f"paper mean {PAPER_NAV[setting]['mean']}",
                                marks={"paper mean": PAPER_NAV[setting]["mean"],
                                       "paper max": PAPER_NAV[setting]["max"]}):
            names.append(f"{fig}_path_ratio.png")
    return names


def as_dicts(runs: list[NavRun]) -> list[dict]:
    return [asdict(r) for r in runs]


__all__ = ["PAPER_NAV", "NavRun", "moves_to_reach", "nav_metrics", "plots", "quick_nav_steps", "run_navigation",
           "summary_rows", "table"]
