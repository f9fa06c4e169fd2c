#!/usr/bin/env python3
"""Is the estimate's uncertainty the uncertainty it has? Coverage of its σ ellipses near the hand,
and what the grasp service's "go" decisions would do in the world.

Each trial is one fine scan as :mod:`tools.sensitivity` makes it (the youBot, ``table_leg_3`` with
its 2 tags within 25 cm of the hand, four passes 1.2 m from the robot, 2 m long), then the
services' own code on it with their defaults: the sweeps as ``tag_sensing`` assembles them,
``multitrack`` with the base and hand tags as references (its tag covariances, rfc.proximity v2),
the localization service's task fusion (:class:`rfcompass.localization.service.LocalizationNode`,
fed the arm state and the proximity message), the grasp service's decision
(:func:`rfcompass.grasp.model.plan_grasp` with ``p_go`` and the arm's repeatability as its
``Settings`` have them) and, for every trial, the world's contact model
(:func:`rfcompass.world.contact.grasp`) closing the gripper where the plan puts it (the hand
landing with the arm's 2 mm / 0.2° repeatability). Printed per world: errors, the share of true
errors inside the estimate's 1σ / 2σ ellipse (centre, 2-D: 39.3 % / 86.5 % if calibrated) and
interval (orientation, 1-D: 68.3 % / 95.4 %), how many trials the service said "go" and how many
of those the fingers held, and how many would have held had the robot closed anyway.

    python tools/calibration_table.py                       # evaluation seeds 2000-2005, LOS
    python tools/calibration_table.py --nlos --seeds 2000 2001 2002
    python tools/calibration_table.py --worlds ideal all --jobs 2

Seeds follow :mod:`rfcompass.experiments.seeds`: 0–1999 tune the chain, 2000 and up report it.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from rfcompass.catalog.model import default_catalog
from rfcompass.core.errors import InputError
from rfcompass.core.frames import Rigid2, wrap_angle
from rfcompass.experiments.calibration import coverage, expected, mahalanobis2
from rfcompass.experiments.seeds import role_of
from rfcompass.grasp.model import GraspModel, plan_grasp
from rfcompass.grasp.service import Settings as GraspSettings
from rfcompass.localization.service import LocalizationNode
from rfcompass.localization.service import Settings as LocSettings
from rfcompass.mesh import keys
from rfcompass.mesh.codec import Message
from rfcompass.proximity import proximity_matrix
from rfcompass.proximity.methods.multitrack import robot_references
from rfcompass.tag_sensing import SweepConfig, assemble_sweep
from rfcompass.world import contact

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import sensitivity

ROBOT_NAME = "youbot"


class _Recorder:
    """What the localization node needs of a service: its publications, kept."""

    def __init__(self):
        self.published = []

    def publish(self, key, schema, body, frame=None, stamp_ns=None):
        self.published.append((schema, body))


def estimate(sim: dict, cat) -> dict | str:
    """The localization service's estimate (its ``rfc.estimate`` body) from one simulated scan."""
    robot, part = cat.robot(ROBOT_NAME), cat.part(sensitivity.PART)
    try:
        sweeps = [assemble_sweep(p, SweepConfig()) for p in sim["passes"]]
        refs = robot_references(robot, sim["hand2base"])
        rob = [t for t in robot.tags if any(t.epc in s.epcs for s in sweeps)]
        ptags = [t for t in part.tags if any(t.epc in s.epcs for s in sweeps)]
        if not ptags:
            return "no part tag read"
        pm = proximity_matrix(sweeps, [t.epc for t in ptags], [t.epc for t in rob], "multitrack", references=refs)
    except InputError as exc:
        return f"proximity: {exc}"
    ids = {t.epc: t.id for t in (*part.tags, *robot.tags)}
    body = {"sweep_id": "scan", "robot": ROBOT_NAME, "part": part.name,
            "object_tags": [ids[e] for e in pm.object_tags], "robot_tags": [ids[e] for e in pm.robot_tags],
            "distance": pm.distance}
    if pm.covariance is not None:
        body["covariance"] = pm.covariance
    svc = _Recorder()
    node = LocalizationNode(svc, LocSettings(robot=ROBOT_NAME), cat)
    h = sim["hand2base"]
    node.on_arm(Message("rfc.arm", 1, 1, f"{ROBOT_NAME}/base", {
        "robot": ROBOT_NAME, "hand": {"x": h.x, "y": h.y, "yaw": h.yaw}, "moving": False, "gripper": "open",
        "holding": None}), keys.ARM.key(robot=ROBOT_NAME))
    node.on_task_state(Message("rfc.task.state", 1, 1, f"{ROBOT_NAME}/base", {
        "task_id": "t", "part": part.name, "state": "grasping", "event": "accepted", "message": ""}),
        keys.TASK_STATE.key(robot=ROBOT_NAME))
    try:
        node.on_proximity(Message("rfc.proximity", 2, 2, f"{ROBOT_NAME}/base", body),
                          keys.PROXIMITY.key(robot=ROBOT_NAME, part=part.name))
    except Exception as exc:  # a refusal says why
        return f"localization: {exc}"
    est = [b for s, b in svc.published if s == "rfc.estimate"]
    if not est or est[-1]["status"] != "ok":
        return f"localization: {est[-1]['message'] if est else 'no estimate'}"
    return est[-1]


