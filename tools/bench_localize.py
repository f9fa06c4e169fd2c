#!/usr/bin/env python3
"""Benchmark of the localization engine and of `rfcompass localize` (issues 2 and 14).

1. `rfcompass localize` as a command on bare comparisons with 10 % flipped (the maximum-consensus
   path), 3 moves, 6 robot / 2 part tags and 9 robot / 4 part tags (Fig. 8's settings):
   - per problem: one process is started and fed one line at a time; the time from writing a
     problem to reading its answer, median and p99 (the process's start-up not included);
   - start-up alone: the command on empty input, median of 5 runs;
   - the whole command over all the problems from a file, start-up included, per problem: with
     the default ``--jobs`` (worker processes on the cores) and with ``--jobs 1``.
2. In process, measured proximity: 3 moves × 4 part tags × 9 robot tags (432 comparisons) with
   log-normal noise σ = 0.05, so the ε loop of outlier rejection runs (ε mostly 0.05–0.15); the
   same instances through the generic formulation (the lifted Chebyshev centre as a linear
   programme, HiGHS through scipy and PIQP through qpsolvers, same ε loop).

    python tools/bench_localize.py [--problems 1000] [--sigma 0.05] [--repeat 3] [--only cli|solve]

With ``--repeat R`` each in-process problem's time is its fastest of R solves: on a shared or
virtual machine single solves pick up pauses of the scheduler that have nothing to do with the
problem; both ways are worth printing, and docs/benchmarks.md records both.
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

CLI = [sys.executable, "-m", "rfcompass.cli", "localize"]
TARGET_CLI_MS, TARGET_CLI_P99_MS, TARGET_SOLVE_MS = 2.0, 20.0, 0.5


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


def bare_lines(n: int, robot_tags: int, part_tags: int, seed: int) -> list[str]:
    """JSON lines of ``n`` bare-comparison problems with 10 % of the comparisons flipped."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        d = make_trial(rng, robot_tags=robot_tags, part_tags=part_tags, moves=3, flip=0.1).problem.to_json()
        d["id"] = f"p{k}"
        out.append(json.dumps(d))
    return out


def cli_per_problem(lines: list[str]) -> tuple[np.ndarray, int]:
    """Round trip of each line through one running command (ms), and how many were answered."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(CLI, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1, env=env)
    ms, answered = [], 0
    try:
        proc.stdin.write("{}\n")  # answered with an error once the command has started: not timed
        proc.stdin.flush()
        proc.stdout.readline()
        for line in lines:
            t0 = time.perf_counter()
            proc.stdin.write(line + "\n")
            proc.stdin.flush()
            out = proc.stdout.readline()
            ms.append((time.perf_counter() - t0) * 1e3)
            answered += "error" not in json.loads(out)
    finally:
        proc.stdin.close()
        proc.wait(timeout=60)
    return np.array(ms), answered


def cli_startup(runs: int = 5) -> float:
    """Median wall time of the command on empty input, ms."""
    ms = []
    for _ in range(runs):
        t0 = time.perf_counter()
        subprocess.run(CLI, input="", capture_output=True, text=True, check=True)
        ms.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(ms))


def cli_whole(lines: list[str], jobs: int | None = None) -> tuple[float, int]:
    """Wall time of the command over a file of the lines, start-up included (s), and answers;
    ``jobs`` its ``--jobs`` (default the command's: worker processes on the cores)."""
    with tempfile.NamedTemporaryFile("w", suffix=".jsonl", delete=False) as f:
        f.write("\n".join(lines) + "\n")
        path = f.name
    try:
        t0 = time.perf_counter()
        res = subprocess.run([*CLI, "--input", path, *([] if jobs is None else ["--jobs", str(jobs)])],
                             capture_output=True, text=True, check=True)
        wall = time.perf_counter() - t0
    finally:
        os.unlink(path)
    return wall, sum(1 for line in res.stdout.splitlines() if "error" not in json.loads(line))


def bench_cli(n: int, seed: int) -> str:
    startup = cli_startup()
    rows = []
    for robot_tags, part_tags in ((6, 2), (9, 4)):
        lines = bare_lines(n, robot_tags, part_tags, seed)
        per, answered = cli_per_problem(lines)
        wall, answered_whole = cli_whole(lines)
        one, _ = cli_whole(lines, jobs=1)
        rows.append([f"{robot_tags} / {part_tags}", n, f"{answered}/{answered_whole}", float(np.median(per)),
                     float(np.percentile(per, 99)), float(per.max()), startup, wall * 1e3 / n, one * 1e3 / n])
    load = os.getloadavg()[0]
    head = (f"`rfcompass localize`, bare comparisons, 10 % flipped, 3 moves, {n} problems per row, seed {seed}; "
            f"{machine()}; load average {load:.2f}\n")
    table = markdown_table(["robot / part tags", "problems", "answered (per line / file)", "per problem median ms",
                            "p99 ms", "max ms", "start-up alone ms", "file, start-up included, ms per problem",
                            "the same, --jobs 1"],
                           rows)
    return (head + "\n" + table + f"\n\ntargets: ≤ {TARGET_CLI_MS} ms per problem start-up included, "
            f"p99 ≤ {TARGET_CLI_P99_MS} ms\n")


def bench_solve(n: int, sigma: float, seed: int, repeat: int) -> str:
    rng = np.random.default_rng(seed)
    problems = [make_trial(rng, robot_tags=9, part_tags=4, moves=3, motion="step", measured_noise=sigma).problem
                for _ in range(n)]
    for p in problems[:20]:  # warm caches and imports
        localize(p)
    rows, ours = [], None
    load = os.getloadavg()[0]
    for solver in ("slices", "chebyshev", "chebyshev_piqp"):
        ms, cpu, eps = time_solver(problems, solver, repeat)
        if solver == "slices":
            ours = np.median(ms)
        rows.append([solver, float(np.median(ms)), float(np.percentile(ms, 99)), float(np.median(cpu)),
                     float(np.percentile(cpu, 99)), float(np.median(ms) / ours), f"{np.mean(eps):.3f}"])
    head = (f"Localization solve time per problem in process, {n} problems (3 moves × 4 part × 9 robot tags = "
            f"432 comparisons, σ = {sigma}, seed {seed}, best of {repeat}); {machine()}; load average {load:.2f} "
            "(CPU time is the process's own, less sensitive to other load)\n")
    table = markdown_table(["solver", "wall median ms", "wall p99 ms", "CPU median ms", "CPU p99 ms",
                            "median / slices", "mean ε"], rows)
    return (head + "\n" + table + f"\n\ntargets: slices median ≤ {TARGET_SOLVE_MS} ms; "
            "the paper: 0.6 s per solve (CVX, MATLAB)\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=1000)
    ap.add_argument("--sigma", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=11, help="seed of the measured-proximity instances")
    ap.add_argument("--cli-seed", type=int, default=14, help="seed of the bare-comparison instances")
    ap.add_argument("--repeat", type=int, default=1,
                    help="solve each problem this many times and keep its fastest (default 1: every solve counts)")
    ap.add_argument("--only", choices=("cli", "solve"), help="run one of the two parts")
    args = ap.parse_args(argv)
    if args.only in (None, "cli"):
        print(bench_cli(args.problems, args.cli_seed))
    if args.only in (None, "solve"):
        print(bench_solve(args.problems, args.sigma, args.seed, args.repeat))
    return 0


if __name__ == "__main__":
    sys.exit(main())
