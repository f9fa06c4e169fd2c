"""From the reads of one pass to a *sweep*: per tag, complex samples on common antenna positions.

Steps (:func:`assemble_sweep`):

1. keep reads inside the odometry's time span (and of the chosen antenna port);
2. place each read on the track from its time stamp (interpolated reader odometry);
3. with hopping, make each tag's phase continuous across channel dwells: each channel has its own
   reader phase offset and the round-trip phase ``4*pi*f*d/c`` jumps with ``f``. By default the
   jumps are modelled jointly for all tags (:func:`stitch_joint`), else per tag
   (:func:`stitch_phase`);
4. average the samples falling into each of ``n_positions`` equal bins along the track, fill empty
   bins by interpolating amplitude and unwrapped phase;
5. drop tags read too rarely or covering too little of the track, saying why.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import InputError
from .reads import Pass, normalise_epc, phase_to_rad


@dataclass(frozen=True)
class Sweep:
    """One SAR pass, resampled: N tags × M antenna positions.

    Attributes
    ----------
    epcs : tuple of str, length N
    antenna_xyz : ndarray, shape (M, 3)
        Antenna positions along the pass, metres, in ``frame`` (from the reader's odometry).
    iq : ndarray of complex, shape (N, M)
        Complex round-trip channel sample of tag ``n`` at position ``m`` (arbitrary common scale,
        per-tag constant phase offset unknown), phase referred to ``frequency_hz``.
    frequency_hz : float
        Carrier the phases refer to.
    sweep_id, frame : str
    t_start_us, t_end_us : int
        Time span of the reads used.
    reads_per_tag : tuple of int, length N
    dropped : dict
        EPC → why that tag was left out.
    """

    epcs: tuple[str, ...]
    antenna_xyz: np.ndarray
    iq: np.ndarray
    frequency_hz: float
    sweep_id: str = "sweep"
    frame: str = "reader/odom"
    t_start_us: int = 0
    t_end_us: int = 0
    reads_per_tag: tuple[int, ...] = ()
    dropped: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        a = np.asarray(self.antenna_xyz)
        q = np.asarray(self.iq)
        if a.ndim != 2 or a.shape[1] != 3 or len(a) < 2:
            raise InputError(f"antenna_xyz must be M x 3 with M >= 2, got shape {a.shape}")
        if q.ndim != 2 or q.shape != (len(self.epcs), len(a)):
            raise InputError(f"iq must be {len(self.epcs)} tags x {len(a)} positions, got shape {q.shape}")
        if len(set(self.epcs)) != len(self.epcs):
            raise InputError("a tag appears twice in the sweep")
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(q))):
            raise InputError("sweep has NaN or infinite antenna positions or samples")
        if not (math.isfinite(self.frequency_hz) and 1e8 < self.frequency_hz < 1e10):
            raise InputError(f"frequency_hz {self.frequency_hz} is not a UHF carrier (Hz)")

    @property
    def n_positions(self) -> int:
        return len(self.antenna_xyz)

    def index(self, epc: str) -> int:
        """Row of ``epc`` in :attr:`iq`; :class:`InputError` if the sweep does not have it."""
        try:
            return self.epcs.index(epc)
        except ValueError:
            why = self.dropped.get(epc)
            raise InputError(f"tag {epc} is not in sweep {self.sweep_id}"
                             + (f" (dropped: {why})" if why else "")) from None

    def to_dict(self) -> dict:
        """The ``rfcompass proximity`` input form (without ``object_tags`` / ``robot_tags``)."""
        return {
            "id": self.sweep_id,
            "frequency_hz": self.frequency_hz,
            "antenna_xyz": np.asarray(self.antenna_xyz).tolist(),
            "tags": [{"epc": e, "iq": np.column_stack([row.real, row.imag]).tolist()}
                     for e, row in zip(self.epcs, self.iq, strict=True)],
        }

    @classmethod
    def from_dict(cls, d: Mapping) -> Sweep:
        """Parse the ``rfcompass proximity`` input form; :class:`InputError` says what is wrong."""
        if not isinstance(d, Mapping):
            raise InputError("a sweep is a JSON object")
        for key in ("frequency_hz", "antenna_xyz", "tags"):
            if key not in d:
                raise InputError(f"sweep is missing '{key}'")
        try:
            freq = float(d["frequency_hz"])
            ant = np.asarray(d["antenna_xyz"], dtype=float)
        except (TypeError, ValueError) as exc:
            raise InputError(f"frequency_hz must be a number and antenna_xyz an M x 3 list: {exc}") from exc
        if ant.ndim != 2 or ant.shape[1] != 3:
            raise InputError(f"antenna_xyz must be a list of [x, y, z], got shape {ant.shape}")
        tags = d["tags"]
        if not isinstance(tags, Sequence) or not tags:
            raise InputError("'tags' must be a non-empty list of {epc, iq}")
        epcs, rows = [], []
        for i, t in enumerate(tags):
            if not isinstance(t, Mapping) or "epc" not in t or "iq" not in t:
                raise InputError(f"tags[{i}] must have 'epc' and 'iq'")
            try:
                iq = np.asarray(t["iq"], dtype=float)
            except (TypeError, ValueError) as exc:
                raise InputError(f"tags[{i}].iq must be a list of [re, im]: {exc}") from exc
            if iq.ndim != 2 or iq.shape[1] != 2:
                raise InputError(f"tags[{i}].iq must be a list of [re, im], got shape {iq.shape}")
            if len(iq) != len(ant):
                raise InputError(f"tags[{i}] ({t['epc']}) has {len(iq)} samples, antenna_xyz has {len(ant)}")
            epcs.append(normalise_epc(t["epc"]))
            rows.append(iq[:, 0] + 1j * iq[:, 1])
        return cls(tuple(epcs), ant, np.vstack(rows), freq, sweep_id=str(d.get("id", "sweep")))


@dataclass(frozen=True)
class SweepConfig:
    """How reads become a sweep.

    Parameters
    ----------
    n_positions : int
        Bins along the track (common antenna positions of the sweep).
    min_reads : int
        Fewer reads than this in the pass → the tag is dropped.
    min_coverage : float
        Fraction of bins that must hold at least one read of the tag.
    reference_hz : float or None
        Carrier the phases are referred to with ``per_tag`` stitching or one channel (``None``:
        the mean of the carriers used); joint stitching refers to the reads' mean carrier.
    antenna_id : int or None
        Use only reads of this port (``None``: all).
    stitch_window : int
        Reads used on each side of a channel change to fit the phase trend (``per_tag``).
    stitch : {"joint", "per_tag"}
        How hopping reads are made coherent: ``joint`` (:func:`stitch_joint`, the reader's
        per-channel offset shared by all tags) or ``per_tag`` (:func:`stitch_phase`).
    """

    n_positions: int = 200
    min_reads: int = 40
    min_coverage: float = 0.5
    reference_hz: float | None = None
    antenna_id: int | None = None
    stitch_window: int = 6
    stitch: str = "joint"


def track_axis(xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Origin and unit direction of the straight line best fitting antenna positions (R, 3).

    The direction is the principal axis of the horizontal positions, signed along the motion.
    """
    xy = xyz[:, :2]
    origin = xy.mean(axis=0)
    _, _, vt = np.linalg.svd(xy - origin, full_matrices=False)
    u = vt[0]
    if np.dot(xy[-1] - xy[0], u) < 0:
        u = -u
    return np.array([origin[0], origin[1], xyz[:, 2].mean()]), np.array([u[0], u[1], 0.0])


def stitch_phase(phase: np.ndarray, s: np.ndarray, freq: np.ndarray, ref_hz: float, window: int = 6
                 ) -> np.ndarray:
    """Unwrapped phase of one tag referred to ``ref_hz``, continuous across channel changes.

    Parameters
    ----------
    phase : ndarray, shape (R,)
        Reported phase, radians, in time order.
    s : ndarray, shape (R,)
        Along-track antenna coordinate of each read, metres.
    freq : ndarray, shape (R,)
        Carrier of each read, Hz.
    ref_hz : float
    window : int
        Reads on each side of a channel change used to fit the local phase-vs-position line.

    Returns
    -------
    ndarray, shape (R,)
        Phase (radians) as if every read had been made on ``ref_hz`` with one offset. Within a
        dwell the increments are scaled by ``ref_hz / f`` (round-trip phase is ``4*pi*f*d/c``);
        across a change the new dwell's offset is set so that the linear trends fitted on both
        sides meet at the boundary.
    """
    out = np.empty_like(phase, dtype=float)
    change = np.flatnonzero(np.diff(freq) != 0) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [len(phase)]])
    for k, (a, b) in enumerate(zip(starts, ends, strict=True)):
        seg = np.unwrap(phase[a:b]) * (ref_hz / freq[a])
        if k == 0:
            out[a:b] = seg
            continue
        lo = max(0, a - window)
        hi = min(b, a + window)
        s_b = 0.5 * (s[a - 1] + s[a])
        prev = _line_at(s[lo:a], out[lo:a], s_b)
        nxt = _line_at(s[a:hi], seg[: hi - a], s_b)
        out[a:b] = seg + (prev - nxt)
    return out