def trial(args) -> dict | str:
    room, seed, world, nlos = args
    cat = default_catalog()
    sim = sensitivity.simulate(room, seed, sensitivity.realism_for(world), cat, nlos)
    if isinstance(sim, str):
        return sim
    e = estimate(sim, cat)
    if isinstance(e, str):
        return e
    true = sim["true_part"]
    cov = np.asarray(e["uncertainty"]["covariance"], float)
    err = np.array([e["x"] - true.x, e["y"] - true.y])
    out = {"centre": float(np.linalg.norm(err)), "m2": mahalanobis2(err, cov[:2, :2]),
           "yaw": None, "m2_yaw": None}
    if e["yaw"] is not None:
        dy = float(wrap_angle(2.0 * (e["yaw"] - true.yaw))) / 2.0
        out["yaw"], out["m2_yaw"] = abs(dy), (dy * dy / cov[2, 2] if cov[2, 2] > 0 else None)
    part, gs = cat.part(sensitivity.PART), GraspSettings()
    robot = cat.robot(ROBOT_NAME)
    aperture = cat.gripper(robot.gripper).aperture
    model = GraspModel(part.width, part.length, aperture, gs.finger_half_width, gs.pad, gs.max_misalign)
    plan = plan_grasp(model, e["x"], e["y"], e["yaw"], cov, k=gs.k, arm_mount=robot.arm_mount, reach=robot.arm_reach,
                      p_go=gs.p_go, hand_sigma=gs.hand_sigma, hand_yaw_sigma=gs.hand_yaw_sigma)
    rng = np.random.default_rng(seed)
    n = rng.normal(0.0, 1.0, 3)
    hand = Rigid2(plan.hand.x + 0.002 * n[0], plan.hand.y + 0.002 * n[1], plan.hand.yaw + math.radians(0.2) * n[2])
    c = contact.grasp(hand, true, (part.length, part.width), contact.Gripper(aperture), rng)
    out.update(decision=plan.decision, probability=plan.probability, held=bool(c.held))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(2000, 2006)))
    ap.add_argument("--rooms", nargs="+", default=["small_lab", "cluttered_office", "large_hall"])
    ap.add_argument("--worlds", nargs="+", default=["all"],
                    help="all (the world's defaults), ideal, or one effect alone (tools/sensitivity.py)")
    ap.add_argument("--nlos", action="store_true", help="the paper's obstruction between the first pass and the robot")
    ap.add_argument("--jobs", type=int, default=1, help="trials simulated in parallel")
    args = ap.parse_args(argv)
    t0 = time.time()
    print(f"command: python tools/calibration_table.py {' '.join(sys.argv[1:] if argv is None else argv)}".rstrip())
    print(f"{'NLOS' if args.nlos else 'LOS'}; rooms {', '.join(args.rooms)}; seeds {', '.join(map(str, args.seeds))} "
          f"({' and '.join(sorted({role_of(s) for s in args.seeds}))}); {platform.machine()}, nproc {os.cpu_count()}, "
          f"load average {os.getloadavg()[0]:.1f} at the start")
    print(f"| world | trials | centre median / p75 (cm) | orientation median / p75 (°) | centre in 1σ / 2σ "
          f"(Gaussian {100 * expected(1):.1f} / {100 * expected(2):.1f} %) | orientation in 1σ / 2σ "
          f"({100 * expected(1, 1):.1f} / {100 * expected(2, 1):.1f} %) | go | go held | held closing anyway "
          f"| left out |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for world in args.worlds:
        jobs = [(room, seed, world, args.nlos) for room in args.rooms for seed in args.seeds]
        with ProcessPoolExecutor(max(1, args.jobs)) as ex:
            res = list(ex.map(trial, jobs))
        ok = [r for r in res if isinstance(r, dict)]
        for (room, seed, *_), r in zip(jobs, res, strict=True):
            if isinstance(r, str):
                print(f"  {world} {room} seed {seed}: left out: {r}", file=sys.stderr)
        if not ok:
            print(f"| {world} | 0 | – | – | – | – | – | – | – | {len(res)} |", flush=True)
            continue
        c = np.array([r["centre"] for r in ok]) * 100
        y = np.degrees([r["yaw"] for r in ok if r["yaw"] is not None])
        cc = coverage([r["m2"] for r in ok])
        cy = coverage([r["m2_yaw"] for r in ok if r["m2_yaw"] is not None])
        go = [r for r in ok if r["decision"] == "go"]
        label = {"all": "all effects on (the world's defaults)", "ideal": "ideal (every effect off)"}.get(world, world)
        ys = f"{np.median(y):.1f} / {np.percentile(y, 75):.1f}" if len(y) else "–"
        print(f"| {label} | {len(ok)} | {np.median(c):.1f} / {np.percentile(c, 75):.1f} | {ys} | "
              f"{100 * cc[0]:.0f} / {100 * cc[1]:.0f} % | {100 * cy[0]:.0f} / {100 * cy[1]:.0f} % | {len(go)} | "
              f"{sum(r['held'] for r in go)} | {sum(r['held'] for r in ok)} of {len(ok)} | {len(res) - len(ok)} |",
              flush=True)
    print(f"({time.time() - t0:.0f} s, load average {os.getloadavg()[0]:.1f} at the end)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
