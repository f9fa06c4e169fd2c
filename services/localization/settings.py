"""Settings of the localization engine: one typed object, checked on construction."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from ..core.errors import ConfigError

ESTIMATORS = ("comparisons", "ranges")


@dataclass(frozen=True)
class LocalizeSettings:
    """How a problem is solved.

    Attributes
    ----------
    solver : str
        Centre of the feasible region: ``slices`` (exact θ slices, centre of mass; default),
        ``analytic`` (the paper's log-barrier interior point on the lifted Eq. 8) or
        ``chebyshev`` (Chebyshev centre of the lifted Eq. 8 through HiGHS).
    max_moves : int
        Combine at most this many of the latest moves (paper: 3).
    max_travel : float
        ... spanning at most this much travel, metres (paper: 2 m).
    epsilon_step, epsilon_max : float
        Outlier rejection: ε starts at 0 and rises by ``epsilon_step`` while infeasible (§4.3.A).
    max_range : float
        Reach bound on the part centre when the problem has no ``bounds``: |x|, |y| ≤ max_range
        in the robot frame of the last move, metres (UHF read range).
    theta_nodes : int
        Orientation slices integrated by the ``slices`` solver.
    consensus_resolution : float
        Smallest box edge of the search for the region consistent with the most bare
        comparisons, metres (the θ edge is this over the part's radius).
    estimator : str
        ``comparisons`` (default, the paper: only the order of the proximities counts) or
        ``ranges`` (the proximities are distances in metres, e.g. from ``multitrack``: the
        comparisons' estimate refined by a robust least-squares fit to them,
        :mod:`rfcompass.localization.ranges`).
    range_sigma : float
        ``ranges``: per-axis error of a located tag, metres — the robust loss's scale and the
        floor of the estimate's covariance (1.5 cm: a little under the median tag error of
        ``multitrack`` near the hand with the demo's passes, 1.7–2.6 cm in
        tools/sensing_standoff.py; the grasp decisions it gives are on the optimistic side).
    """

    solver: str = "slices"
    max_moves: int = 3
    max_travel: float = 2.0
    epsilon_step: float = 0.05
    epsilon_max: float = 0.95
    max_range: float = 10.0
    theta_nodes: int = 8
    consensus_resolution: float = 0.002
    estimator: str = "comparisons"
    range_sigma: float = 0.015

    def __post_init__(self):
        from .solvers import SOLVERS

        if self.solver not in SOLVERS:
            raise ConfigError(f"unknown solver {self.solver!r}; choose one of {sorted(SOLVERS)}")
        if self.max_moves < 1:
            raise ConfigError(f"max_moves must be >= 1, got {self.max_moves}")
        if self.estimator not in ESTIMATORS:
            raise ConfigError(f"unknown estimator {self.estimator!r}; choose one of {list(ESTIMATORS)}")
        for name in ("max_travel", "epsilon_step", "max_range", "consensus_resolution", "range_sigma"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be a positive number, got {value}")
        if not 0 < self.epsilon_max < 1:
            raise ConfigError(f"epsilon_max must be in (0, 1), got {self.epsilon_max}")
        if self.theta_nodes < 4:
            raise ConfigError(f"theta_nodes must be >= 4, got {self.theta_nodes}")

    @classmethod
    def from_mapping(cls, data: dict) -> LocalizeSettings:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"unknown localization setting(s) {unknown}; known: {sorted(known)}")
        return cls(**data)