def stitch_joint(tag: np.ndarray, s: np.ndarray, phase: np.ndarray, freq: np.ndarray,
                 max_range_diff: float = 4.0, iterations: int = 3) -> np.ndarray:
    """Phases of all tags made continuous across channel dwells, with one model for all tags.

    At the change from dwell ``k-1`` (carrier ``f_{k-1}``) to dwell ``k`` the reported phase of
    tag ``n`` jumps by ``J_nk = C_k + 4*pi*(f_k - f_{k-1}) * d_n / c``: ``C_k`` is the change of
    the reader's per-channel offset, common to all tags, and the second term depends on the tag's
    range ``d_n``. Each measured jump (a line with a common slope and a step fitted to the tag's
    reads of the two dwells) is noisy; the model is fitted to all of them: ``C_k`` as the
    circular mean over tags, the range of each tag relative to the others (``C_k`` absorbs the
    common part) by a periodogram over ``[-max_range_diff, max_range_diff]`` metres, alternated
    ``iterations`` times. The predicted jumps — known for every tag at every change, even where the
    tag was not read in one of the two dwells — are then removed.

    Parameters
    ----------
    tag : ndarray of int, shape (R,)
        Tag code of each read, reads in time order.
    s, phase, freq : ndarray, shape (R,)
        Along-track position (m), reported phase (rad), carrier (Hz) of each read.

    Returns
    -------
    ndarray, shape (R,)
        Phase with the jumps removed (radians, defined modulo 2*pi), referring to about the mean
        carrier of the pass.
    """
    r = len(phase)
    change = np.flatnonzero(np.diff(freq) != 0) + 1
    dwell = np.zeros(r, int)
    dwell[change] = 1
    dwell = np.cumsum(dwell)
    n_dw = int(dwell[-1]) + 1
    n_tag = int(tag.max()) + 1
    if n_dw == 1:
        return phase.astype(float)
    f_dw = np.empty(n_dw)
    f_dw[dwell] = freq
    df = np.diff(f_dw)  # (K-1,) change of carrier at each boundary
    # measured jump per (tag, boundary) as a unit phasor with a weight
    jump = np.zeros((n_tag, n_dw - 1), complex)
    for n in range(n_tag):
        idx = np.flatnonzero(tag == n)
        dw = dwell[idx]
        for k in np.unique(dw[1:][np.diff(dw) == 1]):  # boundaries k-1 -> k where the tag has reads on both sides
            a = idx[dw == k - 1][-6:]
            b = idx[dw == k][:6]
            ya = np.unwrap(phase[a])
            yb = np.unwrap(phase[b])
            yb = yb + 2 * np.pi * np.round((ya[-1] - yb[0]) / (2 * np.pi))
            x = np.r_[s[a], s[b]]
            design = np.column_stack([np.ones(len(x)), x - x.mean(), np.r_[np.zeros(len(a)), np.ones(len(b))]])
            coef, *_ = np.linalg.lstsq(design, np.r_[ya, yb], rcond=None)
            jump[n, k - 1] = min(len(a), len(b)) * np.exp(1j * coef[2])
    have = jump != 0
    unit = np.where(have, jump / np.where(have, np.abs(jump), 1.0), 0.0)
    weight = np.abs(jump)
    ddiff = np.zeros(n_tag)
    grid = np.linspace(-max_range_diff, max_range_diff, int(2 * max_range_diff / 0.01) + 1)
    k4 = 4.0 * np.pi / 299_792_458.0
    for _ in range(iterations):
        rot = np.exp(-1j * k4 * ddiff[:, None] * df[None, :])
        common = np.angle(np.sum(weight * unit * rot, axis=0))  # C_k
        resid = unit * np.exp(-1j * common)[None, :]
        # periodogram over the relative range of each tag
        steer = np.exp(-1j * k4 * grid[:, None] * df[None, :])  # (G, K-1)
        power = np.abs((weight * resid) @ steer.T)  # (N, G)
        ddiff = grid[np.argmax(power, axis=1)]
        ddiff -= np.median(ddiff)
    rot = np.exp(-1j * k4 * ddiff[:, None] * df[None, :])
    common = np.angle(np.sum(weight * unit * rot, axis=0))
    predicted = common[None, :] + k4 * ddiff[:, None] * df[None, :]  # (N, K-1)
    offset = np.concatenate([np.zeros((n_tag, 1)), np.cumsum(predicted, axis=1)], axis=1)  # (N, K)
    return phase - offset[tag, dwell]


