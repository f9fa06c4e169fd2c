"""SAR multipath profiles over angle (paper §4.1, method of PinIt).

Steering model. The antenna slides along a line with unit direction ``u``; sample ``m`` is taken
at along-track coordinate ``s_m``. For a path arriving from a direction at angle ``alpha`` to
``u`` (far field of the *aperture*, not of the channel), the one-way path length changes by
``-s_m cos(alpha)``. A reader is monostatic: the same antenna sends the query and hears the
backscatter, so the reply travels the path twice and its phase changes by
``+2 k s_m cos(alpha)`` with ``k = 2*pi/lambda``. The matched steering vector is therefore
``a_m(alpha) = exp(+1j * 2k * s_m * cos(alpha))`` and the profile

    P(alpha) = | (1/M) sum_m  z_m * conj(a_m(alpha)) |

With the one-way steering (factor 1 instead of 2) every peak lands at the wrong angle
(``cos(alpha)`` doubled) and the profile aliases once ``|2 cos(alpha)| > 1``.
"""

from __future__ import annotations

import numpy as np

from ..core.errors import InputError
from ..tag_sensing.sweep import track_axis

SPEED_OF_LIGHT = 299_792_458.0


def along_track(antenna_xyz: np.ndarray) -> np.ndarray:
    """Along-track coordinate of each antenna position (M, 3) → (M,), metres, zero at the mean.

    The track direction is the principal axis of the horizontal positions, signed along the
    order of the samples (:func:`rfcompass.tag_sensing.sweep.track_axis`).
    """
    a = np.asarray(antenna_xyz, dtype=float)
    origin, u = track_axis(a)
    s = (a - origin) @ u
    if np.ptp(s) < 1e-3:
        raise InputError("the antenna positions span less than 1 mm: no aperture to form a profile")
    return s


def angle_grid(n: int = 91) -> np.ndarray:
    """Angles (radians) from 0 to pi to the track direction, ``n`` points."""
    return np.linspace(0.0, np.pi, n)


def cmatmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Complex matrix product through four real ones (complex BLAS kernels are several times slower
    than the real ones on some builds, e.g. ~12 ms instead of ~0.05 ms for 13 x 200 @ 200 x 91)."""
    ar, ai = np.ascontiguousarray(a.real), np.ascontiguousarray(a.imag)
    br, bi = np.ascontiguousarray(b.real), np.ascontiguousarray(b.imag)
    return (ar @ br - ai @ bi) + 1j * (ar @ bi + ai @ br)


def steering_matrix(s: np.ndarray, frequency_hz: float, angles: np.ndarray, round_trip: bool = True
                    ) -> np.ndarray:
    """Conjugate steering vectors, shape (len(angles), M): ``exp(-1j * f * k * s cos(alpha))``.

    ``f`` is 2 for monostatic backscatter (``round_trip=True``), 1 for a one-way link.
    """
    k = 2.0 * np.pi * frequency_hz / SPEED_OF_LIGHT
    factor = 2.0 if round_trip else 1.0
    return np.exp(-1j * factor * k * np.cos(angles)[:, None] * s[None, :])


def sar_profiles(antenna_xyz: np.ndarray, iq: np.ndarray, frequency_hz: float, angles: np.ndarray | None = None,
                 normalise: str = "max", round_trip: bool = True) -> np.ndarray:
    """Multipath profile of every tag over angle.

    Parameters
    ----------
    antenna_xyz : ndarray, shape (M, 3)
        Antenna positions, metres.
    iq : ndarray of complex, shape (N, M)
        Samples of N tags.
    frequency_hz : float
    angles : ndarray, shape (L,), optional
        Radians to the track direction (default :func:`angle_grid`).
    normalise : {"max", "energy", "none"}
        ``max``: peak = 1 (removes tag gain and range loss, as PinIt); ``energy``: unit L2 norm.
    round_trip : bool
        Monostatic steering (see module doc).

    Returns
    -------
    ndarray, shape (N, L)
        Profile magnitude per tag and angle.
    """
    angles = angle_grid() if angles is None else np.asarray(angles, dtype=float)
    s = along_track(antenna_xyz)
    iq = np.atleast_2d(np.asarray(iq))
    prof = np.abs(cmatmul(iq, steering_matrix(s, frequency_hz, angles, round_trip).T)) / iq.shape[1]
    if normalise == "max":
        prof /= np.maximum(prof.max(axis=1, keepdims=True), 1e-300)
    elif normalise == "energy":
        prof /= np.maximum(np.linalg.norm(prof, axis=1, keepdims=True), 1e-300)
    elif normalise != "none":
        raise InputError(f"normalise is 'max', 'energy' or 'none', not {normalise!r}")
    return prof
