"""Along-track separation of two tags from the slope of their phase difference; tracks combined.

For tags ``a`` and ``b`` seen from antenna position ``s`` the phase of ``z_b * conj(z_a)`` is
``2k (d_a(s) - d_b(s)) + c`` (per-tag offsets fold into ``c``). Displacing ``a`` from ``b`` by
``delta`` along the track changes it by ``-2k (s - s_b) / d_b(s) * delta``, a regressor that
sweeps through the whole aperture, whereas a displacement in range changes it by
``2k rho_b / d_b(s)``, nearly constant and so nearly indistinguishable from ``c``. One straight
track therefore measures the along-track separation well and the range separation hardly at all
(the same holds for the angle profiles of ``sar_dtw``). This method fits ``delta`` and ``c`` by
weighted least squares on the unwrapped phase difference (tag ``b`` placed by near-field
focusing) and reports ``hypot(delta, range_floor)``; over several sweeps from tracks at different headings the
separations add in quadrature (:meth:`combine`), which for two perpendicular tracks is the full
horizontal distance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...core.errors import InputError
from ...tag_sensing.sweep import Sweep
from ..profiles import SPEED_OF_LIGHT, along_track
from .nearfield import NearField


@dataclass
class PhaseAlong:
    """Weighted LS fit of the along-track offset per pair (see module doc).

    Parameters
    ----------
    range_floor : float
        Metres. The range separation a track cannot see is taken as this typical value, so the
        reported distance is ``sqrt(delta**2 + range_floor**2)`` per track: tags apart mostly in
        range do not look co-located, and the ratio test of the outlier rejection
        (``m_i <= (1 - eps) m_j``) does not treat a near-zero along-track separation as an
        overwhelming certainty. It is monotone in ``|delta|``, so it changes no comparison.
    """

    range_floor: float = 0.1
    name: str = "phase_along"

    def __call__(self, sweep: Sweep, object_rows: np.ndarray, robot_rows: np.ndarray) -> np.ndarray:
        loc = NearField().locate(sweep, robot_rows)
        s_m = along_track(sweep.antenna_xyz)
        k2 = 2.0 * 2.0 * np.pi * sweep.frequency_hz / SPEED_OF_LIGHT
        zo, zr = sweep.iq[object_rows], sweep.iq[robot_rows]
        ao = np.abs(zo) / np.maximum(np.abs(zo).max(axis=1, keepdims=True), 1e-300)
        ar = np.abs(zr) / np.maximum(np.abs(zr).max(axis=1, keepdims=True), 1e-300)
        out = np.empty((len(object_rows), len(robot_rows)))
        for j in range(len(robot_rows)):
            sb, rb = loc[j]
            db = np.hypot(s_m - sb, rb)
            g = -k2 * (s_m - sb) / db
            for i in range(len(object_rows)):
                both = (zr[j] != 0) & (zo[i] != 0)  # positions where both tags were read
                if both.sum() < 3:
                    raise InputError(f"tags {sweep.epcs[object_rows[i]]} and {sweep.epcs[robot_rows[j]]} were read "
                                     f"together at {both.sum()} position(s) of sweep {sweep.sweep_id}; phase_along "
                                     "needs at least 3")
                dpsi = np.unwrap(np.angle(zr[j, both] * np.conj(zo[i, both])))
                w = np.sqrt(np.minimum(ao[i, both], ar[j, both]))
                a = np.column_stack([g[both], np.ones(both.sum())])
                x, *_ = np.linalg.lstsq(a * w[:, None], dpsi * w, rcond=None)
                out[i, j] = np.hypot(x[0], self.range_floor)
        return out

    def combine(self, matrices: list[np.ndarray]) -> np.ndarray:
        """Separations measured along different tracks add in quadrature (one range floor)."""
        sq = np.sum(np.square(matrices), axis=0) - (len(matrices) - 1) * self.range_floor**2
        return np.sqrt(sq)
