"""``rfcompass proximity``: sweeps in, proximity lists out, one JSON object a line.

Input line::

    {"id": "s1", "frequency_hz": 920e6, "antenna_xyz": [[x, y, z], ...],
     "tags": [{"epc": "E280...", "iq": [[re, im], ...]}, ...],
     "object_tags": ["E280...", ...], "robot_tags": ["E280...", ...],
     "robot_layout": [{"epc": "E280...", "xy": [x, y], "z": 0.12, "hand": false}, ...],   (optional)
     "robot_footprint": [length, width],       (optional)
     "method": "multitrack"}                   (optional, default from --method)

or, for a scan of several passes, ``"sweeps": [{"id", "frequency_hz", "antenna_xyz", "tags"}, ...]``
in place of the one sweep's fields.

``robot_layout`` is where the robot's tags are in its own frame (metres; ``z`` optional, the
tags' height above the floor): methods that calibrate the passes on the robot's tags
(``multitrack``, the default) need it — without it they use the shipped catalog's robots when the
sweep's robot tags are theirs, and otherwise the line gets an error saying what to add. Methods
that do not need it ignore it. A layout entry with ``"hand": true`` is a tag on the hand, placed
over a part (next to it a weak tag is not taken for a ghost of the robot's metal, ``multitrack``'s
``hand_tags``). ``robot_footprint`` is the robot base's rectangle (metres, centred on the robot
frame, length along x): no object tag is placed under it (``keep_out``); without it, the catalog
robot's when the robot tags are a catalog robot's, else none.

Output line: ``{"id": "s1", "method": ..., "proximity": [{"object_tag", "robot_tag", "distance"}, ...]}``,
with ``"covariance": {object_tag: [[xx, xy], [xy, yy]]}`` (m², robot frame) from a method that
locates the object tags (``multitrack`` over crossing passes); or ``{"id": "s1", "error": "what is
wrong"}``; the next line is processed either way.
Exit status 0 once the input was read, 2 for usage errors (e.g. an unreadable --input).

``--jobs N`` processes N lines side by side (threads: the focusing kernels release the GIL), the
output still in the input's order; default: the machine's cores (at most 4) with ``--input``, one
when reading standard input, so that each line is answered as soon as it is processed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import deque
from collections.abc import Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import IO

import numpy as np

from ..core import parallel
from ..core.errors import InputError
from ..tag_sensing.reads import normalise_epc
from ..tag_sensing.sweep import Sweep
from .matrix import proximity_matrix
from .methods import DEFAULT_METHOD, REGISTRY
from .methods.multitrack import catalog_keep_out, footprint_keep_out

# methods that calibrate each pass on the robot's own tags (option ``references``)
NEEDS_LAYOUT = ("multitrack",)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--input", metavar="FILE", help="JSON lines to read (default: standard input)")
    parser.add_argument("--method", default=DEFAULT_METHOD, choices=REGISTRY,
                        help=f"proximity method (default {DEFAULT_METHOD}); a line's 'method' overrides it")
    parser.add_argument("--jobs", type=int, default=None, metavar="N",
                        help="lines processed side by side, the output in the input's order (default: the "
                             f"cores, at most {parallel.MAX}, with --input; 1 on standard input)")


def _reject_constant(token: str):
    raise ValueError(f"{token} is not a number")


def process_line(line: str, method: str = DEFAULT_METHOD) -> dict:
    """One input line → one output object (result or error)."""
    try:
        d = json.loads(line, parse_constant=_reject_constant)
    except ValueError as exc:
        return {"id": None, "error": f"not JSON: {exc}"}
    ident = d.get("id") if isinstance(d, dict) else None
    try:
        if not isinstance(d, dict):
            raise InputError("a line must be a JSON object")
        sweeps = _sweeps(d)
        for key in ("object_tags", "robot_tags"):
            if not isinstance(d.get(key), list) or not d[key]:
                raise InputError(f"'{key}' must be a non-empty list of EPCs")
        obj = [normalise_epc(e) for e in d["object_tags"]]
        rob = [normalise_epc(e) for e in d["robot_tags"]]
        for i, sw in enumerate(sweeps):
            for e in obj + rob:
                if e not in sw.epcs:
                    where = "the sweep's" if len(sweeps) == 1 else f"sweeps[{i}]'s"
                    raise InputError(f"unknown tag {e}: not among {where} tags")
        name = d.get("method", method)
        if name not in REGISTRY:
            raise InputError(f"unknown method {name!r}; known: {', '.join(REGISTRY)}")
        layout = parse_layout(d["robot_layout"]) if "robot_layout" in d else None
        options = _layout_options(name, layout, rob)
        if name in NEEDS_LAYOUT:
            options.update(_body_options(d, rob))
        pm = proximity_matrix(sweeps, obj, rob, name, **options)
        # report EPCs as the caller spelt them
        spelt = {normalise_epc(e): e for e in d["object_tags"] + d["robot_tags"]}
        out = pm.to_list(rename=spelt)
        if not all(math.isfinite(p["distance"]) for p in out):
            raise InputError("the method produced a non-finite distance")
        res = {"id": ident, "method": pm.method, "proximity": out}
        if pm.covariance is not None:  # a locating method: how well it placed each object tag
            res["covariance"] = {spelt[e]: c.tolist() for e, c in zip(pm.object_tags, pm.covariance, strict=True)}
        return res
    except InputError as exc:
        return {"id": ident, "error": str(exc)}
    except Exception as exc:  # a line the checks above let through: said, and the next line still runs
        return {"id": ident, "error": f"could not process the line ({type(exc).__name__}: {exc})"}


def _sweeps(d: dict) -> list[Sweep]:
    if "sweeps" not in d:
        return [Sweep.from_dict(d)]
    if not isinstance(d["sweeps"], list) or not d["sweeps"]:
        raise InputError("'sweeps' must be a non-empty list of sweeps ({frequency_hz, antenna_xyz, tags})")
    out = []
    for i, sd in enumerate(d["sweeps"]):
        try:
            out.append(Sweep.from_dict(sd))
        except InputError as exc:
            raise InputError(f"sweeps[{i}]: {exc}") from exc
    return out


def parse_layout(layout) -> dict[str, tuple[float, float, float | None]]:
    """``robot_layout`` → EPC → (x, y, z or None), robot frame, metres; :class:`InputError` says what is wrong."""
    if not isinstance(layout, list) or not layout:
        raise InputError("'robot_layout' must be a non-empty list of {\"epc\": ..., \"xy\": [x, y], \"z\": height}")
    out: dict[str, tuple[float, float, float | None]] = {}
    for i, t in enumerate(layout):
        if not isinstance(t, dict) or "epc" not in t or "xy" not in t:
            raise InputError(f"robot_layout[{i}] must have 'epc' and 'xy' ([x, y] in the robot frame, metres)")
        epc = normalise_epc(t["epc"])
        xy = t["xy"]
        if (not isinstance(xy, list) or len(xy) != 2 or not all(isinstance(v, int | float) and not isinstance(v, bool)
                                                                   and math.isfinite(v) for v in xy)):
            raise InputError(f"robot_layout[{i}].xy must be two finite numbers [x, y] in metres, got {xy!r}")
        z = t.get("z")
        if z is not None and not (isinstance(z, int | float) and not isinstance(z, bool) and math.isfinite(z)):
            raise InputError(f"robot_layout[{i}].z must be a finite height in metres, got {z!r}")
        if epc in out:
            raise InputError(f"robot_layout lists {epc} twice")
        out[epc] = (float(xy[0]), float(xy[1]), None if z is None else float(z))
    return out


def _layout_options(method: str, layout, robot_tags: list[str]) -> dict:
    """Options that give a method needing the robot's layout its references (see the module doc)."""
    if method not in NEEDS_LAYOUT:
        return {}
    if layout is None:
        from .methods.multitrack import default_references

        known = default_references()
        if sum(e in known for e in robot_tags) >= 3:
            return {}
        raise InputError(f"method {method} calibrates each pass on the robot's own tags and needs their layout: "
                         "add \"robot_layout\": [{\"epc\": ..., \"xy\": [x, y], \"z\": height}, ...] (robot frame, "
                         "metres) to the line, or choose a method that does not (e.g. --method phase_along)")
    missing = [e for e in robot_tags if e not in layout]
    if missing:
        raise InputError(f"robot_layout does not place the robot tags {missing}")
    options: dict = {"references": {e: layout[e][:2] for e in robot_tags}}
    heights = [layout[e][2] for e in robot_tags if layout[e][2] is not None]
    if heights:
        options["tag_height"] = float(np.median(heights))
    return options


