"""Multi-track relative positioning: the robot's own tags place each pass, every other tag is
focused over all passes at once in the robot frame, proximity = distance in metres.

One straight pass measures where a tag is *along* the track well (the phase slope, i.e. the
bearing) and its distance from the track hardly at all (wavefront curvature, which multipath
distorts first). Passes along tracks of other headings measure other components, so a tag is
located in 2-D where the bearings from all passes agree. That needs each pass's pose in a common
frame, which the reader robot's odometry (its own frame per pass) does not give. The robot's
base tags give it: their positions in the robot frame are known exactly (catalog), so each
pass is *calibrated* by finding the track pose (heading, origin) at which the reference tags
focus best:

1. **calibration** (per pass) — near-field back-projection images ``I_j(s, rho)`` of every
   reference tag in the track's own half-plane (along-track ``s``, distance from the track line
   ``rho``), then for every heading (2° steps) the reference layout is slid over the images
   (a shifted sum, the coarse 3-D search), and the best few poses are refined by Nelder–Mead on
   the exact objective: the mean coherence ``|sum_m z_jm exp(+j 2k d_jm)| / sum_m |z_jm|`` of
   the references at their known positions (``d_jm`` the exact antenna–tag distance: spherical
   waves, antenna and tag heights). The side of the track the robot is on is a property of the
   scan plan (``side``; the world's passes keep the manipulator on the antenna's left), because
   the layout of the base tags is mirror-symmetric and a straight track cannot tell a layout
   from its mirror image through range alone;
2. **location** (per unknown tag: part tags, and hand tags whose pose the proximity does not
   know) — the sum over passes of the same coherence at a candidate position ``p`` in the robot
   frame, first on a grid (finer near the robot, coarser far away), then refined by Nelder–Mead.
   Each pass contributes a ray-like ridge along its bearing; the ridges cross at the tag. A pass
   whose multipath garbles the tag focuses it poorly and so weighs less in the sum;
3. **proximity** — the Euclidean distance between the located tag and each robot tag (known
   references at their catalog positions). With one pass only the along-track component is
   measured: the distance is ``hypot(along-track separation, range_floor)``, as ``phase_along``.

The per-tag and per-channel phase offsets do not matter (magnitudes only); where the reader
robot really drove (its odometry frame is its own) is what the calibration finds. The odometry's
distance scale error is not in the pose model: it biases a pass's range by about twice the
error (4 cm at 2 m for 1 %) and the bearings hardly. Hopping sweeps work as they come (phases
stitched when the sweep is assembled, :func:`rfcompass.tag_sensing.sweep.stitch_joint`).
Memory is bounded: the grids are at most a few 10^4 points and are focused in chunks.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ...core import parallel
from ...core.errors import InputError
from ...tag_sensing.sweep import Sweep
from .. import _focus
from ..profiles import SPEED_OF_LIGHT, along_track


@dataclass(frozen=True)
class TrackPose:
    """A pass's track in the robot frame, found by calibration.

    Attributes
    ----------
    heading : float
        Direction of travel in the robot frame, radians.
    origin : tuple of 2 float
        Antenna position at along-track coordinate 0 (the middle of the pass), robot frame, metres.
    score : float
        Mean coherence (0–1) of the reference tags focused at their known positions with this pose.
    n_references : int
        Reference tags used.
    """

    heading: float
    origin: tuple[float, float]
    score: float
    n_references: int

    def antenna_xy(self, s: np.ndarray) -> np.ndarray:
        """Antenna positions (M, 2) in the robot frame for along-track coordinates ``s`` (M,)."""
        u = np.array([math.cos(self.heading), math.sin(self.heading)])
        return np.asarray(self.origin)[None, :] + np.asarray(s)[:, None] * u[None, :]


@lru_cache(maxsize=1)
def _default_references() -> dict[str, tuple[float, float]]:
    from ...catalog.model import default_catalog

    cat = default_catalog()
    return {t.epc: t.xy for r in cat.robots.values() for t in r.tags if t.body == "base"}


def default_references() -> dict[str, tuple[float, float]]:
    """Base tags of every robot in the shipped catalog: EPC → (x, y) in that robot's base frame, m."""
    return dict(_default_references())


def footprint_keep_out(footprint: Sequence[float]) -> tuple[float, float, float, float]:
    """``keep_out`` of a robot base's ``(length, width)`` (metres), centred on its frame."""
    length, width = (float(v) for v in footprint)
    return (-0.5 * length, 0.5 * length, -0.5 * width, 0.5 * width)


@lru_cache(maxsize=1)
def _catalog_keep_outs() -> tuple[tuple[frozenset, tuple[float, float, float, float]], ...]:
    from ...catalog.model import default_catalog

    return tuple((frozenset(t.epc for t in r.tags), footprint_keep_out(r.footprint))
                 for r in default_catalog().robots.values())


def catalog_keep_out(robot_tags: Sequence[str]) -> tuple[float, float, float, float] | None:
    """``keep_out`` of the shipped catalog's robot that carries any of ``robot_tags``; None if none does."""
    tags = set(robot_tags)
    return next((k for epcs, k in _catalog_keep_outs() if tags & epcs), None)


def robot_references(robot, hand2base=None) -> dict[str, tuple[float, float]]:
    """Reference positions of a catalog robot's tags: EPC → (x, y) in its base frame, metres.

    Parameters
    ----------
    robot : rfcompass.catalog.model.Robot
    hand2base : Rigid2, optional
        Where the hand is (the arm's own state). Given, the hand tags are references too — the
        nearest ones to a part being picked, which is what makes them worth it; without it only
        the base tags are.
    """
    pos = robot.tag_positions(hand2base)
    return {t.epc: tuple(float(v) for v in pos[t.id]) for t in robot.tags
            if t.body == "base" or (hand2base is not None and t.body == "hand")}


