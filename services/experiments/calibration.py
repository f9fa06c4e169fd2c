"""Is the uncertainty an estimate carries the uncertainty it has? Coverage of its σ ellipses.

An estimate with covariance ``C`` whose true error is ``e`` has the squared Mahalanobis distance
``m² = eᵀ C⁻¹ e``. Over many estimates whose errors really follow their covariances, the share with
``m² ≤ k²`` is the chi-square probability ``P(χ²_dof ≤ k²)``: in 2-D 39.3 % inside the 1σ ellipse
and 86.5 % inside the 2σ ellipse; in 1-D (an orientation) 68.3 % and 95.4 %. A smaller share means
the estimates claim more than they know (a "go" that misses); a larger one, that they waste scans.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
from scipy.stats import chi2


def mahalanobis2(error: Sequence[float], cov: np.ndarray) -> float | None:
    """``eᵀ C⁻¹ e``; None when the covariance is not positive definite."""
    e = np.asarray(error, float)
    c = np.asarray(cov, float)
    if c.shape != (len(e), len(e)) or not np.all(np.isfinite(c)):
        return None
    try:
        w = np.linalg.eigvalsh(0.5 * (c + c.T))
        if w.min() <= 0:
            return None
        return float(e @ np.linalg.solve(c, e))
    except np.linalg.LinAlgError:
        return None


def expected(k: float, dof: int = 2) -> float:
    """Share of a Gaussian inside its ``k``σ ellipsoid in ``dof`` dimensions."""
    return float(chi2.cdf(k * k, dof))


def coverage(m2: Iterable[float], levels: Sequence[float] = (1.0, 2.0)) -> list[float]:
    """Share of squared Mahalanobis distances within each ``k``σ level (NaN when there are none)."""
    v = np.asarray([x for x in m2 if x is not None], float)
    if not len(v):
        return [float("nan")] * len(levels)
    return [float(np.mean(v <= k * k)) for k in levels]


def table(rows: dict[str, Iterable[float]], dof: int = 2, levels: Sequence[float] = (1.0, 2.0)) -> str:
    """A markdown table of coverage per row label, with the Gaussian share beside."""
    head = " | ".join(f"{k:g}σ" for k in levels)
    out = [f"| estimates | n | {head} |", "|---|---|" + "---|" * len(levels),
           f"| Gaussian ({dof}-D) | — | " + " | ".join(f"{100 * expected(k, dof):.1f} %" for k in levels) + " |"]
    for label, m2 in rows.items():
        m2 = [x for x in m2 if x is not None]
        cov = coverage(m2, levels)
        out.append(f"| {label} | {len(m2)} | " + " | ".join(f"{100 * c:.1f} %" for c in cov) + " |")
    return "\n".join(out)
