#!/usr/bin/env python3
"""How much each of the world's realism effects costs the demo's chain near the hand.

Each trial: a preset scene (the youBot, the 2-tag part ``table_leg_3`` drawn within 25 cm of the
hand, any yaw; the hand over it; with ``--nlos`` the paper's obstruction), one scan of four passes
round the robot 1.2 m away and 2 m long (the demo's scan), sweeps as ``tag_sensing`` assembles them
with its default settings (π resolution on), ``multitrack`` with its defaults and the base tags and
the hand tags (at the arm's reported pose) as references, and the localization's ``ranges``
estimator over the arm's reach box, as the services chain them with their defaults (the chain
``rfcompass demo`` runs: each service's ``Settings``; ``services/mesh/profiles/`` holds the
others). Printed per realism setting — every effect of the world (:class:`rfcompass.world.Realism`)
off (``ideal``), each on alone, all on (the world's defaults) — are the located part tags' error
in the robot frame (median, p75), and the part centre's and orientation's error of the
localization's estimate (orientation modulo 180°: the part is symmetric for the gripper). A trial
whose part tag was read in no pass, or whose scan could not be calibrated, is counted as left out.

    python tools/sensitivity.py                                  # seeds 2000-2001, three rooms
    python tools/sensitivity.py --seeds 100 101 102 --rooms small_lab --nlos
    python tools/sensitivity.py --settings ideal all pi_ambiguity

Seeds follow :mod:`rfcompass.experiments.seeds`: 0–1999 tune the chain, 2000 and up report it.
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
from rfcompass.core.errors import InfeasibleError, InputError
from rfcompass.core.frames import concat, wrap_angle
from rfcompass.experiments.seeds import role_of
from rfcompass.localization import LocalizeSettings, Problem, localize
from rfcompass.localization.service import MoveRecord, problem_dict, reach_box
from rfcompass.proximity.methods.multitrack import MultiTrack, robot_references
from rfcompass.tag_sensing import SweepConfig, assemble_sweep
from rfcompass.world import Realism, World, preset

PART = "table_leg_3"
STAND, LENGTH = 1.2, 2.0  # the demo's scan: passes 1.2 m from the robot, 2 m long


def effects() -> list[str]:
    """The world's switchable effects (boolean fields of :class:`Realism`)."""
    return [f.name for f in dataclasses.fields(Realism) if f.type in ("bool", bool)]


def realism_for(setting: str) -> Realism:
    """``ideal``, ``all`` (the world's defaults) or one effect on alone."""
    if setting == "all":
        return Realism()
    if setting in ("ideal", "ideal_plain"):
        return Realism.ideal()
    if setting not in effects():
        raise SystemExit(f"unknown setting {setting!r}; known: ideal, ideal_plain, all, {', '.join(effects())}")
    return dataclasses.replace(Realism.ideal(), **{setting: True})


def simulate(room: str, seed: int, realism: Realism, catalog, nlos: bool = False) -> dict | str:
    """The world's side of a trial: the four passes' reads and the truth, or why there is none.

    Returns
    -------
    dict
        ``passes`` (list of Pass), ``hand2base`` (what the arm reports), ``odometry``,
        ``travelled``, ``truth`` (EPC → true (x, y) in the robot frame, m) and ``true_part``
        (the part's true pose in the robot frame).
    """
    try:
        scene = preset(room, nlos=nlos, seed=seed, part=PART, n_tracks=4, stand=STAND, track_length=LENGTH,
                       realism=realism)
    except InputError as exc:
        return str(exc)
    world = World(scene, catalog.to_file_dict())
    passes = [world.sar_pass(i, pass_id=f"p{i}")[0] for i in range(len(scene.tracks))]
    w2b = world.robot.base2world.inverse()
    return {"passes": passes, "hand2base": world.robot.hand2base, "odometry": world.robot.odometry,
            "travelled": world.robot.travelled, "truth": {t.epc: w2b.apply(t.xyz[:2]) for t in world.tags()},
            "true_part": concat(world.parts[PART], w2b)}


