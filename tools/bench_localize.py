#!/usr/bin/env python3
"""Benchmark of the localization engine (issue: ≤ 1 ms median, ≤ 5 ms p99 per problem in-process).

Instances: 3 moves × 4 part tags × 9 robot tags (432 comparisons) with measured proximity
d·exp(σ·N(0,1)), σ = 0.05, so outlier rejection runs (ε mostly 0.05–0.15). The same instances go
through the generic formulation (the lifted Chebyshev centre as a linear programme, HiGHS through
scipy and PIQP through qpsolvers, same ε loop), and `rfcompass localize` is timed on 1000 of them
as a whole command, start-up included.

    python tools/bench_localize.py [--problems 1000] [--sigma 0.05] [--repeat 3]

With ``--repeat R`` each problem's time is its fastest of R solves: on a shared or virtual machine
single solves pick up pauses of the scheduler that have nothing to do with the problem; both
ways are worth printing, and docs/benchmarks.md records both.
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

from rfcompass.experiments.partition_sim import make_trial
from rfcompass.experiments.tables import cpu_model, markdown_table
from rfcompass.localization import LocalizeSettings, localize


def machine() -> str:
    return f"{cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}"


def time_solver(problems, solver: str, repeat: int = 1):
    """Wall and CPU ms per problem (the minimum over ``repeat`` solves, as ``timeit`` takes, so
    that a shared machine's scheduling pauses do not land in the percentiles), and the ε used."""
    settings = LocalizeSettings(solver=solver)
    ms = np.full(len(problems), np.inf)
    cpu = np.full(len(problems), np.inf)
    eps = []
    for r in range(repeat):
        for n, p in enumerate(problems):
            t0, c0 = time.perf_counter(), time.process_time()
            est = localize(p, settings)
            ms[n] = min(ms[n], (time.perf_counter() - t0) * 1e3)
            cpu[n] = min(cpu[n], (time.process_time() - c0) * 1e3)
            if r == 0:
                eps.append(est.epsilon)
    return ms, cpu, np.array(eps)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=1000)
    ap.add_argument("--sigma", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--repeat", type=int, default=1,
                    help="solve each problem this many times and keep its fastest (default 1: every solve counts)")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    trials = [make_trial(rng, robot_tags=9, part_tags=4, moves=3, motion="step", measured_noise=args.sigma)
              for _ in range(args.problems)]
    problems = [t.problem for t in trials]
    for p in problems[:20]:  # warm caches and imports
        localize(p)
    rows, ours = [], None
    load = os.getloadavg()[0]
    for solver in ("slices", "chebyshev", "chebyshev_piqp"):
        ms, cpu, eps = time_solver(problems, solver, args.repeat)
        if solver == "slices":
            ours = np.median(ms)
        rows.append([solver, float(np.median(ms)), float(np.percentile(ms, 99)), float(np.median(cpu)),
                     float(np.percentile(cpu, 99)), float(np.median(ms) / ours), f"{np.mean(eps):.3f}"])
    print(f"Localization solve time per problem, {args.problems} problems (3 moves × 4 part × 9 robot tags = "
          f"432 comparisons, σ = {args.sigma}, seed {args.seed}, best of {args.repeat}); "
          f"{machine()}; load average {load:.2f} "
          "(CPU time is the process's own, less sensitive to other load)\n")
    print(markdown_table(["solver", "wall median ms", "wall p99 ms", "CPU median ms", "CPU p99 ms",
                          "median / slices", "mean ε"], rows))
    print("\ntargets: slices median ≤ 1 ms, p99 ≤ 5 ms; the paper: 0.6 s per solve (CVX, MATLAB)\n")

    with tempfile.NamedTemporaryFile("w", suffix=".jsonl", delete=False) as f:
        for n, p in enumerate(problems):
            d = p.to_json()
            d["id"] = f"p{n}"
            f.write(json.dumps(d) + "\n")
        path = f.name
    try:
        t0 = time.perf_counter()
        res = subprocess.run([sys.executable, "-m", "rfcompass.cli", "localize", "--input", path],
                             capture_output=True, text=True, check=True)
        wall = time.perf_counter() - t0
    finally:
        os.unlink(path)
    answered = sum(1 for line in res.stdout.splitlines() if "error" not in json.loads(line))
    print(markdown_table(["command", "problems", "answered", "wall s (start-up included)", "target s"],
                         [["rfcompass localize --input", args.problems, answered, wall, 3.0 * args.problems / 1000]]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
