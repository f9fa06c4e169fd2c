"""From the reads of one pass to a *sweep*: per tag, complex samples on common antenna positions.

Steps (:func:`assemble_sweep`):

1. keep reads inside the odometry's time span (and of the chosen antenna port);
2. place each read on the track from its time stamp (interpolated reader odometry);
3. resolve the reader's π ambiguity within each *piece* of a tag's reads (below);
4. with hopping, make each tag's phase continuous across channel dwells: each channel has its own
   reader phase offset and the round-trip phase ``4*pi*f*d/c`` jumps with ``f``. By default the
   jumps are modelled jointly for all tags (:func:`stitch_joint`), else per tag
   (:func:`stitch_phase`);
5. tie the pieces of each tag together: each piece's π by continuity with the tag's reads before it;
6. average the samples falling into each of ``n_positions`` equal bins along the track; a bin
   without a read of the tag holds a zero sample (nothing is interpolated: a tag powered over
   part of the track only — the dipole's null, the body's shadow, collisions — keeps its samples
   where it was read, and the methods that need a continuous phase mask the zeros,
   :attr:`Sweep.read_mask`);
7. drop tags read too rarely or covering too little of the track, saying why.

**The π ambiguity** (``SweepConfig.pi_ambiguity``, on by default). An Impinj reader may report a
read's phase as θ or θ + π, independently per read. Twice the phase is free of it, so the
assembly works on what twice the phase determines and on continuity:

- a *piece* is a run of one tag's consecutive reads on one channel (one dwell) whose antenna
  positions are at most ``max_read_gap`` apart (default λ/8 of the highest carrier of the pass);
  within it each read is taken as θ or θ + π, whichever lies nearer the line fitted to the
  piece's last few resolved reads (:func:`resolve_pieces`): the same as unwrapping the doubled
  phase, but a few noisy reads cannot send the rest of the piece onto the other branch. This
  leaves one unknown π per piece;
- with hopping, the channel correction is fitted on the doubled phases (:func:`stitch_joint` with
  ``harmonic=2``): the doubled jumps carry the doubled reader offsets and ranges, which fixes
  each dwell's correction modulo π, the same unknown the piece's own π already is;
- each piece's π is then chosen by continuity with the tag's resolved reads before it: a line
  with one slope and a step fitted to the last reads before and the first reads of the piece,
  the step rounded to a multiple of π (:func:`bridge_pieces`). With one fixed channel and no gap
  this leaves a single π per tag, a constant like the tag's unknown phase offset.

*What is assumed.* Between two consecutive reads of a tag within a dwell the antenna moves at
most λ/8 (4 cm at 927 MHz): the round-trip phase then moves by at most π/2, half the distance
between the two branches, even towards endfire. That bounds the pass speed by the read rate per
tag (:func:`max_pass_speed`; 0.26 m/s at 30 reads/s per tag, the world's default pass runs at
0.1 m/s). *When it is not met* the dwell is split at the gap. The pieces on both sides are tied by
their trend lines when each has at least ``min_piece_reads`` reads and the gap is at most
``max_bridge``; otherwise the tag's reads fall into groups whose relative π is unknown: the group
with the most reads is kept, the others' reads are dropped and :attr:`Sweep.notes` says how many
and why (a tag left with too few reads is dropped, :attr:`Sweep.dropped`). Never is a piece of
unknown π silently summed with the rest.

*What is not corrected.* A tag's own per-channel phase (the phase of its chip and antenna varies
with frequency: a group-delay slope, which :func:`stitch_joint` absorbs into the tag's apparent
range, and a small per-channel residue) stays in the samples as a per-dwell phase error; it
costs coherence (σ 0.1 rad: 0.5 %) but does not accumulate along the pass.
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
        per-tag constant phase offset unknown), phase referred to ``frequency_hz``; exactly 0
        where the tag was not read (:attr:`read_mask`).
    frequency_hz : float
        Carrier the phases refer to.
    sweep_id, frame : str
    t_start_us, t_end_us : int
        Time span of the reads used.
    reads_per_tag : tuple of int, length N
    dropped : dict
        EPC → why that tag was left out.
    notes : dict
        EPC → which of the reads of a tag *in* the sweep were left out and why (reads whose π
        could not be tied to the rest, see the module doc); tags not listed kept all their reads.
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
    notes: dict[str, str] = field(default_factory=dict)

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

    @property
    def read_mask(self) -> np.ndarray:
        """(N, M) bool: where each tag holds a sample (was read); elsewhere its ``iq`` is 0."""
        return np.asarray(self.iq) != 0

    @property
    def coverage(self) -> np.ndarray:
        """(N,) fraction of the antenna positions at which each tag holds a sample."""
        return self.read_mask.mean(axis=1)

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
        Fraction of bins that must hold at least one read of the tag (the bins without one hold
        zero samples, not interpolated ones).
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
    pi_ambiguity : bool
        The reader may report a read's phase as θ or θ + π (Impinj): resolve it as the module doc
        says. ``False`` takes every phase as reported (a reader known not to do it).
    max_read_gap : float or None
        Antenna travel (m) between consecutive reads of a tag beyond which its dwell is split into
        pieces; ``None``: λ/8 of the highest carrier of the pass.
    max_bridge : float
        Longest travel without a read of a tag (m) across which two pieces are tied by their trend
        lines; beyond it their relative π is taken as unknown.
    min_piece_reads : int
        Reads each side needs to be tied across a gap longer than ``max_read_gap``.
    min_focus_gain : float
        Groups of pieces that continuity could not tie are tied by focusing the tag
        (:func:`focus_groups`) when the image's peak with the chosen sign is at least this many
        times the peak with the other; else their reads are dropped (``Sweep.notes``).
    """

    n_positions: int = 200
    min_reads: int = 40
    min_coverage: float = 0.2
    reference_hz: float | None = None
    antenna_id: int | None = None
    stitch_window: int = 6
    stitch: str = "joint"
    pi_ambiguity: bool = True
    max_read_gap: float | None = None
    max_bridge: float = 0.08
    min_piece_reads: int = 3
    min_focus_gain: float = 1.1

    def __post_init__(self):
        if self.stitch not in ("joint", "per_tag"):
            raise InputError(f"stitch is 'joint' or 'per_tag', not {self.stitch!r}")
        if self.max_read_gap is not None and not self.max_read_gap > 0:
            raise InputError(f"max_read_gap is a positive travel in metres (or None), not {self.max_read_gap}")
        if not (self.max_bridge >= 0 and self.min_piece_reads >= 1):
            raise InputError("max_bridge must be >= 0 m and min_piece_reads >= 1")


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


