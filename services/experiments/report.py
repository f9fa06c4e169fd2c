"""``rfcompass report``: the paper's evaluation (§6) through the running services, beside the paper.

Runs, on this machine, a Zenoh router and the services as separate processes (on a free
loopback port) and:

1. **navigation** (§6.1, Fig. 10/11): fetch scenes in ``large_hall`` with the robot 2–6 m from
   ``table_leg_3``, LOS and NLOS, the planner driven by ``localization`` (RF-Compass) and by
   ``mocap`` (the VICON baseline) on the same seeds; path length over the straight line;
2. **accuracy** (§6.2, Fig. 12/13): the part within 25 cm of the hand, 1 / 2 / 4 part tags, the
   planner's positioning moves, the estimate of ``localization`` against the truth;
3. **grasping** (§6.3, Fig. 14/15): attempts until a grasp succeeds, trace-driven by the errors of
   (2), 1000 runs per gripper (7.5 / 8.5 / 10 cm), and the same with the paper's own error
   figures as a check of the grasp model;
4. **Fig. 7/8** (§4): :func:`rfcompass.experiments.fig78.run_fig7` / ``run_fig8``;
5. **fetch**: whole tasks (:mod:`rfcompass.experiments.fetching`): grasped, first attempt, robot time
   (median, p90), wall time, error at the grasp, the calibration of the uncertainty (coverage of the
   1σ / 2σ ellipses, LOS and NLOS) and the precision of "go".

With ``--baseline`` (on unless ``--quick``) navigation and fetch run again on a mesh of the ``paper``
profile (the paper's chain: SAR + DTW, comparisons, the last 3 moves, D/2 steps), a column beside ours.

Writes ``OUT/report.md`` (our numbers beside the paper's, world, seeds, settings and machine
stated), ``OUT/results.json`` (every run) and PNG figures; progress goes to stderr. The services
run with their default settings (the current default chain) unless ``--set`` says otherwise.
``--quick`` runs every experiment small enough for CI (a few minutes on 2 cores): its numbers
show the wiring works, not what the system achieves.

    rfcompass report --out report            # the full evaluation (about an hour on 2 cores)
    rfcompass report --quick --out /tmp/r    # every experiment, small
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import pathlib
import platform
import subprocess
import sys
import time
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from ..catalog.model import default_catalog
from ..core.errors import ConfigError
from ..grasp.model import GraspModel
from . import accuracy, fetching, grasping, navigation
from . import seeds as scene_seeds
from .calibration import table as calibration_table
from .tables import can_plot, fmt, markdown_table, plot_cdfs

EXPERIMENTS = ("navigation", "accuracy", "grasping", "fig78", "fetch")


@dataclass
class Plan:
    """How much of each experiment to run (from the command line)."""

    quick: bool
    only: tuple[str, ...]
    room: str
    seed: int
    nav_runs: int
    nav_settings: tuple[str, ...]
    acc_trials: int
    acc_settings: tuple[str, ...]
    grasp_runs: int
    grasp_cap: int
    fig7_runs: int
    fig8_runs: int
    fetch_runs: int = 10
    fetch_settings: tuple[str, ...] = ("los", "nlos")
    baseline: bool = True
    fetch: dict = field(default_factory=dict)

    @classmethod
    def from_args(cls, a: argparse.Namespace) -> Plan:
        q = a.quick

        def pick(value, full, quick):
            return value if value is not None else (quick if q else full)

        only = tuple(a.only or EXPERIMENTS)
        if a.seed < 0:
            raise ConfigError(f"--seed is a scene seed, 0 or more, not {a.seed}")
        for name in only:
            if name not in EXPERIMENTS:
                raise ConfigError(f"--only takes {', '.join(EXPERIMENTS)}, got {name!r}")
        # quick: fewer base moves, hand moves and lost scans per task, so that every task is short;
        # still the base moves that the farthest start needs (a 6 m start takes 4 moves of 1.5 m),
        # or no localizer, the motion-capture baseline included, could reach the part
        fetch = {"max_nav_steps": navigation.quick_nav_steps(), "lost_scans": 2, "max_hand_moves": 2} if q else {}
        baseline = (not q) if getattr(a, "baseline", None) is None else a.baseline
        return cls(q, only, a.room, a.seed, pick(a.nav_runs, 10, 1), tuple(a.nav_settings or ("los", "nlos")),
                   pick(a.acc_trials, 10, 1), tuple(a.acc_settings or (("los",) if q else ("los", "nlos"))),
                   pick(a.grasp_runs, 1000, 200), 100, pick(a.fig7_runs, 1000, 20), pick(a.fig8_runs, 200, 3),
                   pick(getattr(a, "fetch_runs", None), 10, 1),
                   tuple(getattr(a, "fetch_settings", None) or (("los",) if q else ("los", "nlos"))), baseline, fetch)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="rfcompass-report", type=pathlib.Path,
                        help="folder for report.md, results.json, the PNGs and the services' logs")
    parser.add_argument("--quick", action="store_true", help="every experiment, small (for CI)")
    parser.add_argument("--only", action="append", choices=EXPERIMENTS,
                        help="run only this experiment (repeatable); grasping uses this report's accuracy runs")
    parser.add_argument("--room", default="large_hall", help="room preset (default large_hall: 2-6 m fits)")
    parser.add_argument("--seed", type=int, default=scene_seeds.EVALUATION_FIRST,
                        help=f"first scene seed; run i uses seed + i (default {scene_seeds.EVALUATION_FIRST}: the "
                             "evaluation seeds, no setting was chosen on them; rfcompass.experiments.seeds)")
    parser.add_argument("--nav-runs", type=int, help="navigation runs per setting and system (default 10, quick 1)")
    parser.add_argument("--nav-settings", nargs="+", choices=("los", "nlos"), help="default: los nlos")
    parser.add_argument("--acc-trials", type=int, help="accuracy trials per part and setting (default 10, quick 1)")
    parser.add_argument("--acc-settings", nargs="+", choices=("los", "nlos"),
                        help="default: los nlos (quick: los)")
    parser.add_argument("--grasp-runs", type=int, help="grasping runs per gripper (default 1000, quick 200)")
    parser.add_argument("--fig7-runs", type=int, help="Fig. 7 runs per configuration (default 1000, quick 20)")
    parser.add_argument("--fig8-runs", type=int, help="Fig. 8 runs per configuration (default 200, quick 3)")
    parser.add_argument("--fetch-runs", type=int, help="fetch scenes per setting (default 10, quick 1)")
    parser.add_argument("--fetch-settings", nargs="+", choices=("los", "nlos"), help="default: los nlos (quick: los)")
    parser.add_argument("--baseline", action=argparse.BooleanOptionalAction, default=None,
                        help="run navigation and fetch with the paper profile too (default: yes, no with --quick)")
    parser.add_argument("--set", dest="overrides", metavar="SERVICE.KEY=VALUE", action="append", default=[],
                        help="a setting of one service for every run, e.g. --set proximity.method=coherence")
    from ..run import add_profile_argument

    add_profile_argument(parser)


def _split(items: list[str]) -> dict[str, list[str]]:
    from ..run import SERVICES

    out: dict[str, list[str]] = defaultdict(list)
    for item in items:
        name, dot, kv = item.partition(".")
        if not dot or "=" not in kv or name not in SERVICES:
            raise ConfigError(f"--set expects SERVICE.KEY=VALUE with a service of {sorted(SERVICES)}, got {item!r}")
        out[name].append(kv)
    return dict(out)


def _settings_used(overrides: dict[str, list[str]], profile: str | None = None) -> dict:
    """The settings the services run with (profile, defaults, --set) that decide the numbers."""
    from ..run import load

    def get(name):
        return load(name, None, overrides.get(name, ()), profile)[1]

    prox, loc, world = get("proximity"), get("localization"), get("world")
    return {"proximity.method": prox.method, "localization.max_moves": loc.max_moves,
            "localization.max_travel": loc.max_travel, "localization.engine": loc.engine or "defaults",
            "world.tracks_per_scan": world.tracks_per_scan, "world.reader_stand": world.reader_stand,
            "world.track_length": world.track_length, "world.hopping": world.hopping,
            "world.ideal": world.ideal, "world.realism": dict(world.realism)}


def _machine() -> dict:
    cpu = ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), "")
    except OSError:
        pass
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = None
    commit = ""
    try:
        here = pathlib.Path(__file__).resolve().parent
        commit = subprocess.run(["git", "-C", str(here), "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return {"nproc": os.cpu_count(), "cpu": cpu or platform.processor(), "python": platform.python_version(),
            "load_average_at_start": load, "commit": commit or "unknown"}


class Progress:
    def __init__(self):
        self.t0 = time.monotonic()

    def __call__(self, line: str) -> None:
        print(f"[{time.monotonic() - self.t0:6.0f} s] {line}", file=sys.stderr, flush=True)


# -- grasping from the accuracy runs -------------------------------------------------------------
def measured_samples(runs: list[accuracy.AccRun], tags: int) -> grasping.ErrorSamples | None:
    rs = [r for r in runs if r.tags == tags and r.error_along is not None and r.error_yaw is not None]
    if not rs:
        return None
    settings = sorted({r.setting.upper() for r in rs})
    return grasping.ErrorSamples(np.array([[r.error_along, r.error_across] for r in rs]),
                                 np.array([r.error_yaw for r in rs]),
                                 f"our {len(rs)} accuracy trials ({'/'.join(settings)})")


def run_grasping(acc_runs: list[accuracy.AccRun], plan: Plan, log) -> dict:
    cat = default_catalog()
    part = cat.part("table_leg_1")
    out: dict = {"rows": [], "curves": {}, "cap": plan.grasp_cap}
    rng = np.random.default_rng([plan.seed, 63])
    sources = []
    for tags in (2, 4):
        measured = measured_samples(acc_runs, tags)
        if measured is not None:
            sources.append(("ours", tags, measured))
        c, y = accuracy.PAPER_ACC[tags]
        sources.append(("paper's figures", tags, grasping.paper_samples(c / 100, math.radians(y), 1000, rng)))
    for label, tags, samples in sources:
        for g in grasping.GRIPPERS:
            gripper = cat.gripper(g)
            model = GraspModel(part.width, part.length, gripper.aperture)
            att = grasping.attempts_until_grasped(samples, model, plan.grasp_runs, rng, plan.grasp_cap)
            s = grasping.summarize(att, plan.grasp_cap)
            out["rows"].append({"errors": label, "source": samples.source, "tags": tags, "gripper": g,
                                "aperture_cm": gripper.aperture * 100, **s,
                                "paper": grasping.PAPER_GRASP.get((tags, g), "—")})
            out["curves"][f"{tags}|{label}|{g}"] = att.tolist()
        log(f"[grasping] {tags} tags, {label}: {plan.grasp_runs} runs per gripper done")
    return out


def grasp_table(g: dict) -> str:
    rows = []
    for r in g["rows"]:
        mean = f"{'≥ ' if r['not_grasped'] else ''}{r['mean']:.2f}"
        rows.append([r["tags"], f"{r['aperture_cm']:.1f} cm", r["errors"], r["runs"], mean, r["median"],
                     f"{r['first_try'] * 100:.0f} %", r["not_grasped"], r["paper"]])
    return markdown_table(["part tags", "gripper", "errors from", "runs", "mean attempts", "median",
                           "first try", f"not grasped in {g['rows'][0]['cap'] if g['rows'] else 0}", "paper"], rows)


def grasp_plots(g: dict, out: pathlib.Path) -> list[str]:
    names = []
    for tags, fig in ((2, "fig14"), (4, "fig15")):
        series = {}
        for key, att in g["curves"].items():
            t, label, gripper = key.split("|")
            if int(t) == tags:
                a = default_catalog().gripper(gripper).aperture * 100
                missed = sum(1 for v in att if v > g["cap"])
                note = f", {missed}/{len(att)} not grasped in {g['cap']}" if missed else ""
                series[f"{a:.1f} cm, {label}{note}"] = att
        if series and plot_cdfs(out / f"{fig}_attempts.png", series, "attempts until the part is grasped",
                                f"Fig. {fig[3:]}: {tags} part tags, trace-driven", xmax=20 if tags == 2 else 10):
            names.append(f"{fig}_attempts.png")
    return names


def _grasp_verdicts(g: dict) -> list[str]:
    """Plain sentences: each of the paper's grasp statements against ours, and the model check."""
    lines = []
    rows = {(r["tags"], r["gripper"], r["errors"]): r for r in g["rows"]}
    for (tags, gr), paper in grasping.PAPER_GRASP.items():
        for errors in ("ours", "paper's figures"):
            r = rows.get((tags, gr, errors))
            if r is None:
                continue
            head = f"{tags} tags, {r['aperture_cm']:.1f} cm gripper"
            if "first try" in paper:
                target = 0.8 if ">" in paper else 0.9
                ok = r["first_try"] >= target
                got = f"{r['first_try'] * 100:.0f} % first try"
                agrees = ok if ">" in paper else abs(r["first_try"] - target) <= 0.05
            else:
                target = float(paper.split()[1])
                ok = r["mean"] <= target and not r["not_grasped"]
                got = f"mean {'≥ ' if r['not_grasped'] else ''}{r['mean']:.1f} attempts"
                agrees = not r["not_grasped"] and abs(r["mean"] - target) <= 0.25 * target
            if errors == "ours":
                lines.append(f"{head}, with our measured errors: {got} (paper: {paper}) — "
                             f"{'at least the paper' if ok else 'short of the paper'}.")
            else:
                verdict = "consistent" if agrees else (
                    "not consistent: Gaussian errors of those medians do not give the paper's figure in this model")
                lines.append(f"{head}, model check with the paper's own medians: {got} where the paper reports "
                             f"{paper} — {verdict}.")
    return lines