def _body_options(d: dict, robot_tags: list[str]) -> dict:
    """``keep_out`` from ``robot_footprint`` (else the catalog robot's) and ``hand_tags`` from the
    layout's ``"hand": true`` entries (see the module doc)."""
    options: dict = {}
    fp = d.get("robot_footprint")
    if fp is not None:
        if (not isinstance(fp, list) or len(fp) != 2 or not all(
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0 for v in fp)):
            raise InputError(f"'robot_footprint' must be [length, width], two positive numbers in metres, got {fp!r}")
        keep_out = footprint_keep_out(fp)
    else:
        keep_out = catalog_keep_out(robot_tags)
    if keep_out is not None:
        options["keep_out"] = keep_out
    hands = []
    for i, t in enumerate(d.get("robot_layout") or []):
        flag = t.get("hand", False)
        if not isinstance(flag, bool):
            raise InputError(f"robot_layout[{i}].hand must be true or false, got {flag!r}")
        if flag:
            hands.append(normalise_epc(t["epc"]))
    if hands:
        options["hand_tags"] = tuple(hands)
    return options


def process(lines: Iterable[str], method: str = DEFAULT_METHOD, jobs: int = 1) -> Iterator[dict]:
    """:func:`process_line` of every non-blank line, in order; ``jobs`` > 1 processes that many at once
    (at most ``2 jobs`` lines read ahead)."""
    todo = (line for line in lines if line.strip())
    if jobs <= 1:
        for line in todo:
            yield process_line(line, method)
        return
    with ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="proximity-line") as pool:
        ahead: deque = deque()
        for line in todo:
            ahead.append(pool.submit(process_line, line, method))
            while ahead and (len(ahead) >= 2 * jobs or ahead[0].done()):
                yield ahead.popleft().result()
        while ahead:
            yield ahead.popleft().result()


def run(args: argparse.Namespace, stdin: IO[str] | None = None, stdout: IO[str] | None = None) -> int:
    out = stdout or sys.stdout
    jobs = getattr(args, "jobs", None)
    if jobs is not None and jobs < 1:
        print(f"rfcompass proximity: --jobs must be at least 1, not {jobs}", file=sys.stderr)
        return 2
    if not args.input:
        _emit(process(stdin or sys.stdin, args.method, jobs or 1), out)
        return 0
    try:
        with open(args.input, encoding="utf-8") as src:
            _emit(process(src, args.method, jobs or parallel.cores()), out)
    except OSError as exc:
        print(f"rfcompass proximity: cannot read {args.input}: {exc}", file=sys.stderr)
        return 2
    return 0


def _emit(results: Iterable[dict], out: IO[str]) -> None:
    for result in results:
        out.write(json.dumps(result) + "\n")
        out.flush()
