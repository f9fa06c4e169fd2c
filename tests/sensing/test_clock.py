"""The world's clock: wall time while idle, physical durations while acting, never backwards."""

import pytest

from rfcompass.world.clock import SimClock


class FakeWall:
    def __init__(self):
        self.t = 1_000_000_000

    def __call__(self):
        return self.t

    def sleep(self, seconds):
        self.t += round(seconds * 1e9)


def test_idle_follows_the_wall_and_actions_add_their_duration():
    wall = FakeWall()
    c = SimClock(wall=wall)
    t0 = c.now_ns()
    wall.sleep(2.0)  # the robots wait 2 s for a stage
    assert c.now_ns() - t0 == 2_000_000_000
    c.advance(5.0)  # a 5 s motion simulated in no time
    assert c.now_ns() - t0 == 7_000_000_000
    wall.sleep(0.5)
    assert c.now_ns() - t0 == 7_500_000_000


def test_background_action_counts_its_duration_not_its_compute():
    wall = FakeWall()
    c = SimClock(wall=wall)
    start = c.begin(20.0)  # a pass of 20 s
    readings = []
    for _ in range(30):  # its simulation takes 30 s of wall time
        wall.sleep(1.0)
        readings.append(c.now_ns())
    assert readings == sorted(readings), "the clock went back"
    assert max(readings) == start + 20_000_000_000, "it ran past the action's end"
    end = c.end()
    assert end == start + 20_000_000_000
    wall.sleep(1.0)
    assert c.now_ns() == end + 1_000_000_000


def test_fast_compute_jumps_to_the_end():
    wall = FakeWall()
    c = SimClock(wall=wall)
    start = c.begin(20.0)
    wall.sleep(3.0)
    assert c.now_ns() == start + 3_000_000_000
    assert c.end() == start + 20_000_000_000


def test_misuse_is_refused():
    c = SimClock()
    with pytest.raises(ValueError):
        c.advance(-1.0)
    with pytest.raises(RuntimeError):
        c.end()
    c.begin(1.0)
    with pytest.raises(RuntimeError):
        c.advance(1.0)
    with pytest.raises(RuntimeError):
        c.begin(1.0)