# -- the report ---------------------------------------------------------------------------------
def _fig(names: list[str], name: str, caption: str) -> str:
    return f"![{caption}]({name})" if name in names else f"({caption}: no PNG, matplotlib is not installed)"


def _nav_words(nav: list[navigation.NavRun]) -> list[str]:
    lines = []
    for row in navigation.summary_rows(nav):
        setting, system, n, said, reached, mean, mx = row[:7]
        if system == "mocap":
            if setting == "LOS":
                lines.append(f"{setting}, motion capture: {reached} of {n} runs reached the part, path "
                             f"{fmt(mean)} × the straight line on average (max {fmt(mx)}); the paper's VICON "
                             "always takes the optimal path (1.00).")
            else:
                lines.append(f"{setting}, motion capture: {reached} of {n} runs reached the part — the part under "
                             "the chair-like obstacle is occluded from every camera, as the paper's VICON "
                             "\"cannot locate\" it.")
            continue
        p = navigation.PAPER_NAV[setting.lower()]
        if reached == 0:
            lines.append(f"{setting}, RF-Compass: **none of the {n} runs reached the part** (the planner said "
                         f"\"in reach\" in {said}); the paper's path is {p['mean']} × the straight line on average. "
                         "Far short of the paper.")
            continue
        ok = reached == n and mean is not None and mean <= p["mean"] and mx <= p["max"]
        lines.append(f"{setting}, RF-Compass: {reached} of {n} runs truly reached the part (the planner said "
                     f"\"in reach\" in {said}); over those the path is {fmt(mean)} × the straight line on average, "
                     f"at most {fmt(mx)} (paper: {p['mean']}, at most {p['max']}, every run). "
                     f"{'At least the paper.' if ok else 'Short of the paper.'}")
    return lines


