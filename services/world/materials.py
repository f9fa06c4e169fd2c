"""Building materials at UHF and plane-wave reflection/transmission of a slab (ITU-R P.2040).

Material parameters are ITU-R P.2040-3 (2023), Table 3: relative permittivity ``a * f**b`` and
conductivity ``c * f**d`` S/m with ``f`` in GHz. Wood and glass are given from 1 MHz and 100 MHz
up; concrete, brick, plasterboard, ceiling board and chipboard from 1 GHz, so at 0.9 GHz they are
a slight extrapolation. Metal is the table's 1e7 S/m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError

# name -> (a, b, c, d) of ITU-R P.2040-3 Table 3
ITU_P2040: dict[str, tuple[float, float, float, float]] = {
    "concrete": (5.24, 0.0, 0.0462, 0.7822),
    "brick": (3.91, 0.0, 0.0238, 0.16),
    "plasterboard": (2.73, 0.0, 0.0085, 0.9395),
    "wood": (1.99, 0.0, 0.0047, 1.0718),
    "glass": (6.31, 0.0, 0.0036, 1.3394),
    "ceiling_board": (1.48, 0.0, 0.0011, 1.0750),
    "chipboard": (2.58, 0.0, 0.0217, 0.7800),
    "floorboard": (3.66, 0.0, 0.0044, 1.3515),
    "metal": (1.0, 0.0, 1.0e7, 0.0),
}


def permittivity(material: str, frequency_hz) -> np.ndarray:
    """Complex relative permittivity ``eps' - 1j * 17.98 * sigma / f_GHz`` (ITU-R P.2040 eq. 9b)."""
    try:
        a, b, c, d = ITU_P2040[material]
    except KeyError:
        raise InputError(f"unknown material {material!r}; known: {', '.join(ITU_P2040)}") from None
    f = np.asarray(frequency_hz, dtype=float) / 1e9
    return a * f**b - 1j * 17.98 * (c * f**d) / f


@dataclass(frozen=True)
class Surface:
    """A wall, floor, ceiling or panel: a homogeneous slab of ``material`` and ``thickness`` metres."""

    material: str = "concrete"
    thickness: float = 0.2

    def __post_init__(self):
        if self.material not in ITU_P2040:
            raise InputError(f"unknown material {self.material!r}; known: {', '.join(ITU_P2040)}")
        if not self.thickness > 0:
            raise InputError(f"a surface needs a positive thickness, got {self.thickness}")

    def coefficients(self, cos_theta, frequency_hz, te: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Reflection ``R`` and transmission ``T`` of the slab for a plane wave (ITU-R P.2040 §3.4).

        Parameters
        ----------
        cos_theta : array_like
            Cosine of the incidence angle to the surface normal.
        frequency_hz : array_like
        te : bool
            E field perpendicular to the plane of incidence (a vertical antenna and a wall),
            else parallel (a vertical antenna and the floor).

        Returns
        -------
        R, T : ndarray of complex
            ``T`` is relative to the same path without the slab: it includes ``exp(+1j k0 d cos)``
            so that a path through it keeps the free-space phase of its full length.
        """
        cos_t = np.clip(np.abs(np.asarray(cos_theta, dtype=float)), 1e-6, 1.0)
        f = np.asarray(frequency_hz, dtype=float)
        eta = permittivity(self.material, f)
        sin2 = 1.0 - cos_t**2
        root = np.sqrt(eta - sin2)
        r1 = (cos_t - root) / (cos_t + root) if te else (eta * cos_t - root) / (eta * cos_t + root)
        k0 = 2.0 * np.pi * f / 299_792_458.0
        q = k0 * self.thickness * root
        e2 = np.exp(-2j * q)
        den = 1.0 - r1**2 * e2
        refl = r1 * (1.0 - e2) / den
        trans = (1.0 - r1**2) * np.exp(-1j * q) / den * np.exp(1j * k0 * self.thickness * cos_t)
        return refl, trans
