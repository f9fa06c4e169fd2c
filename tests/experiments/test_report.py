"""The evaluation: metrics, trace-driven grasping, the report text, and `rfcompass report --quick`
end to end over the services (router and services as processes on a free loopback port)."""

from __future__ import annotations

import argparse
import inspect
import json
import math
import os
import pathlib
import runpy
import subprocess
import sys

import numpy as np
import pytest

from rfcompass.catalog.model import default_catalog
from rfcompass.core.errors import ConfigError
from rfcompass.core.frames import Rigid2, concat
from rfcompass.experiments import accuracy, grasping, navigation, report
from rfcompass.grasp.model import GraspModel

CAT = default_catalog()
ROBOT = CAT.robot("youbot")


# -- metrics --------------------------------------------------------------------------------------
def test_nav_metrics_straight_detour_and_reach():
    part = Rigid2(4.0, 0.0, 0.0)
    straight = [Rigid2(0, 0, 0), Rigid2(2, 0, 0), Rigid2(3.4, 0, 0)]
    m = navigation.nav_metrics(straight, part, ROBOT)
    assert m["ratio"] == pytest.approx(1.0) and m["start_distance"] == pytest.approx(4.0)
    assert m["end_reach"] == pytest.approx(0.45) and m["reached"]
    detour = [Rigid2(0, 0, 0), Rigid2(1.5, 2.0, 0), Rigid2(3.0, 0, 0)]
    m = navigation.nav_metrics(detour, part, ROBOT)
    assert m["ratio"] == pytest.approx(5.0 / 3.0)
    assert not m["reached"]  # the arm mount (x + 0.15) is 0.85 m away, beyond a 0.655 m reach
    m = navigation.nav_metrics([Rigid2(0, 0, math.pi)], part, ROBOT)
    assert m["ratio"] is None and not m["reached"]  # did not move, part behind and far


def test_nav_metrics_reach_uses_the_arm_mount_and_heading():
    part = Rigid2(1.0, 0.0, 0.0)
    facing = navigation.nav_metrics([Rigid2(0.3, 0, 0)], part, ROBOT)
    away = navigation.nav_metrics([Rigid2(0.3, 0, math.pi)], part, ROBOT)
    assert facing["end_reach"] == pytest.approx(0.55) and facing["reached"]
    assert away["end_reach"] == pytest.approx(0.85) and not away["reached"]


def test_estimate_error_in_the_part_frame():
    true = Rigid2(0.5, 0.1, math.pi / 2)  # bar along the base's y axis
    e = accuracy.estimate_error({"x": 0.52, "y": 0.13, "yaw": math.pi / 2 + math.pi + 0.1}, true)
    assert e["centre_error"] == pytest.approx(math.hypot(0.02, 0.03))
    assert e["error_along"] == pytest.approx(0.03) and e["error_across"] == pytest.approx(-0.02)
    assert e["error_yaw"] == pytest.approx(0.1) and e["yaw_error"] == pytest.approx(0.1)  # half-turn folded
    assert accuracy.estimate_error({"x": 0.5, "y": 0.1, "yaw": None}, true)["yaw_error"] is None


# -- trace-driven grasping -------------------------------------------------------------------------
def test_grasping_perfect_estimates_need_one_attempt_and_hopeless_ones_hit_the_cap():
    m = GraspModel(0.05, 0.4, 0.075)
    rng = np.random.default_rng(0)
    perfect = grasping.ErrorSamples(np.zeros((3, 2)), np.zeros(3), "zero")
    assert set(grasping.attempts_until_grasped(perfect, m, 50, rng)) == {1}
    hopeless = grasping.ErrorSamples(np.array([[0.0, 0.05]]), np.zeros(1), "5 cm across")
    att = grasping.attempts_until_grasped(hopeless, m, 20, rng, cap=7)
    assert set(att) == {8}
    s = grasping.summarize(att, 7)
    assert s["not_grasped"] == 20 and s["first_try"] == 0.0


