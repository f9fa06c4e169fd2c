"""The RF channel between the reader antenna and a tag: spherical waves, images, scatterers, slabs.

One-way channel (antenna → tag, equal to tag → antenna by reciprocity), normalised so that a
free-space path is the Friis field ratio ``lambda/(4 pi L) * exp(-1j k L)``:

- direct path;
- wall, floor and ceiling reflections by the image method for a box, up to ``room.max_order``
  bounces: each image is one straight *unfolded* line of length ``L``, with the slab reflection
  coefficient of every surface it bounces on, at its true incidence angle;
- single-bounce point scatterers, ``lambda/(4 pi) sqrt(rcs/(4 pi)) exp(1j phase) / (d1 d2)`` (each
  leg's distance in the amplitude floored at the object's size ``sqrt(rcs)``);
- every straight leg that crosses a panel picks up the panel's transmission coefficient, every
  one that crosses a box (the robot's chassis) its diffraction loss;
- the reader antenna is a vertical half-wave dipole: field pattern ``cos(pi/2 cos psi)/sin psi``;
- the tag's own pattern (``tag_pattern``, optional) weighs each path by the direction in which it
  leaves the tag: towards the antenna, its image's mirror, or the scatterer.

No far-field shortcut: every path length is the exact distance from the antenna position to
the (image of the) tag. The backscatter (monostatic) round trip is ``h_fwd * h_rev = h**2``,
see :func:`round_trip`.

:func:`one_way` runs the compiled kernel (``_channel.pyx``, the same arithmetic pair by pair, the
rows split over threads); :func:`one_way_reference` is the numpy formulation it is tested against,
and what a tag pattern other than :class:`rfcompass.world.tags.TagPattern` goes through.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from itertools import product

import numpy as np

from ..core import parallel
from .materials import permittivity
from .room import BOX_MARGIN, WALL_NAMES, Box, Panel, Room, Scatterer
from .tags import TagPattern

try:
    from . import _channel
except ImportError as exc:  # a source tree, or a build older than its sources
    raise ImportError("rfcompass.world's compiled channel kernel is missing or stale: reinstall the package "
                      "(pip install . or pip install -e .), which builds it; it needs a C compiler and the "
                      "Python headers") from exc

C = 299_792_458.0


def dipole_pattern(direction: np.ndarray) -> np.ndarray:
    """Field pattern of a vertical half-wave dipole for unit-ish directions (R, 3)."""
    d = direction / np.maximum(np.linalg.norm(direction, axis=-1, keepdims=True), 1e-12)
    cz = np.clip(d[..., 2], -0.999999, 0.999999)
    return np.cos(0.5 * np.pi * cz) / np.sqrt(1.0 - cz**2)


def image_indices(max_order: int) -> list[tuple[int, int, int]]:
    """Image indices ``(ux, uy, uz)`` with ``|ux| + |uy| + |uz| <= max_order`` (0,0,0 = direct)."""
    r = range(-max_order, max_order + 1)
    return [u for u in product(r, r, r) if sum(abs(v) for v in u) <= max_order]


def _image_coord(x: np.ndarray, u: int, length: float) -> np.ndarray:
    # even u: translated copy; odd u: mirrored copy (see docs/sensing.md)
    return x + u * length if u % 2 == 0 else -x + (u + 1) * length


def _bounces(u: int) -> tuple[int, int]:
    """Bounces on the low (coordinate 0) and high (coordinate L) wall of an axis for image ``u``."""
    a = abs(u)
    return ((a // 2, (a + 1) // 2) if u > 0 else ((a + 1) // 2, a // 2))


def _fold(x: np.ndarray, length: float) -> np.ndarray:
    return length - np.abs(np.mod(x, 2.0 * length) - length)


@dataclass(frozen=True)
class Geometry:
    """What the channel needs of a scene: room, panels, scatterers, opaque boxes."""

    room: Room
    panels: Sequence[Panel] = ()
    scatterers: Sequence[Scatterer] = ()
    boxes: Sequence[Box] = ()


def _box_factor(p0: np.ndarray, p1: np.ndarray, boxes: Sequence[Box]) -> np.ndarray:
    """Diffraction loss of the boxes crossed by segments p0 → p1 (R, 3), as field factors (R,)."""
    out = np.ones(len(p0))
    for box in boxes:
        out[box.crossed(p0, p1)] *= 10.0 ** (-box.loss_db / 20.0)
    return out


def _leg_factor(p0: np.ndarray, p1: np.ndarray, geometry: Geometry, freq: np.ndarray) -> np.ndarray:
    """Panels' transmission and boxes' diffraction loss along straight segments p0 → p1 (R, 3)."""
    out = _panel_factor(p0, p1, geometry.panels, freq) if geometry.panels else np.ones(len(p0), complex)
    return out * _box_factor(p0, p1, geometry.boxes) if geometry.boxes else out


def _panel_factor(p0: np.ndarray, p1: np.ndarray, panels: Sequence[Panel], freq: np.ndarray) -> np.ndarray:
    """Product of transmission coefficients of the panels crossed by segments p0 → p1 (R, 3)."""
    out = np.ones(len(p0), complex)
    d = p1 - p0
    seg_len = np.linalg.norm(d, axis=1)
    for pan in panels:
        n, e1, e2 = pan.axes()
        c = np.asarray(pan.centre, float)
        den = d @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((c - p0) @ n) / den
        hit = (np.abs(den) > 1e-12) & (t > PANEL_T_EPS) & (t < 1.0 - PANEL_T_EPS)
        if not hit.any():
            continue
        q = p0[hit] + t[hit, None] * d[hit] - c
        inside = (np.abs(q @ e1) <= 0.5 * pan.width) & (np.abs(q @ e2) <= 0.5 * pan.height)
        idx = np.flatnonzero(hit)[inside]
        if len(idx) == 0:
            continue
        cos_i = np.abs(den[idx]) / seg_len[idx]
        _, trans = pan.surface.coefficients(cos_i, freq[idx], te=abs(n[2]) < 0.5)
        out[idx] *= trans
    return out


# a segment that starts or ends on a panel's plane (the NLOS board's posts stand on it) does not
# cross it: without this the rounding of its dot products would decide, path by path
PANEL_T_EPS = 1e-9
THREAD_ROWS = 2048  # rows per thread below which one thread computes them all


def one_way(geometry: Geometry, antenna: np.ndarray, tag: np.ndarray, frequency_hz,
            tag_pattern: Callable[[np.ndarray], np.ndarray] | None = None) -> np.ndarray:
    """One-way channel for pairs ``antenna[r]`` ↔ ``tag[r]``.

    Parameters
    ----------
    geometry : Geometry
    antenna, tag : ndarray, shape (R, 3)
        Positions in the room frame, metres (broadcast: one of them may be (1, 3)).
    frequency_hz : float or ndarray, shape (R,)
    tag_pattern : callable, optional
        Unit directions (R, ..., 3) in which paths leave the tag of pair ``r`` (row ``r``; one
        row for all pairs with one tag) → complex field factors (R, ...). A
        :class:`~rfcompass.world.tags.TagPattern` runs in the compiled kernel; any other callable
        in :func:`one_way_reference`.

    Returns
    -------
    ndarray of complex, shape (R,)
    """
    if tag_pattern is not None and not isinstance(tag_pattern, TagPattern):
        return one_way_reference(geometry, antenna, tag, frequency_hz, tag_pattern)
    antenna = np.atleast_2d(np.asarray(antenna, float))
    tag = np.atleast_2d(np.asarray(tag, float))
    n = max(len(antenna), len(tag))
    antenna = np.ascontiguousarray(np.broadcast_to(antenna, (n, 3)))
    tag = np.ascontiguousarray(np.broadcast_to(tag, (n, 3)))
    freq = np.ascontiguousarray(np.broadcast_to(np.asarray(frequency_hz, float), (n,)))
    room = geometry.room
    walls_eta = np.ascontiguousarray([np.broadcast_to(permittivity(room.walls[w].material, freq), (n,))
                                      for w in WALL_NAMES], complex).reshape(6, n)
    walls_thick = np.array([room.walls[w].thickness for w in WALL_NAMES], float)
    panels = np.zeros((len(geometry.panels), 14))
    for i, pan in enumerate(geometry.panels):
        nrm, e1, e2 = pan.axes()
        panels[i] = [*pan.centre, *nrm, *e1, *e2, pan.width, pan.height]
    panels_eta = np.ascontiguousarray([np.broadcast_to(permittivity(p.surface.material, freq), (n,))
                                       for p in geometry.panels], complex).reshape(len(geometry.panels), n)
    panels_thick = np.array([p.surface.thickness for p in geometry.panels], float)
    panels_te = np.array([abs(panels[i, 5]) < 0.5 for i in range(len(geometry.panels))], np.intc)
    boxes = np.zeros((len(geometry.boxes), 9))
    for i, b in enumerate(geometry.boxes):
        half = np.maximum(0.5 * np.asarray(b.size, float) - BOX_MARGIN, 0.0)  # as Box.crossed shrinks it
        boxes[i] = [*b.centre, np.cos(b.yaw), np.sin(b.yaw), *half, 10.0 ** (-b.loss_db / 20.0)]
    scat = np.array([[*c.position, c.rcs, c.phase] for c in geometry.scatterers], float).reshape(-1, 5)
    mode, floor = 0, 0.0  # no pattern: the per-row arrays are placeholders
    yaw_c, yaw_s, turn, coeffs = np.zeros(1), np.zeros(1), np.zeros(1, complex), np.zeros((1, 1, 2))
    if tag_pattern is not None:
        yaw = np.broadcast_to(tag_pattern.yaw, (n,))
        yaw_c, yaw_s = np.ascontiguousarray(np.cos(yaw)), np.ascontiguousarray(np.sin(yaw))
        turn = np.ascontiguousarray(np.exp(-1j * yaw))
        mode = (1 if tag_pattern.dipole else 0) | (0 if tag_pattern.coeffs is None else 2)
        if tag_pattern.coeffs is not None:
            c = np.asarray(tag_pattern.coeffs, float)
            coeffs = np.ascontiguousarray(np.broadcast_to(c, (n, *c.shape[-2:])))
        floor = float(tag_pattern.floor)
    images = np.array(image_indices(room.max_order), np.intc).reshape(-1, 3)
    size = np.asarray(room.size, float)
    out = np.empty(n, complex)
    args = (antenna, tag, freq, size, images, walls_eta, walls_thick, panels, panels_eta, panels_thick, panels_te,
            boxes, scat, mode, yaw_c, yaw_s, turn, coeffs, floor, PANEL_T_EPS, out)
    parts = max(1, min(parallel.THREADS, n // THREAD_ROWS))
    cuts = np.linspace(0, n, parts + 1).astype(int)
    parallel.each(lambda i: _channel.one_way_rows(int(cuts[i]), int(cuts[i + 1]), *args), range(parts))
    return out


def one_way_reference(geometry: Geometry, antenna: np.ndarray, tag: np.ndarray, frequency_hz,
                      tag_pattern: Callable[[np.ndarray], np.ndarray] | None = None) -> np.ndarray:
    """One-way channel for pairs ``antenna[r]`` ↔ ``tag[r]``, in numpy: :func:`one_way`'s reference, the
    same parameters and result, for any ``tag_pattern`` callable."""
    antenna = np.atleast_2d(np.asarray(antenna, float))
    tag = np.atleast_2d(np.asarray(tag, float))
    one_tag = len(tag) == 1
    n = max(len(antenna), len(tag))
    antenna = np.broadcast_to(antenna, (n, 3))
    tag = np.broadcast_to(tag, (n, 3))
    freq = np.broadcast_to(np.asarray(frequency_hz, float), (n,)).copy()
    k = 2.0 * np.pi * freq / C
    lam = C / freq
    room = geometry.room
    size = np.asarray(room.size)
    walls = room.walls
    pair = (("x0", "x1"), ("y0", "y1"), ("floor", "ceiling"))
    h = np.zeros(n, complex)
    for u in image_indices(room.max_order):
        img = np.column_stack([_image_coord(tag[:, a], u[a], size[a]) for a in range(3)])
        v = antenna - img
        length = np.linalg.norm(v, axis=1)
        amp = lam / (4.0 * np.pi * length) * np.exp(-1j * k * length) * dipole_pattern(-v)
        if tag_pattern is not None:
            # the real path leaves the tag along v mirrored on every axis with an odd image index
            sign = np.array([-1.0 if ua % 2 else 1.0 for ua in u])
            amp = amp * tag_pattern(v * sign / length[:, None])
        for a in range(3):
            if u[a] == 0:
                continue
            cos_i = np.abs(v[:, a]) / length
            lo, hi = _bounces(u[a])
            te = a < 2  # vertical E on walls is TE; on floor/ceiling it lies in the incidence plane
            for name, count in zip(pair[a], (lo, hi), strict=True):
                if count:
                    refl, _ = walls[name].coefficients(cos_i, freq, te=te)
                    amp = amp * refl**count
        if geometry.panels or (geometry.boxes and _may_reach_boxes(u, tag, antenna, size, geometry.boxes)):
            amp = amp * _folded_factor(img, antenna, u, size, geometry, freq)
        h += amp
    if geometry.scatterers:
        h += _scattered(geometry, antenna, tag, one_tag, freq, k, lam, tag_pattern)
    return h


def _may_reach_boxes(u: tuple[int, int, int], tag: np.ndarray, antenna: np.ndarray, size: np.ndarray,
                     boxes: Sequence[Box]) -> bool:
    """Whether the real path of image ``u`` can come to a box's heights (it spans the ends' heights,
    down to the floor with a floor bounce, up to the ceiling with a ceiling bounce)."""
    floor, ceiling = _bounces(u[2])
    lo = 0.0 if floor else min(tag[:, 2].min(), antenna[:, 2].min())
    hi = size[2] if ceiling else max(tag[:, 2].max(), antenna[:, 2].max())
    return any(lo < b.centre[2] + 0.5 * b.size[2] and hi > b.centre[2] - 0.5 * b.size[2] for b in boxes)


def _scattered(geometry: Geometry, antenna: np.ndarray, tag: np.ndarray, one_tag: bool, freq: np.ndarray,
               k: np.ndarray, lam: np.ndarray, tag_pattern) -> np.ndarray:
    """Sum of the single-bounce scatterer paths, all scatterers at once (R rows x S scatterers)."""
    sc = geometry.scatterers
    pos = np.array([c.position for c in sc], float)  # (S, 3)
    rcs = np.array([c.rcs for c in sc], float)
    ph = np.array([c.phase for c in sc], float)
    to_sc = pos[None, :, :] - antenna[:, None, :]  # (R, S, 3)
    d1 = np.linalg.norm(to_sc, axis=2)
    leave = pos[None, :, :] - (tag[:1, None, :] if one_tag else tag[:, None, :])  # tag -> scatterer
    d2 = np.linalg.norm(leave, axis=2)
    # the point model holds beyond about the object's size (sqrt(rcs)); nearer, cap the gain
    size = np.sqrt(rcs)[None, :]
    amp = (lam[:, None] / (4.0 * np.pi) * np.sqrt(rcs / (4.0 * np.pi))[None, :]
           / (np.maximum(d1, size) * np.maximum(d2, size)) * np.exp(-1j * (k[:, None] * (d1 + d2) - ph[None, :]))
           * dipole_pattern(to_sc))
    if tag_pattern is not None:
        amp = amp * tag_pattern(leave / np.maximum(d2, 1e-12)[..., None])
    if geometry.panels or geometry.boxes:
        n = amp.shape[0]
        # the legs' losses depend on their ends (and the frequency) only: each is computed once per
        # distinct antenna row and once per distinct tag row (a pass has a few tags; the power grid
        # repeats every antenna position once per tag), then spread over the pairs
        fa, inv_a = _legs_once(np.column_stack([antenna, freq]), pos, geometry, outward=True)
        amp = amp * fa[inv_a]
        ft, inv_t = _legs_once(np.column_stack([np.broadcast_to(tag, (n, 3)), freq]), pos, geometry, outward=False)
        amp = amp * ft[inv_t]
    return amp.sum(axis=1)


def _legs_once(ends: np.ndarray, pos: np.ndarray, geometry: Geometry, outward: bool) -> tuple[np.ndarray, np.ndarray]:
    """Losses of the legs between each distinct row of ``ends`` (R, 4: x, y, z, frequency) and every
    scatterer ``pos`` (S, 3): antenna → scatterer (``outward``: panels and boxes) or scatterer → tag
    (panels, then boxes). Returns the (U, S) factors and the row → distinct-row index (R,)."""
    uniq, inv = np.unique(ends, axis=0, return_inverse=True)
    m = len(pos)
    e, f = np.repeat(uniq[:, :3], m, axis=0), np.repeat(uniq[:, 3], m)
    p = np.tile(pos, (len(uniq), 1))
    if outward:
        out = _leg_factor(e, p, geometry, f)
    else:
        out = _panel_factor(p, e, geometry.panels, f) if geometry.panels else np.ones(len(e), complex)
        if geometry.boxes:
            out = out * _box_factor(p, e, geometry.boxes)
    return out.reshape(len(uniq), m), inv.reshape(-1)


def _folded_factor(img: np.ndarray, antenna: np.ndarray, u: tuple[int, int, int], size: np.ndarray,
                   geometry: Geometry, freq: np.ndarray) -> np.ndarray:
    """Panels and boxes along the real (folded) path of an image ray from ``img`` to ``antenna``."""
    d = antenna - img
    ts = [np.zeros(len(img)), np.ones(len(img))]
    for a in range(3):
        if u[a] == 0:
            continue
        planes = (np.arange(1, u[a] + 1) if u[a] > 0 else np.arange(u[a] + 1, 1)) * size[a]
        with np.errstate(divide="ignore", invalid="ignore"):
            for pl in planes:
                ts.append(np.clip((pl - img[:, a]) / d[:, a], 0.0, 1.0))
    t = np.sort(np.column_stack(ts), axis=1)
    pts = img[:, None, :] + t[:, :, None] * d[:, None, :]
    for a in range(3):
        pts[:, :, a] = _fold(pts[:, :, a], size[a])
    out = np.ones(len(img), complex)
    for s in range(t.shape[1] - 1):
        out *= _leg_factor(pts[:, s].copy(), pts[:, s + 1].copy(), geometry, freq)
    return out


def round_trip(h_forward: np.ndarray, h_reverse: np.ndarray | None = None) -> np.ndarray:
    """Monostatic backscatter channel: product of the forward and reverse one-way channels."""
    return h_forward * (h_forward if h_reverse is None else h_reverse)
