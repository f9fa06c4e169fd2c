"""The paper's method (§4.1, after PinIt): SAR multipath profile per tag, DTW between profiles."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...tag_sensing.sweep import Sweep
from ..dtw import dtw_matrix
from ..profiles import angle_grid, sar_profiles


@dataclass
class SarDtw:
    """Max-normalised round-trip SAR profile over ``n_angles`` angles, banded DTW (|x - y| cost).

    Parameters
    ----------
    n_angles : int
        Profile samples from 0 to 180°; 2° steps resolve the aperture's ~8° beam (1.2 m track).
    band : float
        Sakoe–Chiba half-width as a fraction of the profile length.
    normalise : str
        See :func:`rfcompass.proximity.profiles.sar_profiles`.
    """

    n_angles: int = 91
    band: float = 0.1
    normalise: str = "max"
    name: str = "sar_dtw"

    def profiles(self, sweep: Sweep) -> np.ndarray:
        return sar_profiles(sweep.antenna_xyz, sweep.iq, sweep.frequency_hz, angle_grid(self.n_angles),
                            self.normalise)

    def __call__(self, sweep: Sweep, object_rows: np.ndarray, robot_rows: np.ndarray) -> np.ndarray:
        prof = sar_profiles(sweep.antenna_xyz, sweep.iq[np.r_[object_rows, robot_rows]], sweep.frequency_hz,
                            angle_grid(self.n_angles), self.normalise)
        k = len(object_rows)
        return dtw_matrix(prof[:k], prof[k:], band=round(self.band * self.n_angles))


@dataclass
class SarL1(SarDtw):
    """Same profiles, plain L1 distance (no warping): isolates what DTW's warping adds."""

    name: str = "sar_l1"

    def __call__(self, sweep: Sweep, object_rows: np.ndarray, robot_rows: np.ndarray) -> np.ndarray:
        prof = sar_profiles(sweep.antenna_xyz, sweep.iq[np.r_[object_rows, robot_rows]], sweep.frequency_hz,
                            angle_grid(self.n_angles), self.normalise)
        k = len(object_rows)
        return np.abs(prof[:k, None, :] - prof[None, k:, :]).sum(axis=2)
