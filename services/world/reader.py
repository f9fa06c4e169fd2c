"""The reader robot: an antenna sliding at constant speed along a straight track, a Gen2 reader
singulating the tags it powers (inventory rounds with collisions, :mod:`rfcompass.world.gen2`,
or the ideal reader's uniform sharing), and what it reports (reads + odometry).

Link budget (all in dB): a tag is powered when ``P_tx + G_r + G_t + 20 log10 |h| >= tag
sensitivity`` (forward one-way channel ``h``, the tag's pattern and gain in it); its reply reaches
the reader with ``P_rx = P_tx + 2 G_r + 2 G_t - L_mod + 20 log10 |h_fwd h_rev|`` and is decoded
when above the reader's sensitivity. Receiver noise is complex Gaussian with a fixed floor, stated
as the SNR of an unobstructed tag at 2 m in free space (``snr_db``): nearer/stronger tags get
more, farther or shadowed ones less. Each read carries the tag's phase offset
(:meth:`rfcompass.world.tags.TagRadio.offsets`) and the reader's per-channel phase offset. With
``pi_ambiguity`` the reported phase is the true one or that + π, independently per read with
probability 1/2, as an Impinj reader may report it.

Which tags are powered is evaluated on a grid along the pass (every ``POWER_GRID_M`` of travel);
the channel of every read is then computed exactly at the antenna's position at its time.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field

import numpy as np

from ..core.errors import InputError
from ..tag_sensing.reads import (
    PHASE_LEVELS,
    FrequencyPlan,
    Pass,
    ReaderOdometry,
    ReadLog,
    quantise_phase,
    quantise_rssi,
)
from .channel import C, Geometry, one_way, round_trip
from .gen2 import SlotTimes, inventory
from .tags import TagRadio

POWER_GRID_M = 0.005  # antenna travel between two evaluations of which tags are powered (λ/65)


@dataclass(frozen=True)
class ReaderConfig:
    """Reader and tag radio parameters (sources in docs/sensing.md).

    Parameters
    ----------
    tx_power_dbm : float
        Conducted power (30 dBm, the FCC limit with a ≤6 dBi antenna).
    antenna_gain_dbi : float
        VERT900-class vertical antenna, 3 dBi.
    tag_gain_dbi : float
        Dipole-like inlay (Alien Squiggle), 2 dBi.
    modulation_loss_db : float
        Backscatter modulation loss of the tag.
    tag_sensitivity_dbm : float
        Power the tag chip needs to wake (Higgs-3: -18 dBm).
    reader_sensitivity_dbm : float
        Impinj Speedway R420: -84 dBm.
    snr_db : float
        SNR of one read of a free-space tag at 2 m (sets the noise floor).
    read_rate_hz : float
        With ``singulation = "uniform"`` only: the successful reads per second, shared uniformly
        among the tags in view at each instant (the ideal reader). With ``"gen2"`` the rate comes
        out of the link profile and the tags in view.
    hopping : bool
        Hop over the FCC plan (dwell ``dwell_s``, as a reader must under FCC rules; the default)
        or stay on ``frequency_hz``.
    frequency_hz, dwell_s : float
    antenna_id : int
    pi_ambiguity : bool
        Report each read's phase as the true one or that + π (probability 1/2 each), as an Impinj
        reader may: its receiver cannot tell the backscatter's two modulation states apart.
    singulation : str
        ``gen2``: inventory rounds of the Q algorithm with collisions (:mod:`rfcompass.world.gen2`);
        ``uniform``: each of ``read_rate_hz`` Poisson slots goes to one tag in view, no collisions.
    tari_s, blf_hz, miller, pie : float, float, int, float
        Link profile: reader symbol Tari (12.5 µs), backscatter link frequency (320 kHz), Miller
        subcarrier M (2), PIE ratio data-1/data-0 (2): a hybrid-type profile (Impinj's mode 1,
        "Hybrid", is Miller 2).
    q_start, q_c : float
        The Q algorithm's initial Qfp and step C.
    capture_db : float
        Colliding replies: the strongest is read when this much above the sum of the others
        (``inf``: no capture).
    """

    tx_power_dbm: float = 30.0
    antenna_gain_dbi: float = 3.0
    tag_gain_dbi: float = 2.0
    modulation_loss_db: float = 6.0
    tag_sensitivity_dbm: float = -18.0
    reader_sensitivity_dbm: float = -84.0
    snr_db: float = 20.0
    read_rate_hz: float = 400.0
    hopping: bool = True
    frequency_hz: float = 920e6
    dwell_s: float = 0.2
    antenna_id: int = 1
    pi_ambiguity: bool = True
    singulation: str = "gen2"
    tari_s: float = 12.5e-6
    blf_hz: float = 320e3
    miller: int = 2
    pie: float = 2.0
    q_start: float = 4.0
    q_c: float = 0.3
    capture_db: float = 6.0

    def __post_init__(self):
        if self.singulation not in ("gen2", "uniform"):
            raise InputError(f"reader config: singulation is 'gen2' or 'uniform', got {self.singulation!r}")
        if self.miller not in (1, 2, 4, 8):
            raise InputError(f"reader config: miller is 1 (FM0), 2, 4 or 8, got {self.miller!r}")
        for name in ("tari_s", "blf_hz", "pie", "q_c", "read_rate_hz", "dwell_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InputError(f"reader config: {name} must be a positive number, got {v!r}")
        if not 0 <= self.q_start <= 15:
            raise InputError(f"reader config: q_start is 0 to 15, got {self.q_start!r}")

    def slot_times(self) -> SlotTimes:
        """Durations of an empty, a collided and a read slot of this link profile."""
        return SlotTimes.of(self.tari_s, self.blf_hz, self.miller, self.pie)

    def plan(self) -> FrequencyPlan:
        return FrequencyPlan.fcc() if self.hopping else FrequencyPlan.fixed(self.frequency_hz)

    def noise_dbm(self) -> float:
        lam = C / (915e6 if self.hopping else self.frequency_hz)
        ref = (self.tx_power_dbm + 2 * self.antenna_gain_dbi + 2 * self.tag_gain_dbi - self.modulation_loss_db
               + 40.0 * math.log10(lam / (4.0 * math.pi * 2.0)))
        return ref - self.snr_db

    @classmethod
    def from_dict(cls, d: Mapping) -> ReaderConfig:
        try:
            return cls(**d)
        except TypeError as exc:
            raise InputError(f"reader config: {exc}") from exc

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Track:
    """A straight pass of the reader robot.

    Parameters
    ----------
    start : tuple of 2 float
        Antenna's nominal start point in the room, metres.
    heading : float
        Direction of travel, radians (room frame).
    length : float
        Commanded travel, metres.
    speed : float
        m/s.
    height : float
        Antenna phase centre above the floor, metres.
    odometry_scale_sigma : float
        Std of the reader robot's distance scale error (wheel radius, slip), fraction.
    odometry_jitter : float
        Std of the random-walk error of its odometry, m/sqrt(m).
    wobble_sigma, wobble_length : float
        Lateral deviation from the straight line (std, metres; correlation length, metres),
        invisible to the odometry.
    odometry_rate_hz : float
    """

    start: tuple[float, float] = (1.0, 1.0)
    heading: float = 0.0
    length: float = 1.2
    speed: float = 0.1
    height: float = 0.3
    odometry_scale_sigma: float = 0.01
    odometry_jitter: float = 0.002
    wobble_sigma: float = 0.002
    wobble_length: float = 0.3
    odometry_rate_hz: float = 50.0

    @classmethod
    def from_dict(cls, d: Mapping) -> Track:
        try:
            dd = dict(d)
            if "start" in dd:
                dd["start"] = tuple(float(v) for v in dd["start"])
            return cls(**dd)
        except (TypeError, ValueError) as exc:
            raise InputError(f"track: {exc}") from exc

    def to_dict(self) -> dict:
        d = asdict(self)
        d["start"] = list(self.start)
        return d

    def point(self, s: float) -> np.ndarray:
        """The nominal antenna position ``s`` metres along the track (room frame, (2,))."""
        return np.asarray(self.start, float) + s * np.array([math.cos(self.heading), math.sin(self.heading)])

    @property
    def end(self) -> np.ndarray:
        """Where the pass ends (room frame, (2,)): where the reader robot stands after it."""
        return self.point(self.length)


@dataclass(frozen=True)
class PassTruth:
    """Ground truth of one pass, for evaluation only."""

    antenna_xyz: np.ndarray  # (R, 3) true antenna position at each read (room frame)
    tag_xyz: dict[str, np.ndarray] = field(default_factory=dict)  # EPC -> (3,) room frame (the tag itself)
    odom2world: tuple[float, float, float] = (0.0, 0.0, 0.0)  # reader odometry frame in the room
    phase_centre_xyz: dict[str, np.ndarray] = field(default_factory=dict)  # EPC -> (3,) where its phase comes from


def _smooth_field(rng: np.random.Generator, lo: float, hi: float, sigma: float,
                  corr: float) -> Callable[[np.ndarray], np.ndarray]:
    """A Gaussian-process sample on [lo, hi] with std ``sigma`` and squared-exponential
    correlation ``corr``, as a function of position."""
    if sigma <= 0:
        return np.zeros_like
    knots = np.arange(lo - 2 * corr, hi + 2 * corr + corr / 4, corr / 4)
    white = rng.normal(0.0, 1.0, len(knots))
    kern = np.exp(-0.5 * ((knots[:, None] - knots[None, :]) / (corr / 2)) ** 2)
    field_ = kern @ white
    field_ *= sigma / max(np.std(field_), 1e-12)
    return lambda s: np.interp(s, knots, field_)


def _channels(tags: TagRadio, geometry: Geometry, ant: np.ndarray, freq: np.ndarray, who: np.ndarray) -> np.ndarray:
    """One-way channel of tag ``who[r]`` at antenna position ``ant[r]`` and ``freq[r]``, (R,)."""
    who = np.asarray(who, int)
    if not len(who):
        return np.zeros(0, complex)
    # every tag's rows in one call: the paths are computed row by row, so this is the per-tag
    # channel exactly, without paying the image and surface loops once per tag
    return one_way(geometry, ant, tags.xyz[who], freq, tag_pattern=tags.pattern_rows(who))


def simulate_pass(geometry: Geometry, track: Track, reader: ReaderConfig, tags: TagRadio, channel_phase: np.ndarray,
                  rng: np.random.Generator, t0_us: int = 0, pass_id: str = "pass",
                  flip_rng: np.random.Generator | None = None, slot_rng: np.random.Generator | None = None,
                  tag_truth: Mapping[str, np.ndarray] | None = None) -> tuple[Pass, PassTruth]:
    """Simulate one pass: the reads a reader reports and the reader robot's odometry.

    Parameters
    ----------
    geometry : Geometry
    track : Track
    reader : ReaderConfig
    tags : TagRadio
        The tags as the radio sees them (static during the pass); :meth:`TagRadio.simple` for
        isotropic tags with constant offsets.
    channel_phase : ndarray, shape (n_channels,)
        Reader phase offset per channel of the plan.
    rng : numpy Generator
        The reader robot's motion and odometry, the hop order, the receiver noise.
    t0_us : int
        Reader clock at the start of the pass.
    flip_rng, slot_rng : numpy Generator, optional
        Sources of the π flips (``reader.pi_ambiguity``) and of the singulation; default ``rng``.
        Streams of their own keep every other draw the same when an effect is switched.
    tag_truth : mapping EPC → (3,), optional
        Where the tags truly are (for :class:`PassTruth`; default: ``tags.xyz``).

    Returns
    -------
    Pass, PassTruth
    """
    if not len(tags):
        raise InputError("a pass needs at least one tag")
    if track.length <= 0 or track.speed <= 0:
        raise InputError("a track needs a positive length and speed")
    slot_rng = rng if slot_rng is None else slot_rng
    plan = reader.plan()
    freqs = np.asarray(plan.frequencies_hz)
    duration = track.length / track.speed
    # the reader robot: a distance-scale error and a lateral wobble its odometry does not see
    u = np.array([math.cos(track.heading), math.sin(track.heading)])
    nrm = np.array([-u[1], u[0]])
    scale = 1.0 + rng.normal(0.0, track.odometry_scale_sigma)
    wobble = _smooth_field(rng, 0.0, track.length * scale, track.wobble_sigma, track.wobble_length)
    start = np.asarray(track.start, float)

    def antenna_at(t: np.ndarray) -> np.ndarray:
        s_true = track.speed * t * scale
        lat = wobble(s_true)
        return np.column_stack([start[0] + s_true * u[0] + lat * nrm[0], start[1] + s_true * u[1] + lat * nrm[1],
                                np.full(len(t), track.height)])

    # pseudo-random hop sequence, one channel per dwell
    seq = rng.permutation(len(plan)) if len(plan) > 1 else np.zeros(1, int)

    def channel_at(t: np.ndarray) -> np.ndarray:
        return seq[(t // reader.dwell_s).astype(int) % len(seq)]

    # which tags are powered, on a grid along the pass: (N, G)
    n = len(tags)
    dt = min(0.05, POWER_GRID_M / track.speed)
    grid_t = np.arange(0.0, duration, dt)
    g_ant, g_freq = antenna_at(grid_t), freqs[channel_at(grid_t)]
    g_who = np.repeat(np.arange(n), len(grid_t))
    h_grid = _channels(tags, geometry, np.tile(g_ant, (n, 1)), np.tile(g_freq, n), g_who).reshape(n, -1)
    fwd_db = reader.tx_power_dbm + reader.antenna_gain_dbi + reader.tag_gain_dbi + tags.gain_db[:, None]
    h_db = 20 * np.log10(np.maximum(np.abs(h_grid), 1e-30))
    powered = fwd_db + h_db >= reader.tag_sensitivity_dbm
    if reader.singulation == "gen2":
        reply_dbm = fwd_db + reader.antenna_gain_dbi + reader.tag_gain_dbi + tags.gain_db[:, None] \
            - reader.modulation_loss_db + 2 * h_db
        t, who = inventory(powered, reply_dbm, dt, duration, reader.slot_times(), slot_rng, reader.q_start,
                           reader.q_c, reader.capture_db)
    else:
        t, who = _singulate_uniform(powered, dt, duration, reader.read_rate_hz, slot_rng)

    # every read: the exact channel at the antenna's position then
    ant, ch = antenna_at(t), channel_at(t)
    freq = freqs[ch]
    h = _channels(tags, geometry, ant, freq, who)
    g_db = tags.gain_db[who]
    hh = round_trip(h)
    g_lin = 10.0 ** ((reader.tx_power_dbm + 2 * reader.antenna_gain_dbi + 2 * reader.tag_gain_dbi
                      - reader.modulation_loss_db + 2 * g_db) / 20.0)
    offs = tags.offsets(who, ch, freq) + channel_phase[ch]
    clean = g_lin * hh * np.exp(-1j * offs)  # sqrt(mW) complex amplitude
    heard = ((reader.tx_power_dbm + reader.antenna_gain_dbi + reader.tag_gain_dbi + g_db
              + 20 * np.log10(np.maximum(np.abs(h), 1e-30)) >= reader.tag_sensitivity_dbm)
             & (20.0 * np.log10(np.maximum(np.abs(clean), 1e-30)) >= reader.reader_sensitivity_dbm))
    t, who, ant, ch, clean = t[heard], who[heard], ant[heard], ch[heard], clean[heard]
    # odometry: the reader robot believes it drives straight at the commanded speed, plus jitter,
    # in its odometry frame (origin: base at the start, antenna mounted at the base origin)
    t_odo = np.arange(0.0, duration + 1e-9, 1.0 / track.odometry_rate_hz)
    s_odo = track.speed * t_odo
    steps = np.diff(s_odo, prepend=0.0)
    s_odo = s_odo + np.cumsum(rng.normal(0.0, 1.0, len(s_odo)) * track.odometry_jitter * np.sqrt(steps))
    odo = ReaderOdometry(
        timestamp_us=(t0_us + np.round(t_odo * 1e6)).astype(np.int64),
        pose=np.column_stack([s_odo, np.zeros_like(s_odo), np.zeros_like(s_odo)]),
        antenna_offset=(0.0, 0.0, track.height),
    )
    # receiver noise last: its draws depend on how many reads there are
    n0 = 10.0 ** (reader.noise_dbm() / 10.0)
    x = clean + math.sqrt(n0 / 2.0) * (rng.normal(size=len(clean)) + 1j * rng.normal(size=len(clean)))
    phase_raw = quantise_phase(-np.angle(x))
    if reader.pi_ambiguity:
        flip = (rng if flip_rng is None else flip_rng).random(len(phase_raw)) < 0.5
        phase_raw = ((phase_raw.astype(np.int64) + flip * (PHASE_LEVELS // 2)) % PHASE_LEVELS).astype(np.uint16)
    reads = ReadLog(
        epc=np.asarray(tags.epc, dtype="<U24")[who],
        antenna_id=np.full(len(t), reader.antenna_id, np.int64),
        channel_index=(ch + plan.first_index).astype(np.int64),
        phase_raw=phase_raw,
        rssi_dbm=quantise_rssi(10.0 * np.log10(np.abs(x) ** 2)),
        timestamp_us=(t0_us + np.round(t * 1e6)).astype(np.int64),
    )
    centres = {e: tags.xyz[i].copy() for i, e in enumerate(tags.epc)}
    truth_xyz = {e: np.asarray(v, float).copy() for e, v in tag_truth.items()} if tag_truth else dict(centres)
    truth = PassTruth(ant, truth_xyz, (float(start[0]), float(start[1]), float(track.heading)), centres)
    return Pass(reads, odo, plan, pass_id), truth


def _singulate_uniform(powered: np.ndarray, dt: float, duration: float, rate_hz: float,
                       rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The ideal reader: Poisson slots at ``rate_hz``, each to one powered tag, uniformly.

    Parameters
    ----------
    powered : ndarray of bool, shape (N, G)
        Tag ``i`` powered at grid time ``g * dt``.

    Returns
    -------
    t, who : ndarray, shape (R,)
        Read times (s from the start of the pass) and tag indices.
    """
    n_slots = int(rng.poisson(rate_hz * duration))
    t = np.sort(rng.uniform(0.0, duration, n_slots))
    g = np.minimum((t / dt).astype(int), powered.shape[1] - 1)
    p = powered[:, g]
    nview = p.sum(axis=0)
    r = rng.random(n_slots)
    pick = np.argmax(np.cumsum(p, axis=0) > (r * nview)[None, :], axis=0)
    ok = nview > 0
    return t[ok], pick[ok]
