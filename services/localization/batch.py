"""``rfcompass localize``: JSON lines in (stdin or ``--input``), one JSON line out per problem.

A line that cannot be used (not JSON, unknown tag, NaN, no moves, ...) is answered with
``{"id": ..., "error": "what is wrong"}`` and the next line is processed. The exit status is 0
once the input was read, 2 for usage errors (bad options, unreadable input file).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from typing import TextIO

from ..core.errors import ConfigError, InfeasibleError, InputError, RFCompassError
from .engine import localize
from .problem import Problem
from .settings import LocalizeSettings


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--input", "-i", metavar="FILE", help="read problems from FILE instead of stdin")
    parser.add_argument("--output", "-o", metavar="FILE", help="write answers to FILE instead of stdout")
    parser.add_argument("--solver", default="slices",
                        help="centre of the region: slices (default), analytic, chebyshev, chebyshev_piqp")
    parser.add_argument("--max-moves", type=int, default=3, help="moves combined at most (default 3)")
    parser.add_argument("--max-travel", type=float, default=2.0, help="travel spanned at most, m (default 2)")
    parser.add_argument("--epsilon-step", type=float, default=0.05, help="outlier rejection step (default 0.05)")
    parser.add_argument("--max-range", type=float, default=10.0,
                        help="reach bound on the part centre without 'bounds', m (default 10)")


def settings_from(args: argparse.Namespace) -> LocalizeSettings:
    return LocalizeSettings(solver=args.solver, max_moves=args.max_moves, max_travel=args.max_travel,
                            epsilon_step=args.epsilon_step, max_range=args.max_range)


def answer(line: str, settings: LocalizeSettings) -> dict | None:
    """The answer to one input line (None for a blank line)."""
    if not line.strip():
        return None
    try:
        data = json.loads(line)
    except json.JSONDecodeError as exc:
        return {"id": None, "error": f"not JSON: {exc.msg} at column {exc.colno}"}
    pid = data.get("id") if isinstance(data, dict) else None
    try:
        return localize(Problem.from_json(data), settings).to_json()
    except (InputError, InfeasibleError) as exc:
        return {"id": pid, "error": str(exc)}
    except RFCompassError as exc:
        return {"id": pid, "error": f"{type(exc).__name__}: {exc}"}


def process(src: TextIO, dst: TextIO, settings: LocalizeSettings) -> int:
    """Answer every line of ``src`` on ``dst``; returns the number of error lines."""
    errors = 0
    for line in src:
        out = answer(line, settings)
        if out is None:
            continue
        errors += "error" in out
        dst.write(json.dumps(out) + "\n")
    return errors


def run(args: argparse.Namespace) -> int:
    try:
        settings = settings_from(args)
    except ConfigError as exc:
        print(f"rfcompass localize: {exc}", file=sys.stderr)
        return 2
    with contextlib.ExitStack() as stack:
        try:
            src = stack.enter_context(open(args.input, encoding="utf-8")) if args.input else sys.stdin
            dst = stack.enter_context(open(args.output, "w", encoding="utf-8")) if args.output else sys.stdout
        except OSError as exc:
            print(f"rfcompass localize: {exc.filename}: {exc.strerror}", file=sys.stderr)
            return 2
        process(src, dst, settings)
    return 0
