"""The reader robot: an antenna sliding at constant speed along a straight track, a Gen2 reader
sharing its read rate among the tags it powers, and what it reports (reads + odometry).

Link budget (all in dB): a tag is powered when ``P_tx + G_r + G_t + 20 log10 |h| >= tag
sensitivity`` (forward one-way channel ``h``); its reply reaches the reader with
``P_rx = P_tx + 2 G_r + 2 G_t - L_mod + 20 log10 |h_fwd h_rev|`` and is decoded when above the
reader's sensitivity. Receiver noise is complex Gaussian with a fixed floor, stated as the SNR of
an unobstructed tag at 2 m in free space (``snr_db``): nearer/stronger tags get more, farther or
shadowed ones less. Each read carries the tag's constant phase offset and the reader's
per-channel phase offset. With ``pi_ambiguity`` the reported phase is the true one or that + π,
independently per read with probability 1/2, as an Impinj reader may report it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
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
        Total successful reads per second shared by all tags in view.
    hopping : bool
        Hop over the FCC plan (dwell ``dwell_s``, as a reader must under FCC rules; the default)
        or stay on ``frequency_hz``.
    frequency_hz, dwell_s : float
    antenna_id : int
    pi_ambiguity : bool
        Report each read's phase as the true one or that + π (probability 1/2 each), as an Impinj
        reader may: its receiver cannot tell the backscatter's two modulation states apart.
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


@dataclass(frozen=True)
class PassTruth:
    """Ground truth of one pass, for evaluation only."""

    antenna_xyz: np.ndarray  # (R, 3) true antenna position at each read (room frame)
    tag_xyz: dict[str, np.ndarray] = field(default_factory=dict)  # EPC -> (3,) room frame
    odom2world: tuple[float, float, float] = (0.0, 0.0, 0.0)  # reader odometry frame in the room


def _smooth_noise(rng: np.random.Generator, s: np.ndarray, sigma: float, corr: float) -> np.ndarray:
    """Gaussian process sample along ``s`` with std ``sigma`` and squared-exponential correlation."""
    if sigma <= 0:
        return np.zeros_like(s)
    knots = np.arange(s.min() - 2 * corr, s.max() + 2 * corr + corr / 4, corr / 4)
    white = rng.normal(0.0, 1.0, len(knots))
    kern = np.exp(-0.5 * ((knots[:, None] - knots[None, :]) / (corr / 2)) ** 2)
    field_ = kern @ white
    field_ *= sigma / max(np.std(field_), 1e-12)
    return np.interp(s, knots, field_)


def simulate_pass(geometry: Geometry, track: Track, reader: ReaderConfig, tags: Mapping[str, np.ndarray],
                  tag_gain_db: Mapping[str, float], tag_phase: Mapping[str, float], channel_phase: np.ndarray,
                  rng: np.random.Generator, t0_us: int = 0, pass_id: str = "pass",
                  flip_rng: np.random.Generator | None = None) -> tuple[Pass, PassTruth]:
    """Simulate one pass: the reads a reader reports and the reader robot's odometry.

    Parameters
    ----------
    geometry : Geometry
    track : Track
    reader : ReaderConfig
    tags : mapping EPC → (3,) position in the room (static during the pass)
    tag_gain_db, tag_phase : mapping EPC → float
        Per-tag constant gain (dB) and phase offset (rad).
    channel_phase : ndarray, shape (n_channels,)
        Reader phase offset per channel of the plan.
    rng : numpy Generator
    t0_us : int
        Reader clock at the start of the pass.
    flip_rng : numpy Generator, optional
        Source of the π flips (``reader.pi_ambiguity``); default ``rng``. A stream of its own
        keeps every other draw of the pass the same with the ambiguity on or off.

    Returns
    -------
    Pass, PassTruth
    """
    if not tags:
        raise InputError("a pass needs at least one tag")
    if track.length <= 0 or track.speed <= 0:
        raise InputError("a track needs a positive length and speed")
    plan = reader.plan()
    duration = track.length / track.speed
    n_slots = int(rng.poisson(reader.read_rate_hz * duration))
    t = np.sort(rng.uniform(0.0, duration, n_slots))
    u = np.array([math.cos(track.heading), math.sin(track.heading)])
    nrm = np.array([-u[1], u[0]])
    scale = 1.0 + rng.normal(0.0, track.odometry_scale_sigma)
    s_cmd = track.speed * t
    s_true = s_cmd * scale
    lateral = _smooth_noise(rng, s_true, track.wobble_sigma, track.wobble_length)
    start = np.asarray(track.start, float)
    ant = np.column_stack([start[0] + s_true * u[0] + lateral * nrm[0],
                           start[1] + s_true * u[1] + lateral * nrm[1], np.full(n_slots, track.height)])
    # channel per slot: pseudo-random hop sequence, one channel per dwell
    if len(plan) > 1:
        seq = rng.permutation(len(plan))
        ch = seq[(t // reader.dwell_s).astype(int) % len(plan)]
    else:
        ch = np.zeros(n_slots, int)
    freq = np.asarray(plan.frequencies_hz)[ch]

    epcs = sorted(tags)
    pos = np.array([tags[e] for e in epcs])
    # one-way channel of every tag at every slot: (N, R)
    h = np.vstack([one_way(geometry, ant, pos[i][None, :], freq) for i in range(len(epcs))])
    gain = np.array([tag_gain_db[e] for e in epcs])[:, None]
    p_tag = reader.tx_power_dbm + reader.antenna_gain_dbi + reader.tag_gain_dbi + gain + 20 * np.log10(np.abs(h))
    powered = p_tag >= reader.tag_sensitivity_dbm
    # Gen2 singulation: each slot goes to one powered tag, uniformly (Q algorithm, no capture)
    nview = powered.sum(axis=0)
    r = rng.random(n_slots)
    cum = np.cumsum(powered, axis=0)
    pick = np.argmax(cum > (r * nview)[None, :], axis=0)
    ok = nview > 0
    slot = np.flatnonzero(ok)
    who = pick[ok]
    hh = round_trip(h[who, slot])
    g_lin = 10.0 ** ((reader.tx_power_dbm + 2 * reader.antenna_gain_dbi + 2 * reader.tag_gain_dbi
                      - reader.modulation_loss_db + 2 * gain[who, 0]) / 20.0)
    offs = np.array([tag_phase[e] for e in epcs])[who] + channel_phase[ch[slot]]
    x = g_lin * hh * np.exp(-1j * offs)  # sqrt(mW) complex amplitude
    n0 = 10.0 ** (reader.noise_dbm() / 10.0)
    x = x + math.sqrt(n0 / 2.0) * (rng.normal(size=len(x)) + 1j * rng.normal(size=len(x)))
    rssi = 10.0 * np.log10(np.abs(x) ** 2)
    heard = 10.0 * np.log10(np.abs(g_lin * hh) ** 2) >= reader.reader_sensitivity_dbm
    slot, who, x, rssi = slot[heard], who[heard], x[heard], rssi[heard]
    phase_raw = quantise_phase(-np.angle(x))
    if reader.pi_ambiguity:
        flip = (rng if flip_rng is None else flip_rng).random(len(phase_raw)) < 0.5
        phase_raw = ((phase_raw.astype(np.int64) + flip * (PHASE_LEVELS // 2)) % PHASE_LEVELS).astype(np.uint16)
    reads = ReadLog(
        epc=np.asarray(epcs, dtype="<U24")[who],
        antenna_id=np.full(len(slot), reader.antenna_id, np.int64),
        channel_index=(ch[slot] + plan.first_index).astype(np.int64),
        phase_raw=phase_raw,
        rssi_dbm=quantise_rssi(rssi),
        timestamp_us=(t0_us + np.round(t[slot] * 1e6)).astype(np.int64),
    )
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
    truth = PassTruth(ant[slot], {e: pos[i].copy() for i, e in enumerate(epcs)},
                      (float(start[0]), float(start[1]), float(track.heading)))
    return Pass(reads, odo, plan, pass_id), truth