def _acc_words(acc: list[accuracy.AccRun]) -> list[str]:
    lines = []
    for row in accuracy.summary_rows(acc):
        setting, tags, n, with_est, mc, _p90, pc, my, _yp90, py, verdict = row
        yaw = "" if py is None else f", orientation median {fmt(my, 1)}° (paper ≈ {py}°)"
        words = "at least the paper" if verdict == "meets" else "short of the paper"
        lines.append(f"{setting}, {tags}: centre median {fmt(mc)} cm (paper {pc} cm){yaw}, {with_est} of {n} "
                     f"trials with an estimate — {words}.")
    return lines


def _fetch_words(fetch: dict) -> list[str]:
    lines = []
    for chain, runs in fetch.items():
        for setting in sorted({r["setting"] for r in runs}, key=lambda x: x != "los"):
            rs = [r for r in runs if r["setting"] == setting]
            n = len(rs)
            ok = sum(r["ok"] for r in rs)
            first = sum(r["first"] for r in rs)
            robot = [r["robot_s"] for r in rs if r["robot_s"] is not None]
            med = f"{np.median(robot) / 60:.1f}" if robot else "—"
            p90 = f"{np.percentile(robot, 90) / 60:.1f}" if robot else "—"
            lines.append(f"{setting.upper()}, fetch with {chain}: {ok} of {n} grasped, {first} at the first attempt, "
                         f"robot time median {med} min (p90 {p90} min); the targets are ≥ 98 % grasped, ≥ 90 % at "
                         "the first attempt, median ≤ 2 min, p90 ≤ 4 min.")
    return lines


