#!/usr/bin/env python3
"""The network-fault matrix across three hosts, several runs each, as one table (docs/mesh.md).

    sudo python tools/bench_faults.py --runs 3 --log faults.jsonl      # runs, then prints the table
    python tools/bench_faults.py --table faults.jsonl                  # the table of runs already made

Each run is one case of ``tests/mesh/test_netns.py::test_fault_matrix`` (network namespaces: needs
root), which appends its outcome to the log: grasped or not, the wall time of the task, the robot
time (the world's clock over the task), passes and scans the reader made, the planner's retries
and waits, what tag_sensing lost or recovered, the restarts. The table gives, per case, the
grasps, the mean (min–max) of the times and what the fault cost against the runs without one.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
CASES = ("none", "link_down", "netem", "lossy", "router_restart", "sigstop")


def run(cases, runs: int, log: pathlib.Path) -> None:
    for i in range(runs):
        for case in cases:
            print(f"run {i + 1}/{runs}: {case}", flush=True)
            subprocess.run([sys.executable, "-m", "pytest", "-q", "-m", "faults", "-p", "no:cacheprovider",
                            str(ROOT / "tests" / "mesh" / "test_netns.py"), "-k", f"test_fault_matrix and {case}"],
                           env={**os.environ, "RFC_FAULT_LOG": str(log)}, cwd=ROOT, timeout=1200)


def _span(values) -> str:
    values = [v for v in values if v is not None]
    if not values:
        return "—"
    return f"{statistics.mean(values):.0f} ({min(values):.0f}–{max(values):.0f})"


def table(log: pathlib.Path) -> str:
    rows = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    by = {c: [r for r in rows if r["fault"] == c] for c in CASES}
    base = by["none"]
    b_wall = statistics.mean(r["wall_s"] for r in base) if base else None
    b_robot = statistics.mean(r["robot_time_s"] for r in base if r["robot_time_s"] is not None) if base else None
    out = ["| fault | runs | grasped | wall time s | extra wall s | robot time s | extra robot s | passes | scans "
           "| retries | waits | reads: gaps / stalls / late, passes incomplete → recovered / lost | restarts |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for c, rs in by.items():
        if not rs:
            continue
        wall = [r["wall_s"] for r in rs]
        robot = [r["robot_time_s"] for r in rs]
        extra_w = f"{statistics.mean(wall) - b_wall:+.0f}" if b_wall is not None and c != "none" else "—"
        extra_r = (f"{statistics.mean(v for v in robot if v is not None) - b_robot:+.0f}"
                   if b_robot is not None and c != "none" and any(v is not None for v in robot) else "—")

        def tot(k, rs=rs):
            return sum((r["sensing"].get(k) or 0) for r in rs)

        restarts: dict[str, int] = {}
        for r in rs:
            for name, n in r["restarts"].items():
                restarts[name] = restarts.get(name, 0) + n
        out.append(f"| {c} | {len(rs)} | {sum(r['grasped'] for r in rs)} | {_span(wall)} | {extra_w} | "
                   f"{_span(robot)} | {extra_r} | {_span([r['passes'] for r in rs])} | "
                   f"{_span([r['scans'] for r in rs])} | {sum(r['retries'] for r in rs)} | "
                   f"{sum(r['waits'] for r in rs)} | {tot('gaps')} / {tot('stalls')} / {tot('late')}, "
                   f"{tot('passes_incomplete')} → {tot('passes_recovered')} / {tot('passes_lost')} | "
                   f"{', '.join(f'{k} {v}' for k, v in sorted(restarts.items())) or '—'} |")
    return "\n".join(out) + "\n\nSums over the runs for retries, waits, reads and restarts; times as mean (min–max)."


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--cases", default=",".join(CASES), help=f"comma-separated, of {', '.join(CASES)}")
    ap.add_argument("--log", default="faults.jsonl", help="JSON lines the runs append to")
    ap.add_argument("--table", metavar="LOG", help="only print the table of an existing log")
    args = ap.parse_args(argv)
    if args.table:
        print(table(pathlib.Path(args.table)))
        return 0
    cases = [c for c in args.cases.split(",") if c]
    unknown = set(cases) - set(CASES)
    if unknown:
        ap.error(f"unknown cases {sorted(unknown)}; the cases are {', '.join(CASES)}")
    log = pathlib.Path(args.log).resolve()
    run(cases, args.runs, log)
    print(table(log))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