def _line_at(x: np.ndarray, y: np.ndarray, x0: float) -> float:
    """Value at ``x0`` of the least-squares line through (x, y); the mean if too few distinct x."""
    if len(x) >= 3 and np.ptp(x) > 1e-6:
        _slope, icpt = np.polyfit(x - x0, y, 1)
        return float(icpt)
    return float(np.mean(y))


def assemble_sweep(p: Pass, config: SweepConfig | None = None) -> Sweep:
    """Group a pass's reads by tag, place them on the track and resample them (see module doc).

    Raises
    ------
    InputError
        No read falls inside the odometry, or no tag survives the thresholds.
    """
    cfg = config or SweepConfig()
    reads, odo = p.reads, p.odometry
    t_lo, t_hi = int(odo.timestamp_us[0]), int(odo.timestamp_us[-1])
    keep = (reads.timestamp_us >= t_lo) & (reads.timestamp_us <= t_hi)
    if cfg.antenna_id is not None:
        keep &= reads.antenna_id == cfg.antenna_id
    reads = reads.select(keep)
    if len(reads) == 0:
        raise InputError(f"pass {p.pass_id}: no read falls inside the reader odometry's time span")
    return build_sweep(reads.epc, reads.timestamp_us, odo.antenna_xyz(reads.timestamp_us),
                       phase_to_rad(reads.phase_raw), reads.rssi_dbm, p.plan.frequency(reads.channel_index),
                       cfg, sweep_id=p.pass_id, frame=odo.frame,
                       track_xyz=odo.antenna_xyz(odo.timestamp_us))


