"""Near-field SAR focusing: locate each tag on the track's half-plane, then measure distances.

A straight track leaves one ambiguity, rotation about its own axis, so each tag is placed in
cylindrical coordinates ``(s, rho)``: along-track position and distance from the track line.
The image is the coherent back-projection with spherical wavefronts,

    I(s, rho) = | sum_m z_m exp(+1j * 2k * sqrt((s_m - s)**2 + rho**2)) |

(round trip, so ``2k``), whose magnitude ignores the per-tag phase offset. The peak is found on a
grid and refined with Nelder–Mead; the distance of two tags is the Euclidean distance of their
``(s, rho)`` (exact for tags at the same height, within ~1 % for height differences of a few
decimetres at 2 m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from ...tag_sensing.sweep import Sweep
from ..profiles import SPEED_OF_LIGHT, along_track, cmatmul


@dataclass
class NearField:
    """Back-projection focusing per tag.

    Parameters
    ----------
    rho_range : tuple of float
        Distances from the track searched, metres.
    margin : float
        The along-track search extends this far beyond both ends of the track, metres.
    step : float
        Coarse grid step, metres (well under the along-track resolution ``lambda*R/(2*L)``).
    """

    rho_range: tuple[float, float] = (0.3, 5.0)
    margin: float = 1.0
    step: float = 0.05
    name: str = "nearfield"

    def locate(self, sweep: Sweep, rows: np.ndarray | None = None) -> np.ndarray:
        """``(s, rho)`` of the tags in ``rows`` (default all), shape (n, 2), metres."""
        rows = np.arange(len(sweep.epcs)) if rows is None else np.asarray(rows)
        s_m = along_track(sweep.antenna_xyz)
        k2 = 2.0 * 2.0 * np.pi * sweep.frequency_hz / SPEED_OF_LIGHT
        z = sweep.iq[rows]
        z = z / np.maximum(np.abs(z).max(axis=1, keepdims=True), 1e-300)
        gs = np.arange(s_m.min() - self.margin, s_m.max() + self.margin + 1e-9, self.step)
        gr = np.arange(self.rho_range[0], self.rho_range[1] + 1e-9, self.step)
        S, R = np.meshgrid(gs, gr, indexing="ij")
        pts = np.column_stack([S.ravel(), R.ravel()])
        dist = np.sqrt((s_m[None, :] - pts[:, :1]) ** 2 + pts[:, 1:] ** 2)
        img = np.abs(cmatmul(np.exp(1j * k2 * dist), z.T))  # (P, n)
        out = np.empty((len(rows), 2))
        for i in range(len(rows)):
            p0 = pts[int(np.argmax(img[:, i]))]

            def neg(p, zi=z[i]):
                d = np.sqrt((s_m - p[0]) ** 2 + p[1] ** 2)
                return -np.abs(np.exp(1j * k2 * d) @ zi)

            res = minimize(neg, p0, method="Nelder-Mead",
                           options={"xatol": 1e-4, "fatol": 1e-9, "initial_simplex":
                                    [p0, p0 + np.array([self.step, 0.0]), p0 + np.array([0.0, self.step])]})
            out[i] = res.x if res.fun <= neg(p0) else p0
        return out

    def __call__(self, sweep: Sweep, object_rows: np.ndarray, robot_rows: np.ndarray) -> np.ndarray:
        pos = self.locate(sweep, np.r_[object_rows, robot_rows])
        k = len(object_rows)
        return np.linalg.norm(pos[:k, None, :] - pos[None, k:, :], axis=2)