def fetch_section(fetch: dict) -> list[str]:
    """The report's fetch section: one row per chain and setting, then the calibration table."""
    L = ["## 5. Fetch: robot time, first-attempt grasps, calibration", "",
         "Whole fetch tasks of `table_leg_3` with the youBot's 7.5 cm gripper, the robot 2–6 m from the part as "
         "the room allows, each in a fresh world (`rfcompass.experiments.fetching`). Robot time is the world's "
         "clock from the task request to its end: physical durations of passes, transits and motions, and real "
         "time while the robots wait for the other stages (the simulation's own compute does not count). Wall "
         "time is the task's time on this machine. Error at the grasp: of the estimate the last grasp was planned "
         "on. Coverage: share of the estimates near the part whose true centre lies in their 1σ / 2σ ellipse "
         "(Gaussian: 39 % / 86 %).", "", fetching.HEADER]
    times = ["", "Where the robot time goes: median seconds per fetch (share of all the row's robot time).", "",
             fetching.TIME_HEADER]
    for chain, runs in fetch.items():
        for setting in sorted({r["setting"] for r in runs}, key=lambda x: x != "los"):
            label, rs = f"{chain}, {setting.upper()}", [r for r in runs if r["setting"] == setting]
            L.append(fetching.row(label, rs))
            times.append(fetching.time_row(label, rs))
    L += times
    L += ["", "Calibration of the estimates near the part (centre, 2-D):", "",
          calibration_table({f"{chain}, {setting.upper()}": [v for r in runs if r["setting"] == setting
                                                               for v in r["m2"]]
                             for chain, runs in fetch.items() for setting in sorted({r["setting"] for r in runs})}),
          "", "Every run:", "",
          markdown_table(["chain", "room", "setting", "seed", "grasped", "attempts", "robot min", "wall s", "passes",
                          "error cm", "reason"],
                         [[chain, r["room"], r["setting"].upper(), r["seed"], "yes" if r["ok"] else "no", r["attempts"],
                           None if r["robot_s"] is None else r["robot_s"] / 60, r["wall_s"], r["passes"],
                           None if r["err_m"] is None else r["err_m"] * 100, r["reason"]]
                          for chain, runs in fetch.items() for r in runs]), ""]
    return L


