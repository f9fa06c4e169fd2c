"""Where the reader robot makes its passes: straight tracks around the manipulator.

Every track is placed by a *look direction* (from the manipulator towards the reader robot) and a
stand-off: the track's middle is ``stand`` metres from the manipulator along the look direction
and the antenna travels perpendicular to it with the manipulator on its **left** — the
convention the proximity method ``multitrack`` relies on to tell the robot's tag layout from its
mirror image (a scan plan fixes the side; the reader robot need not know more of its pose).

- :func:`track_at` — one track;
- :func:`ring_tracks` — tracks at look angles ``start + i * step`` around a point;
- :func:`scan_plan` — the tracks of one scan of the fetch task, following the manipulator:
  1 track beside it (the side with more room), 2 adds one in front or behind (the L of the
  world runner's ``follow_tracks``), 3 and 4 go round it (the square loop), always keeping the
  tracks inside the room; with :func:`plan_time` what the passes cost.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Sequence

import numpy as np

from ..core.frames import Rigid2
from .reader import Track


def track_at(centre_xy, look_angle: float, stand: float = 2.0, length: float = 1.2, speed: float = 0.1,
             height: float = 0.3) -> Track:
    """A track ``stand`` m from ``centre_xy`` towards ``look_angle`` (room frame, radians), travelled
    perpendicular to the look direction with ``centre_xy`` on the antenna's left."""
    look = np.array([math.cos(look_angle), math.sin(look_angle)])
    mid = np.asarray(centre_xy, float)[:2] + stand * look
    heading = look_angle + 0.5 * math.pi  # left of travel = -look, towards the centre
    u = np.array([math.cos(heading), math.sin(heading)])
    start = mid - 0.5 * length * u
    return Track(start=(float(start[0]), float(start[1])), heading=float(math.remainder(heading, 2 * math.pi)),
                 length=length, speed=speed, height=height)


def keep_left(tracks: Sequence[Track], point) -> list[Track]:
    """``tracks`` with every one that has ``point`` (room frame) on the antenna's right driven the other
    way (from its end to its start): the same line, the reader's dipole sees alike both ways, and the
    manipulator's side is the one ``multitrack`` takes it on. Passes round another anchor than the
    manipulator (the world's ``reader_placement: between``) need it: a pass between the manipulator
    and the anchor has the manipulator beyond it."""
    out = []
    p = np.asarray(point, float)[:2]
    for t in tracks:
        u = np.array([math.cos(t.heading), math.sin(t.heading)])
        rel = p - np.asarray(t.start, float)
        if u[0] * rel[1] - u[1] * rel[0] < 0:  # right of travel
            end = t.end
            t = dataclasses.replace(t, start=(float(end[0]), float(end[1])),
                                    heading=float(math.remainder(t.heading + math.pi, 2 * math.pi)))
        out.append(t)
    return out


def ring_tracks(centre_xy, n: int, start_angle: float, step: float = 0.5 * math.pi, stand: float = 2.0,
                length: float = 1.2, speed: float = 0.1, height: float = 0.3) -> list[Track]:
    """``n`` tracks at look angles ``start_angle + i * step`` (default: the sides of a square,
    counter-clockwise, so that the reader robot drives one loop round ``centre_xy``)."""
    return [track_at(centre_xy, start_angle + i * step, stand, length, speed, height) for i in range(n)]


def _inside(track: Track, size: np.ndarray, margin: float) -> bool:
    a, b = np.asarray(track.start), track.end
    return bool(np.all(np.minimum(a, b) >= margin) and np.all(np.maximum(a, b) <= size - margin))


def _room_left(track: Track, size: np.ndarray) -> float:
    a, b = np.asarray(track.start), track.end
    return float(min(np.minimum(a, b).min(), (size - np.maximum(a, b)).min()))


