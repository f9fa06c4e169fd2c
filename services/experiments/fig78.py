"""Reproduce the paper's Fig. 7 and Fig. 8 (tables beside the paper's numbers, PNG plots).

Used by ``tools/fig7_moves.py``, ``tools/fig8_outliers.py`` and ``rfcompass report``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from ..core.frames import angle_diff
from ..localization import LocalizeSettings
from ..localization.engine import bounds_halfplanes
from ..localization.rows import Layout
from ..localization.solvers.lifted import _chebyshev_lp, _lifted_system
from .partition_figs import PAPER_FIG7, PAPER_FIG8, Errors, fig7, fig8
from .partition_sim import make_trial
from .tables import markdown_table, plot_bands, plot_cdfs

CONFIGS = [(6, 2, "reposition"), (6, 2, "active"), (9, 4, "reposition"), (9, 4, "active")]


def _progress(label):
    t0 = time.perf_counter()

    def tick(done, total):
        if done == total or done % max(1, total // 10) == 0:
            print(f"  {label}: {done}/{total} runs, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    return tick


def run_fig7(runs: int, max_moves: int, out: Path | None, seed: int = 7) -> tuple[str, dict]:
    results = {}
    for cfg in CONFIGS:
        rt, pt, motion = cfg
        results[cfg] = fig7(runs, max_moves, robot_tags=rt, part_tags=pt, motion=motion, seed=seed,
                            progress=_progress(f"fig7 {rt} robot / {pt} part tags, {motion}"))
    lines = [f"Fig. 7 — noise-free comparisons, part within 25 cm of the hand, {runs} runs per cell, "
             f"seed {seed}, all moves combined (noise-free odometry). Paper: {PAPER_FIG7}.", ""]
    header = ["robot/part tags", "motion", "moves", "centre median cm", "p10", "p90", "yaw median °", "p10", "p90"]
    rows = []
    for cfg, per_move in results.items():
        for n, errs in per_move.items():
            s = errs.summary()
            rows.append([f"{cfg[0]}/{cfg[1]}", cfg[2], n, s["centre_median_cm"], s["centre_p10_cm"], s["centre_p90_cm"],
                         s["yaw_median_deg"], s["yaw_p10_deg"], s["yaw_p90_deg"]])
    lines.append(markdown_table(header, rows))
    if out is not None:
        xs = list(range(1, max_moves + 1))
        for what, key, unit in (("centre", "centre", "cm"), ("orientation", "yaw", "°")):
            series = {}
            for cfg, per_move in results.items():
                sums = [per_move[n].summary() for n in xs]
                series[f"{cfg[0]}/{cfg[1]} tags, {cfg[2]}"] = (
                    [s[f"{key}_median_{'cm' if key == 'centre' else 'deg'}"] for s in sums],
                    [s[f"{key}_p10_{'cm' if key == 'centre' else 'deg'}"] for s in sums],
                    [s[f"{key}_p90_{'cm' if key == 'centre' else 'deg'}"] for s in sums],
                )
            plot_bands(out / f"fig7_{what}.png", xs, series, "moves combined", f"{what} error ({unit})",
                       f"Fig. 7 ({what}): median, p10–p90, {runs} runs")
    return "\n".join(lines), results


def relax_all(trial) -> tuple[float, float, float]:
    """The naive alternative: relax every row by the same slack until feasible (least-violated point)."""
    p = trial.problem
    layout = Layout.from_problem(p)
    rows = layout.rows(None, reduce=False)
    box_n, box_h = bounds_halfplanes(p, LocalizeSettings())
    G, h, _ = _lifted_system(rows, layout.pP, box_n, box_h)
    w, _ = _chebyshev_lp(G, h, "highs")
    return float(w[0]), float(w[1]), float(math.atan2(w[3], w[2]))


def run_fig8(runs: int, moves: int, out: Path | None, seed: int = 8, flip: float = 0.1) -> tuple[str, dict]:
    results: dict = {}
    for cfg in CONFIGS:
        rt, pt, motion = cfg
        results[cfg] = fig8(runs, moves, flip=flip, robot_tags=rt, part_tags=pt, motion=motion, seed=seed,
                            progress=_progress(f"fig8 {rt}/{pt} tags, {motion}"))
    # Baselines on the paper's tag counts: the paper's lifted interior point, and relaxing all rows.
    analytic = fig8(runs, moves, flip=flip, robot_tags=6, part_tags=2, motion="reposition", seed=seed,
                    settings=LocalizeSettings(solver="analytic"), progress=_progress("fig8 analytic centre"))
    relaxed = Errors()
    rng = np.random.default_rng(seed)
    for _ in range(runs):
        trial = make_trial(rng, robot_tags=6, part_tags=2, moves=moves, flip=flip)
        x, y, yaw = relax_all(trial)
        t = trial.part2last
        relaxed.centre.append(math.hypot(x - t.x, y - t.y))
        relaxed.yaw.append(abs(float(angle_diff(yaw, t.yaw))))
        relaxed.solve_ms.append(0.0)
    lines = [f"Fig. 8 — {flip:.0%} of comparisons flipped, {moves} moves combined, part within 25 cm of the hand, "
             f"{runs} runs per row, seed {seed}.", ""]
    header = ["robot/part tags", "motion", "method", "centre median cm", "p90", "yaw median °", "p90",
              "flipped dropped", "solve ms (median)"]
    rows = [["paper", "", "", PAPER_FIG8["centre_median_cm"], PAPER_FIG8["centre_p90_cm"],
             PAPER_FIG8["yaw_median_deg"], PAPER_FIG8["yaw_p90_deg"], "", ""]]
    for cfg, errs in results.items():
        s = errs.summary()
        rows.append([f"{cfg[0]}/{cfg[1]}", cfg[2], "slices + consensus", s["centre_median_cm"], s["centre_p90_cm"],
                     s["yaw_median_deg"], s["yaw_p90_deg"], f"{s['flipped_dropped']}/{s['flipped']}",
                     s["solve_ms_median"]])
    for label, errs in (("analytic (paper's IPM) + consensus", analytic), ("relax all rows (no rejection)", relaxed)):
        s = errs.summary()
        dropped = f"{s['flipped_dropped']}/{s['flipped']}" if "flipped" in s else "0"
        rows.append(["6/2", "reposition", label, s["centre_median_cm"], s["centre_p90_cm"], s["yaw_median_deg"],
                     s["yaw_p90_deg"], dropped, s["solve_ms_median"] or None])
    lines.append(markdown_table(header, rows))
    if out is not None:
        centre = {f"{c[0]}/{c[1]} tags, {c[2]}": np.array(e.centre) * 100 for c, e in results.items()}
        centre["6/2 analytic"] = np.array(analytic.centre) * 100
        centre["6/2 relax all"] = np.array(relaxed.centre) * 100
        plot_cdfs(out / "fig8_centre.png", centre, "centre error (cm)", f"Fig. 8: {flip:.0%} flipped, {moves} moves",
                  xmax=12)
        yaw = {f"{c[0]}/{c[1]} tags, {c[2]}": np.degrees(e.yaw) for c, e in results.items()}
        yaw["6/2 analytic"] = np.degrees(analytic.yaw)
        yaw["6/2 relax all"] = np.degrees(relaxed.yaw)
        plot_cdfs(out / "fig8_orientation.png", yaw, "orientation error (°)",
                  f"Fig. 8: {flip:.0%} flipped, {moves} moves", xmax=30)
    results["analytic"] = analytic
    results["relax_all"] = relaxed
    return "\n".join(lines), results


def main(argv=None, which: str = "both") -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000, help="runs per configuration (default 1000)")
    parser.add_argument("--quick", action="store_true", help="a small run (40 runs) for a fast check")
    parser.add_argument("--max-moves", type=int, default=6, help="Fig. 7: moves combined, 1..N (default 6)")
    parser.add_argument("--moves", type=int, default=3, help="Fig. 8: moves combined (default 3)")
    parser.add_argument("--seed", type=int, default=None, help="random seed (default 7 for Fig. 7, 8 for Fig. 8)")
    parser.add_argument("--out", type=Path, default=Path("out"), help="folder for the PNG plots (default out/)")
    args = parser.parse_args(argv)
    runs = 40 if args.quick else args.runs
    args.out.mkdir(parents=True, exist_ok=True)
    if which in ("both", "fig7"):
        text, _ = run_fig7(runs, args.max_moves, args.out, seed=7 if args.seed is None else args.seed)
        print(text + "\n")
    if which in ("both", "fig8"):
        text, _ = run_fig8(runs, args.moves, args.out, seed=8 if args.seed is None else args.seed)
        print(text + "\n")
    from .tables import can_plot

    print(f"plots in {args.out}/" if can_plot() else "no plots: pip install 'rf-compass[plot]'")
    return 0


__all__ = ["main", "run_fig7", "run_fig8"]