def build_sweep(epc: np.ndarray, timestamp_us: np.ndarray, antenna_xyz: np.ndarray, phase_rad: np.ndarray,
                rssi_dbm: np.ndarray, frequency_hz: np.ndarray, config: SweepConfig | None = None,
                sweep_id: str = "sweep", frame: str = "reader/odom", track_xyz: np.ndarray | None = None
                ) -> Sweep:
    """Core of :func:`assemble_sweep` for reads already placed on the track.

    Parameters
    ----------
    epc : array of str, shape (R,)
    timestamp_us : array of int, shape (R,)
    antenna_xyz : ndarray, shape (R, 3)
        Antenna position at each read, metres.
    phase_rad : ndarray, shape (R,)
        Reported phase (grows with distance), radians.
    rssi_dbm, frequency_hz : ndarray, shape (R,)
    config : SweepConfig
    sweep_id, frame : str
    track_xyz : ndarray, shape (T, 3), optional
        Antenna positions over the whole pass (from odometry) to span the bins; default the reads'.
    """
    cfg = config or SweepConfig()
    epc = np.asarray(epc)
    if len(epc) == 0:
        raise InputError(f"pass {sweep_id}: no reads")
    order = np.argsort(np.asarray(timestamp_us), kind="stable")
    epc, t_us = epc[order], np.asarray(timestamp_us)[order]
    xyz = np.asarray(antenna_xyz, float)[order]
    phase = np.asarray(phase_rad, float)[order]
    amp = 10.0 ** (np.asarray(rssi_dbm, float)[order] / 20.0)
    freq = np.asarray(frequency_hz, float)[order]
    if not (np.all(np.isfinite(xyz)) and np.all(np.isfinite(phase)) and np.all(np.isfinite(amp))):
        raise InputError(f"pass {sweep_id}: NaN in antenna positions, phases or RSSI")
    span = xyz if track_xyz is None else np.asarray(track_xyz, float)
    origin, u = track_axis(span)
    s_all = (xyz - origin) @ u
    s_span = (span - origin) @ u
    s_lo, s_hi = float(s_span.min()), float(s_span.max())
    if s_hi - s_lo < 1e-3:
        raise InputError(f"pass {sweep_id}: the antenna did not move (track shorter than 1 mm)")
    m = cfg.n_positions
    edges = np.linspace(s_lo, s_hi, m + 1)
    centres = 0.5 * (edges[:-1] + edges[1:])
    antenna = origin[None, :] + centres[:, None] * u[None, :]
    antenna[:, 2] = xyz[:, 2].mean()
    if cfg.stitch not in ("joint", "per_tag"):
        raise InputError(f"stitch is 'joint' or 'per_tag', not {cfg.stitch!r}")
    hopping = len(np.unique(freq)) > 1
    if hopping and cfg.stitch == "joint":
        # within a dwell the phase advances at that dwell's carrier: on average, the reads' mean
        ref = float(np.mean(freq))
    else:
        ref = float(cfg.reference_hz) if cfg.reference_hz is not None else float(np.mean(np.unique(freq)))
    bins = np.clip(np.searchsorted(edges, s_all, side="right") - 1, 0, m - 1)

    if hopping and cfg.stitch == "joint":
        _, codes = np.unique(epc, return_inverse=True)
        joint = stitch_joint(codes, s_all, phase, freq)
    epcs, rows, counts, dropped = [], [], [], {}
    for tag in sorted(set(epc.tolist())):
        idx = np.flatnonzero(epc == tag)
        if len(idx) < cfg.min_reads:
            dropped[tag] = f"{len(idx)} reads < min_reads {cfg.min_reads}"
            continue
        b = bins[idx]
        filled = np.bincount(b, minlength=m) > 0
        if filled.mean() < cfg.min_coverage:
            dropped[tag] = f"covers {filled.mean():.0%} of the track < min_coverage {cfg.min_coverage:.0%}"
            continue
        if not hopping:
            z = amp[idx] * np.exp(-1j * phase[idx])
        elif cfg.stitch == "joint":
            z = amp[idx] * np.exp(-1j * joint[idx])
        else:
            z = amp[idx] * np.exp(-1j * stitch_phase(phase[idx], s_all[idx], freq[idx], ref,
                                                     cfg.stitch_window))
        rows.append(_resample(z, b, m, filled))
        epcs.append(tag)
        counts.append(len(idx))
    if not epcs:
        raise InputError(f"pass {sweep_id}: no tag was read often enough ({dropped})")
    return Sweep(tuple(epcs), antenna, np.vstack(rows), ref, sweep_id=sweep_id, frame=frame,
                 t_start_us=int(t_us[0]), t_end_us=int(t_us[-1]), reads_per_tag=tuple(counts), dropped=dropped)


def _resample(z: np.ndarray, b: np.ndarray, m: int, filled: np.ndarray) -> np.ndarray:
    """Mean complex sample per bin; empty bins from amplitude and unwrapped phase interpolation."""
    sums = np.bincount(b, weights=z.real, minlength=m) + 1j * np.bincount(b, weights=z.imag, minlength=m)
    n = np.bincount(b, minlength=m)
    out = np.zeros(m, complex)
    out[filled] = sums[filled] / n[filled]
    if not filled.all():
        xs = np.flatnonzero(filled)
        ph = np.unwrap(np.angle(out[xs]))
        a = np.abs(out[xs])
        gaps = np.flatnonzero(~filled)
        out[gaps] = np.interp(gaps, xs, a) * np.exp(1j * np.interp(gaps, xs, ph))
    return out
