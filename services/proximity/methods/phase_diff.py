"""Relative position of two tags from their phase difference along the track.

For tags ``a`` and ``b`` the phase of ``z_b * conj(z_a)`` is ``2k (d_a(s) - d_b(s)) + c``: the
tags' constant offsets (and the reader's per-channel offset) fold into ``c``, and so, to first
order, does any error shared by both tags — the track's lateral wobble and distance scale, which
shift both ranges alike. Tag ``b`` is placed by near-field focusing (:mod:`.nearfield`); the
offset ``delta`` of tag ``a`` from it in the track's ``(s, rho)`` half-plane is fitted to the
unwrapped phase difference by Gauss–Newton (unknowns ``delta_s``, ``delta_rho``, ``c``), starting
from the difference of the two focused positions. The distance is ``|delta|`` in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...core.errors import InputError
from ...tag_sensing.sweep import Sweep
from ..profiles import SPEED_OF_LIGHT, along_track
from .nearfield import NearField


@dataclass
class PhaseDiff:
    """Pairwise phase-difference fit (see module doc).

    Parameters
    ----------
    iterations : int
        Gauss–Newton steps per pair.
    max_step : float
        Largest change of ``delta`` per step, metres (keeps the fit from jumping branches).
    """

    iterations: int = 10
    max_step: float = 0.1
    name: str = "phase_diff"

    def __call__(self, sweep: Sweep, object_rows: np.ndarray, robot_rows: np.ndarray) -> np.ndarray:
        rows = np.r_[object_rows, robot_rows]
        loc = NearField().locate(sweep, rows)
        s_m = along_track(sweep.antenna_xyz)
        k2 = 2.0 * 2.0 * np.pi * sweep.frequency_hz / SPEED_OF_LIGHT
        z = sweep.iq[rows]
        amp = np.abs(z) / np.maximum(np.abs(z).max(axis=1, keepdims=True), 1e-300)
        n_obj = len(object_rows)
        out = np.empty((n_obj, len(robot_rows)))
        for i in range(n_obj):
            for j in range(len(robot_rows)):
                b = n_obj + j
                both = (z[b] != 0) & (z[i] != 0)  # positions where both tags were read
                if both.sum() < 4:
                    raise InputError(f"tags {sweep.epcs[rows[i]]} and {sweep.epcs[rows[b]]} were read together at "
                                     f"{both.sum()} position(s) of sweep {sweep.sweep_id}; phase_diff needs at least 4")
                dpsi = np.unwrap(np.angle(z[b, both] * np.conj(z[i, both])))
                w = np.minimum(amp[i, both], amp[b, both])
                out[i, j] = np.linalg.norm(self._fit(dpsi, w, s_m[both], loc[b], loc[i] - loc[b], k2))
        return out

    def _fit(self, dpsi, w, s_m, pb, delta, k2) -> np.ndarray:
        db = np.hypot(s_m - pb[0], pb[1])
        sw = np.sqrt(w)
        for _ in range(self.iterations):
            pa = pb + delta
            pa[1] = max(pa[1], 0.05)
            da = np.hypot(s_m - pa[0], pa[1])
            model = k2 * (da - db)
            r = dpsi - model
            # Jacobian of the model w.r.t. (delta_s, delta_rho, c)
            jac = np.column_stack([-k2 * (s_m - pa[0]) / da, k2 * pa[1] / da, np.ones_like(s_m)])
            step, *_ = np.linalg.lstsq(jac * sw[:, None], r * sw, rcond=None)
            dstep = step[:2]
            norm = np.linalg.norm(dstep)
            if norm > self.max_step:
                dstep *= self.max_step / norm
            delta = delta + dstep
            if norm < 1e-5:
                break
        return delta