def write_report(out: pathlib.Path, plan: Plan, meta: dict, nav, acc, grasp, fig_text: dict, figs: list[str],
                 fetch: dict | None = None) -> str:
    L: list[str] = []
    L += ["# RF-Compass evaluation (paper §6), through the running services", ""]
    if plan.quick:
        L += ["**Quick run** (`--quick`): every experiment with one or a few runs and shortened tasks "
              f"({json.dumps(plan.fetch)} in the planner). It shows that each experiment runs end to end; "
              "its numbers are not the evaluation. Run `rfcompass report` without `--quick` for that.", ""]
    m = meta["machine"]
    L += [f"Command: `{meta['command']}`  ", f"Date: {meta['date']}; commit {m['commit']}; {meta['seconds']:.0f} s.  ",
          f"Machine: {m['nproc']} cores ({m['cpu']}), Python {m['python']}, load average at start "
          f"{fmt(m['load_average_at_start'])}.", ""]
    L += ["## Setting", "",
          f"- World: the simulated room `{plan.room}` (`rfcompass.world` preset, 20 × 15 × 6 m for large_hall), "
          "its furniture drawn from the seed; the youBot with 9 tags; every stage a separate process over Zenoh on "
          "loopback (router, catalog, world, tag_sensing, odometry, proximity, localization or mocap, grasp, "
          "planner).",
          f"- Seeds: run *i* of every experiment uses seed {plan.seed} + *i* (the same scenes for RF-Compass and "
          f"the motion-capture baseline; {scene_seeds.role_of(plan.seed)} seeds: settings are chosen on seeds "
          f"0–{scene_seeds.TUNING.stop - 1} and reported on {scene_seeds.EVALUATION_FIRST} and up). Scenes: "
          "`world` settings `layout`, `nlos`, `seed`, `part`.",
          "- NLOS (`nlos=true`): a 1.5 m × 2.2 m wooden board on two metal posts halfway between each pass's "
          "track and the robot, the part under a chair-like obstacle (the library's office chair with four "
          "chipboard sides down to the floor).",
          "- Settings the numbers depend on (service defaults unless `--set`): "
          + ", ".join(f"`{k}` = {json.dumps(v)}" for k, v in meta["settings"].items()) + ".",
          "- Ground truth comes from `rfc/sim/truth/**`, read only by this evaluation (and by the simulated "
          "motion-capture system, which is a sensor of the simulation).", ""]

    # summary
    L += ["## Summary: ours beside the paper", ""]
    words = []
    if nav is not None:
        words += _nav_words(nav)
    if acc is not None:
        words += _acc_words(acc)
    if grasp is not None:
        words += _grasp_verdicts(grasp)
    if fetch:
        words += _fetch_words(fetch)
    L += [f"- {w}" for w in words] + [""]

    if nav is not None:
        L += ["## 1. Navigation (§6.1, Fig. 10/11)", "",
              "Fetch scenes: the robot 2–6 m from `table_leg_3` (2 part tags, as the paper's RF-Compass; the "
              "motion capture tracks 4 markers on it), drawn from the seed; world `reader_placement=between` (the "
              "reader robot's passes (world `track_plan`, `tracks_per_scan` above) stand round the midpoint of the "
              "robot and the part rather than the robot, "
              "so that both stay within the tags' read range — the experiment's setup, as the paper's reader saw "
              "both). The planner in `navigate` mode moves the base D/2 towards the estimate after each scan and "
              "ends when its reach test passes (hand tags closer to the part than the base-end tags, centre within "
              "the arm's reach). Path = the base's true path; straight line = start to where it stopped, as the "
              "paper's \"optimal path\". \"Truly in reach\": the part centre within the arm's reach of its mount "
              "where the base stopped. Ratios are over the runs that truly reached the part.", "",
              navigation.table(nav), "",
              _fig(figs, "fig10_path_ratio.png", "Fig. 10, LOS"), "",
              _fig(figs, "fig11_path_ratio.png", "Fig. 11, NLOS"), "",
              "Every run:", "",
              markdown_table(["setting", "system", "seed", "start m", "planner", "truly in reach", "path m",
                              "straight m", "ratio", "scans", "s", "reason"],
                             [[r.setting.upper(), r.system, r.seed, r.start_distance, "in reach" if r.ok else "failed",
                               "yes" if r.reached else "no", r.path, r.straight, r.ratio, r.scans, r.seconds,
                               r.reason] for r in nav]), ""]
    if acc is not None:
        L += ["## 2. Accuracy (§6.2, Fig. 12/13)", "",
              "Scenes with the part within 25 cm of the hand (world `layout=reach`, reader following the robot); "
              "the planner in `localize` mode puts the hand over the estimate and measures again until positioned "
              "or after its maximum of hand moves, and ends where it would ask for a grasp; the last estimate "
              "of the `localization` service against the truth at that scan. Orientation errors are folded by "
              "the bar's half-turn symmetry. \"paper reached?\" compares medians.", "",
              accuracy.table(acc), "",
              _fig(figs, "fig12_centre.png", "Fig. 12, centre error CDF"), "",
              _fig(figs, "fig13_orientation.png", "Fig. 13, orientation error CDF"), "",
              "Every trial:", "",
              markdown_table(["setting", "part", "seed", "localized", "centre cm", "along cm", "across cm", "yaw °",
                              "scans", "s", "reason"],
                             [[r.setting.upper(), r.part, r.seed, "yes" if r.ok else "no",
                               None if r.centre_error is None else r.centre_error * 100,
                               None if r.error_along is None else r.error_along * 100,
                               None if r.error_across is None else r.error_across * 100,
                               None if r.yaw_error is None else math.degrees(r.yaw_error), r.scans, r.seconds,
                               r.reason] for r in acc]), ""]
    if grasp is not None:
        L += ["## 3. Grasp attempts (§6.3, Fig. 14/15)", "",
              f"Trace-driven as the paper: {plan.grasp_runs} runs per gripper, part 5 cm wide (40 cm long), each "
              "attempt draws a new centre error and a new orientation error uniformly from a set of errors, and "
              "`GraspModel.succeeds` decides (fingers across the bar: |e_across| + w / (2 cos Δθ) ≤ a / 2, ends "
              f"clear of the fingers); at most {plan.grasp_cap} attempts per run. \"ours\": the errors measured in "
              "§2 (their along/across components in the part frame, both settings pooled); \"paper's figures\": "
              "errors with the paper's medians (2.76 cm / 6° and 1.28 cm / 3.3°: centre isotropic Gaussian, "
              "orientation Gaussian), a check of the grasp model against the paper's own statements.", "",
              grasp_table(grasp), "",
              _fig(figs, "fig14_attempts.png", "Fig. 14, 2 part tags"), "",
              _fig(figs, "fig15_attempts.png", "Fig. 15, 4 part tags"), ""]
    if fig_text:
        L += ["## 4. Fig. 7 and Fig. 8 (§4, synthetic comparisons)", "",
              "The existing reproductions (`rfcompass.experiments.fig78`), run here with "
              f"{plan.fig7_runs} (Fig. 7) and {plan.fig8_runs} (Fig. 8) runs per configuration.", ""]
        for key in ("fig7", "fig8"):
            if key in fig_text:
                L += [fig_text[key], ""]
        for name, cap in (("fig7_centre.png", "Fig. 7 centre"), ("fig7_orientation.png", "Fig. 7 orientation"),
                          ("fig8_centre.png", "Fig. 8 centre"), ("fig8_orientation.png", "Fig. 8 orientation")):
            if (out / name).exists():
                L += [f"![{cap}]({name})", ""]
    if fetch:
        L += fetch_section(fetch)
    L += ["## Not covered here", "",
          "- The sensing end to end in one process (`tools/sensing_e2e.py`, docs/sensing.md §4.2) is the same "
          "setting as §2 without the transport; it is not rerun by this report.",
          "- The motion-capture baseline sees the robot's own markers always; its occlusion test covers the "
          "part only, against the room's fixed obstacles (not the board the world puts before each pass).", ""]
    text = "\n".join(L)
    (out / "report.md").write_text(text + "\n", encoding="utf-8")
    return text