def scan_plan(base2world: Rigid2, room_size: Sequence[float], n: int = 4, stand: float = 2.0, length: float = 1.2,
              speed: float = 0.1, height: float = 0.3, margin: float = 0.2,
              looks: Sequence[float] | None = None, near: Sequence[float] | None = None) -> list[Track]:
    """The passes of one scan, around the manipulator at ``base2world``.

    Look directions are taken relative to the manipulator's heading: first its left or right
    side (whichever leaves more room), then its front or back (more room), then the two
    opposite sides, so that ``n`` = 1, 2, 4 give the side track, the L and the square loop. A
    track that would leave the room (``margin`` m inside the walls) is moved along its look
    direction towards the manipulator (stand-off down to 1 m), else shortened (to 80 %, then
    60 % of ``length``, each again from ``stand`` down to 1 m), else replaced by the candidate at
    45° from it that fits best, else left out (fewer passes; :class:`ValueError` if none fits);
    ``n`` is at most 4. ``looks`` (radians in the manipulator's base frame, 0 = ahead, counter-
    clockwise) replaces the automatic choice of look directions: one pass per entry, in that
    order, fitted into the room the same way (``n`` is then ``len(looks)``). ``near`` (where the
    reader robot stands, room frame) lets a side track or an L without ``looks`` be the one of the
    four round the manipulator (left or right side; with front or back) that leaves the reader the
    shortest drive to and between its passes, among those that fit the room whole (their full
    stand-off and length): the rule above when none or only its own choice does.

    Returns
    -------
    list of Track
        In driving order (counter-clockwise round the manipulator when ``n`` ≥ 3; with 3 the
        side with least room is left out).
    """
    if looks is not None:
        n = len(looks)
    if not 1 <= n <= 4:
        raise ValueError(f"a scan has 1 to 4 passes, not {n}")
    size = np.asarray(room_size[:2], float)
    base = np.array([base2world.x, base2world.y])
    yaw = base2world.yaw

    # stand-offs tried: from ``stand`` in 0.25 m steps, then 1 m (a stand-off under 1 m: only itself)
    nearest = min(stand, 1.0)
    stands = [stand - 0.25 * i for i in range(int((stand - nearest) / 0.25 + 1e-9) + 1)]
    if stands[-1] - nearest > 1e-9:
        stands.append(nearest)

    def fitted(angle: float) -> Track | None:
        # nearer first, then shorter (down to 60 % of the length): a pass kept beats a pass dropped
        for ln in (length, 0.8 * length, 0.6 * length):
            for st in stands:
                tr = track_at(base, angle, float(st), ln, speed, height)
                if _inside(tr, size, margin):
                    return tr
        return None

    def room(angle: float) -> float:
        return _room_left(track_at(base, angle, stand, length, speed, height), size)

    side = max((yaw + 0.5 * math.pi, yaw - 0.5 * math.pi), key=room)
    if looks is not None:
        angles = [yaw + float(a) for a in looks]
    elif n <= 2:
        fronts = (yaw, yaw + math.pi)
        angles = [side, max(fronts, key=room)][:n]
        if near is not None:
            def whole(a: float) -> bool:
                return _inside(track_at(base, a, stand, length, speed, height), size, margin)

            cands = [angles] + [[sd, fr][:n] for sd in (yaw + 0.5 * math.pi, yaw - 0.5 * math.pi) for fr in fronts]
            cands = [c for c in cands if all(whole(a) for a in c)]
            if cands:
                angles = min(cands, key=lambda c: round(_shortest([track_at(base, a, stand, length, speed, height)
                                                                    for a in c], near)[0], 9))
    else:
        # the square loop, counter-clockwise from the side track; with 3, the side with least room is left out
        angles = [side + i * 0.5 * math.pi for i in range(4)]
        if n == 3:
            angles.pop(1 + int(np.argmin([room(a) for a in angles[1:]])))
    tracks: list[Track] = []
    for a in angles:
        near = [fitted(b) for b in (a + math.pi / 4, a - math.pi / 4)]
        near.sort(key=lambda t: -_room_left(t, size) if t is not None else math.inf)
        for tr in (fitted(a), *near):  # blocked: the better-fitting neighbour 45° away, unless already used
            if tr is not None and all(abs(math.remainder(t.heading - tr.heading, 2 * math.pi)) > 0.2
                                      for t in tracks):
                tracks.append(tr)
                break
    if not tracks:
        raise ValueError(f"no room for a pass of {length:g} m within {stand:g} m of the manipulator at "
                         f"({base[0]:.2f}, {base[1]:.2f})")
    return tracks


def drives(tracks: Sequence[Track], start: Sequence[float] | None = None) -> list[float]:
    """The reader robot's straight drive before each pass, metres: from ``start`` (where it stands,
    room frame; None: 0) to the first pass's start, then from each pass's end to the next's start."""
    out, at = [], None if start is None else np.asarray(start, float)[:2]
    for t in tracks:
        out.append(0.0 if at is None else float(np.linalg.norm(np.asarray(t.start, float) - at)))
        at = t.end
    return out


def _shortest(tracks: Sequence[Track], start: Sequence[float] | None) -> tuple[float, tuple[int, ...]]:
    """(drive m, order) of the order of ``tracks`` that leaves the reader robot the shortest drive
    (see :func:`drive_order`); of orders equally short, the first in ``itertools.permutations``."""
    def drive(order: tuple[int, ...]) -> float:
        return sum(drives([tracks[i] for i in order], start))

    best = min(itertools.permutations(range(len(tracks))), key=lambda o: round(drive(o), 9))
    return drive(best), best


def drive_order(tracks: Sequence[Track], start: Sequence[float] | None) -> list[Track]:
    """The passes in the order that leaves the reader robot the shortest drive between them: from
    ``start`` (where it stands, room frame; None: wherever it is, only the drives between passes
    count) to the first pass's start, then from each pass's end to the next one's start, straight
    lines. Each pass keeps its direction (the manipulator on the antenna's left); of orders equally
    short, the one given comes first. At most 6 passes (720 orders)."""
    tracks = list(tracks)
    if len(tracks) > 6:
        raise ValueError(f"drive_order orders at most 6 passes, not {len(tracks)}")
    if not tracks:
        return []
    return [tracks[i] for i in _shortest(tracks, start)[1]]


def plan_time(tracks: Sequence[Track], transit_speed: float = 0.3) -> tuple[float, float]:
    """(measuring time, transit time) in seconds: the passes at their speed, the moves between
    the end of one and the start of the next at ``transit_speed`` m/s (straight lines)."""
    measuring = sum(t.length / t.speed for t in tracks)
    transit = sum(d / transit_speed for d in drives(tracks))
    return measuring, transit
