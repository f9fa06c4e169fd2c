"""The tags as the radio sees them: where their phase comes from, their gain, their phase offset
(constant, per channel, per aspect) and their antenna pattern.

A tag's reported phase is ``4 pi d / lambda`` plus the reader's per-channel offset plus the tag's

    phi_tag(f, direction) = phi0 + 2 pi tau (f - f0) + e_(tag, channel) + a(direction)

(:class:`TagRadio`): a constant ``phi0`` (chip and antenna reflection phase), a group-delay slope
``tau`` over the band (the spread of the inlays' resonance), a per-(tag, channel) jitter ``e`` and
an aspect term ``a`` that varies smoothly with the azimuth of the direction from the tag to the
antenna in the tag's own frame (a second-order Fourier series with random coefficients). The
amplitude follows the field pattern of a horizontal half-wave dipole along the tag's axis. Both
the pattern and the aspect term act per propagation path (each path leaves the tag in its own
direction), inside the channel (:func:`rfcompass.world.channel.one_way`'s ``tag_pattern``).
Magnitudes and sources: ``docs/sensing.md`` §1.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

ASPECT_ORDER = 2  # harmonics of the aspect term in the tag's azimuth
N_CHANNELS_DRAWN = 50  # per-channel jitter drawn for the largest plan (FCC), so that the plan does not redraw it


def dipole_field(cos_axis: np.ndarray, floor: float = 0.0) -> np.ndarray:
    """Field pattern of a half-wave dipole, ``cos(pi/2 cos g) / sin g`` (1 broadside, 0 along the
    axis), ``g`` the angle to its axis, floored at ``floor`` (a real inlay's null is not perfect)."""
    c = np.clip(cos_axis, -0.999999, 0.999999)
    return np.maximum(np.cos(0.5 * np.pi * c) / np.sqrt(1.0 - c**2), floor)


def aspect_phase(coeffs: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """``a(psi) = sum_k A_k cos(k psi) + B_k sin(k psi)``, ``k = 1..K``; ``coeffs`` (K, 2)."""
    return _aspect(coeffs, np.exp(1j * np.asarray(psi, float)))


def _aspect(coeffs: np.ndarray, z: np.ndarray) -> np.ndarray:
    """The aspect term for unit complex numbers ``z = exp(1j psi)``; ``coeffs`` (K, 2) for all of
    them, or (R, K, 2) one set per row of ``z`` (R, ...)."""
    out = np.zeros(z.shape)
    zk = np.ones(z.shape, complex)
    for k in range(coeffs.shape[-2]):
        zk = zk * z
        out += _per_row(coeffs[..., k, 0], z.ndim) * zk.real + _per_row(coeffs[..., k, 1], z.ndim) * zk.imag
    return out


def _per_row(x: np.ndarray, ndim: int) -> np.ndarray:
    """A parameter per row (R,) — or one for all, () — shaped to broadcast against (R, ...) of ``ndim``."""
    return x.reshape(x.shape + (1,) * (ndim - x.ndim))


def draw_aspect(rng: np.random.Generator, n: int, peak: float) -> np.ndarray:
    """Aspect coefficients of ``n`` tags, (n, K, 2): random Fourier series scaled to a peak of ``peak`` rad."""
    raw = rng.normal(0.0, 1.0, (n, ASPECT_ORDER, 2))
    psi = np.linspace(-np.pi, np.pi, 721)
    for i in range(n):
        raw[i] *= peak / max(np.max(np.abs(aspect_phase(raw[i], psi))), 1e-12)
    return raw


@dataclass(frozen=True)
class TagRadio:
    """The tags of one pass, in the room frame (``N`` tags).

    Parameters
    ----------
    epc : tuple of str
    xyz : ndarray, shape (N, 3)
        Effective radiating points (phase centres), metres.
    gain_db : ndarray, shape (N,)
        Gain relative to the reader config's tag gain (inlay spread, detuning), dB.
    phase : ndarray, shape (N,)
        Constant phase offset ``phi0``, radians.
    delay_s : ndarray, shape (N,), optional
        Group delay ``tau``, seconds (default 0).
    channel_phase : ndarray, shape (N, C), optional
        Jitter ``e`` per channel index of the plan (column = index - first index), radians.
    axis_yaw : ndarray, shape (N,), optional
        Azimuth of each tag's (horizontal) dipole axis in the room, radians; the frame of the
        aspect term. ``None``: no pattern and no aspect term (an isotropic tag).
    aspect : ndarray, shape (N, K, 2), optional
        Aspect coefficients (:func:`aspect_phase`); ``None``: no aspect term.
    pattern : bool
        Apply the dipole field pattern (needs ``axis_yaw``).
    null_floor : float
        Floor of the field pattern, linear.
    f0 : float
        Reference frequency of ``tau``, Hz.
    """

    epc: tuple[str, ...]
    xyz: np.ndarray
    gain_db: np.ndarray
    phase: np.ndarray
    delay_s: np.ndarray | None = None
    channel_phase: np.ndarray | None = None
    axis_yaw: np.ndarray | None = None
    aspect: np.ndarray | None = None
    pattern: bool = False
    null_floor: float = 0.1
    f0: float = 915e6

    @classmethod
    def simple(cls, tags: Mapping[str, Sequence[float]], gain_db: Mapping[str, float] | None = None,
               phase: Mapping[str, float] | None = None) -> TagRadio:
        """Isotropic tags with one constant phase each (the ideal world), sorted by EPC."""
        epcs = tuple(sorted(tags))
        return cls(epcs, np.array([tags[e] for e in epcs], float).reshape(len(epcs), 3),
                   np.array([(gain_db or {}).get(e, 0.0) for e in epcs], float),
                   np.array([(phase or {}).get(e, 0.0) for e in epcs], float))

    def __len__(self) -> int:
        return len(self.epc)

    def offsets(self, who: np.ndarray, channel: np.ndarray, freq: np.ndarray) -> np.ndarray:
        """The tag's phase offset of each read (``who`` tag index, ``channel`` plan column), radians."""
        out = self.phase[who].astype(float)
        if self.delay_s is not None:
            out = out + 2.0 * np.pi * self.delay_s[who] * (freq - self.f0)
        if self.channel_phase is not None:
            out = out + self.channel_phase[who, channel]
        return out

    def pattern_of(self, i: int) -> TagPattern | None:
        """Tag ``i``'s one-way complex factor for unit directions (..., 3) leaving it, or ``None``.

        ``|factor|`` is the dipole field pattern; its phase is ``-a(psi) / 2`` so that the round
        trip adds ``a(psi)`` to the reported phase.
        """
        if self.axis_yaw is None or not (self.pattern or self.aspect is not None):
            return None
        return self._pattern(np.asarray(float(self.axis_yaw[i])), None if self.aspect is None else self.aspect[i])

    def pattern_rows(self, who: np.ndarray) -> TagPattern | None:
        """As :meth:`pattern_of`, for many tags at once: directions (R, ..., 3) whose row ``r``
        leaves tag ``who[r]`` (each row the factor ``pattern_of(who[r])`` gives), or ``None``."""
        if self.axis_yaw is None or not (self.pattern or self.aspect is not None):
            return None
        who = np.asarray(who, int)
        return self._pattern(self.axis_yaw[who].astype(float), None if self.aspect is None else self.aspect[who])

    def _pattern(self, yaw: np.ndarray, coeffs: np.ndarray | None) -> TagPattern:
        """The factor of tags whose axes are at ``yaw`` (scalar, or one per row) with aspect
        ``coeffs`` ((K, 2), or (R, K, 2) one per row)."""
        return TagPattern(np.asarray(yaw, float), coeffs, self.pattern, self.null_floor)


@dataclass(frozen=True)
class TagPattern:
    """A tag pattern as :func:`rfcompass.world.channel.one_way` takes it: called with unit directions
    (R, ..., 3) leaving the tags, it gives their complex field factors (R, ...); its fields let the
    compiled channel evaluate the same factor path by path.

    Parameters
    ----------
    yaw : ndarray, shape () or (R,)
        Azimuth of the dipole axis, one for all rows or one per row.
    coeffs : ndarray, shape (K, 2) or (R, K, 2), or None
        Aspect coefficients (:func:`aspect_phase`); ``None``: no aspect term.
    dipole : bool
        Apply the dipole field pattern.
    floor : float
        Floor of the field pattern, linear.
    """

    yaw: np.ndarray
    coeffs: np.ndarray | None
    dipole: bool
    floor: float

    def __call__(self, d: np.ndarray) -> np.ndarray:
        n = d.ndim - 1
        yaw = self.yaw
        out = (dipole_field(d[..., 0] * _per_row(np.cos(yaw), n) + d[..., 1] * _per_row(np.sin(yaw), n), self.floor)
               if self.dipole else np.ones(d.shape[:-1]))
        if self.coeffs is None:
            return out.astype(complex)
        z = (d[..., 0] + 1j * d[..., 1]) * _per_row(np.exp(-1j * yaw), n)  # azimuth in the tag's frame, exp(1j psi)
        z = z / np.maximum(np.abs(z), 1e-12)
        return out * np.exp(-0.5j * _aspect(self.coeffs, z))