def test_grasping_success_rate_follows_the_share_of_good_errors():
    m = GraspModel(0.05, 0.4, 0.075)
    # half the centre errors fit the 1.25 cm slack, half do not: attempts are geometric with p = 0.5
    samples = grasping.ErrorSamples(np.array([[0.0, 0.005], [0.0, 0.03]]), np.zeros(1), "half")
    att = grasping.attempts_until_grasped(samples, m, 4000, np.random.default_rng(1))
    assert att.mean() == pytest.approx(2.0, rel=0.08)
    assert np.mean(att == 1) == pytest.approx(0.5, abs=0.03)


def test_paper_samples_have_the_paper_medians():
    s = grasping.paper_samples(0.0276, math.radians(6.0), 40_000, np.random.default_rng(2))
    assert np.median(np.hypot(*s.centre.T)) == pytest.approx(0.0276, rel=0.03)
    assert np.median(np.abs(s.yaw)) == pytest.approx(math.radians(6.0), rel=0.03)
    # a wider gripper never needs more attempts on the same draws
    means = [grasping.attempts_until_grasped(s, GraspModel(0.05, 0.4, a), 500, np.random.default_rng(3)).mean()
             for a in (0.075, 0.085, 0.10)]
    assert means[0] > means[1] > means[2] >= 1.0


# -- seeds: tuning apart from evaluation ------------------------------------------------------------
def test_seed_roles_and_the_tools_defaults(monkeypatch, capsys):
    from rfcompass.experiments import seeds

    assert [seeds.role_of(s) for s in (0, 1000, 1999, 2000, 5000)] == ["tuning"] * 3 + ["evaluation"] * 2
    assert seeds.describe(seeds.seeds("evaluation", 4)) == "seeds 2000..2003 (evaluation)"
    assert seeds.describe(seeds.seeds("tuning", 2)) == "seeds 0..1 (tuning)"
    assert seeds.describe(range(1998, 2002)).endswith("(tuning and evaluation)")
    parser = argparse.ArgumentParser()
    report.configure(parser)
    assert parser.parse_args([]).seed == seeds.EVALUATION_FIRST
    with pytest.raises(ConfigError, match="scene seed"):
        report.Plan.from_args(parser.parse_args(["--seed", "-1"]))
    # tools that report figures start at the evaluation seeds, the one that chooses the stand-off at the tuning seeds
    root = pathlib.Path(__file__).resolve().parents[2] / "tools"
    roles = {"sensing_accuracy.py": "evaluation", "sensing_e2e.py": "evaluation", "sensing_navigation.py": "evaluation",
             "bench_mesh_fetch.py": "evaluation", "bench_fetch.py": "evaluation", "sensing_standoff.py": "tuning"}
    for tool, role in roles.items():
        main = runpy.run_path(str(root / tool), run_name="tool")["main"]
        monkeypatch.setattr(sys, "argv", [tool, "--help"])
        with pytest.raises(SystemExit):
            main(["--help"]) if "argv" in inspect.signature(main).parameters else main()
        text = " ".join(capsys.readouterr().out.split())
        assert f"(default {seeds.first_seed(role)}: the {role} seeds" in text, tool
    # a tool may start elsewhere among its role's seeds (the fine-scan studies: tuning seeds from 1000)
    monkeypatch.syspath_prepend(str(root))  # fine_scan_limits imports its scene from fine_scan_study
    for tool in ("fine_scan_limits.py", "fine_scan_study.py"):
        main = runpy.run_path(str(root / tool), run_name="tool")["main"]
        with pytest.raises(SystemExit):
            main(["--help"])
        assert "(default 1000: the tuning seeds" in " ".join(capsys.readouterr().out.split()), tool
    with pytest.raises(ValueError, match="not a tuning seed"):
        seeds.add_arguments(argparse.ArgumentParser(), "tuning", 4, first=2000)


# -- the report text --------------------------------------------------------------------------------
def _plan(quick=True):
    ns = argparse.Namespace(quick=quick, only=None, room="large_hall", seed=0, nav_runs=None, nav_settings=None,
                            acc_trials=None, acc_settings=None, grasp_runs=50, fig7_runs=None, fig8_runs=None)
    return report.Plan.from_args(ns)


def test_plan_sizes():
    q, full = _plan(True), _plan(False)
    assert (q.nav_runs, q.acc_trials, q.acc_settings) == (1, 1, ("los",))
    assert (full.nav_runs, full.acc_trials, full.acc_settings, full.fetch) == (10, 10, ("los", "nlos"), {})


