"""Which scene seeds choose settings and which report figures.

A scene seed draws a simulated world: furniture, part pose, robot heading, every random constant
(``rfcompass.world``). Settings — stand-offs, pass lengths, thresholds, the chain the demo runs —
are chosen on **tuning** seeds (0–1999); the figures the README and the docs report come from
**evaluation** seeds (2000 and up), which no setting was chosen on. Tools that choose settings
default to the tuning range, tools that report figures to the evaluation range; a figure measured
on tuning seeds says so (:func:`describe`). The tuning range covers every seed settings were chosen
on before the rule: 0–15 (the fetch chain, the stand-off) and 1000 onwards
(``tools/fine_scan_study.py``, the fit of ``rfcompass.proximity.peak``).

The synthetic comparisons of Fig. 7 / 8 (``rfcompass.experiments.partition_sim``) draw no scene
and are outside this convention.
"""

from __future__ import annotations

import argparse

TUNING = range(0, 2000)
EVALUATION_FIRST = TUNING.stop
ROLES = ("tuning", "evaluation")


def first_seed(role: str) -> int:
    """The first seed of ``role`` (``"tuning"``: 0, ``"evaluation"``: 2000)."""
    if role not in ROLES:
        raise ValueError(f"a seed role is one of {ROLES}, not {role!r}")
    return TUNING.start if role == "tuning" else EVALUATION_FIRST


def role_of(seed: int) -> str:
    """``"tuning"`` for seeds 0–1999, ``"evaluation"`` for 2000 and up."""
    if seed < 0:
        raise ValueError(f"scene seeds are >= 0, not {seed}")
    return "tuning" if seed in TUNING else "evaluation"


def seeds(role: str, n: int, first: int | None = None) -> range:
    """``n`` consecutive seeds from ``first`` (default: the first of ``role``)."""
    start = first_seed(role) if first is None else first
    return range(start, start + n)


def describe(chosen: range) -> str:
    """The seeds for a table's header, with their role, e.g. ``seeds 2000..2003 (evaluation)``.

    A range that crosses 2000 is ``tuning and evaluation``: its figure is not held out."""
    if len(chosen) == 0:
        return "no seeds"
    roles = {role_of(chosen[0]), role_of(chosen[-1])}
    role = roles.pop() if len(roles) == 1 else "tuning and evaluation"
    return f"seeds {chosen[0]}..{chosen[-1]} ({role})"


def add_arguments(parser: argparse.ArgumentParser, role: str, n: int, first: int | None = None) -> None:
    """``--seeds N`` (how many, default ``n``) and ``--first-seed S`` (default ``first``, a seed of
    ``role``; without it the first of ``role``)."""
    if first is None:
        first = first_seed(role)
    elif role_of(first) != role:
        raise ValueError(f"default first seed {first} is not a {role} seed")
    parser.add_argument("--seeds", type=int, default=n, help=f"scene seeds per setting (default {n})")
    parser.add_argument("--first-seed", type=int, default=first,
                        help=f"first scene seed (default {first}: the {role} seeds; "
                             f"tuning 0-{TUNING.stop - 1}, evaluation {EVALUATION_FIRST}+, "
                             "rfcompass.experiments.seeds)")
