"""``rfcompass proximity``: sweeps in, proximity lists out, one JSON object a line.

Input line::

    {"id": "s1", "frequency_hz": 920e6, "antenna_xyz": [[x, y, z], ...],
     "tags": [{"epc": "E280...", "iq": [[re, im], ...]}, ...],
     "object_tags": ["E280...", ...], "robot_tags": ["E280...", ...],
     "method": "sar_dtw"}                      (optional, default from --method)

Output line: ``{"id": "s1", "method": ..., "proximity": [{"object_tag", "robot_tag", "distance"}, ...]}``
or ``{"id": "s1", "error": "what is wrong"}``; the next line is processed either way.
Exit status 0 once the input was read, 2 for usage errors (e.g. an unreadable --input).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterable, Iterator
from typing import IO

from ..core.errors import InputError
from ..tag_sensing.reads import normalise_epc
from ..tag_sensing.sweep import Sweep
from .matrix import proximity_matrix
from .methods import DEFAULT_METHOD, REGISTRY


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--input", metavar="FILE", help="JSON lines to read (default: standard input)")
    parser.add_argument("--method", default=DEFAULT_METHOD, choices=REGISTRY,
                        help=f"proximity method (default {DEFAULT_METHOD}); a line's 'method' overrides it")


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
        sweep = Sweep.from_dict(d)
        for key in ("object_tags", "robot_tags"):
            if not isinstance(d.get(key), list) or not d[key]:
                raise InputError(f"'{key}' must be a non-empty list of EPCs")
        obj = [normalise_epc(e) for e in d["object_tags"]]
        rob = [normalise_epc(e) for e in d["robot_tags"]]
        for e in obj + rob:
            if e not in sweep.epcs:
                raise InputError(f"unknown tag {e}: not among the sweep's tags")
        name = d.get("method", method)
        if name not in REGISTRY:
            raise InputError(f"unknown method {name!r}; known: {', '.join(REGISTRY)}")
        pm = proximity_matrix(sweep, obj, rob, name)
        # report EPCs as the caller spelt them
        spelt = {normalise_epc(e): e for e in d["object_tags"] + d["robot_tags"]}
        out = pm.to_list(rename=spelt)
        if not all(math.isfinite(p["distance"]) for p in out):
            raise InputError("the method produced a non-finite distance")
        return {"id": ident, "method": pm.method, "proximity": out}
    except InputError as exc:
        return {"id": ident, "error": str(exc)}


def process(lines: Iterable[str], method: str = DEFAULT_METHOD) -> Iterator[dict]:
    for line in lines:
        if line.strip():
            yield process_line(line, method)


def run(args: argparse.Namespace, stdin: IO[str] | None = None, stdout: IO[str] | None = None) -> int:
    out = stdout or sys.stdout
    if not args.input:
        _emit(process(stdin or sys.stdin, args.method), out)
        return 0
    try:
        with open(args.input, encoding="utf-8") as src:
            _emit(process(src, args.method), out)
    except OSError as exc:
        print(f"rfcompass proximity: cannot read {args.input}: {exc}", file=sys.stderr)
        return 2
    return 0


def _emit(results: Iterable[dict], out: IO[str]) -> None:
    for result in results:
        out.write(json.dumps(result) + "\n")
        out.flush()
