"""Centre-of-region backends, one file each, looked up by name.

A backend is a function ``solve(rows, pP, box_n, box_h, settings) -> Region | None``: the
centre of the region that ``rows`` (reference frame) and the centre bounds ``box_n·c ≤ box_h``
leave for the part pose, or None when that region is empty.
"""

from __future__ import annotations

from collections.abc import Callable

from ..region import Region, solve_region
from ..rows import RowSet


def _slices(rows: RowSet, pP, box_n, box_h, settings) -> Region | None:
    return solve_region(rows, pP, box_n, box_h, nodes=settings.theta_nodes)


def _analytic(rows, pP, box_n, box_h, settings):
    from .lifted import analytic_centre

    return analytic_centre(rows, pP, box_n, box_h)


def _chebyshev(rows, pP, box_n, box_h, settings):
    from .lifted import chebyshev_centre

    return chebyshev_centre(rows, pP, box_n, box_h, lp="highs")


def _chebyshev_piqp(rows, pP, box_n, box_h, settings):
    from .lifted import chebyshev_centre

    return chebyshev_centre(rows, pP, box_n, box_h, lp="piqp")


SOLVERS: dict[str, Callable] = {
    "slices": _slices,
    "analytic": _analytic,
    "chebyshev": _chebyshev,
    "chebyshev_piqp": _chebyshev_piqp,
}