def test_report_text_states_the_paper_and_the_shortfall(tmp_path):
    nav = [navigation.NavRun("los", "rf-compass", 0, True, "in reach", 3.0, 4.0, 2.5, 1.6, 0.5, True, 4, 5, 1.0),
           navigation.NavRun("los", "mocap", 0, True, "in reach", 3.0, 2.6, 2.6, 1.0, 0.4, True, 3, 4, 1.0),
           navigation.NavRun("nlos", "mocap", 0, False, "no estimate", 3.0, 0.0, 0.0, None, 3.0, False, 0, 2, 1.0)]
    acc = [accuracy.AccRun("table_leg_1", 2, "los", s, True, "localized", 0.02 + 0.01 * s, math.radians(4.0),
                           0.01, 0.005 * s, 0.05, 3, 1.0) for s in range(3)]
    plan = _plan(True)
    g = report.run_grasping(acc, plan, lambda line: None)
    meta = {"command": "rfcompass report --quick", "date": "today", "seconds": 1.0, "settings": {"x": 1},
            "machine": {"commit": "abc", "nproc": 2, "cpu": "cpu", "python": "3.11", "load_average_at_start": 0.5}}
    text = report.write_report(tmp_path, plan, meta, nav, acc, g, {}, [])
    assert (tmp_path / "report.md").read_text(encoding="utf-8").strip() == text.strip()
    assert "Quick run" in text
    assert "LOS, RF-Compass: 1 of 1 runs truly reached the part" in text and "1.60" in text
    assert "Short of the paper." in text  # 1.60 against 1.06
    assert "cannot locate" in text
    assert "centre median 3.00 cm (paper 2.76 cm)" in text and "short of the paper" in text
    assert "paper: mean 9 attempts" in text
    assert "/tmp" not in text


# -- the quick report's navigation, in process -------------------------------------------------------
def _navigate_with_cameras(scene, fetch: dict, max_actions: int = 100):
    """The quick report's motion-capture navigation run without the mesh: the default planner policy
    in ``navigate`` mode, each scan answered by the motion-capture model of the room (what the
    ``mocap`` service reports) with the part's true tag distances as its proximity, the base moving
    exactly. Returns the planner's last action and the base's true poses."""
    from rfcompass.mocap.model import MocapModel, ring_cameras
    from rfcompass.planner.fetch import Estimate, Finish, MoveBase, Observation, PlannerSettings, Scan
    from rfcompass.planner.informed import make_task

    part = CAT.part(navigation.PART)
    cams = MocapModel(ring_cameras(scene.room.size), tuple(scene.panels))
    part2world, base = Rigid2(*scene.parts[navigation.PART]), Rigid2(*scene.base_pose)
    task = make_task(ROBOT, part, CAT.gripper("youbot"), PlannerSettings(**{**fetch, "mode": "navigate"}))
    rng = np.random.default_rng(0)
    poses, action = [base], task.start()
    for _ in range(max_actions):
        if isinstance(action, Finish):
            return action, poses
        if isinstance(action, Scan):
            p2b = cams.measure(part2world, base, part.length, rng)
            truth = concat(part2world, base.inverse())
            tags = ROBOT.tag_positions(ROBOT.default_hand)
            prox = {(t.id, r): float(np.hypot(*(truth.apply(t.xy) - np.asarray(xy))))
                    for t in part.tags for r, xy in tags.items()}
            est = None if p2b is None else Estimate(p2b.x, p2b.y, p2b.yaw, cams.covariance())
            action = task.on_observation(Observation(est, prox, ROBOT.default_hand))
        else:
            assert isinstance(action, MoveBase), action  # navigate mode: the hand never moves
            base = concat(action.target, base)
            poses.append(base)
            task.after_base_move(action.target)
            action = task.on_motion_done(True)
    raise AssertionError("the task did not end")


