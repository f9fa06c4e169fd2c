#!/usr/bin/env python3
"""Wall time of the simulated world: one scan of the demo's chain, four passes round the robot.

The scene is the world runner's fetch scene (``rfcompass.world.service.scene_for`` with the demo's
settings: ``small_lab``, the part 2 m away, :func:`rfcompass.world.tracks.scan_plan` with four
passes 1.2 m from the robot, 2 m long), in line of sight and with the §6.1 board before every
pass (NLOS, as the runner places it). Each row times ``World.sar_pass`` for the four passes of
one scan (world construction not counted), per seed, and prints the median and the range over
the seeds of the wall time and of the process's CPU time (less sensitive to a shared machine),
with the reads per pass.

    python tools/bench_world.py                  # seeds 0-4
    python tools/bench_world.py --seeds 0 1 2

``--save FILE`` writes every pass's reads and channels (the power grid's and the reads') to an
``.npz``; ``--against FILE`` compares this checkout's with a file another checkout saved (the same
seeds): whether the reads are identical and the largest relative difference of the channels.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import time

import numpy as np

from rfcompass.catalog.model import default_catalog
from rfcompass.experiments.tables import cpu_model
from rfcompass.world import World, reader
from rfcompass.world.service import Settings, board_for, scene_for
from rfcompass.world.tracks import scan_plan


def one_scan(seed: int, nlos: bool, catalog: dict, keep: dict | None = None) -> tuple[float, float, float]:
    """(wall seconds, CPU seconds of four passes, mean reads per pass) for one seed; with ``keep``,
    each pass's reads and channels go into it (``--save``)."""
    s = Settings(room="small_lab", seed=seed, part="table_leg_3", distance=2.0, nlos=nlos, track_plan="scan",
                 tracks_per_scan=4, reader_stand=1.2, track_length=2.0)
    scene = scene_for(s)
    world = World(scene, catalog=catalog)
    tracks = scan_plan(world.robot.base2world, scene.room.size, 4, s.reader_stand, s.track_length)
    rng = np.random.default_rng([seed, 41])
    reads = []
    channels: list[np.ndarray] = []
    if keep is not None:  # the channels of the power grid and of the reads, as the pass computes them
        def spy(*a):
            channels.append(h := real_channels(*a))
            return h
        real_channels, reader._channels = reader._channels, spy
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        for i, tr in enumerate(tracks):
            if nlos:
                board, posts = board_for(tr, world.robot.base2world.translation, rng)
                world.scene = dataclasses.replace(scene, panels=(*scene.panels, board),
                                                  scatterers=(*scene.scatterers, *posts))
            p, _ = world.sar_pass(tr, pass_id=f"bench{i}")
            reads.append(len(p.reads))
            if keep is not None:
                key = f"{'nlos' if nlos else 'los'}_{seed}_{i}"
                keep.update({f"{key}_phase": p.reads.phase_raw, f"{key}_rssi": p.reads.rssi_dbm,
                             f"{key}_time": p.reads.timestamp_us, f"{key}_epc": p.reads.epc,
                             f"{key}_grid": channels[-2], f"{key}_reads": channels[-1]})
    finally:
        if keep is not None:
            reader._channels = real_channels
    return time.perf_counter() - t0, time.process_time() - c0, float(np.mean(reads))


def compare(mine: dict, path: str) -> None:
    """Print, pass by pass, whether the reads are the same as the saved ones and how far the channels are."""
    theirs = np.load(path)
    print("\n| pass (scene_seed_pass) | reads identical | channels, max relative difference |")
    print("|---|---|---|")
    for key in sorted({k.rsplit("_", 1)[0] for k in mine}):
        if f"{key}_phase" not in theirs.files:
            print(f"| {key} | not in {path} | |")
            continue
        same = all(np.array_equal(mine[f"{key}_{f}"], theirs[f"{key}_{f}"]) for f in ("phase", "rssi", "time", "epc"))
        pairs = [(mine[f"{key}_{f}"], theirs[f"{key}_{f}"]) for f in ("grid", "reads")]
        rel = [np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-30)) for a, b in pairs if a.shape == b.shape]
        print(f"| {key} | {'yes' if same else 'no'} | {max(rel):.1e} |" if rel else f"| {key} | no | (other reads) |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--save", metavar="FILE", help="write the passes' reads and channels to FILE (.npz)")
    ap.add_argument("--against", metavar="FILE", help="compare the passes with a FILE --save wrote")
    args = ap.parse_args()
    keep = {} if (args.save or args.against) else None
    catalog = default_catalog().to_file_dict()
    print(f"{os.cpu_count()} cores ({cpu_model()}), load average {os.getloadavg()[0]:.2f} before the run; "
          f"seeds {args.seeds}")
    print()
    print("| scene | wall s per 4-pass scan, median (min-max) | CPU s, median (min-max) | reads per pass |")
    print("|---|---|---|---|")
    for nlos in (False, True):
        runs = [one_scan(seed, nlos, catalog, keep) for seed in args.seeds]
        wall, cpu = [r[0] for r in runs], [r[1] for r in runs]
        cells = [f"{statistics.median(v):.2f} ({min(v):.2f}-{max(v):.2f})" for v in (wall, cpu)]
        print(f"| small_lab {'NLOS' if nlos else 'LOS'} | {cells[0]} | {cells[1]} | "
              f"{statistics.mean(r[2] for r in runs):.0f} |")
    print(f"\nload average {os.getloadavg()[0]:.2f} after the run")
    if args.save:
        np.savez_compressed(args.save, **keep)
        print(f"saved the passes to {args.save}")
    if args.against:
        compare(keep, args.against)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
