"""Phase-difference coherence: how constant the phase difference of two tags stays along the track.

For tags ``k`` and ``i`` the product ``z_k * conj(z_i)`` has phase ``2k (d_k - d_i) + c``:
the per-tag constant offsets (and, with hopping, the reader's per-channel offset) fold into
``c`` and cancel. Two tags at the same place keep a constant difference all along the pass;
the further apart (across the look direction), the more it turns. The distance is
``1 - |mean_m exp(1j * (phi_k - phi_i))|``, 0 for co-located tags, saturating towards 1 once
the difference turns by more than a cycle over the aperture (tags more than ~λ/(2·ΔcosΘ) apart).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...tag_sensing.sweep import Sweep
from ..profiles import cmatmul


@dataclass
class Coherence:
    """``1 - |mean(exp(j dphi))|`` (``weighting="phase"``) or ``1 - |<z_k, z_i>|/(|z_k||z_i|)``
    (``weighting="amplitude"``)."""

    weighting: str = "phase"
    name: str = "coherence"

    def __call__(self, sweep: Sweep, object_rows: np.ndarray, robot_rows: np.ndarray) -> np.ndarray:
        z = sweep.iq
        if self.weighting == "phase":
            z = np.where(z != 0, np.exp(1j * np.angle(z)), 0)  # positions without a read stay out
        zo, zr = z[object_rows], z[robot_rows]
        num = np.abs(cmatmul(zo, zr.conj().T))
        den = np.linalg.norm(zo, axis=1)[:, None] * np.linalg.norm(zr, axis=1)[None, :]
        return 1.0 - num / np.maximum(den, 1e-300)