def test_quick_plan_lets_the_motion_capture_baseline_reach_the_part_from_its_scenes():
    """What the quick report's full-tier test asks of the baseline (in reach, truly, on a straight
    path), in process: for the quick plan's own navigation scenes and for the farthest start the
    scenes draw (6 m), with the quick plan's shortened task bounds."""
    from rfcompass.world.service import fetch_scene

    parser = argparse.ArgumentParser()
    report.configure(parser)
    plan = report.Plan.from_args(parser.parse_args(["--quick"]))
    scenes = [fetch_scene(plan.room, seed, navigation.PART) for seed in range(plan.seed, plan.seed + plan.nav_runs)]
    scenes.append(fetch_scene(plan.room, plan.seed, navigation.PART, distance=6.0))
    assert navigation.moves_to_reach(6.0, plan.fetch) == 4  # 5.35 m to the stand-off, 1.5 m a move
    for scene in scenes:
        end, poses = _navigate_with_cameras(scene, plan.fetch)
        m = navigation.nav_metrics(poses, Rigid2(*scene.parts[navigation.PART]), ROBOT)
        where = f"seed {scene.seed}, {m['start_distance']:.2f} m"
        assert end.success and "in reach" in end.reason, (where, end.reason)
        assert m["reached"] and m["ratio"] < 1.05, (where, m)


# -- end to end -----------------------------------------------------------------------------------
def _open_by_anyone(folder: pathlib.Path) -> list[int]:
    """Pids of processes that hold a file under ``folder`` open (Linux /proc)."""
    pids = []
    for proc in pathlib.Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            for fd in (proc / "fd").iterdir():
                if str(folder) in os.readlink(fd):
                    pids.append(int(proc.name))
                    break
        except OSError:
            continue
    return pids


@pytest.mark.mesh
@pytest.mark.slow
@pytest.mark.full
def test_quick_report_runs_every_experiment_through_the_services(tmp_path):
    if not pathlib.Path("/proc/self/fd").exists():
        pytest.skip("needs /proc to check that every service process ended")
    out = tmp_path / "report"
    # the ideal world: the chain the report drives is built on its closed forms
    p = subprocess.run([sys.executable, "-m", "rfcompass.cli", "report", "--quick", "--out", str(out),
                        "--set", "world.ideal=true"], capture_output=True, text=True, timeout=1800)
    assert p.returncode == 0, p.stderr[-3000:]
    text = (out / "report.md").read_text(encoding="utf-8")
    for heading in ("## 1. Navigation", "## 2. Accuracy", "## 3. Grasp attempts", "## 4. Fig. 7 and Fig. 8"):
        assert heading in text
    for fig in ("fig10_path_ratio", "fig12_centre", "fig13_orientation", "fig14_attempts", "fig15_attempts",
                "fig7_centre", "fig8_centre"):
        assert (out / f"{fig}.png").stat().st_size > 1000, fig
    res = json.loads((out / "results.json").read_text())
    nav = {(r["setting"], r["system"]): r for r in res["navigation"]}
    assert set(nav) == {("los", "rf-compass"), ("los", "mocap"), ("nlos", "rf-compass"), ("nlos", "mocap")}
    # the motion-capture swap-in drives the same planner: in LOS it reaches the part on a straight path
    los = nav[("los", "mocap")]
    assert los["ok"] and los["reached"] and los["ratio"] < 1.05, los
    # ... and under the chair it sees nothing: the task explores round the start (every point a scan
    # that places nothing), and ends once the exploration is spent, the part never in reach
    nlos = nav[("nlos", "mocap")]
    assert not nlos["ok"] and not nlos["reached"] and "no estimate" in nlos["reason"], nlos
    assert nlos["path"] > 2.0, nlos  # it drove to the exploration's points
    acc = res["accuracy"]
    assert sorted(r["tags"] for r in acc) == [1, 2, 4]
    assert all(r["centre_error"] is not None for r in acc if r["ok"])
    # line of sight: the centre within 5 cm (median over 1, 2 and 4 part tags; seed 1000, measured
    # 1.1 / 1.7 / 0.8 cm); a run without an estimate counts as infinitely far, so the test fails
    # when most or all runs fail
    los = [r for r in acc if r["setting"] == "los"]
    errors = [r["centre_error"] if r["ok"] and r["centre_error"] is not None else math.inf for r in los]
    assert len(los) == 3 and np.median(errors) <= 0.05, errors
    assert len(res["grasping"]) == 12  # (ours + paper's figures) x 2 tag counts x 3 grippers
    assert "[navigation] 4/4" in p.stderr and "[accuracy] 3/3" in p.stderr  # progress was shown
    assert _open_by_anyone(out / "logs") == [], "a service process outlived the report"
