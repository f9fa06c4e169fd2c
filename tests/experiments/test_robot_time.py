"""Where a fetch's robot time goes: the world's busy counters, split per fetch and per table row."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rfcompass.core.frames import Rigid2
from rfcompass.demo.watch import describe_robot_time, robot_costs
from rfcompass.experiments.fetching import HEADER, TIME_HEADER, failed_run, row, said_chance, time_row
from rfcompass.grasp.model import GraspModel, plan_grasp


def _status(clock_s, **busy):
    return {"clock_ns": round(clock_s * 1e9), "reader_path_m": 1.0, "passes": 2, "scans": 1,
            "busy_s": {k: busy.get(k, 0.0) for k in ("passes", "transit", "base", "hand", "grasp")}}


def test_the_robot_time_is_split_by_what_it_was_spent_on_and_the_rest_is_waiting():
    before = _status(100.0, passes=10.0, transit=2.0)
    after = _status(400.0, passes=210.0, transit=62.0, base=8.0, hand=6.0, grasp=12.0)
    c = robot_costs(before, after)
    assert c["robot_time_s"] == pytest.approx(300.0)
    by = c["robot_time_by_s"]
    assert by == pytest.approx({"passes": 200.0, "transit": 60.0, "base": 8.0, "hand": 6.0, "grasp": 12.0,
                                "waiting": 14.0})
    assert sum(by.values()) == pytest.approx(c["robot_time_s"])
    assert describe_robot_time(by).startswith("passes 200 s, reader between passes 60 s, waiting for the other")
    # a world that does not count (another implementation of the key): no split, the rest as before
    old = {k: v for k, v in after.items() if k != "busy_s"}
    assert robot_costs(before, old)["robot_time_by_s"] is None and robot_costs(before, old)["robot_time_s"] == 300.0
    assert describe_robot_time(None) == ""


def test_a_row_gives_the_median_per_fetch_and_the_share_of_all_its_robot_time():
    rs = [{"robot_by": {"passes": p, "transit": t, "base": 0.0, "hand": 0.0, "grasp": 0.0, "waiting": 0.0}}
          for p, t in ((100.0, 100.0), (300.0, 0.0), (200.0, 100.0))]
    rs.append(failed_run("the mesh broke", 3.0))  # no split: left out, and said
    line = time_row("all LOS", rs)
    assert line.startswith("| all LOS (3) | 200 s (75 %) | 100 s (25 %) | 0 s (0 %) |")
    assert line.count("|") == TIME_HEADER.splitlines()[0].count("|")
    assert time_row("none", [failed_run("x", 1.0)]) == "| none (0) | — | — | — | — | — | — |"


def test_a_row_says_the_grasps_mean_chance_beside_the_share_of_closes_that_held():
    # the chance read back from the reason the grasp service gives (the task state carries that text),
    # with misses and without
    m = GraspModel(0.05, 0.4, 0.075)
    cov = np.diag([0.02 ** 2, 0.02 ** 2, math.radians(5) ** 2])
    for misses in ((), (Rigid2(0.5, 0.0, 0.0),)):
        plan = plan_grasp(m, 0.5, 0.0, 0.0, cov, p_go=0.97, misses=misses)
        assert said_chance(f"{plan.decision}: {plan.reason}") == pytest.approx(plan.probability, abs=5e-4)
    assert said_chance("out_of_reach: part centre is 0.80 m from the arm mount") is None
    base = failed_run("x", 1.0)
    rs = [{**base, "ok": True, "first": True, "robot_s": 60.0, "passes": 4, "err_m": 0.01, "yaw_err": 0.01,
           "close_chances": [[0.2, False], [0.4, True]]},
          {**base, "close_chances": [[None, False], [0.3, False]]}]
    line = row("all", rs)
    assert "| 30 % / 33 % (3) |" in line, line
    assert line.count("|") == HEADER.splitlines()[0].count("|")
    assert "| — |" in row("none", [base])
