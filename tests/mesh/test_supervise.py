"""The supervisor: back-off and budget (pure), and real processes killed and started again."""

from __future__ import annotations

import itertools
import signal
import sys
import time

import pytest

from rfcompass.core.errors import ConfigError
from rfcompass.mesh.procs import Mesh
from rfcompass.mesh.supervise import RestartBudget, RestartPolicy

SLEEPER = [sys.executable, "-c", "import sys, time; print('argv', sys.argv[1:], flush=True); time.sleep(60)"]


def test_delays_grow_from_half_a_second_to_five_as_systemd_steps_them():
    p = RestartPolicy()
    delays = [p.delay(k) for k in range(7)]
    assert delays[0] == pytest.approx(0.5)
    assert delays[4] == delays[5] == delays[6] == pytest.approx(5.0)
    assert all(a < b for a, b in itertools.pairwise(delays[:5]))
    # systemd's RestartSteps=4 from 0.5 s to 5 s: geometric steps
    assert delays[2] == pytest.approx((0.5 * 5.0) ** 0.5)


def test_budget_counts_only_the_window():
    b = RestartBudget(RestartPolicy(budget=3, window=60.0))
    t = 1000.0
    for k in range(3):
        assert b.next_delay(t) == pytest.approx(RestartPolicy().delay(k))
        b.restarted(t)
        t += 1.0
    assert b.next_delay(t) is None, "a fourth restart within the minute is over the budget"
    assert b.next_delay(t + 61.0) == pytest.approx(0.5), "a quiet minute starts from the shortest delay again"


def test_policy_refuses_nonsense():
    with pytest.raises(ConfigError):
        RestartPolicy(initial=6.0, longest=5.0)
    with pytest.raises(ConfigError):
        RestartPolicy(budget=0)


def wait(pred, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.05)
    return pred()


def test_killed_process_comes_back_and_is_told_its_count(tmp_path):
    lines = []
    policy = RestartPolicy(initial=0.2, longest=0.4, steps=1, budget=2, window=60.0)
    with Mesh("", tmp_path, argvs={"sleeper": SLEEPER}, supervise=policy, log=lines.append) as m:
        m.start(["sleeper"])
        first = m.procs["sleeper"].pid
        for n in (1, 2):
            pid = m.procs["sleeper"].pid
            assert m.kill("sleeper", signal.SIGKILL) == pid
            assert wait(lambda p=pid: m.procs["sleeper"].running() and m.procs["sleeper"].pid != p, 10), lines
            assert m.procs["sleeper"].argv[-2:] == ["--restarts", str(n)]
            log = tmp_path / "sleeper.log"
            assert wait(lambda n=n, log=log: f"argv ['--restarts', '{n}']" in log.read_text(), 20), "not told its count"
        assert m.procs["sleeper"].pid != first
        # over the budget: given up, and left dead
        m.kill("sleeper", signal.SIGKILL)
        assert wait(lambda: "sleeper" in m.supervisor.given_up, 10), lines
        time.sleep(0.5)
        assert not m.procs["sleeper"].running()
        summary = m.supervisor.summary()
    assert summary["restarts"] == {"sleeper": 2}
    assert [e["what"] for e in summary["events"]] == ["exited", "restarted", "exited", "restarted", "gave_up"]
    assert any("killed by signal 9" in line for line in lines)


def test_stopped_on_purpose_or_refused_settings_is_not_restarted(tmp_path):
    refuses = [sys.executable, "-c", "raise SystemExit(2)"]
    with Mesh("", tmp_path, argvs={"sleeper": SLEEPER, "refuses": refuses}, supervise=RestartPolicy(initial=0.1)) as m:
        m.start(["sleeper", "refuses"])
        assert wait(lambda: "refuses" in m.supervisor.given_up, 10)
        assert "settings were refused" in m.supervisor.given_up["refuses"]
        m.stop("sleeper")
        time.sleep(0.5)
        assert not m.procs["sleeper"].running()
        assert m.supervisor.restarts == {}