def stitch_phase(phase: np.ndarray, s: np.ndarray, freq: np.ndarray, ref_hz: float, window: int = 6,
                 unit: np.ndarray | None = None) -> np.ndarray:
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
    unit : ndarray of int, shape (R,), optional
        Runs of reads with one free offset each (e.g. the pieces of :func:`resolve_pieces`, whose
        π is unknown); default: each dwell.

    Returns
    -------
    ndarray, shape (R,)
        Phase (radians) as if every read had been made on ``ref_hz`` with one offset. Within a
        dwell the increments are scaled by ``ref_hz / f`` (round-trip phase is ``4*pi*f*d/c``);
        across a change the new dwell's offset is set so that the linear trends fitted on both
        sides meet at the boundary.
    """
    out = np.empty_like(phase, dtype=float)
    change = np.flatnonzero(np.diff(freq if unit is None else unit) != 0) + 1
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


def dwell_index(freq: np.ndarray) -> np.ndarray:
    """Dwell number of each read (reads of all tags in time order): it grows at every change of carrier."""
    d = np.zeros(len(freq), int)
    d[1:] = np.diff(freq) != 0
    return np.cumsum(d)


def stitch_joint(tag: np.ndarray, s: np.ndarray, phase: np.ndarray, freq: np.ndarray, amp: np.ndarray | None = None,
                 max_range_diff: float = 4.0, iterations: int = 3, harmonic: int = 1) -> np.ndarray:
    """Phases of all tags made continuous across channel dwells, with one model for all tags.

    At the change from dwell ``k-1`` (carrier ``f_{k-1}``) to dwell ``k`` the reported phase of
    tag ``n`` jumps by ``J_nk = C_k + 4*pi*(f_k - f_{k-1}) * d_n / c``: ``C_k`` is the change of
    the reader's per-channel offset, common to all tags, and the second term depends on the tag's
    range ``d_n``. Each measured jump (:func:`_jumps`: a common slope and a step fitted to the
    tag's last and first reads of the two dwells, as phasors weighted by their energy, so that
    no noisy read is unwrapped against another) is noisy; the model is fitted to all of them,
    each weighted by the coherent energy of its two sides: ``C_k`` as the
    circular mean over tags, the range of each tag relative to the others (``C_k`` absorbs the
    common part) by a periodogram over ``[-max_range_diff, max_range_diff]`` metres, alternated
    ``iterations`` times. The predicted jumps — known for every tag at every change, even where the
    tag was not read in one of the two dwells — are then removed.

    A real tag's own phase depends on the carrier too, so ``C_k`` is not all that a channel
    change does to a tag. The tag's group-delay slope (linear in ``f``) is absorbed in ``d_n``,
    which is thus an apparent range (a coherent periodogram, without a constant per tag); what
    remains per (tag, channel) is in no model term: it is left in the residuals, each tag's
    measured jumps enter ``C_k`` only as unit phasors (a circular mean, whose pull by one tag
    is bounded), and the predicted jumps, not the measured ones, are removed, so that residue
    stays a per-dwell phase error of that tag instead of adding up along the pass.

    Parameters
    ----------
    tag : ndarray of int, shape (R,)
        Tag code of each read, reads in time order.
    s, phase, freq : ndarray, shape (R,)
        Along-track position (m), reported phase (rad), carrier (Hz) of each read.
    amp : ndarray, shape (R,), optional
        Amplitude of each read (default: all 1).
    harmonic : int
        Fit the jumps of ``harmonic * phase``; with 2 the fit is blind to a π in any read (the
        reader's ambiguity) and the correction returned is known modulo ``2*pi / harmonic``.

    Returns
    -------
    ndarray, shape (R,)
        Phase with the jumps removed (radians; defined modulo ``2*pi / harmonic`` per tag and
        dwell), referring to about the mean carrier of the pass.
    """
    r = len(phase)
    dwell = dwell_index(freq)
    n_dw = int(dwell[-1]) + 1 if r else 1
    n_tag = int(tag.max()) + 1
    if n_dw == 1:
        return phase.astype(float)
    y = harmonic * np.asarray(phase, float)
    f_dw = np.empty(n_dw)
    f_dw[dwell] = freq
    df = np.diff(f_dw)  # (K-1,) change of carrier at each boundary
    jump = _jumps(tag, s, y, np.ones(r) if amp is None else np.asarray(amp, float), dwell, n_tag, n_dw,
                  harmonic * 4.0 * np.pi * float(np.max(freq)) / 299_792_458.0)
    have = jump != 0
    unit = np.where(have, jump / np.where(have, np.abs(jump), 1.0), 0.0)
    weight = np.abs(jump)
    ddiff = np.zeros(n_tag)
    grid = np.linspace(-max_range_diff, max_range_diff, int(2 * max_range_diff / 0.01) + 1)
    k4 = harmonic * 4.0 * np.pi / 299_792_458.0
    steer = np.exp(-1j * k4 * grid[:, None] * df[None, :])  # (G, K-1)
    for _ in range(iterations):
        rot = np.exp(-1j * k4 * ddiff[:, None] * df[None, :])
        common = np.angle(np.sum(weight * unit * rot, axis=0))  # C_k
        resid = unit * np.exp(-1j * common)[None, :]
        # periodogram over the relative range of each tag, its real part: the model has no constant
        # per tag (the magnitude would let one in, and with it aliases where the carrier steps
        # share a common divisor)
        power = ((weight * resid) @ steer.T).real  # (N, G)
        ddiff = grid[np.argmax(power, axis=1)]
        ddiff -= np.median(ddiff)
    rot = np.exp(-1j * k4 * ddiff[:, None] * df[None, :])
    common = np.angle(np.sum(weight * unit * rot, axis=0))
    predicted = common[None, :] + k4 * ddiff[:, None] * df[None, :]  # (N, K-1)
    offset = np.concatenate([np.zeros((n_tag, 1)), np.cumsum(predicted, axis=1)], axis=1)  # (N, K)
    return phase - offset[tag, dwell] / harmonic


def _jumps(tag: np.ndarray, s: np.ndarray, y: np.ndarray, amp: np.ndarray, dwell: np.ndarray, n_tag: int, n_dw: int,
           max_slope: float, side: int = 6, n_slopes: int = 33) -> np.ndarray:
    """Measured jump of ``y`` (a multiple of the phase) of every tag at every dwell change it was read across.

    For the last ``side`` reads ``a`` of dwell ``k-1`` and the first ``side`` reads ``b`` of dwell
    ``k`` of a tag, the phasors ``amp**2 exp(j y)``, taken relative to the boundary (the midpoint of
    the two reads that meet there), are summed on each side after turning them by a common slope,
    the slope in ``[-max_slope, max_slope]`` (``n_slopes`` steps) that makes both sums largest; the
    jump is the angle of ``S_b conj(S_a)``, its weight ``|S_a| |S_b| / (|S_a| + |S_b|)``.

    Returns
    -------
    ndarray of complex, shape (n_tag, n_dw - 1)
        ``weight * exp(1j * jump)`` at [tag, boundary k - 1]; 0 where the tag was not read on both sides.
    """
    key = tag * n_dw + dwell
    order = np.lexsort((np.arange(len(key)), key))  # by (tag, dwell), then time
    ks = key[order]
    starts = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    ends = np.r_[starts[1:], len(ks)]
    gk = ks[starts]
    nxt = np.minimum(np.searchsorted(gk, gk + 1), len(gk) - 1)
    pairs = np.flatnonzero((gk[nxt] == gk + 1) & ((gk + 1) % n_dw != 0))  # the same tag's next dwell
    out = np.zeros((n_tag, n_dw - 1), complex)
    if not len(pairs):
        return out
    i, j = pairs, nxt[pairs]
    offs = np.arange(side)
    ia = ends[i][:, None] - side + offs[None, :]  # (P, side): last reads of dwell k - 1
    ma = ia >= starts[i][:, None]
    ib = starts[j][:, None] + offs[None, :]
    mb = ib < ends[j][:, None]
    ra, rb = order[np.where(ma, ia, ends[i][:, None] - 1)], order[np.where(mb, ib, starts[j][:, None])]
    s0 = 0.5 * (s[order[ends[i] - 1]] + s[order[starts[j]]])[:, None]
    xa, xb = s[ra] - s0, s[rb] - s0
    ua = np.where(ma, amp[ra] ** 2 * np.exp(1j * y[ra]), 0.0)
    ub = np.where(mb, amp[rb] ** 2 * np.exp(1j * y[rb]), 0.0)
    best = np.full(len(pairs), -1.0)
    sa = np.zeros(len(pairs), complex)
    sb = np.zeros(len(pairs), complex)
    for beta in np.linspace(-max_slope, max_slope, n_slopes):
        ta = (ua * np.exp(-1j * beta * xa)).sum(axis=1)
        tb = (ub * np.exp(-1j * beta * xb)).sum(axis=1)
        score = np.abs(ta) + np.abs(tb)
        better = score > best
        best[better], sa[better], sb[better] = score[better], ta[better], tb[better]
    weight = np.abs(sa) * np.abs(sb) / np.maximum(np.abs(sa) + np.abs(sb), 1e-300)
    out[gk[i] // n_dw, gk[i] % n_dw] = weight * np.exp(1j * np.angle(sb * np.conj(sa)))
    return out


SPEED_OF_LIGHT = 299_792_458.0
FCC_TOP_HZ = 927.25e6  # highest carrier of the FCC plan (shortest wavelength)


def max_pass_speed(read_rate_per_tag: float, frequency_hz: float = FCC_TOP_HZ, split_fraction: float = 0.01
                   ) -> float:
    """Fastest pass (m/s) at which sweep assembly can resolve the reader's π ambiguity.

    Consecutive reads of a tag within a dwell must be at most λ/8 of antenna travel apart (module
    doc). A tag's reads arrive about as a Poisson process (Gen2 slots drawn at random), so the
    travel between two of them is exponential with mean ``v / r``; at the speed returned a
    fraction ``split_fraction`` of the gaps exceeds λ/8. Those split a dwell into pieces that are
    tied by their trend lines or, failing that, dropped and counted (:attr:`Sweep.notes`)::

        v = r * (λ / 8) / ln(1 / split_fraction)

    Parameters
    ----------
    read_rate_per_tag : float
        Successful reads per second of one tag (the reader's rate shared by the tags in view).
    frequency_hz : float
        Carrier (default the top of the FCC plan, the shortest wavelength).
    split_fraction : float
        Share of gaps allowed above λ/8, in (0, 1).

    Returns
    -------
    float
        m/s; e.g. 0.26 at 30 reads/s per tag (400 reads/s over 13 tags).
    """
    if not (read_rate_per_tag > 0 and frequency_hz > 0 and 0 < split_fraction < 1):
        raise InputError("max_pass_speed needs a positive read rate (reads/s per tag) and carrier (Hz), "
                         f"and 0 < split_fraction < 1; got {read_rate_per_tag}, {frequency_hz}, {split_fraction}")
    wavelength = SPEED_OF_LIGHT / frequency_hz
    return float(read_rate_per_tag * wavelength / 8.0 / math.log(1.0 / split_fraction))


def pieces(tag: np.ndarray, s: np.ndarray, dwell: np.ndarray, max_gap: float, max_length: float) -> np.ndarray:
    """Piece number of each read (reads in time order), shape (R,).

    A piece is a run of one tag's consecutive reads within one dwell, none more than ``max_gap``
    metres of travel after the tag's previous read, spanning at most ``max_length`` metres.
    Pieces of a tag are numbered in time order."""
    order = np.lexsort((np.arange(len(tag)), tag))  # by tag, then time
    t, d, x = tag[order], dwell[order], s[order]
    new = np.ones(len(order), bool)
    new[1:] = (t[1:] != t[:-1]) | (d[1:] != d[:-1]) | (np.abs(np.diff(x)) > max_gap)
    run = np.cumsum(new) - 1
    chunk = np.floor(np.abs(x - x[np.flatnonzero(new)][run]) / max_length).astype(int)
    new[1:] |= chunk[1:] != chunk[:-1]
    out = np.empty(len(order), int)
    out[order] = np.cumsum(new) - 1
    return out


@dataclass(frozen=True)
class PieceFit:
    """A line fitted to the doubled phase of every piece: ``2 phase ≈ doubled + slope2 (s - centre)``.

    Attributes
    ----------
    centre : ndarray, shape (P,)
        Energy-weighted along-track centre, metres.
    slope2 : ndarray, shape (P,)
        Slope of the doubled phase, rad/m.
    doubled : ndarray, shape (P,)
        Doubled phase at the centre, radians.
    energy : ndarray, shape (P,)
        Sum of the squared amplitudes of the piece's reads.
    first, last : ndarray, shape (P,)
        Along-track position of the piece's first and last read, metres.
    n_reads : ndarray of int, shape (P,)
    moment : ndarray, shape (P,)
        ``sum amp**2 (s - centre)**2``: how much the piece tells about its slope (0 for one read,
        whose slope is set to 0).
    """

    centre: np.ndarray
    slope2: np.ndarray
    doubled: np.ndarray
    energy: np.ndarray
    first: np.ndarray
    last: np.ndarray
    n_reads: np.ndarray
    moment: np.ndarray


def fit_pieces(phase: np.ndarray, amp: np.ndarray, s: np.ndarray, piece: np.ndarray, max_slope: float,
               n_slopes: int = 33) -> PieceFit:
    """Fit a line to the doubled phase of each piece (blind to a π in any read).

    The slope is the peak of the energy-weighted periodogram of ``amp**2 exp(2j phase)`` over
    ``n_slopes`` slopes in ``[-2 max_slope, 2 max_slope]`` (twice the round trip's ``4 pi / λ``),
    the doubled phase at the centre that of the sum at the peak: a noisy or faded read weighs as
    its energy, and no read is unwrapped against another.

    Parameters
    ----------
    phase, amp, s : ndarray, shape (R,)
        Phase (rad), amplitude, along-track position (m) of each read, in time order.
    piece : ndarray of int, shape (R,)
        Piece numbers 0..P-1 (:func:`pieces`).
    max_slope : float
        rad/m.
    """
    n = int(piece.max()) + 1
    w = amp**2
    energy = np.bincount(piece, weights=w, minlength=n)
    centre = np.bincount(piece, weights=w * s, minlength=n) / np.maximum(energy, 1e-300)
    x = s - centre[piece]
    u = w * np.exp(2j * phase)
    best = np.full(n, -1.0)
    slope2 = np.zeros(n)
    doubled = np.zeros(n)
    for b in np.linspace(-2.0 * max_slope, 2.0 * max_slope, n_slopes):  # a few tens of passes over the reads
        v = u * np.exp(-1j * b * x)
        tot = np.bincount(piece, weights=v.real, minlength=n) + 1j * np.bincount(piece, weights=v.imag, minlength=n)
        better = np.abs(tot) > best
        best[better] = np.abs(tot[better])
        slope2[better] = b
        doubled[better] = np.angle(tot[better])
    moment = np.bincount(piece, weights=w * x**2, minlength=n)
    flat = moment <= 1e-9 * np.maximum(energy, 1e-300)  # one read, or reads at one place: no slope
    slope2[flat] = 0.0
    doubled[flat] = np.angle(np.bincount(piece, weights=u.real, minlength=n)
                             + 1j * np.bincount(piece, weights=u.imag, minlength=n))[flat]
    reads = np.arange(len(s))
    first = np.full(n, len(s))
    last = np.zeros(n, int)
    np.minimum.at(first, piece, reads)
    np.maximum.at(last, piece, reads)
    return PieceFit(centre, slope2, doubled, energy, s[first], s[last], np.bincount(piece, minlength=n),
                    np.where(flat, 0.0, moment))


def resolve_pieces(phase: np.ndarray, s: np.ndarray, piece: np.ndarray, fit: PieceFit) -> np.ndarray:
    """Which reads to take as reported + π: each read goes on the branch nearer its piece's line.

    The line of a piece (:func:`fit_pieces`, halved: one of its two branches, the same for all the
    piece's reads) is fitted to all its reads at once, so a noisy read lands where it lands without
    moving any other read's branch, as one can in a read-by-read unwrap of the doubled phase.

    Returns
    -------
    ndarray of bool, shape (R,)
        True where the read's phase is to be taken as reported + π.
    """
    model = 0.5 * (fit.doubled[piece] + fit.slope2[piece] * (s - fit.centre[piece]))
    return np.abs(np.angle(np.exp(1j * (phase - model)))) > 0.5 * np.pi


def noise_power(z: np.ndarray, s: np.ndarray, piece: np.ndarray, fit: PieceFit) -> float:
    """Receiver noise power per read (units of ``|z|**2``) from consecutive reads of one piece.

    Two consecutive reads of a piece see nearly the same channel (a few mm apart, turned by the
    piece's slope), so their difference is mostly noise: ``|Δz|**2`` is exponential with mean
    ``2 N0``, whose median gives ``N0`` robustly (``z`` after :func:`resolve_pieces`)."""
    order = np.lexsort((np.arange(len(piece)), piece))
    pc, zz, xs = piece[order], z[order], s[order]
    same = pc[1:] == pc[:-1]
    if not np.any(same):
        return float(np.median(np.abs(z) ** 2))
    dz = np.abs(zz[1:] - zz[:-1] * np.exp(-0.5j * fit.slope2[pc[1:]] * np.diff(xs)))[same] ** 2
    return float(np.median(dz) / (2.0 * math.log(2.0)))


def tie_pieces(ptag: np.ndarray, fit: PieceFit, pfreq: np.ndarray, n0: float, max_bridge: float, max_slope: float,
               fade_var: float = 1.1, multipath_spread: float = 1.5, slope_sigma: float = 5.0, min_span: float = 0.003,
               reach: int = 6, min_tie: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Tie the pieces of each tag together: every piece's π chosen jointly (Z2 synchronisation).

    After :func:`resolve_pieces` piece ``p`` lies near ``phase_p + slope_p (s - centre_p)`` up to
    one π of its own (``phase_p = doubled_p / 2``, ``slope_p = slope2_p / 2``). For two pieces
    ``q < p`` of a tag at most ``reach`` pieces apart the mismatch ``r_qp = phase_p - phase_q -
    slope (centre_p - centre_q)`` (``slope``: energy-weighted mean over the pieces from ``q`` to
    ``p``) is near 0 or π. Taken as von Mises about the true value with concentration
    ``1 / var_qp`` — ``var_qp`` adds the noise of both phases (``N0 / 2E``), how much a multipath
    channel changes with frequency between the two dwells (``(4 pi Δf multipath_spread / c)**2``:
    the hop correction removes the direct path's range term, not the other paths') and the
    extension of the line (``(slope_sigma Δs)**2``) — the turns ``t`` of all the pieces of a tag
    maximise ``sum_qp cos(r_qp - π (t_p - t_q)) / var_qp``. The problem is banded and solved
    exactly by dynamic programming over the turns of the last ``reach`` pieces. A weak piece, or
    one across a large frequency step, is outvoted by its neighbours instead of turning every
    piece after it.

    Two pieces are linked only when the travel between them is at most ``max_gap``, or at most
    ``max_bridge`` with ``min_reads`` reads in each. Where the links across a point of the pass add
    up to a concentration under ``min_tie`` (a single link with about 0.7 rad of phase error), the
    pieces after it start a new *group*, whose π relative to the earlier ones is unknown.

    Parameters
    ----------
    ptag : ndarray of int, shape (P,)
        Tag of each piece (pieces of a tag numbered in time order).
    fit : PieceFit
    pfreq : ndarray, shape (P,)
        Carrier of each piece, Hz.
    n0 : float
        Noise power per read (:func:`noise_power`).
    max_gap, max_bridge, multipath_spread : float
        Metres.
    slope_sigma : float
        Uncertainty of the phase slope a piece is extended with, rad/m.

    Returns
    -------
    turn : ndarray of bool, shape (P,)
        Pieces to turn by π.
    group : ndarray of int, shape (P,)
        Group of each piece, numbered per tag from 0.
    """
    turn = np.zeros(len(ptag), bool)
    group = np.zeros(len(ptag), int)
    k4 = 4.0 * np.pi / SPEED_OF_LIGHT
    half = 0.5 * fit.doubled
    inv_e = 1.0 / np.maximum(fit.energy, 1e-300)
    for n in np.unique(ptag):
        idx = np.flatnonzero(ptag == n)
        m = len(idx)
        mom = fit.moment[idx]
        cum_ms = np.r_[0.0, np.cumsum(mom * 0.5 * fit.slope2[idx])]
        cum_m = np.r_[0.0, np.cumsum(mom)]
        cum_e = np.r_[0.0, np.cumsum(fit.energy[idx])]
        links = []
        for lag in range(1, min(reach, m - 1) + 1):
            jq = np.arange(m - lag)
            q, p = idx[jq], idx[jq + lag]
            m_sum = cum_m[jq + lag + 1] - cum_m[jq]
            slope = (cum_ms[jq + lag + 1] - cum_ms[jq]) / np.maximum(m_sum, 1e-300)
            # pieces of a few reads within a millimetre or so tell nothing of the slope: any in ±max_slope
            known = m_sum >= (min_span**2) * (cum_e[jq + lag + 1] - cum_e[jq])
            ds = fit.centre[p] - fit.centre[q]
            r = half[p] - half[q] - slope * ds
            inv_snr = n0 * (inv_e[p] + inv_e[q])  # the two pieces' 1 / SNR, summed
            root = np.sqrt(n0 * inv_e[p]) + np.sqrt(n0 * inv_e[q])
            fixed = (0.5 * inv_snr + fade_var * root
                     + np.where(known, slope_sigma**2, max_slope**2 / 3.0) * ds**2)
            ok = np.abs(fit.first[p] - fit.last[q]) <= max_bridge
            links.append((lag, jq, r, fixed, k4 * (pfreq[p] - pfreq[q]), ok))
        spread2 = _tag_spread2(links, multipath_spread)
        J = np.zeros((m, reach))  # J[j, lag - 1]: coupling of piece j with piece j - lag
        cut = np.zeros(m + 1)  # concentration of the links across the point before piece j
        for lag, jq, r, fixed, kdf, ok in links:
            kappa = np.where(ok, 1.0 / np.maximum(fixed + spread2 * kdf**2, 1e-6), 0.0)
            J[lag:, lag - 1] = kappa * np.cos(r)
            step = np.zeros(m + 1)
            np.add.at(step, jq + 1, kappa)
            np.add.at(step, jq + lag + 1, -kappa)
            cut += np.cumsum(step)
        starts = [0] + [j for j in range(1, m) if cut[j] < min_tie]
        for g, (a, b) in enumerate(zip(starts, [*starts[1:], m], strict=True)):
            group[idx[a:b]] = g
            turn[idx[a:b]] = _best_turns(J[a:b], reach)
    return turn, group


def _tag_spread2(links, default: float) -> float:
    """Squared multipath spread (m²) of one tag from its links' doubled mismatches.

    ``2 r`` is blind to the π being resolved, so its spread measures how much the tag's phase
    really moves between dwells on different carriers: per link the excess of ``wrap(2 r)**2 / 4``
    over the noise and extension variance, divided by ``(4 pi Δf / c)**2``; the median over the
    links with a carrier step, divided by the median of a χ² with one degree of freedom (0.455).
    ``default`` where the tag has fewer than 5 such links."""
    excess = []
    for _lag, _jq, r, fixed, kdf, ok in links:
        use = ok & (np.abs(kdf) > 1e-3)  # carrier steps above ~24 kHz... in practice every hop
        d2 = np.angle(np.exp(2j * r[use]))
        excess.append(np.maximum(d2**2 / 4.0 - fixed[use], 0.0) / kdf[use] ** 2)
    excess = np.concatenate(excess) if excess else np.zeros(0)
    if len(excess) < 5:
        return default**2
    return float(np.clip(np.median(excess) / 0.455, 0.01, 9.0))


def focus_groups(s: np.ndarray, z: np.ndarray, group: np.ndarray, k2: float, bins: np.ndarray, n_bins: int,
                 rho: tuple[float, float] = (0.3, 5.0), margin: float = 1.0, step: float = 0.05
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Relative π of a tag's groups of pieces from focusing all its reads as one point source.

    A tag is a point: its reads focus (near-field back-projection with the round trip's spherical
    wavefronts, ``|sum_r z_r exp(+j k2 sqrt((s_r - s)**2 + rho**2))|``, as
    :mod:`rfcompass.proximity.methods.nearfield`) best when every group has its true sign. The
    signs are chosen, relative to the group with the most energy, to maximise the image's peak
    over a grid of ``(s, rho)`` (exhaustively up to 8 groups, else one group at a time); the
    *gain* of a group is the peak with its chosen sign over the peak with the other one.

    Parameters
    ----------
    s : ndarray, shape (R,)
        Along-track positions of the tag's reads, metres.
    z : ndarray of complex, shape (R,)
        Samples, each group continuous in itself.
    group : ndarray of int, shape (R,)
        Group of each read, 0..G-1.
    k2 : float
        Round-trip wavenumber ``4 pi f / c``, rad/m.
    bins, n_bins
        Bin of each read along the track (the sweep's), to focus bin sums instead of reads.

    Returns
    -------
    sign : ndarray, shape (G,)
        +1 or -1 per group.
    gain : ndarray, shape (G,)
        Peak ratio of the chosen sign to the other (inf for the reference group).
    """
    n_g = int(group.max()) + 1
    key = group * n_bins + bins
    sums = np.bincount(key, weights=z.real, minlength=n_g * n_bins) + 1j * np.bincount(
        key, weights=z.imag, minlength=n_g * n_bins)
    pos = np.bincount(key, weights=s, minlength=n_g * n_bins) / np.maximum(np.bincount(key, minlength=n_g * n_bins), 1)
    used = np.flatnonzero(sums != 0)
    gs = np.arange(s.min() - margin, s.max() + margin + 1e-9, step)
    gr = np.arange(rho[0], rho[1] + 1e-9, step)
    S_, R_ = np.meshgrid(gs, gr, indexing="ij")
    # the steering in single precision (phases to ~3e-5 rad; numpy's float32 sin and cos are vectorised,
    # an order of magnitude faster than complex128's exp): the images only choose signs and compare
    # peaks against min_focus_gain
    f32 = np.float32
    d = np.sqrt((pos[used].astype(f32)[None, :] - S_.reshape(-1, 1).astype(f32)) ** 2
                + R_.reshape(-1, 1).astype(f32) ** 2)  # (P, B)
    ph = f32(k2) * d
    steer = np.empty(d.shape, np.complex64)
    np.cos(ph, out=steer.real)
    np.sin(ph, out=steer.imag)
    # every group's image in one product: its bins' sums in its own column
    weights = np.zeros((len(used), n_g), np.complex64)
    weights[np.arange(len(used)), used // n_bins] = sums[used]
    images = (steer @ weights).T
    energy = np.bincount(group, weights=np.abs(z) ** 2, minlength=n_g)
    ref = int(np.argmax(energy))
    others = [gi for gi in range(n_g) if gi != ref]
    sign = np.ones(n_g)

    def peak(sg):
        return float(np.max(np.abs(sg @ images)))

    if len(others) <= 7:
        best = -1.0
        for bits in range(1 << len(others)):
            sg = np.ones(n_g)
            for i, gi in enumerate(others):
                if bits >> i & 1:
                    sg[gi] = -1.0
            v = peak(sg)
            if v > best:
                best, sign = v, sg
    else:
        for gi in sorted(others, key=lambda x: -energy[x]):
            alt = sign.copy()
            alt[gi] = -1.0
            if peak(alt) > peak(sign):
                sign = alt
    gain = np.full(n_g, np.inf)
    top = peak(sign)
    for gi in others:
        alt = sign.copy()
        alt[gi] = -alt[gi]
        gain[gi] = top / max(peak(alt), 1e-300)
    return sign, gain


def _best_turns(J: np.ndarray, reach: int) -> np.ndarray:
    """Turns ``t`` (the first piece's 0) maximising ``sum_j sum_lag J[j, lag-1] (-1)**(t_j + t_{j-lag})``.

    Dynamic programming over states = turns of the last ``reach`` pieces (bit ``i``: piece
    ``j - i``); each state has two predecessors, the turn of the piece that drops out."""
    m = len(J)
    n_states = 1 << reach
    states = np.arange(n_states)
    t = states & 1
    pred = np.stack([states >> 1, (states >> 1) | (1 << (reach - 1))])  # (2, S)
    bits = (states[:, None] >> np.arange(reach)[None, :]) & 1  # (S, reach): turn of piece j - lag in state j
    agree = np.where(bits[pred] == t[None, :, None], 1.0, -1.0)  # (2, S, reach)
    score = np.full(n_states, -np.inf)
    score[0] = 0.0
    back = np.zeros((m, n_states), np.int64)
    for j in range(1, m):
        cand = score[pred] + agree @ J[j]  # (2, S)
        k = np.argmax(cand, axis=0)
        back[j] = pred[k, states]
        score = cand[k, states]
    state = int(np.argmax(score))
    out = np.zeros(m, bool)
    for j in range(m - 1, 0, -1):
        out[j] = bool(state & 1)
        state = int(back[j, state])
    return out


def _line_at(x: np.ndarray, y: np.ndarray, x0: float) -> float:
    """Value at ``x0`` of the least-squares line through (x, y); the mean if too few distinct x."""
    if len(x) >= 3 and np.ptp(x) > 1e-6:
        _slope, icpt = np.polyfit(x - x0, y, 1)
        return float(icpt)
    return float(np.mean(y))


class NoTagError(InputError):
    """A pass of which no tag survives (no reads, or none often enough): ``dropped`` says why per tag."""

    def __init__(self, message: str, dropped: dict[str, str] | None = None):
        super().__init__(message)
        self.dropped = dict(dropped or {})


def assemble_sweep(p: Pass, config: SweepConfig | None = None, empty_ok: bool = False) -> Sweep:
    """Group a pass's reads by tag, place them on the track and resample them (see module doc).

    With ``empty_ok`` a pass of which no tag survives gives an *empty* sweep (:func:`empty_sweep`:
    no tags, the track's antenna positions, every tag read in ``dropped`` with why) instead of the
    error: the pass was made, and a scan's consumers need not wait for a sweep that will not come.

    Raises
    ------
    NoTagError
        No read falls inside the odometry, or no tag survives the thresholds (without ``empty_ok``).
    InputError
        The pass itself is unusable (the antenna did not move, NaN, an unknown channel).
    """
    cfg = config or SweepConfig()
    reads, odo = p.reads, p.odometry
    t_lo, t_hi = int(odo.timestamp_us[0]), int(odo.timestamp_us[-1])
    keep = (reads.timestamp_us >= t_lo) & (reads.timestamp_us <= t_hi)
    if cfg.antenna_id is not None:
        keep &= reads.antenna_id == cfg.antenna_id
    reads = reads.select(keep)
    try:
        if len(reads) == 0:
            raise NoTagError(f"pass {p.pass_id}: no read falls inside the reader odometry's time span")
        return build_sweep(reads.epc, reads.timestamp_us, odo.antenna_xyz(reads.timestamp_us),
                           phase_to_rad(reads.phase_raw), reads.rssi_dbm, p.plan.frequency(reads.channel_index),
                           cfg, sweep_id=p.pass_id, frame=odo.frame,
                           track_xyz=odo.antenna_xyz(odo.timestamp_us))
    except NoTagError as exc:
        if not empty_ok:
            raise
        return empty_sweep(p, cfg, exc.dropped)


def empty_sweep(p: Pass, config: SweepConfig | None = None, dropped: dict[str, str] | None = None) -> Sweep:
    """The sweep of a pass that kept no tag: no rows, the ``n_positions`` antenna positions along the
    track the odometry gives (as :func:`build_sweep` bins them), ``dropped`` as given."""
    cfg = config or SweepConfig()
    odo = p.odometry
    track = np.asarray(odo.antenna_xyz(odo.timestamp_us), float)
    m = cfg.n_positions
    _, _, _, antenna = _track_bins(track, m, p.pass_id)
    antenna[:, 2] = track[:, 2].mean()
    ref = float(cfg.reference_hz) if cfg.reference_hz is not None else float(np.mean(p.plan.frequencies_hz))
    return Sweep((), antenna, np.zeros((0, m), complex), ref, sweep_id=p.pass_id, frame=odo.frame,
                 t_start_us=int(odo.timestamp_us[0]), t_end_us=int(odo.timestamp_us[-1]), reads_per_tag=(),
                 dropped=dict(dropped or {}))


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
        raise NoTagError(f"pass {sweep_id}: no reads")
    order = np.argsort(np.asarray(timestamp_us), kind="stable")
    epc, t_us = epc[order], np.asarray(timestamp_us)[order]
    xyz = np.asarray(antenna_xyz, float)[order]
    phase = np.asarray(phase_rad, float)[order]
    amp = 10.0 ** (np.asarray(rssi_dbm, float)[order] / 20.0)
    freq = np.asarray(frequency_hz, float)[order]
    if not (np.all(np.isfinite(xyz)) and np.all(np.isfinite(phase)) and np.all(np.isfinite(amp))):
        raise InputError(f"pass {sweep_id}: NaN in antenna positions, phases or RSSI")
    span = xyz if track_xyz is None else np.asarray(track_xyz, float)
    m = cfg.n_positions
    origin, u, edges, antenna = _track_bins(span, m, sweep_id)
    s_all = (xyz - origin) @ u
    antenna[:, 2] = xyz[:, 2].mean()
    hopping = len(np.unique(freq)) > 1
    if hopping and cfg.stitch == "joint":
        # within a dwell the phase advances at that dwell's carrier: on average, the reads' mean
        ref = float(np.mean(freq))
    else:
        ref = float(cfg.reference_hz) if cfg.reference_hz is not None else float(np.mean(np.unique(freq)))
    bins = np.clip(np.searchsorted(edges, s_all, side="right") - 1, 0, m - 1)
    names, codes = np.unique(epc, return_inverse=True)
    keep = np.ones(len(epc), bool)
    notes: dict[str, str] = {}
    if cfg.pi_ambiguity:
        phase, group, piece = _resolve_ambiguity(codes, s_all, phase, amp, freq, cfg)
        k2 = 4.0 * np.pi * ref / SPEED_OF_LIGHT
        for n in np.unique(codes):
            sel = np.flatnonzero(codes == n)
            g = group[sel]
            if g.max() == 0:
                continue
            # groups whose π continuity could not give: by focusing the tag's reads as one point
            sign, gain = focus_groups(s_all[sel], amp[sel] * np.exp(-1j * phase[sel]), g, k2, bins[sel], m)
            phase[sel[sign[g] < 0]] += np.pi
            out = sel[gain[g] < cfg.min_focus_gain]
            keep[out] = False
            tied = int(np.sum(gain[np.unique(g)] >= cfg.min_focus_gain)) - 1
            notes[str(names[n])] = (
                f"{g.max() + 1} groups of pieces not tied by continuity (fades or too few reads), {tied} tied by "
                f"focusing" + (f"; {len(out)} of {len(sel)} reads ({len(np.unique(piece[out]))} pieces) dropped: "
                               "their π stayed ambiguous (the pass may be too fast for the read rate, "
                               "max_pass_speed)" if len(out) else ""))
    elif hopping and cfg.stitch == "joint":
        phase = stitch_joint(codes, s_all, phase, freq, amp)
    per_tag = hopping and cfg.stitch == "per_tag"
    epcs, rows, counts, dropped = [], [], [], {}
    for n, tag in enumerate(names.tolist()):
        read = np.bincount(bins[codes == n], minlength=m) > 0  # what the reader saw of the tag
        idx = np.flatnonzero((codes == n) & keep)
        if len(idx) < cfg.min_reads:
            dropped[tag] = f"{len(idx)} reads < min_reads {cfg.min_reads}" + (f" ({notes.pop(tag)})" if tag in notes
                                                                               else "")
            continue
        if read.mean() < cfg.min_coverage:
            dropped[tag] = f"covers {read.mean():.0%} of the track < min_coverage {cfg.min_coverage:.0%}"
            notes.pop(tag, None)
            continue
        b = bins[idx]
        filled = np.bincount(b, minlength=m) > 0
        if per_tag:
            ph = stitch_phase(phase[idx], s_all[idx], freq[idx], ref, cfg.stitch_window,
                              unit=piece[idx] if cfg.pi_ambiguity else None)
        else:
            ph = phase[idx]
        row = _resample(amp[idx] * np.exp(-1j * ph), b, m, filled)
        rows.append(row)
        epcs.append(tag)
        counts.append(len(idx))
    if not epcs:
        raise NoTagError(f"pass {sweep_id}: no tag was read often enough ({dropped})", dropped)
    return Sweep(tuple(epcs), antenna, np.vstack(rows), ref, sweep_id=sweep_id, frame=frame,
                 t_start_us=int(t_us[0]), t_end_us=int(t_us[-1]), reads_per_tag=tuple(counts), dropped=dropped,
                 notes=notes)


def _track_bins(span: np.ndarray, m: int, sweep_id: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The pass's straight axis and its ``m`` common antenna positions: (origin, unit direction,
    the ``m + 1`` bin edges along it, the bins' centres (m, 3), their height still to be set).
    :class:`InputError` when the antenna did not move."""
    origin, u = track_axis(span)
    s_span = (span - origin) @ u
    s_lo, s_hi = float(s_span.min()), float(s_span.max())
    if s_hi - s_lo < 1e-3:
        raise InputError(f"pass {sweep_id}: the antenna did not move (track shorter than 1 mm)")
    edges = np.linspace(s_lo, s_hi, m + 1)
    centres = 0.5 * (edges[:-1] + edges[1:])
    return origin, u, edges, origin[None, :] + centres[:, None] * u[None, :]


def _resolve_ambiguity(codes: np.ndarray, s: np.ndarray, phase: np.ndarray, amp: np.ndarray, freq: np.ndarray,
                       cfg: SweepConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps 3–5 of the module doc: (phase, group, piece) per read, reads in time order.

    With hopping and ``stitch="per_tag"`` the pieces are left for :func:`stitch_phase` to tie
    (all in group 0)."""
    wavelength = SPEED_OF_LIGHT / float(freq.max())
    max_gap = cfg.max_read_gap if cfg.max_read_gap is not None else wavelength / 8.0
    max_slope = 4.0 * np.pi / wavelength
    dwell = dwell_index(freq)
    piece = pieces(codes, s, dwell, max_gap, wavelength / 16.0)
    if dwell[-1] > 0 and cfg.stitch == "joint":
        phase = stitch_joint(codes, s, phase, freq, amp, harmonic=2)
    fit = fit_pieces(phase, amp, s, piece, max_slope)
    phase = phase + np.pi * resolve_pieces(phase, s, piece, fit)
    if dwell[-1] > 0 and cfg.stitch == "per_tag":
        return phase, np.zeros(len(phase), int), piece
    n_p = int(piece.max()) + 1
    ptag = np.zeros(n_p, int)
    ptag[piece] = codes
    pfreq = np.zeros(n_p)
    pfreq[piece] = freq
    n0 = noise_power(amp * np.exp(-1j * phase), s, piece, fit)
    turn, pgroup = tie_pieces(ptag, fit, pfreq, n0, cfg.max_bridge, max_slope)
    return phase + np.pi * turn[piece], pgroup[piece], piece


def _resample(z: np.ndarray, b: np.ndarray, m: int, filled: np.ndarray) -> np.ndarray:
    """Mean complex sample per bin (M,); 0 in the bins without a read (``~filled``)."""
    sums = np.bincount(b, weights=z.real, minlength=m) + 1j * np.bincount(b, weights=z.imag, minlength=m)
    n = np.bincount(b, minlength=m)
    out = np.zeros(m, complex)
    out[filled] = sums[filled] / n[filled]
    return out
