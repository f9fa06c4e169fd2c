"""The width of a focusing peak: how far a located point may move before its objective drops.

A method that locates a tag by maximising a focusing objective ``F(p)`` (the coherence summed over
passes, say) knows more than the point ``p*``: how sharp the peak is. Near the maximum
``F(p* + δ) ≈ F* − ½ δᵀ H δ`` with ``H`` the negative Hessian; ``F* · H⁻¹`` is the peak's
"resolution covariance" — the spread at which the objective would fall to about half. A multipath
path or a noisy sample moves the peak by a fraction of that width, so the width, scaled by a factor
fitted on data (and floored), predicts the fix's error; see ``tools/fine_scan_study.py``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def peak_covariance(objective: Callable[[np.ndarray], float], p: np.ndarray, h: float,
                    cap: float = 1.0) -> tuple[np.ndarray, float]:
    """Resolution covariance ``F* · H⁻¹`` (2 × 2, m²) of ``objective`` at its maximum ``p`` (2,), and ``F*``.

    ``H`` by central differences of step ``h`` (metres). A direction in which the peak is flat or the
    point is not a maximum gets variance ``cap²``.
    """
    p = np.asarray(p, float)
    f0 = float(objective(p))
    H = np.zeros((2, 2))
    e = np.eye(2) * h
    for i in range(2):
        fp, fm = objective(p + e[i]), objective(p - e[i])
        H[i, i] = -(fp - 2.0 * f0 + fm) / (h * h)
    fpp = objective(p + e[0] + e[1])
    fpm = objective(p + e[0] - e[1])
    fmp = objective(p - e[0] + e[1])
    fmm = objective(p - e[0] - e[1])
    H[0, 1] = H[1, 0] = -(fpp - fpm - fmp + fmm) / (4.0 * h * h)
    w, v = np.linalg.eigh(0.5 * (H + H.T))
    var = np.where(w > 0, max(f0, 0.0) / np.maximum(w, 1e-300), cap * cap)
    var = np.minimum(var, cap * cap)
    return (v * var) @ v.T, f0
