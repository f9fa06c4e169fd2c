#!/usr/bin/env python3
"""Benchmark: sweep → proximity matrix, 13 tags × 200 positions (4 part tags × 9 robot tags).

Times, in-process and on the same profiles in the same run:
- the whole ``proximity_matrix(sweep, ..., "sar_dtw")`` (profiles + our vectorised banded DTW),
- our DTW alone on the 4 × 9 profile pairs,
- ``dtaidistance`` (C DTW, ``use_c=True``) on the same 36 pairs, with the same band and squared cost,
- the other methods' full matrices, for scale;
- ``multitrack``'s ``joint`` for one scan: 4 passes round the robot (``preset(..., n_tracks=4)``),
  the 2 tags of table_leg_1 and the robot's 9 tags, references the base tags (the hand tags are
  located like the part's) or base and hand tags (the arm's state known); with the passes
  calibrated one after another (1 thread) and side by side (``rfcompass.core.parallel.THREADS``).

- ``rfcompass proximity`` as a command, the default method, on single-pass sweeps with the
  robot's layout (``robot_layout``, the hand tags at the arm's pose): one file of ``--cli``
  sweeps (four passes of each of several small_lab scenes), start-up included, per sweep, with
  the default ``--jobs`` and with ``--jobs 1``; and the start-up alone (empty input).

One BLAS thread, as the services run (``rfcompass.cli.one_blas_thread``).

    python tools/bench_proximity.py [--repeat 200] [--cli 40]
"""

# ruff: noqa: E402 - numpy and what imports it load after one_blas_thread()
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

from rfcompass.cli import one_blas_thread

one_blas_thread()  # before numpy loads: one BLAS thread, as every service runs (rfcompass.cli)

import numpy as np

from rfcompass.catalog.model import default_catalog
from rfcompass.core import parallel
from rfcompass.experiments.tables import cpu_model
from rfcompass.proximity import proximity_matrix
from rfcompass.proximity.dtw import dtw_matrix
from rfcompass.proximity.methods.multitrack import MultiTrack, robot_references
from rfcompass.proximity.methods.sar_dtw import SarDtw
from rfcompass.tag_sensing import SweepConfig, assemble_sweep
from rfcompass.world import World, preset


def timed(fn, repeat: int) -> tuple[float, float]:
    """Median and minimum wall time of ``fn()`` in ms (the minimum is the cost without contention)."""
    fn()
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return 1e3 * float(np.median(ts)), 1e3 * float(np.min(ts))


def cli_lines(n: int) -> list[str]:
    """``n`` single-pass sweep lines with the robot's layout (four passes per small_lab scene)."""
    lines = []
    seed = 100
    while len(lines) < n:
        seed += 1
        w = World(preset("small_lab", seed=seed, part="table_leg_3", n_tracks=4))
        hand = {t.epc for t in w.tags() if t.body == "hand"}
        refs = robot_references(default_catalog().robot(w.scene.robot), w.robot.hand_commanded)
        layout = [{"epc": e, "xy": list(xy), "hand": e in hand} for e, xy in refs.items()]
        obj = [t.epc for t in w.tags() if t.body == "table_leg_3"]
        for i in range(4):
            sweep = assemble_sweep(w.sar_pass(i)[0], SweepConfig(n_positions=200))
            read = set(sweep.epcs)  # a user lists the tags the pass read
            if not read & set(obj):
                continue
            lines.append(json.dumps({**sweep.to_dict(), "id": f"s{seed}-{i}", "object_tags": sorted(read & set(obj)),
                                     "robot_tags": sorted(read & set(refs)), "robot_layout": layout}))
    return lines[:n]