def run(args: argparse.Namespace) -> int:
    from .meshrun import ExperimentMesh

    t_start = time.monotonic()
    try:
        plan = Plan.from_args(args)
        overrides = _split(args.overrides)
        settings = _settings_used(overrides, args.profile)
    except ConfigError as exc:
        print(f"rfcompass report: {exc}", file=sys.stderr)
        return 2
    out: pathlib.Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    log = Progress()
    called = sys.argv[2:] if sys.argv[1:2] == ["report"] else None
    command = "rfcompass report " + " ".join(called) if called is not None else "rfcompass report (in process)"
    meta = {"command": command,
            "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"), "machine": _machine(),
            "settings": settings, "profile": args.profile, "plan": plan.__dict__}
    nav = acc = grasp = None
    fetch: dict = {}
    fig_text: dict = {}
    figs: list[str] = []
    seeds_nav = range(plan.seed, plan.seed + plan.nav_runs)
    seeds_acc = range(plan.seed, plan.seed + plan.acc_trials)
    scenes = [(plan.room, setting, seed) for setting in plan.fetch_settings
              for seed in range(plan.seed, plan.seed + plan.fetch_runs)]
    ours = "our chain" if args.profile in (None, "default") else f"profile {args.profile}"
    if {"navigation", "accuracy", "grasping", "fetch"} & set(plan.only):
        log(f"starting the services (logs in {out / 'logs'})")
        try:
            with ExperimentMesh(out, overrides, log=log, profile=args.profile) as em:
                log(f"services up on {em.endpoint}")
                if "navigation" in plan.only:
                    nav = navigation.run_navigation(em, seeds_nav, room=plan.room, settings=plan.nav_settings,
                                                    fetch=plan.fetch, progress=log)
                if "accuracy" in plan.only or "grasping" in plan.only:
                    acc = accuracy.run_accuracy(em, seeds_acc, room=plan.room, settings=plan.acc_settings,
                                                fetch=plan.fetch, progress=log)
                if "fetch" in plan.only:
                    fetch[ours] = fetching.run_fetches(em, scenes, lambda line: log(f"[fetch] {line}"),
                                                       fetch=plan.fetch or None)
            if plan.baseline and args.profile != "paper" and {"navigation", "fetch"} & set(plan.only):
                log("the paper's chain as the baseline (profile paper)")
                with ExperimentMesh(out / "baseline", overrides, log=log, profile="paper") as em:
                    if nav is not None:
                        nav += navigation.run_navigation(em, seeds_nav, room=plan.room, settings=plan.nav_settings,
                                                         systems=("rf-compass",), fetch=plan.fetch, progress=log,
                                                         label="rf-compass, paper chain")
                    if "fetch" in plan.only:
                        fetch["the paper's chain"] = fetching.run_fetches(
                            em, scenes, lambda line: log(f"[fetch, paper chain] {line}"), fetch=plan.fetch or None)
        except ConfigError as exc:
            print(f"rfcompass report: {exc}", file=sys.stderr)
            return 2
    if nav is not None:
        figs += navigation.plots(nav, out)
    if acc is not None:
        figs += accuracy.plots(acc, out)
    if "grasping" in plan.only:
        grasp = run_grasping(acc or [], plan, log)
        figs += grasp_plots(grasp, out)
    if "fig78" in plan.only:
        from .fig78 import run_fig7, run_fig8

        plot_to = out if can_plot() else None
        fig_text["fig7"], _ = run_fig7(plan.fig7_runs, 6 if not plan.quick else 3, plot_to)
        log("[fig78] Fig. 7 done")
        fig_text["fig8"], _ = run_fig8(plan.fig8_runs, 3, plot_to)
        log("[fig78] Fig. 8 done")
    meta["seconds"] = time.monotonic() - t_start
    write_report(out, plan, meta, nav, acc, grasp, fig_text, figs, fetch)
    results = {"meta": meta,
               "navigation": navigation.as_dicts(nav) if nav is not None else None,
               "accuracy": accuracy.as_dicts(acc) if acc is not None else None,
               "grasping": grasp["rows"] if grasp is not None else None,
               "fetch": fetch or None}
    (out / "results.json").write_text(json.dumps(results, indent=1, default=_jsonable) + "\n", encoding="utf-8")
    log(f"report: {out / 'report.md'} ({meta['seconds']:.0f} s)")
    return 0


def _jsonable(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, tuple | set):
        return list(v)
    raise TypeError(type(v).__name__)


__all__ = ["EXPERIMENTS", "Plan", "configure", "run", "write_report"]
