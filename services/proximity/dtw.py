"""Banded dynamic time warping between profiles, vectorised over all pairs.

``D[i, j] = c(i, j) + min(D[i-1, j-1], D[i-1, j], D[i, j-1])`` inside a Sakoe–Chiba band
``|i - j| <= band``. Each row is computed for every pair at once: unrolling the horizontal
moves gives ``D[i, j] = C[j] + min_{k<=j} (m[k] - C[k-1])`` with ``C`` the running sum of the
row's costs and ``m[k] = min(D[i-1, k-1], D[i-1, k])``, i.e. one ``cumsum`` and one
``minimum.accumulate`` per row instead of a Python loop over cells.
"""

from __future__ import annotations

import numpy as np

from ..core.errors import InputError


def dtw_matrix(a: np.ndarray, b: np.ndarray, band: int | None = None, cost: str = "abs") -> np.ndarray:
    """DTW distance of every row of ``a`` to every row of ``b``.

    Parameters
    ----------
    a : ndarray, shape (K, L)
    b : ndarray, shape (N, L)
        Sequences of equal length ``L``.
    band : int, optional
        Sakoe–Chiba half-width in samples (default ``L // 10``); ``>= L - 1`` is unconstrained.
    cost : {"abs", "sq"}
        Local cost ``|x - y|`` (sum along the path) or ``(x - y)**2`` (square root of the sum,
        the convention of ``dtaidistance``).

    Returns
    -------
    ndarray, shape (K, N)
    """
    a = np.atleast_2d(np.asarray(a, dtype=float))
    b = np.atleast_2d(np.asarray(b, dtype=float))
    if a.shape[1] != b.shape[1]:
        raise InputError(f"DTW here needs sequences of equal length, got {a.shape[1]} and {b.shape[1]}")
    if cost not in ("abs", "sq"):
        raise InputError(f"cost is 'abs' or 'sq', not {cost!r}")
    k, n, length = a.shape[0], b.shape[0], a.shape[1]
    w = max(0, min(length - 1, length // 10 if band is None else int(band)))
    width = 2 * w + 1
    # pair p = (ka, nb): rows of a repeated, rows of b tiled
    pa = np.repeat(a, n, axis=0)
    bpad = np.zeros((k * n, length + 2 * w))
    bpad[:, w:w + length] = np.tile(b, (k, 1))
    buf = np.full((k * n, width + 1), np.inf)
    buf[:, w] = 0.0  # virtual D[-1, -1] = 0 starts the path at (0, 0)
    for i in range(length):
        c = bpad[:, i:i + width] - pa[:, i:i + 1]
        c = np.abs(c) if cost == "abs" else c * c
        csum = np.cumsum(c, axis=1)
        m = np.minimum(buf[:, :width], buf[:, 1:])
        buf[:, :width] = csum + np.minimum.accumulate(m - (csum - c), axis=1)
        if i < w:  # cells left of j = 0 are outside the matrix
            buf[:, : w - i] = np.inf
    out = buf[:, w].reshape(k, n)
    return np.sqrt(out) if cost == "sq" else out


def dtw_reference(x: np.ndarray, y: np.ndarray, band: int | None = None, cost: str = "abs") -> float:
    """Textbook O(L^2) DTW of two sequences, for tests."""
    length = len(x)
    w = length // 10 if band is None else int(band)
    d = np.full((length + 1, len(y) + 1), np.inf)
    d[0, 0] = 0.0
    for i in range(1, length + 1):
        for j in range(max(1, i - w), min(len(y), i + w) + 1):
            c = abs(x[i - 1] - y[j - 1]) if cost == "abs" else (x[i - 1] - y[j - 1]) ** 2
            d[i, j] = c + min(d[i - 1, j - 1], d[i - 1, j], d[i, j - 1])
    return float(np.sqrt(d[length, len(y)]) if cost == "sq" else d[length, len(y)])