def chain(sim: dict, cfg: SweepConfig, robot, part, multitrack: dict | None = None
          ) -> tuple[list[float], float, float] | str:
    """The services' side: (part tag errors m, centre error m, orientation error rad), or why the
    trial was left out. ``multitrack``: options of the method (default: its defaults)."""
    sweeps = []
    for i, p in enumerate(sim["passes"]):
        try:
            sweeps.append(assemble_sweep(p, cfg))
        except InputError as exc:
            return f"pass {i}: {exc}"
    pe = [t.epc for t in part.tags]
    missing = [e for e in pe if not any(e in s.epcs for s in sweeps)]
    if missing:
        return f"part tag(s) {', '.join(missing)} in no sweep"
    refs = robot_references(robot, sim["hand2base"])
    rob_epcs = [t.epc for t in robot.tags if any(t.epc in s.epcs for s in sweeps)]
    mt = MultiTrack(references=refs, **(multitrack or {}))
    try:
        pos, poses = mt.locate(sweeps, pe + rob_epcs, {e: v for e, v in refs.items() if e in rob_epcs})
    except InputError as exc:
        return f"calibration: {exc}"
    truth = sim["truth"]
    pe = [e for e in pe if e in pos]  # the method leaves out a tag it cannot place (MultiTrack.left_out)
    if not pe:
        return f"no part tag located: {mt.left_out}"
    tag_err = [float(np.linalg.norm(pos[e] - truth[e])) for e in pe]
    dist = mt.distances(pos, poses, pe, rob_epcs)
    ids = {t.epc: t.id for t in (*part.tags, *robot.tags)}
    plist = [{"object_tag": ids[o], "robot_tag": ids[r], "distance": float(dist[i, j])}
             for i, o in enumerate(pe) for j, r in enumerate(rob_epcs)]
    layout = robot.tag_positions(sim["hand2base"])
    move = MoveRecord("scan", 0, sim["odometry"], sim["travelled"], layout, plist)
    try:
        est = localize(Problem.from_json(problem_dict(layout, part.tag_positions(), [move], "s", reach_box(robot))),
                       LocalizeSettings(estimator="ranges"))
    except InfeasibleError as exc:
        return f"localization: {exc}"
    true = sim["true_part"]
    yaw = abs(float(wrap_angle(2.0 * (est.yaw - true.yaw))) / 2.0) if est.yaw is not None else math.nan
    return tag_err, math.hypot(est.x - true.x, est.y - true.y), yaw


def trial(room: str, seed: int, realism: Realism, cfg: SweepConfig, catalog, robot, part, nlos: bool = False
          ) -> tuple[list[float], float, float] | str:
    """:func:`simulate` then :func:`chain`."""
    sim = simulate(room, seed, realism, catalog, nlos)
    return sim if isinstance(sim, str) else chain(sim, cfg, robot, part)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[2000, 2001],
                    help="scene seeds (default 2000 2001: evaluation; 0-1999 are the tuning range)")
    ap.add_argument("--rooms", nargs="+", default=["small_lab", "cluttered_office", "large_hall"])
    ap.add_argument("--settings", nargs="+", default=None,
                    help="ideal, ideal_plain (ideal, sweeps assembled without π resolution), all, or effect "
                         f"names ({', '.join(effects())}); default: ideal_plain, ideal, each effect, all")
    ap.add_argument("--nlos", action="store_true", help="the paper's obstruction between the first pass and the robot")
    args = ap.parse_args(argv)
    roles = sorted({role_of(s) for s in args.seeds})
    settings = args.settings or ["ideal_plain", "ideal", *effects(), "all"]
    cat = default_catalog()
    robot, part = cat.robot("youbot"), cat.part(PART)
    t0 = time.time()
    print(f"command: python tools/sensitivity.py {' '.join(sys.argv[1:] if argv is None else argv)}".rstrip())
    print(f"part {PART} (2 tags) within 25 cm of the hand, four passes {STAND:g} m from the robot, {LENGTH:g} m long; "
          f"{'NLOS' if args.nlos else 'LOS'}; rooms {', '.join(args.rooms)}, "
          f"seeds {', '.join(map(str, args.seeds))} ({' and '.join(roles)}); "
          f"{platform.processor() or platform.machine()}, nproc {os.cpu_count()}, python {platform.python_version()}, "
          f"load average {os.getloadavg()[0]:.1f} at the start")
    print("| world | trials | tag error median / p75 (cm) | centre median / p75 (cm) | orientation median / p75 (°) "
          "| left out |")
    print("|---|---|---|---|---|---|")
    for setting in settings:
        realism = realism_for(setting)
        cfg = SweepConfig(pi_ambiguity=setting != "ideal_plain")
        tags, centres, yaws, out = [], [], [], 0
        for room in args.rooms:
            for seed in args.seeds:
                r = trial(room, seed, realism, cfg, cat, robot, part, args.nlos)
                if isinstance(r, str):
                    out += 1
                    print(f"  {setting} {room} seed {seed}: left out: {r}", file=sys.stderr)
                    continue
                tags += r[0]
                centres.append(r[1])
                yaws.append(r[2])
        label = {"ideal": "ideal (every effect off)", "ideal_plain": "ideal, sweeps without π resolution",
                 "all": "all effects on (the world's defaults)"}.get(setting, f"{setting} alone")
        if not centres:
            print(f"| {label} | 0 | – | – | – | {out} |", flush=True)
            continue
        t, c, y = np.array(tags) * 100, np.array(centres) * 100, np.degrees(yaws)
        print(f"| {label} | {len(centres)} | {np.median(t):.1f} / {np.percentile(t, 75):.1f} | {np.median(c):.1f} / "
              f"{np.percentile(c, 75):.1f} | {np.nanmedian(y):.1f} / {np.nanpercentile(y, 75):.1f} | {out} |",
              flush=True)
    print(f"({time.time() - t0:.0f} s, load average {os.getloadavg()[0]:.1f} at the end)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
