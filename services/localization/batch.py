"""``rfcompass localize``: JSON lines in (stdin or ``--input``), one JSON line out per problem.

A line that cannot be used (not JSON, unknown tag, NaN, no moves, ...) is answered with
``{"id": ..., "error": "what is wrong"}`` and the next line is processed. The exit status is 0
once the input was read, 2 for usage errors (bad options, unreadable input file).

``--jobs N`` answers a file's problems in N worker processes (the solvers hold the GIL, so threads
would not help), the answers in the input's order; default: the cores (at most 4) for an
``--input`` file of more than a few hundred lines, else one. Standard input is answered line by
line as it comes.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import multiprocessing
import sys
from concurrent.futures import ProcessPoolExecutor
from typing import TextIO

from ..core import parallel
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
    parser.add_argument("--jobs", type=int, default=None, metavar="N",
                        help=f"worker processes for an --input file, the answers in its order (default: the cores, "
                             f"at most {parallel.MAX}, for a file of more than {PARALLEL_LINES} lines; else 1)")


PARALLEL_LINES = 256  # a smaller file is answered before worker processes would have started
CHUNK = 16  # problems handed to a worker at a time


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
    except Exception as exc:  # a problem the checks let through: said, and the next line still runs
        return {"id": pid, "error": f"could not solve the problem ({type(exc).__name__}: {exc})"}


def _answers(src: TextIO, settings: LocalizeSettings, jobs: int | None):
    if jobs == 1:
        yield from (answer(line, settings) for line in src)
        return
    lines = src.readlines()  # a file: its length decides
    n = jobs or (parallel.cores() if len(lines) > PARALLEL_LINES else 1)
    if n == 1:
        yield from (answer(line, settings) for line in lines)
        return
    # fork where there is one: the workers start with the modules loaded (the command has no
    # threads yet); elsewhere each worker imports them
    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    with ProcessPoolExecutor(n, mp_context=multiprocessing.get_context(method)) as pool:
        yield from pool.map(functools.partial(answer, settings=settings), lines, chunksize=CHUNK)


def process(src: TextIO, dst: TextIO, settings: LocalizeSettings, jobs: int | None = 1) -> int:
    """Answer every line of ``src`` on ``dst``; returns the number of error lines. ``jobs`` 1 answers
    each line as it is read; more, or None (the default for a file, see the module doc), read ``src``
    to its end first."""
    errors = 0
    for out in _answers(src, settings, jobs):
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
    jobs = getattr(args, "jobs", None)
    if jobs is not None and jobs < 1:
        print(f"rfcompass localize: --jobs must be at least 1, not {jobs}", file=sys.stderr)
        return 2
    with contextlib.ExitStack() as stack:
        try:
            src = stack.enter_context(open(args.input, encoding="utf-8")) if args.input else sys.stdin
            dst = stack.enter_context(open(args.output, "w", encoding="utf-8")) if args.output else sys.stdout
        except OSError as exc:
            print(f"rfcompass localize: {exc.filename}: {exc.strerror}", file=sys.stderr)
            return 2
        process(src, dst, settings, jobs if args.input else 1)  # standard input: each line as it comes
    return 0
