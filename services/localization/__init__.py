"""Localization by space partitioning (paper §4.2–4.3): proximity → part pose relative to the robot.

>>> from rfcompass.localization import Problem, localize
>>> est = localize(Problem.from_json(line))      # doctest: +SKIP
"""

from .engine import Estimate, localize
from .problem import Bounds, Comparison, Move, Problem
from .settings import LocalizeSettings

__all__ = ["Bounds", "Comparison", "Estimate", "LocalizeSettings", "Move", "Problem", "localize"]
