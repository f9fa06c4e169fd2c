"""Localization problems: tag layouts, moves with their proximity measurements, bounds.

A :class:`Problem` is what ``rfcompass localize`` reads on one line and what the localization
service assembles from the wire. It checks itself on construction and raises
:class:`~rfcompass.core.errors.ProblemError` with a sentence saying what is wrong.
"""

from __future__ import annotations

import functools
import itertools
import math
import operator
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..core.errors import FrameError, ProblemError
from ..core.frames import Rigid2, concat


def _finite_xy(value, what: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise ProblemError(f"{what}: expected [x, y] in metres, got {value!r}") from exc
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ProblemError(f"{what}: position must be finite, got [{x}, {y}]")
    return x, y


def _tag_table(items, what: str) -> dict[str, tuple[float, float]]:
    if isinstance(items, Mapping):
        items = [{"id": k, "xy": v} for k, v in items.items()]
    if not isinstance(items, Sequence) or isinstance(items, str | bytes):
        raise ProblemError(f"{what}: expected a list of {{'id': ..., 'xy': [x, y]}}")
    table: dict[str, tuple[float, float]] = {}
    for n, item in enumerate(items):
        if not isinstance(item, Mapping) or "id" not in item or "xy" not in item:
            raise ProblemError(f"{what}[{n}]: expected {{'id': ..., 'xy': [x, y]}}, got {item!r}")
        tag = str(item["id"])
        if tag in table:
            raise ProblemError(f"{what}: tag id {tag!r} appears twice")
        table[tag] = _finite_xy(item["xy"], f"{what} {tag!r}")
    return table


class Comparison(NamedTuple):
    """Part tag ``object_tag`` is closer to robot tag ``closer`` than to robot tag ``farther``.

    A named tuple: a problem carries hundreds of them, and a tuple is built several times faster
    than a frozen dataclass.
    """

    object_tag: str
    closer: str
    farther: str


@dataclass(frozen=True)
class Move:
    """One robot position and what was measured there.

    Parameters
    ----------
    pose : Rigid2
        This move's robot frame expressed in the common frame of the problem (``move2common``);
        by convention the common frame is the robot frame of ``moves[0]``.
    proximity : dict[(object_tag, robot_tag), float]
        Measured proximity (e.g. DTW distance), smaller = closer; compared with the ε rule.
    comparisons : tuple[Comparison, ...]
        Bare comparisons given without a measure.
    robot_tags : dict or None
        This move's robot tag positions (robot frame, m) when they differ from the problem's,
        e.g. after the hand moved.
    """

    pose: Rigid2
    proximity: dict[tuple[str, str], float] = field(default_factory=dict)
    comparisons: tuple[Comparison, ...] = ()
    robot_tags: dict[str, tuple[float, float]] | None = None


@dataclass(frozen=True)
class Bounds:
    """Axis-aligned box where the part centre can be, in the robot frame of the first or last move."""

    x: tuple[float, float]
    y: tuple[float, float]
    frame: str = "last"

    def __post_init__(self):
        if self.frame not in ("last", "first"):
            raise ProblemError(f"bounds.frame must be 'last' or 'first', got {self.frame!r}")
        for name, (lo, hi) in (("x", self.x), ("y", self.y)):
            if not (math.isfinite(lo) and math.isfinite(hi)) or not lo < hi:
                raise ProblemError(f"bounds.{name} must be [lo, hi] with lo < hi, got [{lo}, {hi}]")


@dataclass(frozen=True)
class Problem:
    """A part to localize relative to the robot.

    Parameters
    ----------
    robot_tags : dict[str, (x, y)]
        Robot tag positions in the robot frame, metres (at least two).
    object_tags : dict[str, (x, y)]
        Part tag positions in the part frame, metres (at least one); the part frame's origin is
        the part centre that is estimated.
    moves : list[Move]
        Oldest first; at least one.
    bounds : Bounds or None
        Where the part centre can be; without it a reach bound from the settings applies.
    id : str or None
        Echoed in the answer.
    """

    robot_tags: dict[str, tuple[float, float]]
    object_tags: dict[str, tuple[float, float]]
    moves: tuple[Move, ...]
    bounds: Bounds | None = None
    id: str | None = None

    def __post_init__(self):
        if len(self.robot_tags) < 2:
            raise ProblemError(f"need at least two robot tags to compare distances, got {len(self.robot_tags)}")
        if len(self.object_tags) < 1:
            raise ProblemError("need at least one object tag")
        if not self.moves:
            raise ProblemError("need at least one move")
        for n, move in enumerate(self.moves):
            tags = self.robot_tags_at(n)
            if move.robot_tags is not None and set(move.robot_tags) - set(self.robot_tags):
                unknown = sorted(set(move.robot_tags) - set(self.robot_tags))
                raise ProblemError(f"moves[{n}].robot_tags: unknown robot tag(s) {unknown}")
            for (obj, rob), value in move.proximity.items():
                self._check_ids(n, obj, (rob,), tags)
                if not math.isfinite(value) or value < 0:
                    raise ProblemError(
                        f"moves[{n}]: proximity of {obj!r} to {rob!r} must be finite and >= 0, got {value}"
                    )
            if move.comparisons:
                objs, closer, farther = zip(*move.comparisons, strict=True)
                # Checked as sets (hundreds of comparisons per move); the first culprit is named.
                if not (self.object_tags.keys() >= set(objs) and tags.keys() >= set(closer) | set(farther)):
                    for c in move.comparisons:
                        self._check_ids(n, c.object_tag, (c.closer, c.farther), tags)
                same = [c for c, f in zip(closer, farther, strict=True) if c == f]
                if same:
                    raise ProblemError(f"moves[{n}]: comparison of {same[0]!r} with itself")

    def _check_ids(self, n, obj, robs, tags):
        if obj not in self.object_tags:
            raise ProblemError(f"moves[{n}]: unknown object tag {obj!r} (known: {sorted(self.object_tags)})")
        for rob in robs:
            if rob not in tags:
                raise ProblemError(f"moves[{n}]: unknown robot tag {rob!r} (known: {sorted(tags)})")

    def robot_tags_at(self, n: int) -> dict[str, tuple[float, float]]:
        """Robot tag positions at move ``n`` (the move's own layout where it has one)."""
        own = self.moves[n].robot_tags
        return self.robot_tags if own is None else {**self.robot_tags, **own}

    @property
    def object_ids(self) -> list[str]:
        return list(self.object_tags)

    # -- windowing -------------------------------------------------------------------------
    def window(self, max_moves: int, max_travel: float) -> Problem:
        """The last ``max_moves`` moves whose path, back from the last, spans at most ``max_travel`` m."""
        keep = [len(self.moves) - 1]
        travel = 0.0
        for n in range(len(self.moves) - 2, -1, -1):
            if len(keep) >= max_moves:
                break
            a, b = self.moves[n].pose, self.moves[n + 1].pose
            travel += math.hypot(b.x - a.x, b.y - a.y)
            if travel > max_travel:
                break
            keep.append(n)
        if len(keep) == len(self.moves):
            return self
        moves = tuple(self.moves[n] for n in sorted(keep))
        bounds = self.bounds
        if bounds is not None and bounds.frame == "first" and sorted(keep)[0] != 0:
            raise ProblemError("bounds in frame 'first' cannot be used once the first move left the window")
        return self._checked(self.robot_tags, self.object_tags, moves, bounds, self.id)

    @classmethod
    def _checked(cls, *fields) -> Problem:
        """A problem from parts of one already checked on construction: not checked again."""
        problem = object.__new__(cls)
        for f, value in zip(("robot_tags", "object_tags", "moves", "bounds", "id"), fields, strict=True):
            object.__setattr__(problem, f, value)
        return problem

    def move2last(self) -> list[Rigid2]:
        """For each move, the transform from its robot frame to the robot frame of the last move."""
        common2last = self.moves[-1].pose.inverse()
        return [concat(m.pose, common2last) for m in self.moves]

    # -- JSON ------------------------------------------------------------------------------
    @classmethod
    def from_json(cls, data: Mapping) -> Problem:
        """Build from the ``rfcompass localize`` line format (see the module README)."""
        if not isinstance(data, Mapping):
            raise ProblemError(f"a problem is a JSON object, got {type(data).__name__}")
        for key in ("robot_tags", "object_tags", "moves"):
            if key not in data:
                raise ProblemError(f"missing {key!r}")
        robot_tags = _tag_table(data["robot_tags"], "robot_tags")
        object_tags = _tag_table(data["object_tags"], "object_tags")
        raw_moves = data["moves"]
        if not isinstance(raw_moves, Sequence) or isinstance(raw_moves, str | bytes):
            raise ProblemError("moves: expected a list")
        moves = []
        for n, raw in enumerate(raw_moves):
            if not isinstance(raw, Mapping):
                raise ProblemError(f"moves[{n}]: expected an object")
            try:
                pose = Rigid2.from_sequence(raw.get("pose", (0.0, 0.0, 0.0)))
            except FrameError as exc:
                raise ProblemError(f"moves[{n}].pose: {exc}") from exc
            proximity: dict[tuple[str, str], float] = {}
            for item in raw.get("proximity", ()) or ():
                try:
                    key = (str(item["object_tag"]), str(item["robot_tag"]))
                    value = float(item["distance"])
                except (KeyError, TypeError, ValueError) as exc:
                    raise ProblemError(
                        f"moves[{n}].proximity: expected {{'object_tag', 'robot_tag', 'distance'}}, got {item!r}"
                    ) from exc
                if key in proximity:
                    raise ProblemError(f"moves[{n}].proximity: {key[0]!r}/{key[1]!r} given twice")
                proximity[key] = value
            comparisons = _comparisons(raw.get("comparisons", ()) or (), n)
            own = raw.get("robot_tags")
            moves.append(
                Move(
                    pose=pose,
                    proximity=proximity,
                    comparisons=tuple(comparisons),
                    robot_tags=None if own is None else _tag_table(own, f"moves[{n}].robot_tags"),
                )
            )
        bounds = None
        if data.get("bounds") is not None:
            raw = data["bounds"]
            try:
                x = tuple(float(v) for v in raw["x"])
                y = tuple(float(v) for v in raw["y"])
                frame = str(raw.get("frame", "last"))
                if len(x) != 2 or len(y) != 2:
                    raise ValueError("two numbers each")
            except (KeyError, TypeError, ValueError, AttributeError) as exc:
                raise ProblemError(f"bounds: expected {{'x': [lo, hi], 'y': [lo, hi]}}, got {raw!r}") from exc
            bounds = Bounds(x=x, y=y, frame=frame)
        pid = data.get("id")
        return cls(robot_tags, object_tags, tuple(moves), bounds, None if pid is None else str(pid))

    def to_json(self) -> dict:
        out: dict = {
            "robot_tags": [{"id": k, "xy": list(v)} for k, v in self.robot_tags.items()],
            "object_tags": [{"id": k, "xy": list(v)} for k, v in self.object_tags.items()],
            "moves": [],
        }
        if self.id is not None:
            out["id"] = self.id
        if self.bounds is not None:
            out["bounds"] = {"frame": self.bounds.frame, "x": list(self.bounds.x), "y": list(self.bounds.y)}
        for m in self.moves:
            d: dict = {"pose": m.pose.as_list()}
            if m.proximity:
                d["proximity"] = [
                    {"object_tag": o, "robot_tag": r, "distance": v} for (o, r), v in m.proximity.items()
                ]
            if m.comparisons:
                d["comparisons"] = [
                    {"object_tag": c.object_tag, "closer": c.closer, "farther": c.farther} for c in m.comparisons
                ]
            if m.robot_tags is not None:
                d["robot_tags"] = [{"id": k, "xy": list(v)} for k, v in m.robot_tags.items()]
            out["moves"].append(d)
        return out


_COMPARISON_FIELDS = operator.itemgetter("object_tag", "closer", "farther")
_as_comparison = functools.partial(tuple.__new__, Comparison)


def _comparisons(items, n: int) -> list[Comparison]:
    """``moves[n].comparisons`` of a JSON problem (hundreds per move: built by C-level maps)."""
    if not isinstance(items, Sequence) or isinstance(items, str | bytes):
        raise ProblemError(f"moves[{n}].comparisons: expected a list, got {items!r}")
    try:
        out = list(map(_as_comparison, map(_COMPARISON_FIELDS, items)))
        if set(map(type, itertools.chain.from_iterable(out))) <= {str}:
            return out
    except (KeyError, TypeError):
        pass
    out = []  # an id that is not a string, or an item that is not a comparison: one by one
    for item in items:
        try:
            out.append(Comparison(str(item["object_tag"]), str(item["closer"]), str(item["farther"])))
        except (KeyError, TypeError) as exc:
            raise ProblemError(
                f"moves[{n}].comparisons: expected {{'object_tag', 'closer', 'farther'}}, got {item!r}"
            ) from exc
    return out


def positions(table: Mapping[str, tuple[float, float]], ids: Sequence[str]) -> np.ndarray:
    """Positions of ``ids`` as an array of shape (len(ids), 2)."""
    return np.array([table[i] for i in ids], dtype=float).reshape(-1, 2)
