#!/usr/bin/env python3
"""What limits one fine scan on the realistic world: the pass calibration, or the scene itself?

Each scene (tuning seeds by default): a preset room, the youBot with ``table_leg_3`` 0.6 m in front
of its base (lateral offset within ±10 cm, any yaw) and the hand ``--hand-offset`` m from the part
in a random direction, as the planner leaves it before a fine scan. One scan of four passes round
the robot (1.2 m away, 2 m long, 0.25 m/s, the planner's fine scan), then ``multitrack`` three ways:

- ``service``: the base and hand tags as references, as the proximity service runs it;
- ``base only``: the base tags only (the hand's tags sit on the gripper's metal);
- ``true poses``: the service's references, but every pass placed where the reader truly drove it
  (its samples moved onto its true path in the robot frame, the odometry's scale error included)
  instead of calibrated — what the location would be with a perfect calibration;
- ``joint``: the passes calibrated together, as if the reader robot's odometry between them were
  known: their poses relative to one another are the true ones with a random walk of
  ``--joint-noise`` (degrees and centimetres per move from one pass to the next), and one rigid
  transform of all four is fitted to the references (the sum of the passes' coherences, from the
  mean of what the passes calibrated alone imply); each pass's own samples as the odometry gave
  them (its scale error unknown). What a wire carrying the reader's odometry across a scan would
  be worth.

It prints the part centre's error (median / p75 / max, cm) per way, and the calibrated headings'
error against the true ones (degrees). A scene whose error stays with the true poses is limited by
its multipath, not by the calibration. ``--ablate`` runs the same scenes again with each of the
world's effects turned off in turn (``rfcompass.world.Realism``; the service's way only): which
effect the calibration and the location suffer from.

    python tools/fine_scan_limits.py --seeds 4 --rooms small_lab cluttered_office
    python tools/fine_scan_limits.py --seeds 3 --ablate
    python tools/fine_scan_limits.py --seeds 4 --joint-noise 0 0 1 1 2 2
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time

import numpy as np
from fine_scan_study import PART, looks  # the same scene and look directions (this folder)

from rfcompass.catalog.model import default_catalog
from rfcompass.core.errors import InputError
from rfcompass.core.frames import Rigid2, concat
from rfcompass.experiments import seeds as scene_seeds
from rfcompass.proximity.methods.multitrack import MultiTrack, TrackPose, _Pass, robot_references
from rfcompass.proximity.profiles import along_track
from rfcompass.tag_sensing import Sweep, assemble_sweep
from rfcompass.world import Realism, World, load_catalog, preset
from rfcompass.world.tracks import scan_plan

WAYS = ("service", "base only", "true poses")
JOINT = "joint {:g}° {:g} cm"
EFFECTS = ("pi_ambiguity", "hopping", "tag_phase", "tag_pattern", "collisions", "placement", "body_scatterers",
           "shadowing", "near_metal", "hand_repeatability")


def true_track(sweep: Sweep, pas, truth, w2b: Rigid2) -> tuple[Sweep, TrackPose]:
    """The sweep with its antenna where the reader truly was (robot frame), and that line's pose.

    The reader's odometry is mapped onto its true path by a least-squares line over the pass's
    reads (the true positions against the odometry's along-track coordinate): its scale error and
    its start are in that map, only the few-millimetre lateral wobble is not.
    """
    ts = np.asarray(pas.reads.timestamp_us)
    odo = pas.odometry.antenna_xyz(ts)[:, :2]
    u = odo[-1] - odo[0]
    u /= np.linalg.norm(u)
    s_reads = odo @ u
    true_xy = np.array([w2b.apply(x[:2]) for x in truth.antenna_xyz])
    coef, *_ = np.linalg.lstsq(np.column_stack([np.ones_like(s_reads), s_reads]), true_xy, rcond=None)
    s_samples = sweep.antenna_xyz[:, :2] @ u
    xy = coef[0][None, :] + s_samples[:, None] * coef[1][None, :]
    moved = Sweep(sweep.epcs, np.column_stack([xy, sweep.antenna_xyz[:, 2]]), sweep.iq, sweep.frequency_hz,
                  sweep_id=sweep.sweep_id)
    s = along_track(moved.antenna_xyz)
    fit, *_ = np.linalg.lstsq(np.column_stack([np.ones_like(s), s]), xy, rcond=None)
    return moved, TrackPose(math.atan2(fit[1][1], fit[1][0]), (float(fit[0][0]), float(fit[0][1])), 1.0, 0)


def _line(pose: TrackPose) -> Rigid2:
    """A track pose as the frame of its line (x along the travel, origin at its middle)."""
    return Rigid2(pose.origin[0], pose.origin[1], pose.heading)


def _pose(line: Rigid2, score: float = 1.0) -> TrackPose:
    return TrackPose(line.yaw, (line.x, line.y), score, 0)


def joint_poses(mt: MultiTrack, sweeps, truth: list[TrackPose], alone: list[TrackPose | None], refs,
                noise: tuple[float, float], rng: np.random.Generator) -> list[TrackPose]:
    """The passes' poses fitted together (the ``joint`` way): ``truth`` moved into an arbitrary
    frame with a random walk of ``noise`` (radians, metres per move) as their odometry, one rigid
    map from that frame to the robot's fitted to every pass's references, from the mean map that
    the passes calibrated ``alone`` imply."""
    from scipy.optimize import minimize

    frame = Rigid2(float(rng.normal(0, 3)), float(rng.normal(0, 3)), float(rng.uniform(-math.pi, math.pi)))
    walk, odo = Rigid2.identity(), []
    for i, t in enumerate(truth):
        if i:
            walk = concat(walk, Rigid2(float(rng.normal(0, noise[1])), float(rng.normal(0, noise[1])),
                                       float(rng.normal(0, noise[0]))))
        odo.append(concat(concat(_line(t), walk), frame))  # the pass's line in the odometry's frame
    implied = [concat(o.inverse(), _line(a)) for o, a in zip(odo, alone, strict=True) if a is not None]
    yaw = math.atan2(np.mean([math.sin(m.yaw) for m in implied]), np.mean([math.cos(m.yaw) for m in implied]))
    rot = Rigid2(0.0, 0.0, yaw)
    xy = np.mean([_line(a).translation - rot.apply(o.translation)
                  for o, a in zip(odo, alone, strict=True) if a is not None], axis=0)
    start = Rigid2(float(xy[0]), float(xy[1]), yaw)
    # the fit moves that map by a small turn and shift about the robot's centre, not the odometry's origin
    passes = [_Pass(sw, mt.tag_height) for sw in sweeps]
    known = mt._references(refs)
    used = []
    for ps in passes:
        seen = [e for e in ps.sweep.epcs if e in known]
        used.append((ps.rows(seen), np.array([known[e] for e in seen], float).reshape(-1, 2)))

    def lines(g) -> list[Rigid2]:
        move = Rigid2(float(g[1]), float(g[2]), float(g[0]))
        return [concat(concat(o, start), move) for o in odo]

    def neg(g: np.ndarray) -> float:
        tot = 0.0
        for ps, line, (rows, q) in zip(passes, lines(g), used, strict=True):
            if len(rows) >= 3:
                tot += float(np.mean(ps.pose_coherence(np.array([line.yaw, line.x, line.y]), q, rows)))
        return -tot

    best = None
    for turn in (0.0, math.radians(-4), math.radians(4)):
        x0 = np.array([turn, 0.0, 0.0])
        res = minimize(neg, x0, method="Nelder-Mead",
                       options={"xatol": 1e-4, "fatol": 1e-6, "maxiter": 800,
                                "initial_simplex": x0 + np.vstack([np.zeros(3), 0.02 * np.eye(3)])})
        if best is None or res.fun < best.fun:
            best = res
    return [_pose(line, -best.fun / len(passes)) for line in lines(best.x)]


def trial(room: str, seed: int, offset: float, catalog, robot, realism: Realism | None = None,
          ways=WAYS, ghost_test: bool = True, joint: tuple[tuple[float, float], ...] = ()) -> dict:
    world = World(preset(room, seed=seed, part=PART, realism=realism), catalog)
    rng = np.random.default_rng([seed, 99])
    b2w = world.robot.base2world
    lateral = float(rng.uniform(-0.1, 0.1))
    world.parts[PART] = Rigid2(*b2w.apply(np.array([0.6, lateral])), b2w.yaw + float(rng.uniform(-np.pi, np.pi)))
    a = rng.uniform(-np.pi, np.pi)
    world.robot.set_hand(0.6 + offset * math.cos(a), lateral + offset * math.sin(a), float(rng.uniform(-0.3, 0.3)))
    tracks = scan_plan(b2w, world.scene.room.size, 4, 1.2, 2.0, speed=0.25, looks=looks(4))
    passes = [world.sar_pass(t, pass_id=f"p{i}") for i, t in enumerate(tracks)]
    sweeps = [assemble_sweep(p) for p, _ in passes]
    epcs = [t["epc"] for t in world.catalog["parts"][PART]["tags"]]
    w2b = b2w.inverse()
    part = world.parts[PART]
    centre = w2b.apply(np.array([part.x, part.y]))
    full = robot_references(robot, world.robot.hand_commanded)
    oracle = {sw.sweep_id: true_track(sw, p, tru, w2b) for sw, (p, tru) in zip(sweeps, passes, strict=True)}
    out = {}
    for way in ways:
        mt = MultiTrack() if ghost_test else MultiTrack(ghost_db=None)
        use = sweeps
        if way == "true poses":
            mt._calibrate = lambda ps, refs: oracle[ps.sweep.sweep_id][1]
            use = [oracle[sw.sweep_id][0] for sw in sweeps]
        pos, poses = mt.locate(use, epcs, robot_references(robot) if way == "base only" else full)
        if way == "service":
            alone = poses
        if not all(e in pos for e in epcs):
            out[way] = None
            continue
        out[way] = float(np.linalg.norm((pos[epcs[0]] + pos[epcs[1]]) / 2 - centre))
        if way == "service":
            out["heading"] = [abs(math.degrees(math.remainder(p.heading - oracle[sw.sweep_id][1].heading, 2 * math.pi)))
                              for p, sw in zip(poses, sweeps, strict=True) if p is not None]
    for deg, cm in joint if "service" in ways else ():
        name = JOINT.format(deg, cm)
        truth = [oracle[sw.sweep_id][1] for sw in sweeps]
        fitted = dict(zip((sw.sweep_id for sw in sweeps),
                          joint_poses(MultiTrack(), sweeps, truth, alone, full, (math.radians(deg), cm / 100),
                                      np.random.default_rng([seed, 98])), strict=True))
        mt = MultiTrack() if ghost_test else MultiTrack(ghost_db=None)
        mt._calibrate = lambda ps, refs, fitted=fitted: fitted[ps.sweep.sweep_id]
        try:
            pos, _ = mt.locate(sweeps, epcs, full)
        except InputError:
            pos = {}
        out[name] = (float(np.linalg.norm((pos[epcs[0]] + pos[epcs[1]]) / 2 - centre))
                     if all(e in pos for e in epcs) else None)
        out["heading " + name] = [abs(math.degrees(math.remainder(fitted[sw.sweep_id].heading - t.heading,
                                                                  2 * math.pi)))
                                  for sw, t in zip(sweeps, truth, strict=True)]
    return out


def ablate(args) -> int:
    catalog, robot = load_catalog(), default_catalog().robot("youbot")
    print(f"command: python tools/fine_scan_limits.py {' '.join(sys.argv[1:])}".rstrip())
    print("| world | scenes placed | centre error median / p75 (cm) | heading error median / p90 (°) |")
    print("|---|---|---|---|")
    variants = [("realistic defaults", Realism()), ("ideal", Realism.ideal())]
    variants += [(f"without {e}", dataclasses.replace(Realism(), **{e: False})) for e in EFFECTS]
    # near_metal is two effects: the gain a tag on metal loses, and its phase centre's shift
    variants += [("near_metal without its detuning", dataclasses.replace(Realism(), detune_contact_db=0.0)),
                 ("near_metal without its centre shift",
                  dataclasses.replace(Realism(), centre_shift_min=0.0, centre_shift_max=0.0)),
                 ("the robot's tags inlays", dataclasses.replace(Realism(), robot_tags="inlay"))]
    variants += [(f"the robot's tags on-metal tags, {loss:g} dB less than an inlay",
                  dataclasses.replace(Realism(), robot_tags="on_metal", on_metal_loss_db=loss)) for loss in (0, 3, 6)]
    if args.variants:
        variants = [(n, r) for n, r in variants if any(v in n for v in args.variants)]
    for name, realism in variants:
        err, head = [], []
        for room in args.rooms:
            for seed in range(args.first_seed, args.first_seed + args.seeds):
                try:
                    r = trial(room, seed, args.hand_offset, catalog, robot, realism, ways=("service",),
                              ghost_test=not args.no_ghost_test)
                except Exception as exc:  # a scene whose scan cannot be located: said, left out
                    print(f"  {name}, {room} seed {seed}: left out: {exc}", file=sys.stderr)
                    continue
                if r["service"] is not None:
                    err.append(100 * r["service"])
                head += r.get("heading", [])
        if err:
            print(f"| {name} | {len(err)} | {np.median(err):.1f} / {np.percentile(err, 75):.1f} | "
                  f"{np.median(head):.1f} / {np.percentile(head, 90):.1f} |", flush=True)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rooms", nargs="+", default=["small_lab", "cluttered_office", "large_hall"])
    scene_seeds.add_arguments(ap, "tuning", 4, first=1000)
    ap.add_argument("--hand-offset", type=float, default=0.05, help="hand from the part centre, metres")
    ap.add_argument("--ablate", action="store_true", help="each effect of the world off in turn")
    ap.add_argument("--variants", nargs="+", metavar="TEXT",
                    help="with --ablate: only the worlds whose name contains one of these")
    ap.add_argument("--no-ghost-test", action="store_true",
                    help="multitrack without its ghost test (ghost_db None; docs/sensing.md §5.6)")
    ap.add_argument("--joint-noise", nargs="+", type=float, default=[], metavar="DEG CM",
                    help="add the 'joint' way once per pair: the passes calibrated together, their relative "
                         "poses known to DEG degrees and CM centimetres per move between passes")
    args = ap.parse_args(argv)
    if len(args.joint_noise) % 2:
        ap.error("--joint-noise takes pairs: DEG CM [DEG CM ...]")
    joint = tuple(zip(args.joint_noise[0::2], args.joint_noise[1::2], strict=True))
    ways = (*WAYS, *(JOINT.format(*j) for j in joint))
    if args.ablate:
        return ablate(args)
    catalog, robot = load_catalog(), default_catalog().robot("youbot")
    print(f"command: python tools/fine_scan_limits.py {' '.join(sys.argv[1:] if argv is None else argv)}".rstrip())
    t0 = time.time()
    rows = []
    for room in args.rooms:
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            try:
                r = trial(room, seed, args.hand_offset, catalog, robot, ghost_test=not args.no_ghost_test, joint=joint)
            except Exception as exc:  # a scene whose scan cannot be located: said, left out
                print(f"  {room} seed {seed}: left out: {exc}", file=sys.stderr)
                continue
            rows.append(r)
            print(f"  {room} seed {seed}: " + ", ".join(
                f"{w} {'—' if r[w] is None else f'{100 * r[w]:.1f} cm'}" for w in ways), file=sys.stderr, flush=True)
    print(f"| way | scenes placed | centre error median / p75 / max (cm) |   ({len(rows)} scenes)")
    print("|---|---|---|")
    for w in ways:
        e = np.array([r[w] for r in rows if r[w] is not None]) * 100
        if len(e):
            print(f"| {w} | {len(e)} | {np.median(e):.1f} / {np.percentile(e, 75):.1f} / {e.max():.1f} |")
    for w, key in (("service", "heading"), *((w, "heading " + w) for w in ways[len(WAYS):])):
        h = np.array([x for r in rows for x in r.get(key, [])])
        if len(h):
            print(f"calibrated heading error per pass, {w}: median {np.median(h):.1f}°, p90 "
                  f"{np.percentile(h, 90):.1f}° ({len(h)} passes)")
    print(f"({time.time() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
