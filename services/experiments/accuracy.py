"""Centre and orientation accuracy with 1, 2 and 4 part tags, through the running services (§6.2).

Each trial: the world's ``reach`` layout (the part within 25 cm of the hand, the paper's "0.25 m
from its hand"), the planner in ``localize`` mode (it positions the hand over the estimate and
measures again, as its positioning phase does before a grasp, and ends there), the estimate from
the ``localization`` service. The error is the last estimate against the truth of
``{prefix}/sim/truth/**`` at that scan. Parts: ``table_leg_5`` (1 tag), ``table_leg_1`` (2
tags), ``table_leg_6`` (4 tags), as Fig. 12/13.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass

import numpy as np

from ..core.frames import Rigid2, concat, wrap_angle
from ..demo.watch import Recorder
from .meshrun import ExperimentMesh
from .tables import markdown_table, plot_cdfs

PARTS = {"table_leg_5": 1, "table_leg_1": 2, "table_leg_6": 4}
# Fig. 12 (centre median, cm) and Fig. 13 (orientation median, degrees)
PAPER_ACC = {1: (4.03, None), 2: (2.76, 6.0), 4: (1.28, 3.3)}


@dataclass
class AccRun:
    """One localization trial.

    Attributes
    ----------
    part : str
    tags : int
    setting : str
        ``los`` or ``nlos``.
    seed : int
    ok : bool
        The task ended as ``localized``.
    reason : str
    centre_error : float or None
        Metres.
    yaw_error : float or None
        Radians, magnitude, folded by the bar's half-turn symmetry (None with one tag).
    error_along, error_across : float or None
        Estimated minus true centre in the true part frame, metres.
    error_yaw : float or None
        Signed orientation error, radians, in [−π/2, π/2).
    scans : int
    seconds : float
    """

    part: str
    tags: int
    setting: str
    seed: int
    ok: bool
    reason: str
    centre_error: float | None
    yaw_error: float | None
    error_along: float | None
    error_across: float | None
    error_yaw: float | None
    scans: int
    seconds: float


def estimate_error(estimate: dict, part2base: Rigid2) -> dict:
    """Error of an estimate (base frame: ``x``, ``y``, ``yaw`` or None) against the true part pose."""
    e = np.array([estimate["x"] - part2base.x, estimate["y"] - part2base.y])
    c, s = math.cos(part2base.yaw), math.sin(part2base.yaw)
    along, across = float(c * e[0] + s * e[1]), float(-s * e[0] + c * e[1])
    out = {"centre_error": float(np.hypot(*e)), "error_along": along, "error_across": across,
           "yaw_error": None, "error_yaw": None}
    if estimate.get("yaw") is not None:
        d = float(wrap_angle(2.0 * (estimate["yaw"] - part2base.yaw)) / 2.0)
        out["error_yaw"], out["yaw_error"] = d, abs(d)
    return out


def truth_part2base(rec: Recorder, robot: str, part: str, stamp_ns: int) -> Rigid2 | None:
    base, prt = rec.truth_at(robot, stamp_ns), rec.truth_at(part, stamp_ns)
    if base is None or prt is None:
        return None
    return concat(prt, base.inverse())


def run_accuracy(em: ExperimentMesh, seeds: Iterable[int], *, room: str = "large_hall",
                 settings: Iterable[str] = ("los",), parts: dict[str, int] | None = None,
                 fetch: dict | None = None, timeout: float = 300.0,
                 progress: Callable[[str], None] | None = None) -> list[AccRun]:
    """Every (setting, part, seed) trial through the services; see the module doc."""
    parts = parts or PARTS
    seeds, settings = list(seeds), list(settings)
    total, done = len(seeds) * len(settings) * len(parts), 0
    runs: list[AccRun] = []
    for setting in settings:
        for part, tags in parts.items():
            for seed in seeds:
                t0 = time.monotonic()
                world = {"room": room, "seed": seed, "part": part, "layout": "reach", "nlos": setting == "nlos",
                         "reader_placement": "follow"}
                r = em.run_task(world=world, part=part, mode="localize", fetch=fetch, timeout=timeout,
                                label=f"acc-{setting}-{part}-{seed}")
                err = {"centre_error": None, "yaw_error": None, "error_along": None, "error_across": None,
                       "error_yaw": None}
                last = r.observations[-1] if r.observations else None
                if last is not None and last["estimate"] is not None and last["scan_stamp_ns"] is not None:
                    true = truth_part2base(r.recorder, em.robot, part, last["scan_stamp_ns"])
                    if true is not None:
                        err = estimate_error(last["estimate"], true)
                final = r.final or {}
                run = AccRun(part, tags, setting, seed, r.ok, r.reason, **err, scans=int(final.get("scans", 0)),
                             seconds=time.monotonic() - t0)
                runs.append(run)
                done += 1
                if progress:
                    ce = "—" if run.centre_error is None else f"{run.centre_error * 100:.1f} cm"
                    ye = "" if run.yaw_error is None else f", {math.degrees(run.yaw_error):.1f}°"
                    progress(f"[accuracy] {done}/{total} {setting} {part} ({tags} tag{'s' * (tags > 1)}) seed {seed}: "
                             f"{ce}{ye}, {run.scans} scans, {run.seconds:.0f} s — {run.reason}")
    return runs


def _med(vals):
    return float(np.median(vals)) if vals else None


def _cells(runs: list[AccRun]):
    """(setting, part, tag count, runs, centre errors cm, orientation errors °) per setting and part run."""
    for setting in ("los", "nlos"):
        for part, tags in PARTS.items():
            rs = [r for r in runs if r.setting == setting and r.part == part]
            if rs:
                yield (setting, part, tags, rs, [r.centre_error * 100 for r in rs if r.centre_error is not None],
                       [math.degrees(r.yaw_error) for r in rs if r.yaw_error is not None])


def summary_rows(runs: list[AccRun]) -> list[list]:
    rows = []
    for setting, part, tags, rs, ce, ye in _cells(runs):
        pc, py = PAPER_ACC[tags]
        mc, my = _med(ce), _med(ye)
        verdict = "—" if mc is None else ("meets" if mc <= pc and (py is None or (my is not None and my <= py))
                                          else "short")
        rows.append([setting.upper(), f"{tags} ({part})", len(rs), len(ce), mc,
                     float(np.percentile(ce, 90)) if ce else None, pc, my,
                     float(np.percentile(ye, 90)) if ye else None, py, verdict])
    return rows


HEADER = ["setting", "part tags", "trials", "with estimate", "centre median cm", "centre p90 cm", "paper cm",
          "yaw median °", "yaw p90 °", "paper °", "paper reached?"]


def table(runs: list[AccRun]) -> str:
    return markdown_table(HEADER, summary_rows(runs))


def plots(runs: list[AccRun], out) -> list[str]:
    """Fig. 12 (centre error CDF per tag count) and Fig. 13 (orientation, 2 and 4 tags)."""
    names = []
    centre, yaw, marks_c, marks_y = {}, {}, {}, {}
    for setting, _part, tags, _rs, ce, ye in _cells(runs):
        centre[f"{tags} tag{'s' * (tags > 1)}, {setting.upper()} ({len(ce)})"] = ce
        marks_c[f"paper {tags} tag{'s' * (tags > 1)}"] = PAPER_ACC[tags][0]
        if tags > 1:
            yaw[f"{tags} tags, {setting.upper()} ({len(ye)})"] = ye
            marks_y[f"paper {tags} tags"] = PAPER_ACC[tags][1]
    if centre and plot_cdfs(out / "fig12_centre.png", centre, "centre error (cm)",
                            "Fig. 12: centre accuracy through the services", marks=marks_c):
        names.append("fig12_centre.png")
    if yaw and plot_cdfs(out / "fig13_orientation.png", yaw, "orientation error (°)",
                         "Fig. 13: orientation accuracy through the services", marks=marks_y):
        names.append("fig13_orientation.png")
    return names


def as_dicts(runs: list[AccRun]) -> list[dict]:
    return [asdict(r) for r in runs]


__all__ = ["PAPER_ACC", "PARTS", "AccRun", "estimate_error", "plots", "run_accuracy", "summary_rows", "table"]