class _Pass:
    """What focusing needs of one sweep: along-track coordinates, samples, wavenumber, height offset.

    ``coarse`` holds the same pass with pairs of neighbouring positions averaged (half the
    samples, float32) for the grid searches; the refinements use the full samples.
    """

    def __init__(self, sweep: Sweep, tag_height: float, coarse: bool = True):
        self.sweep = sweep
        self.s = along_track(sweep.antenna_xyz)
        self.dz2 = (float(np.mean(sweep.antenna_xyz[:, 2])) - tag_height) ** 2
        self.k2 = 2.0 * 2.0 * np.pi * sweep.frequency_hz / SPEED_OF_LIGHT  # round trip
        self.z = sweep.iq
        self.norm = np.maximum(np.abs(self.z).sum(axis=1), 1e-300)
        self._rows_cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
        self.coarse = None
        wavelength = SPEED_OF_LIGHT / sweep.frequency_hz
        if coarse and len(self.s) >= 8 and np.ptp(self.s) / (len(self.s) - 1) <= wavelength / 16:
            # positions <= lambda/16 apart (200 on a 1.2 m track: 6 mm): the round-trip phase steps
            # by <= pi/4 between them, so averaging pairs keeps > 0.9 of the coherence up to endfire
            m = len(self.s) // 2 * 2
            c = _Pass.__new__(_Pass)
            c.sweep, c.dz2, c.k2, c.coarse, c._rows_cache = sweep, self.dz2, self.k2, None, {}
            c.s = 0.5 * (self.s[0:m:2] + self.s[1:m:2])
            c.z = (0.5 * (self.z[:, 0:m:2] + self.z[:, 1:m:2])).astype(np.complex64)
            c.norm = np.maximum(np.abs(c.z).sum(axis=1), 1e-30).astype(np.float64)
            self.coarse = c

    def rows(self, epcs: Sequence[str]) -> np.ndarray:
        return np.array([self.sweep.index(e) for e in epcs], dtype=int)

    def coherence(self, ant_xy: np.ndarray, points: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Coherence of tags ``rows`` focused at ``points`` (P, 2), antenna at ``ant_xy`` (M, 2) → (P, R).

        A coarse pass (single precision) is focused by the compiled ``_focus.coherence_grid``; a
        pass in double precision, and :meth:`coherence_reference`, in numpy."""
        if self.z.dtype != np.complex64:
            return self.coherence_reference(ant_xy, points, rows)
        z = self.z[rows]
        out = np.empty((len(points), len(rows)), np.float32)
        _focus.coherence_grid(np.ascontiguousarray(ant_xy, np.float32), np.ascontiguousarray(points, np.float32),
                              np.ascontiguousarray(z.real), np.ascontiguousarray(z.imag), np.float32(self.k2),
                              np.float32(self.dz2), out)
        return out / self.norm[rows][None, :]

    def coherence_reference(self, ant_xy: np.ndarray, points: np.ndarray, rows: np.ndarray,
                            chunk: int = 4096) -> np.ndarray:
        """:meth:`coherence` in numpy, in the pass's precision."""
        real = np.float32 if self.z.dtype == np.complex64 else np.float64
        zt = self.z[rows].T
        zr, zi = np.ascontiguousarray(zt.real), np.ascontiguousarray(zt.imag)
        ax, ay = ant_xy[None, :, 0].astype(real), ant_xy[None, :, 1].astype(real)
        out = np.empty((len(points), len(rows)))
        for lo in range(0, len(points), chunk):  # bounded memory: chunk x M steering terms at a time
            p = points[lo:lo + chunk].astype(real)
            d = np.sqrt((p[:, None, 0] - ax) ** 2 + (p[:, None, 1] - ay) ** 2 + real(self.dz2))
            ph = real(self.k2) * d
            c, s = np.cos(ph), np.sin(ph)  # cmatmul(cos + 1j sin, zt), the steering never made complex
            out[lo:lo + chunk] = np.abs((c @ zr - s @ zi) + 1j * (c @ zi + s @ zr))
        return out / self.norm[rows][None, :]

    def coherence_at(self, ant_xy: np.ndarray, points: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Coherence of tag ``rows[i]`` at ``points[i]`` only → (R,) (compiled: ``_focus.pyx``)."""
        got = self._rows(rows)
        out = np.empty(len(rows))
        _focus.coherence_at(np.ascontiguousarray(ant_xy, float), np.ascontiguousarray(points, float), got[0], got[1],
                            float(self.k2), float(self.dz2), out)
        return out

    def pose_coherence(self, x: np.ndarray, points: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """:meth:`coherence_at` with the antenna along this pass at the track pose ``x`` (heading,
        origin x, origin y): ``origin + s (cos, sin)(heading)``, as :meth:`TrackPose.antenna_xy`."""
        got = self._rows(rows)
        out = np.empty(len(rows))
        _focus.pose_coherence(float(x[0]), float(x[1]), float(x[2]), np.ascontiguousarray(self.s, float),
                              np.ascontiguousarray(points, float), got[0], got[1], float(self.k2), float(self.dz2), out)
        return out

    def _rows(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = rows.tobytes()
        got = self._rows_cache.get(key)
        if got is None:  # the refinements ask for the same rows hundreds of times
            got = self._rows_cache[key] = (np.ascontiguousarray(self.z[rows], complex),
                                           np.ascontiguousarray(self.norm[rows], float))
        return got

    def coherence_at_reference(self, ant_xy: np.ndarray, points: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """:meth:`coherence_at` in numpy (its reference)."""
        d = np.sqrt(((points[:, None, :] - ant_xy[None, :, :]) ** 2).sum(axis=2) + self.dz2)  # (R, M)
        return np.abs((np.exp(1j * self.k2 * d) * self.z[rows]).sum(axis=1)) / self.norm[rows]


def _amplitudes(sweep: Sweep, epcs: Sequence[str]) -> dict[str, float]:
    """The median read amplitude over a sweep of each of ``epcs`` it read (unread positions left out)."""
    out = {}
    for e in epcs:
        if e in sweep.epcs:
            row = np.abs(sweep.iq[sweep.index(e)])
            read = row[np.isfinite(row) & (row > 0)]
            if len(read):
                out[e] = float(np.median(read))
    return out


def _lever(points: np.ndarray, refs_xy: np.ndarray) -> np.ndarray:
    """Distance (P,) of each of ``points`` (P, 2) from the nearest of ``refs_xy`` (M, 2); 0 without any."""
    if not len(refs_xy):
        return np.zeros(len(points))
    return np.min(np.linalg.norm(points[:, None, :] - refs_xy[None, :, :], axis=2), axis=1)


def _mean_line(headings: Sequence[float]) -> float:
    """Mean direction (radians) of the track lines of ``headings`` (doubled angles: a line and its
    reverse are one)."""
    h = np.asarray(headings, float)
    return 0.5 * math.atan2(np.sin(2 * h).sum(), np.cos(2 * h).sum())


def _spread(headings: Sequence[float]) -> float:
    """Largest angle (radians, 0 to pi/2) between the track lines of ``headings``."""
    return max((abs(math.remainder(a - b, math.pi)) for a in headings for b in headings), default=0.0)


def _pose_xy(theta: float, sigma: float, r: float, side: float) -> np.ndarray:
    """Track origin in the robot frame from the robot origin's track coordinates (sigma, r)."""
    u = np.array([math.cos(theta), math.sin(theta)])
    n = np.array([-u[1], u[0]])  # left of travel
    return -sigma * u - side * r * n


@dataclass
class MultiTrack:
    """Calibrate every pass on the robot's reference tags, locate the other tags over all passes.

    Parameters
    ----------
    references : mapping EPC → (x, y), optional
        Tags whose positions in the robot frame are known (metres); default: the base tags of
        the shipped catalog's robots (:func:`default_references`). Only those among the robot
        tags of a call and read in a pass are used; a pass needs at least 3.
    side : {"left", "right", "either"}
        Side of the direction of travel the robot is on during a pass (a property of the scan
        plan); ``either`` tries both and keeps the better-focusing pose.
    tag_height : float
        Height of the tags above the floor, metres (the antenna's comes with the sweep).
    search_radius : float
        Tags are searched up to this distance from the references' centre, metres.
    step : float
        Grid step near the robot (within ``near_radius``), metres; beyond it the step grows with
        distance (``far_step_ratio`` × distance), as the along-track resolution does.
    near_radius, far_step_ratio : float
    heading_step : float
        Heading step of the coarse calibration search, radians.
    calibration_range : float
        The references are searched up to this distance from the track line, metres.
    range_floor : float
        One pass only: the unseen range separation taken as this (see ``phase_along``), metres.
    candidates : int
        Best poses of the coarse calibration search (10° of heading apart) refined.
    reference_floor : float
        After the calibration, references whose coherence at the pose found is below this
        (0–1) are left out and the pose is refined again on the others (at least 3 kept).
    pass_floor : float
        A tag's passes in which it focuses, at the position the passes found, with a coherence
        below this fraction (0–1) of its best pass's, or below ``focus_floor`` (0–1), are left out
        of its location; a tag whose remaining passes do not
        cross (within ``min_heading_spread``) while the scan's do is not located (left out of
        :meth:`locate`'s positions, :attr:`left_out` says why).
    focus_floor : float
        See ``pass_floor``.
    keep_out : (x_min, x_max, y_min, y_max), optional
        A rectangle of the robot frame (metres) where no unknown tag can be — the robot's own
        footprint, as the proximity service sets it from the catalog: a part lies beside the base,
        never under it. The grid's candidates inside it are not taken, and a refinement that
        ends inside it keeps its start (the robot's metal reflects a tag's signal from there, a
        ghost that can focus better than the tag itself).
    ghost_db, ghost_lever, ghost_hand : float
        A tag placed within ``ghost_lever`` of a reference, but more than ``ghost_hand`` from every
        hand reference, whose reads are more than ``-ghost_db`` dB weaker (median over its passes of
        its median amplitude against the references' median in the same pass) answers like a tag
        far away: the focus is a **ghost** of it, its reply reflected by the robot's metal and
        arriving as from a source on the robot. It is located again over the grid beyond
        ``ghost_lever`` of the references (:attr:`ghosts` says which, and where the ghost was);
        ``ghost_db`` None turns the test off. Near the hand's tags (``hand_tags``: their EPCs among
        the references, as the proximity service sets them from the catalog while the hand is placed
        away from its rest pose) it is not made: a part tag under the gripper is detuned, weak and
        truly there — within 0.3 m, the part's half-length and the hand's error (0.15 m left one
        in 36 fine scans of tuning scenes out as a ghost, 23 cm from the hand's tags). Fitted on
        cached tuning scans, docs/sensing.md §5.7.
    one_sided, one_sided_floor, one_sided_along : float
        A tag whose good passes do not cross while the scan's do (read from one side only: the
        others' in the dipole's null, the body's shadow, out of range) is placed all the same where
        those passes focus it, for a direction to drive in. Across their track line — its range —
        its σ is ``one_sided`` times its distance ``d`` from the nearest reference, at least
        ``one_sided_floor`` metres; along it ``one_sided_along · spread_range · d`` (each plus
        ``spread_two_passes``). :attr:`from_one_side` says which and why. Robot tags so placed are
        left out of the distances (they have no covariance on the wire). ``one_sided`` None leaves
        such tags out (:attr:`left_out`), and so is a tag so placed within ``ghost_lever`` of a
        reference (a ghost of the robot's metal) or by fewer than ``one_sided_passes`` good
        passes: one pass alone hardly tells which side of its line a tag is on (a tag beyond the
        reader robot can focus on the robot's side of the pass).
        On 170 cached scans of tuning scenes (docs/sensing.md §5.8) 86 such fixes beyond 0.5 m of
        the robot's tags, 85 of them from one pass: 0.53 m off (median), 28 % more than 2 m;
        the 7 within 0.5 m were all 1–3.6 m off.
    one_pass_bearing : float, optional
        When a scan places no object tag otherwise (:meth:`joint`), a tag focused well by one pass
        only (beyond ``ghost_lever`` of the references) is placed where that pass focuses it, for a
        bearing to drive by: its covariance σ ``r · tan(one_pass_bearing)`` across the bearing from
        the robot (``r`` its distance) and the one-sided range σ along it. One pass hardly tells the
        range (on the cached tuning scans: 0.81 m off, median of 91; 27 % over 2 m) but the bearing
        from the robot to the focus is 13° off (median; p75 41°, docs/sensing.md §5.9). None (the
        default) leaves such tags out; the proximity service's ``one_pass_bearing_deg`` sets it
        while the hand is at rest (off by default: through the services it cost more than it gave).
        Whatever this setting, :attr:`one_pass_focus` keeps for each such tag the antenna's place
        on that pass nearest its focus (robot frame): the proximity service sends a part's as the
        ``one_pass`` of a scan that placed none of its tags, a direction for the planner to search
        in, never a fix. On 55 such tags of two- and four-pass coarse scans of tuning scenes
        of the three rooms (``tools/one_pass_bearing.py``, docs/sensing.md §5.10) the bearing from
        the robot to that place was 12° off the part's (median; p75 36°), to the focus itself 32°
        (p75 83°; 81° median in the large hall: a part beyond the pass, behind the antenna that
        looks at the robot, can focus on the robot's side of it).
    local_length : float
        Given (metres, > 0), each unknown tag is located again with every pass's pose refined
        on its references weighted by ``exp(-(distance to the tag / local_length)**2 / 2)``.
    min_heading_spread : float
        Passes whose track lines all lie within this angle of each other (radians; parallel or
        antiparallel passes, or one pass) see only the along-track component: with ``parallel``
        ``along`` the distances follow the one-pass rule along their mean direction (a proximity
        for comparisons, no covariance, no location); with ``one_sided`` each tag is placed as a
        tag read from one side (``one_sided``: at least ``one_sided_passes`` good passes, not
        beside the robot's tags, the one-sided covariance; else left out) and the distances are
        Euclidean — what the proximity service sets, as the localization's task fusion takes the
        distances for metres and, without a covariance, as good to ``fix_sigma`` (2 cm): each pass
        of the first coarse scans of tuning scenes alone placed the part's tags 0.97 m off (median
        of 23; 35 % over 2 m, docs/sensing.md §5.9), and a fetch drove 1.5 m the wrong way on an
        estimate that claimed 1.7 cm.
    parallel : {"along", "one_sided"}
        See ``min_heading_spread``.
    spread_scale, spread_floor, spread_two_passes, spread_range : float
        The covariance of a located tag (:attr:`spread`): ``spread_scale**2`` times the jackknife
        covariance over its passes (the tag located again without each pass in turn, where the
        others still cross) plus ``spread_floor**2`` per axis (metres). A tag located by two
        crossing passes only has no jackknife: ``spread_two_passes`` per axis. Either way
        ``(spread_range * d)**2`` per axis is added, ``d`` the tag's distance from the nearest
        reference: the passes are calibrated on the references, and away from them an error of
        the calibration's heading or a ghost of the multipath grows with the lever arm (the
        jackknife, over few passes that share their multipath, does not see it; fitted on
        tuning scenes, docs/sensing.md §5.7). The others are
        fitted on tuning scenes (seeds 101–108, docs/sensing.md §5.5) with the localization's
        ``tag_share`` so that the part's estimate covers its error at the Gaussian rates: the
        jackknife's scale follows the error's from the ideal world (0.7 cm) to the realistic one
        (5 cm), scene by scene hardly, and the realistic errors have heavier tails.
    """

    references: Mapping[str, Sequence[float]] | None = None
    side: str = "left"
    tag_height: float = 0.1
    search_radius: float = 8.0
    step: float = 0.04
    near_radius: float = 2.0
    far_step_ratio: float = 0.03
    heading_step: float = math.radians(2.0)
    calibration_range: float = 5.0
    range_floor: float = 0.1
    min_heading_spread: float = math.radians(20.0)
    parallel: str = "along"
    reference_floor: float = 0.5
    candidates: int = 3
    pass_floor: float = 0.6
    focus_floor: float = 0.5
    local_length: float = 0.0
    keep_out: tuple[float, float, float, float] | None = None
    ghost_db: float | None = -6.5
    ghost_lever: float = 0.5
    ghost_hand: float = 0.3
    hand_tags: tuple[str, ...] = ()
    spread_scale: float = 2.6
    spread_floor: float = 0.003
    spread_two_passes: float = 0.05
    spread_range: float = 0.15
    one_sided: float | None = 0.5
    one_sided_floor: float = 1.0
    one_sided_along: float = 1.5
    one_sided_passes: int = 2
    one_pass_bearing: float | None = None
    name: str = "multitrack"
    partial_sweeps = True  # a tag may be missing from some of the sweeps (proximity_matrix)

    def __post_init__(self):
        if self.side not in ("left", "right", "either"):
            raise ValueError(f"side is 'left', 'right' or 'either', not {self.side!r}")
        if not (self.step > 0 and self.search_radius > 0 and self.heading_step > 0 and self.far_step_ratio > 0):
            raise ValueError("step, search_radius, heading_step and far_step_ratio must be positive")
        if self.keep_out is not None:
            k = tuple(float(v) for v in self.keep_out)
            if len(k) != 4 or not all(math.isfinite(v) for v in k) or k[0] >= k[1] or k[2] >= k[3]:
                raise ValueError(f"keep_out is (x_min, x_max, y_min, y_max) with min < max, not {self.keep_out!r}")
            object.__setattr__(self, "keep_out", k)
        if self.one_sided is not None and not (math.isfinite(self.one_sided) and self.one_sided >= 0):
            raise ValueError(f"one_sided is a share >= 0 of the lever arm, or None; not {self.one_sided}")
        if not (isinstance(self.one_sided_passes, int) and self.one_sided_passes >= 1):
            raise ValueError(f"one_sided_passes is a count >= 1, not {self.one_sided_passes!r}")
        for name in ("one_sided_floor", "one_sided_along"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be >= 0, not {getattr(self, name)}")
        if self.one_pass_bearing is not None and not 0 < self.one_pass_bearing < 0.5 * math.pi:
            raise ValueError(f"one_pass_bearing is an angle in (0, pi/2) radians or None, not {self.one_pass_bearing}")
        if self.parallel not in ("along", "one_sided"):
            raise ValueError(f"parallel is 'along' or 'one_sided', not {self.parallel!r}")
        if not 0 <= self.min_heading_spread < 0.5 * math.pi:
            raise ValueError(f"min_heading_spread is an angle in [0, pi/2) radians, not {self.min_heading_spread}")

    # -- calibration -----------------------------------------------------------------------
    def calibrate(self, sweep: Sweep, references: Mapping[str, Sequence[float]]) -> TrackPose:
        """The track pose of ``sweep`` in the robot frame from the reference tags it read.

        Raises
        ------
        InputError
            Fewer than 3 reference tags in the sweep.
        """
        return self._calibrate(_Pass(sweep, self.tag_height), references)

    def _calibrate(self, ps: _Pass, references: Mapping[str, Sequence[float]]) -> TrackPose:
        refs = [e for e in ps.sweep.epcs if e in references]
        if len(refs) < 3:
            raise InputError(
                f"sweep {ps.sweep.sweep_id} read {len(refs)} reference tag(s) of the robot "
                f"({', '.join(refs) or 'none'}; {len(references)} known); calibrating a pass needs at least 3: "
                "list the robot's tags among the robot tags with their positions as references "
                "(robot_references(robot, hand2base)), or drive the track closer so that more of them are read")
        rows = ps.rows(refs)
        q = np.array([references[e] for e in refs], dtype=float)
        q_c = q.mean(axis=0)
        q0 = q - q_c  # layout about its centre
        g = self.step
        span = float(np.max(np.linalg.norm(q0, axis=1))) + 2 * g
        gs = np.arange(ps.s.min() - 2.0, ps.s.max() + 2.0 + 1e-9, g)
        gr = np.arange(0.2, self.calibration_range + 1e-9, g)
        S, R = np.meshgrid(gs, gr, indexing="ij")
        cp = ps.coarse or ps
        ant = np.column_stack([cp.s, np.zeros_like(cp.s)])
        img = cp.coherence(ant, np.column_stack([S.ravel(), R.ravel()]), rows).T.reshape(len(rows), len(gs), len(gr))
        pad = math.ceil(span / g) + 1
        img = np.ascontiguousarray(np.pad(img, ((0, 0), (pad, pad), (pad, pad))), np.float32)
        sides = {"left": (1.0,), "right": (-1.0,), "either": (1.0, -1.0)}[self.side]
        cands = []
        thetas = np.arange(-math.pi, math.pi, self.heading_step)
        cos, sin = np.cos(thetas), np.sin(thetas)
        along = np.column_stack([cos, sin]) @ q0.T  # (heading, reference): the layout along the track
        across = np.column_stack([-sin, cos]) @ q0.T  # and to its left
        for side in sides:
            # the layout's cells summed at every shift, the best kept, every heading (compiled)
            a = np.ascontiguousarray(np.rint(along / g), np.int64)
            b = np.ascontiguousarray(np.rint(side * across / g), np.int64)
            best_i, top = np.empty(len(thetas), np.int64), np.empty(len(thetas), np.float32)
            _focus.best_shifts(img, a, b, pad, len(gs), len(gr), best_i, top)
            for theta, i, t in zip(thetas, best_i.tolist(), top.tolist(), strict=True):
                cands.append((t / len(rows), float(theta), gs[i // len(gr)], gr[i % len(gr)], side))
        cands.sort(key=lambda c: -c[0])
        best = None
        tried: list[tuple[float, float]] = []
        for _, theta, sigma, r, side in cands:
            if any(abs(math.remainder(theta - t, 2 * math.pi)) < math.radians(10) and sd == side for t, sd in tried):
                continue
            tried.append((theta, side))
            # the grid found the layout centre at (sigma, r); the pose is of the robot frame
            o = _pose_xy(theta, sigma, r, side) + q_c
            pose = self._refine_pose(ps, rows, q, np.array([theta, o[0], o[1]]))
            if best is None or pose.score > best.score:
                best = pose
            if len(tried) >= self.candidates:
                break
        if self.reference_floor > 0:
            # references that focus poorly at the best pose (a garbled sweep: the dipole's null,
            # the body's shadow, multipath off the chassis) pull it: refine again without them
            x = np.array([best.heading, *best.origin])
            c = ps.coherence_at(best.antenna_xy(ps.s), q, rows)
            keep = c >= self.reference_floor
            if keep.sum() < 3:
                keep = c >= np.sort(c)[-3]
            if not keep.all():
                best = self._refine_pose(ps, rows[keep], q[keep], x)
        return best

    def _refine_pose(self, ps: _Pass, rows: np.ndarray, q: np.ndarray, x0: np.ndarray,
                     weights: np.ndarray | None = None, reference: bool = False) -> TrackPose:
        """The track pose (heading, origin) that focuses the references ``q`` (rows ``rows``) best,
        weighted: Nelder–Mead from the simplex ``x0``, ``x0 + step e_k``, xatol 1e-4, fatol 1e-6, at
        most 600 iterations. Compiled (``_focus.refine_pose``: scipy's method step for step);
        ``reference`` runs it through ``scipy.optimize.minimize``."""
        w = np.full(len(rows), 1.0 / len(rows)) if weights is None else np.asarray(weights) / np.sum(weights)
        w = np.ascontiguousarray(w, float)
        q = np.ascontiguousarray(q, float)

        def neg(x):
            return -float(ps.pose_coherence(x, q, rows) @ w)

        if reference:
            from scipy.optimize import minimize  # the reference only: scipy costs 0.4 s of start-up

            res = minimize(neg, x0, method="Nelder-Mead",
                           options={"xatol": 1e-4, "fatol": 1e-6, "maxiter": 600,
                                    "initial_simplex": x0 + np.vstack([np.zeros(3), self.step * np.eye(3)])})
            xr = res.x
        else:
            z, norm = ps._rows(rows)
            xr = np.empty(3)
            _focus.refine_pose(np.ascontiguousarray(x0, float), float(self.step), np.ascontiguousarray(ps.s, float),
                               q, z, norm, w, float(ps.k2), float(ps.dz2), 1e-4, 1e-6, 600, xr)
        f0, fr = neg(x0), neg(xr)
        x, fx = (xr, fr) if fr <= f0 else (x0, f0)
        return TrackPose(float(math.remainder(x[0], 2 * math.pi)), (float(x[1]), float(x[2])), -fx, len(rows))

    # -- location --------------------------------------------------------------------------
    def search_grid(self, centre: np.ndarray) -> np.ndarray:
        """Candidate positions (P, 2): a square grid of ``step`` within ``near_radius`` of
        ``centre``, rings beyond it with radial and tangential steps ``far_step_ratio × r``."""
        g = self.step
        r0 = min(self.near_radius, self.search_radius)
        ax = np.arange(-r0, r0 + 1e-9, g)
        X, Y = np.meshgrid(ax, ax, indexing="ij")
        inner = np.column_stack([X.ravel(), Y.ravel()])
        pts = [inner[np.hypot(inner[:, 0], inner[:, 1]) <= r0]]
        r = r0
        while True:
            r += max(g, self.far_step_ratio * r)
            if r > self.search_radius:
                break
            n = max(8, math.ceil(2 * math.pi * r / max(g, self.far_step_ratio * r)))
            a = np.arange(n) * 2 * math.pi / n
            pts.append(np.column_stack([r * np.cos(a), r * np.sin(a)]))
        return np.vstack(pts) + np.asarray(centre)[None, :]

    def locate(self, sweeps: Sweep | Sequence[Sweep], epcs: Sequence[str],
               references: Mapping[str, Sequence[float]] | None = None
               ) -> tuple[dict[str, np.ndarray], list[TrackPose | None]]:
        """Positions (robot frame, metres) of ``epcs`` and the calibrated pose of every pass.

        Tags in ``references`` are returned at their known positions. An unknown tag is located
        over the calibrated passes that read it (a tag powered over part of the scan only, as the
        dipole's null or the body's shadow leave it, still counts where it was read). A pass
        that read fewer than 3 references has no pose (``None``) and is left out.

        Raises
        ------
        InputError
            No pass could be calibrated, or a tag is in no calibrated pass.
        """
        sweeps = [sweeps] if isinstance(sweeps, Sweep) else list(sweeps)
        self.left_out: dict[str, str] = {}
        self.spread: dict[str, np.ndarray] = {}
        self.ghosts: dict[str, np.ndarray] = {}
        self.from_one_side: dict[str, str] = {}
        self.one_pass: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.one_pass_focus: dict[str, np.ndarray] = {}
        refs = self._references(references)
        passes = [_Pass(sw, self.tag_height) for sw in sweeps]
        poses: list[TrackPose | None] = []
        why = []
        def calibrated(ps):
            try:
                return self._calibrate(ps, refs)
            except InputError as exc:  # this pass has no pose; the others may
                return exc

        for got in parallel.each(calibrated, passes):  # side by side: the kernels release the GIL
            poses.append(None if isinstance(got, InputError) else got)
            if isinstance(got, InputError):
                why.append(str(got))
        if all(p is None for p in poses):
            raise InputError("; ".join(why))
        out = {e: np.asarray(refs[e], float) for e in epcs if e in refs}
        unknown = [e for e in epcs if e not in refs]
        if not unknown:
            return out, poses
        cal = [(ps, pose) for ps, pose in zip(passes, poses, strict=True) if pose is not None]
        for e in unknown:
            if not any(e in ps.sweep.epcs for ps, _ in cal):
                raise InputError(f"tag {e} is in no calibrated sweep of "
                                 f"{', '.join(ps.sweep.sweep_id for ps in passes)}")
        seen = [e for e in refs if any(e in ps.sweep.epcs for ps, _ in cal)]
        centre = np.mean([refs[e] for e in seen] or [[0.0, 0.0]], axis=0)
        seen_xy = np.array([refs[e] for e in seen], float).reshape(-1, 2)
        grid = self.search_grid(centre)
        total = np.zeros((len(grid), len(unknown)))

        def image(item):
            ps, pose = item
            cols = [i for i, e in enumerate(unknown) if e in ps.sweep.epcs]
            cp = ps.coarse or ps
            return cols, cp.coherence(pose.antenna_xy(cp.s), grid, ps.rows([unknown[i] for i in cols]))

        for cols, img in parallel.each(image, cal):  # summed in the passes' order, however many threads
            total[:, cols] += img
        total[self._kept_out(grid)] = -np.inf
        scan_spread = _spread([pose.heading for _, pose in cal])
        for i, e in enumerate(unknown):
            mine = [(ps, pose.antenna_xy(ps.s), ps.rows([e]), pose.heading) for ps, pose in cal if e in ps.sweep.epcs]
            p = self._focus(mine, grid[int(np.argmax(total[:, i]))], centre)
            if self.ghost_db is not None and self._ghost(e, p, mine, refs, seen, seen_xy):
                # placed next to the robot but answering like a tag far away: look beyond
                col = np.where(_lever(grid, seen_xy) >= self.ghost_lever, total[:, i], -np.inf)
                if np.isfinite(col.max()):
                    self.ghosts[e] = p
                    start = grid[int(np.argmax(col))]
                    p = self._focus(mine, start, centre)
                    if _lever(p[None, :], seen_xy)[0] < self.ghost_lever:
                        p = start  # the refinement ran back to the robot: keep the grid's best beyond
            if self.local_length > 0:
                # each pass's pose again, its references weighted by their nearness to the tag: what
                # the pose model misses (odometry scale, a bent track) matters least near the tag
                mine = [(ps, self._local_pose(ps, pose, refs, p).antenna_xy(ps.s), rw, h)
                        for (ps, _, rw, h), pose in zip(mine, [pz for ps, pz in cal if e in ps.sweep.epcs],
                                                         strict=True)]
                p = self._focus(mine, p, centre)
            crossing = scan_spread >= self.min_heading_spread
            why, n_good = None, len(mine)
            if self.pass_floor > 0:
                # a pass in which the tag focuses poorly where the others place it saw it through
                # multipath only (its direct path in the dipole's null or the body's shadow)
                c = np.array([ps.coherence_at(ant, p[None, :], rw)[0] for ps, ant, rw, _ in mine])
                floor = max(self.pass_floor * c.max(), self.focus_floor)
                good = [m for m, ci in zip(mine, c, strict=True) if ci >= floor]
                if good and len(good) < len(mine):
                    mine = good
                    p = self._focus(mine, p, centre)
                n_good = len(good)
                if crossing and (not good or _spread([m[3] for m in mine]) < self.min_heading_spread):
                    # the scan crosses bearings but this tag's good passes do not: its range is unknown
                    why = (f"focused in {len(good)} of the {len(c)} passes that read it "
                           f"(coherence {', '.join(f'{x:.2f}' for x in c)}; in the others below "
                           f"{floor:.2f}: pass_floor of the best, or focus_floor), which do not cross: "
                           "its range is not measured")
            if not crossing and self.parallel == "one_sided":
                why = (f"the scan's calibrated passes ({len(cal)} of {len(passes)}) do not cross (all within "
                       f"{math.degrees(self.min_heading_spread):.0f}° of each other): from {n_good} good "
                       "pass(es) its range is not measured")
            if why is not None:
                lever = float(_lever(p[None, :], seen_xy)[0])
                if n_good < self.one_sided_passes or self.one_sided is None:
                    self.left_out[e] = why
                    if n_good == 1 and lever >= self.ghost_lever:
                        # a direction to search in: where the one pass came nearest its focus (the
                        # focus's along-track place is measured, its side and range hardly), or with
                        # one_pass_bearing the focus as a fix for its bearing if the scan places no
                        # object tag else
                        ant = mine[0][1]
                        self.one_pass_focus[e] = ant[int(np.argmin(np.linalg.norm(ant - p[None, :], axis=1)))]
                        if self.one_pass_bearing is not None:
                            self.one_pass[e] = (p, self._bearing_spread(p, lever))
                    continue
                if lever < self.ghost_lever:
                    # from one side, next to the robot's tags: the robot's metal's ghost of a tag
                    # far away (7 of 7 such fixes of the tuning scans were 1-3.6 m off)
                    self.left_out[e] = (f"{why}; placed from one side within {self.ghost_lever:g} m of the "
                                        "robot's tags, where such a fix is a ghost of the robot's metal")
                    continue
                # placed all the same, for a direction: along the passes as well as ever, across
                # them (the range) within one_sided x the lever arm
                out[e] = p
                self.from_one_side[e] = why
                self.spread[e] = self._one_sided_spread(mine, lever)
                continue
            out[e] = p
            if crossing:
                lever = float(_lever(p[None, :], seen_xy)[0])
                self.spread[e] = self._spread_of(mine, p, centre) + (self.spread_range * lever) ** 2 * np.eye(2)
        return out, poses

    def _range_sigma(self, lever: float) -> float:
        """σ of the range of a tag read from one side, ``lever`` m from the nearest reference (see
        ``one_sided``; with ``one_sided`` None, the lever itself)."""
        return max((1.0 if self.one_sided is None else self.one_sided) * lever, self.one_sided_floor)

    def _bearing_spread(self, p: np.ndarray, lever: float) -> np.ndarray:
        """Covariance (2, 2) of a tag placed by one pass, for its bearing (see ``one_pass_bearing``)."""
        r = max(float(np.linalg.norm(p)), 1e-6)
        u = p / r
        n = np.array([-u[1], u[0]])
        across = r * math.tan(self.one_pass_bearing)
        return self._range_sigma(lever) ** 2 * np.outer(u, u) + across ** 2 * np.outer(n, n)

    def _one_sided_spread(self, mine, lever: float) -> np.ndarray:
        """Covariance (2, 2) of a tag placed by passes that do not cross (see ``one_sided``)."""
        line = _mean_line([m[3] for m in mine])
        u = np.array([math.cos(line), math.sin(line)])
        n = np.array([-u[1], u[0]])
        along = (self.one_sided_along * self.spread_range * lever) ** 2 + self.spread_two_passes ** 2
        across = self._range_sigma(lever) ** 2 + self.spread_two_passes ** 2
        return along * np.outer(u, u) + across * np.outer(n, n)

    def _ghost(self, e: str, p: np.ndarray, mine, refs, seen, seen_xy: np.ndarray) -> bool:
        """Whether tag ``e`` placed at ``p`` is a ghost beside the robot (see ``ghost_db``)."""
        if not seen or _lever(p[None, :], seen_xy)[0] >= self.ghost_lever:
            return False
        hand_xy = np.array([refs[r] for r in seen if r in self.hand_tags], float).reshape(-1, 2)
        if len(hand_xy) and _lever(p[None, :], hand_xy)[0] < self.ghost_hand:
            return False
        rel = []
        for ps, _ant, _rows, _h in mine:
            amp = _amplitudes(ps.sweep, [e, *seen])
            mine_amp = amp.get(e)
            ref_amp = [amp[r] for r in seen if r in amp]
            if mine_amp is not None and ref_amp:
                rel.append(20.0 * math.log10(mine_amp / float(np.median(ref_amp))))
        return bool(rel) and float(np.median(rel)) < self.ghost_db

    def _spread_of(self, mine, p: np.ndarray, centre: np.ndarray) -> np.ndarray:
        """Covariance (2, 2) of a tag located at ``p`` by the passes ``mine``: the jackknife over
        its passes, scaled, plus the floor (see ``spread_scale``)."""
        loo = [self._focus(mine[:i] + mine[i + 1:], p, centre) for i in range(len(mine))
               if _spread([m[3] for k, m in enumerate(mine) if k != i]) >= self.min_heading_spread]
        floor = self.spread_floor ** 2 * np.eye(2)
        if len(loo) < 2:
            return self.spread_two_passes ** 2 * np.eye(2) + floor
        d = np.asarray(loo) - np.mean(loo, axis=0)
        jack = (len(loo) - 1) / len(loo) * d.T @ d
        return self.spread_scale ** 2 * jack + floor

    def _local_pose(self, ps: _Pass, pose: TrackPose, refs: Mapping[str, np.ndarray], p: np.ndarray) -> TrackPose:
        """``pose`` refined with the pass's references weighted ``exp(-(|q - p| / local_length)**2 / 2)``."""
        names = [e for e in ps.sweep.epcs if e in refs]
        q = np.array([refs[e] for e in names])
        rows = ps.rows(names)
        c = ps.coherence_at(pose.antenna_xy(ps.s), q, rows)
        keep = c >= min(self.reference_floor, np.sort(c)[-3])
        w = np.exp(-0.5 * (np.linalg.norm(q[keep] - p[None, :], axis=1) / self.local_length) ** 2) + 1e-3
        return self._refine_pose(ps, rows[keep], q[keep], np.array([pose.heading, *pose.origin]), w)

    def _focus(self, mine, p0: np.ndarray, centre: np.ndarray, reference: bool = False) -> np.ndarray:
        """Refine a tag's position from ``p0`` on the sum of its coherences over the passes ``mine``:
        Nelder–Mead (xatol 1e-4, fatol 1e-7, 400 iterations) from a simplex half a grid cell wide,
        compiled (``_focus.refine_focus``; ``reference``: through ``scipy.optimize.minimize``)."""
        h = 0.5 * max(self.step, self.far_step_ratio * float(np.linalg.norm(p0 - centre)))
        p0 = np.asarray(p0, float)
        if reference:
            from scipy.optimize import minimize  # the reference only: scipy costs 0.4 s of start-up

            def neg(p):
                return -sum(float(ps.coherence_at(ant, p[None, :], rw)[0]) for ps, ant, rw, _ in mine)

            res = minimize(neg, p0, method="Nelder-Mead",
                           options={"xatol": 1e-4, "fatol": 1e-7, "maxiter": 400,
                                    "initial_simplex": p0 + np.vstack([np.zeros(2), h * np.eye(2)])})
            x, fx, f0 = res.x, res.fun, neg(p0)
        else:
            args = (np.ascontiguousarray(np.vstack([ant for _, ant, _, _ in mine]), float),
                    np.concatenate([ps._rows(rw)[0][0] for ps, _, rw, _ in mine]),
                    np.array([ps._rows(rw)[1][0] for ps, _, rw, _ in mine], float),
                    np.concatenate([[0], np.cumsum([len(ant) for _, ant, _, _ in mine])]).astype(np.intp),
                    np.array([ps.k2 for ps, _, _, _ in mine], float), np.array([ps.dz2 for ps, _, _, _ in mine], float))
            x = np.empty(2)
            _focus.refine_focus(p0.copy(), float(h), *args, 1e-4, 1e-7, 400, x)
            fx, f0 = _focus.neg_focus(x, *args), _focus.neg_focus(p0.copy(), *args)
        inside = np.linalg.norm(x - centre) <= self.search_radius and not self._kept_out(x[None, :])[0]
        return x if fx <= f0 and inside else p0  # one pass: the ridge runs off

    def _kept_out(self, pts: np.ndarray) -> np.ndarray:
        """Which of ``pts`` (P, 2) lie in :attr:`keep_out` (all False without one)."""
        if self.keep_out is None:
            return np.zeros(len(pts), bool)
        x0, x1, y0, y1 = self.keep_out
        return (pts[:, 0] > x0) & (pts[:, 0] < x1) & (pts[:, 1] > y0) & (pts[:, 1] < y1)

    def _references(self, references) -> dict[str, np.ndarray]:
        refs = self.references if references is None else references
        refs = default_references() if refs is None else refs
        return {str(e): np.asarray(v, float) for e, v in refs.items()}

    # -- proximity -------------------------------------------------------------------------
    def joint(self, sweeps: Sequence[Sweep], object_tags: Sequence[str], robot_tags: Sequence[str]) -> np.ndarray:
        """Distances (K, N) in metres of every object tag to every robot tag, all sweeps at once; a
        row of NaN for an object tag the passes could not place, a column of NaN for a robot tag
        that is no reference and could not be placed either (:attr:`left_out` says why of both).

        Raises
        ------
        InputError
            Fewer than two robot tags placed (the references among them count as placed).
        """
        refs = {e: v for e, v in self._references(None).items() if e in set(robot_tags)}
        pos, poses = self.locate(sweeps, list(object_tags) + list(robot_tags), refs)
        for e in robot_tags:
            if e in self.from_one_side:  # a robot tag's distances carry no covariance: not from one side
                self.left_out[e] = self.from_one_side.pop(e)
                pos.pop(e)
        mine = [e for e in robot_tags if e in pos]
        if len(mine) < 2:
            missing = [e for e in robot_tags if e not in pos]
            raise InputError(f"robot tag(s) {', '.join(missing)} could not be placed: "
                             + "; ".join(self.left_out[e] for e in missing))
        placed = [e for e in object_tags if e in pos]
        if not placed and any(e in self.one_pass for e in object_tags):
            # the scan places no object tag otherwise: the one-pass fixes stand, for a bearing
            for e in object_tags:
                if e in self.one_pass:
                    pos[e], self.spread[e] = self.one_pass[e]
                    self.from_one_side[e] = (self.left_out.pop(e) + "; placed from that one pass for its "
                                             "bearing (the scan places no other object tag)")
            placed = [e for e in object_tags if e in pos]
        out = np.full((len(object_tags), len(robot_tags)), np.nan)  # NaN rows: left out (left_out says why)
        if placed:
            # a robot tag that is no reference (the hand's, its pose unknown here) and could not be
            # placed is a NaN column: the distances to the others stand
            cols = [list(robot_tags).index(e) for e in mine]
            out[np.ix_([list(object_tags).index(e) for e in placed], cols)] = \
                self.distances(pos, poses, placed, mine)
        return out

    def distances(self, positions: Mapping[str, np.ndarray], poses: Sequence[TrackPose], object_tags: Sequence[str],
                  robot_tags: Sequence[str]) -> np.ndarray:
        """(K, N) distances from :meth:`locate`'s output: Euclidean, or when the passes' track lines
        are within ``min_heading_spread`` of each other (one pass) the along-track separation with
        ``range_floor``."""
        po = np.array([positions[e] for e in object_tags])
        pr = np.array([positions[e] for e in robot_tags])
        h = np.array([p.heading for p in poses if p is not None])
        spread = max((abs(math.remainder(a - b, math.pi)) for a in h for b in h), default=0.0)
        if spread < self.min_heading_spread and self.parallel == "along":
            line = _mean_line(h)
            u = np.array([math.cos(line), math.sin(line)])
            along = (po @ u)[:, None] - (pr @ u)[None, :]
            return np.hypot(along, self.range_floor)
        return np.linalg.norm(po[:, None, :] - pr[None, :, :], axis=2)

    def __call__(self, sweep: Sweep, object_rows: np.ndarray, robot_rows: np.ndarray) -> np.ndarray:
        return self.joint([sweep], [sweep.epcs[i] for i in object_rows], [sweep.epcs[i] for i in robot_rows])
