"""The simulated world's clock: real time while the robots wait, physical durations while they act.

A real fetch costs the time the robots spend: the reader robot's passes and transits, the base's and
the arm's motions, and every wait for a stage that is still computing. In simulation the world also
spends time computing what the robots would do (a pass's RF channel, say), which a real robot would
not; that must not count. :class:`SimClock` therefore runs with the wall clock while the world is
idle (the robots stand and wait for the other stages), and when the world carries an action out it
advances by the action's *physical* duration, whatever the simulation of it cost:

- :meth:`advance` — a quick action (a motion whose simulation takes milliseconds): the clock jumps
  ahead by the action's duration;
- :meth:`begin` / :meth:`end` — a long one simulated in the background (a scan): while it is
  computed the clock shows ``start + min(elapsed, duration)``, so it never runs ahead of the end
  and never goes back; at :meth:`end` it stands at ``start + duration`` and runs on with the wall
  clock.

The clock is monotonic and never falls behind the wall clock it started from by more than the
simulation's own compute time, so that time stamps of the world and of the other stages (wall
clock) stay comparable. The difference of two readings is *robot time*.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable


class SimClock:
    """Monotonic clock in nanoseconds (see the module doc).

    Parameters
    ----------
    start_ns : int, optional
        Reading at creation; default the wall clock.
    wall : callable returning int nanoseconds, optional
        The wall clock (injectable for tests).
    """

    def __init__(self, start_ns: int | None = None, wall: Callable[[], int] = time.time_ns):
        self._wall = wall
        self._lock = threading.Lock()
        now = wall()
        self._base = now if start_ns is None else int(start_ns)
        self._ref = now
        self._busy: tuple[int, int, int] | None = None  # (start, wall at start, duration), ns

    def now_ns(self) -> int:
        with self._lock:
            return self._now()

    def _now(self) -> int:
        w = self._wall()
        if self._busy is not None:
            start, wall0, duration = self._busy
            return start + min(max(w - wall0, 0), duration)
        return self._base + (w - self._ref)

    def advance(self, seconds: float) -> int:
        """Carry out an action of ``seconds`` now; returns the reading after it, ns."""
        if seconds < 0:
            raise ValueError(f"an action cannot take {seconds} s")
        with self._lock:
            if self._busy is not None:
                raise RuntimeError("the clock is busy with a background action")
            self._base = self._now() + round(seconds * 1e9)
            self._ref = self._wall()
            return self._base

    def begin(self, seconds: float) -> int:
        """Start a background action of ``seconds`` (known in advance); returns its start, ns."""
        if seconds < 0:
            raise ValueError(f"an action cannot take {seconds} s")
        with self._lock:
            if self._busy is not None:
                raise RuntimeError("the clock is already busy with a background action")
            start = self._now()
            self._busy = (start, self._wall(), round(seconds * 1e9))
            return start

    def end(self) -> int:
        """The background action is done; returns the reading (its start + its duration), ns."""
        with self._lock:
            if self._busy is None:
                raise RuntimeError("no background action to end")
            start, _wall0, duration = self._busy
            self._busy = None
            self._base = start + duration
            self._ref = self._wall()
            return self._base

    @property
    def busy(self) -> bool:
        return self._busy is not None