def bench_cli(n: int, jobs: int | None = None) -> tuple[float, float, int]:
    """(ms per sweep of the whole command over a file, start-up included; start-up alone ms; answered);
    ``jobs`` its ``--jobs`` (default the command's: the cores, at most 4)."""
    lines = cli_lines(n)
    cmd = [sys.executable, "-m", "rfcompass.cli", "proximity", *([] if jobs is None else ["--jobs", str(jobs)])]
    with tempfile.NamedTemporaryFile("w", suffix=".jsonl", delete=False) as f:
        f.write("\n".join(lines) + "\n")
        path = f.name
    try:
        starts = []
        for _ in range(3):
            t0 = time.perf_counter()
            subprocess.run(cmd, input="", capture_output=True, text=True, check=True)
            starts.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        res = subprocess.run([*cmd, "--input", path], capture_output=True, text=True, check=True)
        wall = time.perf_counter() - t0
    finally:
        os.unlink(path)
    answered = sum(1 for line in res.stdout.splitlines() if "error" not in json.loads(line))
    return 1e3 * wall / len(lines), 1e3 * float(np.median(starts)), answered


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=200)
    ap.add_argument("--cli", type=int, default=40, help="single-pass sweeps through the command (0: skip)")
    args = ap.parse_args(argv)
    world = World(preset("small_lab", seed=0, part="table_leg_6"))
    p, _ = world.sar_pass()
    sw = assemble_sweep(p, SweepConfig(n_positions=200))
    tags = world.tags()
    obj = [t.epc for t in tags if t.body == "table_leg_6"]
    rob = [t.epc for t in tags if t.body in ("hand", "base")]
    assert sw.iq.shape == (13, 200), sw.iq.shape
    m = SarDtw()
    prof = m.profiles(sw)
    rows = {e: i for i, e in enumerate(sw.epcs)}
    po, pr = prof[[rows[e] for e in obj]], prof[[rows[e] for e in rob]]
    band = round(m.band * m.n_angles)
    results = [
        ("proximity_matrix sar_dtw (profiles + DTW)", timed(lambda: proximity_matrix(sw, obj, rob, m), args.repeat)),
        ("  our DTW only, 36 pairs, absolute-difference cost",
         timed(lambda: dtw_matrix(po, pr, band=band), args.repeat)),
        ("  our DTW only, 36 pairs, squared cost", timed(lambda: dtw_matrix(po, pr, band=band, cost="sq"),
                                                          args.repeat)),
    ]
    try:
        from dtaidistance import dtw as dtai

        def peer():
            return [[dtai.distance(a, b, window=band + 1, use_c=True) for b in pr] for a in po]

        ours = dtw_matrix(po, pr, band=band, cost="sq")
        agree = np.allclose(np.array(peer()), ours)
        results.append((f"  dtaidistance C, 36 pairs, squared cost (agrees: {agree})", timed(peer, args.repeat)))
        results.append(("  dtaidistance distance_matrix_fast, 13 x 13 profiles",
                        timed(lambda: dtai.distance_matrix_fast(prof, window=band + 1), args.repeat)))
    except ImportError:
        results.append(("  dtaidistance not installed (extra 'bench')", (float("nan"), float("nan"))))
    for name in ("sar_l1", "coherence", "nearfield", "phase_diff", "phase_along"):
        rep = args.repeat if name in ("sar_l1", "coherence") else max(3, args.repeat // 40)
        results.append((f"proximity_matrix {name}", timed(lambda n=name: proximity_matrix(sw, obj, rob, n), rep)))
    scan = World(preset("small_lab", seed=0, part="table_leg_1", n_tracks=4))
    sweeps = [assemble_sweep(scan.sar_pass(i)[0], SweepConfig(n_positions=200)) for i in range(4)]
    s_obj = [t.epc for t in scan.tags() if t.body == "table_leg_1"]
    s_rob = [t.epc for t in scan.tags() if t.body in ("hand", "base")]
    youbot = default_catalog().robot(scan.scene.robot)
    rep = max(3, args.repeat // 40)
    threads = parallel.THREADS
    for n_threads in sorted({1, threads}):
        parallel.THREADS = n_threads  # the passes calibrated side by side, or one after another
        for label, refs in (("base tags", robot_references(youbot)),
                            ("base + hand tags", robot_references(youbot, scan.robot.hand_commanded))):
            mt = MultiTrack(references=refs)
            results.append((f"multitrack joint, 4 passes x {len(s_obj)} part + {len(s_rob)} robot tags, references "
                            f"{label}, {n_threads} thread(s)", timed(lambda m=mt: m.joint(sweeps, s_obj, s_rob), rep)))
    parallel.THREADS = threads
    print(f"# 13 tags x 200 positions, profiles of {m.n_angles} angles, band {band}; {args.repeat} runs")
    print(f"# {cpu_model()}, nproc {os.cpu_count()}, python {platform.python_version()}, numpy {np.__version__}")
    print(f"# load average before the run: {os.getloadavg()[0]:.2f}")
    print("| what | median ms | min ms |")
    print("|---|---|---|")
    for name, (med, low) in results:
        print(f"| {name} | {med:.3f} | {low:.3f} |")
    if args.cli:
        one, _, _ = bench_cli(args.cli, jobs=1)
        per, start, answered = bench_cli(args.cli)
        print(f"| rfcompass proximity (default method), {args.cli} single-pass sweeps with robot_layout, "
              f"start-up included, per sweep ({answered} answered) | {per:.1f} | |")
        print(f"| the same with --jobs 1 (one line at a time) | {one:.1f} | |")
        print(f"| rfcompass proximity, start-up alone | {start:.1f} | |")
    med, low = results[0][1]
    print(f"\ntarget <= 5 ms for the sar_dtw matrix: {'met' if med <= 5 else 'NOT met'} "
          f"(median {med:.2f} ms, min {low:.2f} ms)")
    if args.cli:
        print(f"target <= 50 ms per single-pass sweep at the command, start-up included: "
              f"{'met' if per <= 50 else 'NOT met'} ({per:.1f} ms)")
    mt_ms = next(t[0] for name, t in results if name.startswith("multitrack") and "hand" in name
                 and f"{threads} thread" in name)
    print(f"target <= 150 ms for a four-pass scan -> estimate (multitrack joint): "
          f"{'met' if mt_ms <= 150 else 'NOT met'} ({mt_ms:.0f} ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
