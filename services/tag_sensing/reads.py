"""Raw reader output: tag reads as a Gen2 reader reports them, the frequency plan, reader odometry.

A *read* is one singulation of one tag: EPC (96-bit, 24 hex digits), antenna port, channel index,
phase quantised to 12 bits, RSSI in 0.5 dB steps and a reader time stamp in µs — what an Impinj
reader reports over LLRP with the Impinj phase/RSSI extensions. Reads are kept columnar
(:class:`ReadLog`) because a SAR pass has thousands of them.

Phase convention (the same for the simulator and for LLRP): the reported phase grows with
distance, ``phase = (4*pi*d/lambda + offsets) mod 2*pi``, so the complex sample of a read is
``sqrt(P_rx) * exp(-1j * phase)`` — the round-trip channel ``h_fwd * h_rev`` up to offsets.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import InputError

PHASE_BITS = 12
PHASE_LEVELS = 1 << PHASE_BITS  # 4096 levels over 2*pi
RSSI_STEP_DB = 0.5

_EPC_RE = re.compile(r"^[0-9A-F]{24}$")


def normalise_epc(epc) -> str:
    """An EPC as 24 upper-case hex digits; accepts ``str`` or hex ``bytes`` (as sllurp gives)."""
    if isinstance(epc, bytes | bytearray):
        epc = epc.decode("ascii", errors="replace")
    if not isinstance(epc, str):
        raise InputError(f"an EPC is a hex string, got {type(epc).__name__} {epc!r}")
    text = epc.strip().upper().replace(" ", "").replace("-", "")
    if not _EPC_RE.match(text):
        raise InputError(f"an EPC is 96 bits = 24 hex digits, got {epc!r}")
    return text


def quantise_phase(phase_rad) -> np.ndarray:
    """Phase in radians → reader units 0..4095 (2*pi / 4096 per step), as a 12-bit reader reports."""
    p = np.mod(np.asarray(phase_rad, dtype=float), 2.0 * np.pi)
    return (np.round(p * PHASE_LEVELS / (2.0 * np.pi)).astype(np.int64) % PHASE_LEVELS).astype(np.uint16)


def phase_to_rad(phase_raw) -> np.ndarray:
    """Reader phase units 0..4095 → radians in [0, 2*pi)."""
    return np.asarray(phase_raw, dtype=float) * (2.0 * np.pi / PHASE_LEVELS)


def quantise_rssi(rssi_dbm) -> np.ndarray:
    """RSSI to the reader's 0.5 dB steps."""
    return np.round(np.asarray(rssi_dbm, dtype=float) / RSSI_STEP_DB) * RSSI_STEP_DB


@dataclass(frozen=True)
class FrequencyPlan:
    """Channel index → carrier frequency, as in the reader's hop table.

    Parameters
    ----------
    frequencies_hz : tuple of float
        Carrier of channel index ``i`` is ``frequencies_hz[i - first_index]``.
    first_index : int
        LLRP channel indices start at 1.
    """

    frequencies_hz: tuple[float, ...]
    first_index: int = 1

    @classmethod
    def fixed(cls, frequency_hz: float = 920e6) -> FrequencyPlan:
        """One channel (the paper: 920 MHz, no hopping)."""
        return cls((float(frequency_hz),))

    @classmethod
    def fcc(cls) -> FrequencyPlan:
        """FCC Part 15.247 plan of Impinj readers: 50 channels, 902.75–927.25 MHz, 500 kHz apart."""
        return cls(tuple(902.75e6 + 0.5e6 * i for i in range(50)))

    def frequency(self, channel_index) -> np.ndarray:
        """Carrier(s) in Hz of channel index(es); raises :class:`InputError` for an unknown index."""
        idx = np.asarray(channel_index, dtype=np.int64) - self.first_index
        if np.any(idx < 0) or np.any(idx >= len(self.frequencies_hz)):
            raise InputError(
                f"channel index outside the plan's {self.first_index}..{self.first_index + len(self) - 1}"
            )
        return np.asarray(self.frequencies_hz)[idx]

    def __len__(self) -> int:
        return len(self.frequencies_hz)

    def to_dict(self) -> dict:
        return {"frequencies_hz": list(self.frequencies_hz), "first_index": self.first_index}

    @classmethod
    def from_dict(cls, d: Mapping) -> FrequencyPlan:
        try:
            return cls(tuple(float(f) for f in d["frequencies_hz"]), int(d.get("first_index", 1)))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"a frequency plan needs 'frequencies_hz' (list of Hz): {exc}") from exc


@dataclass(frozen=True)
class ReadLog:
    """Tag reads of one pass, columnar, in arrival order (not necessarily sorted).

    Attributes
    ----------
    epc : ndarray of str, shape (R,)
        24 upper-case hex digits each.
    antenna_id : ndarray of int, shape (R,)
    channel_index : ndarray of int, shape (R,)
        Index into the :class:`FrequencyPlan`.
    phase_raw : ndarray of uint16, shape (R,)
        0..4095 for 0..2*pi (see the module's phase convention).
    rssi_dbm : ndarray of float, shape (R,)
        Peak RSSI, multiples of 0.5 dB.
    timestamp_us : ndarray of int64, shape (R,)
        Reader clock, µs.
    """

    epc: np.ndarray
    antenna_id: np.ndarray
    channel_index: np.ndarray
    phase_raw: np.ndarray
    rssi_dbm: np.ndarray
    timestamp_us: np.ndarray

    def __post_init__(self):
        n = len(self.epc)
        for name in ("antenna_id", "channel_index", "phase_raw", "rssi_dbm", "timestamp_us"):
            if len(getattr(self, name)) != n:
                raise InputError(f"read log columns differ in length: epc has {n}, {name} has "
                                 f"{len(getattr(self, name))}")
        if n and not np.all(np.isfinite(self.rssi_dbm)):
            raise InputError("read log has a non-finite RSSI")
        if n and (np.any(self.phase_raw < 0) or np.any(self.phase_raw >= PHASE_LEVELS)):
            raise InputError("read log has a phase outside 0..4095")

    def __len__(self) -> int:
        return len(self.epc)

    @classmethod
    def empty(cls) -> ReadLog:
        return cls.from_columns([], [], [], [], [], [])

    @classmethod
    def from_columns(cls, epc, antenna_id, channel_index, phase_raw, rssi_dbm, timestamp_us) -> ReadLog:
        return cls(
            epc=np.asarray([normalise_epc(e) for e in epc], dtype="<U24"),
            antenna_id=np.asarray(antenna_id, dtype=np.int64),
            channel_index=np.asarray(channel_index, dtype=np.int64),
            phase_raw=np.asarray(phase_raw, dtype=np.int64).astype(np.uint16)
            if len(phase_raw) else np.zeros(0, np.uint16),
            rssi_dbm=np.asarray(rssi_dbm, dtype=float),
            timestamp_us=np.asarray(timestamp_us, dtype=np.int64),
        )

    def to_records(self) -> list[dict]:
        """One plain dict per read: ``epc, antenna_id, channel_index, phase_raw, rssi_dbm, timestamp_us``."""
        return [
            {"epc": str(e), "antenna_id": int(a), "channel_index": int(c), "phase_raw": int(p),
             "rssi_dbm": float(r), "timestamp_us": int(t)}
            for e, a, c, p, r, t in zip(self.epc, self.antenna_id, self.channel_index, self.phase_raw,
                                        self.rssi_dbm, self.timestamp_us, strict=True)
        ]

    @classmethod
    def from_records(cls, records: Iterable[Mapping]) -> ReadLog:
        """Inverse of :meth:`to_records`; raises :class:`InputError` naming the bad record."""
        cols: tuple[list, ...] = ([], [], [], [], [], [])
        for i, r in enumerate(records):
            try:
                phase = int(r["phase_raw"])
                rssi = float(r["rssi_dbm"])
                if not 0 <= phase < PHASE_LEVELS or not math.isfinite(rssi):
                    raise ValueError(f"phase_raw {phase} or rssi_dbm {rssi} out of range")
                vals = (normalise_epc(r["epc"]), int(r.get("antenna_id", 1)), int(r["channel_index"]),
                        phase, rssi, int(r["timestamp_us"]))
            except (KeyError, TypeError, ValueError) as exc:
                raise InputError(f"read record {i} is unusable ({exc}); a read has epc, channel_index, "
                                 "phase_raw (0..4095), rssi_dbm, timestamp_us") from exc
            for col, v in zip(cols, vals, strict=True):
                col.append(v)
        return cls.from_columns(*cols)

    @classmethod
    def concatenate(cls, logs: Sequence[ReadLog]) -> ReadLog:
        if not logs:
            return cls.empty()
        return cls(*(np.concatenate([getattr(log, f) for log in logs]) for f in
                     ("epc", "antenna_id", "channel_index", "phase_raw", "rssi_dbm", "timestamp_us")))

    def select(self, mask) -> ReadLog:
        """The reads where ``mask`` (bool or index array) holds."""
        return ReadLog(self.epc[mask], self.antenna_id[mask], self.channel_index[mask],
                       self.phase_raw[mask], self.rssi_dbm[mask], self.timestamp_us[mask])

    def samples(self) -> np.ndarray:
        """Complex sample per read, ``10**(rssi/20) * exp(-1j*phase)`` (sqrt-mW amplitude), shape (R,)."""
        return 10.0 ** (self.rssi_dbm / 20.0) * np.exp(-1j * phase_to_rad(self.phase_raw))


@dataclass(frozen=True)
class ReaderOdometry:
    """Pose stream of the reader robot from its own wheel odometry, and where its antenna sits.

    Attributes
    ----------
    timestamp_us : ndarray of int64, shape (T,)
        Same clock as the reads (the reader robot stamps both).
    pose : ndarray, shape (T, 3)
        ``[x, y, yaw]`` of the reader base in its odometry frame (``frame``), metres / radians.
    antenna_offset : tuple of 3 float
        Antenna phase centre in the reader base frame ``(x, y, z)``, metres.
    frame : str
        Name of the odometry frame; the sweep's antenna positions are given in it.
    """

    timestamp_us: np.ndarray
    pose: np.ndarray
    antenna_offset: tuple[float, float, float] = (0.0, 0.0, 0.3)
    frame: str = "reader/odom"

    def __post_init__(self):
        t = np.asarray(self.timestamp_us)
        p = np.asarray(self.pose, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3 or len(t) != len(p):
            raise InputError(f"reader odometry needs T time stamps and T x 3 poses, got {t.shape}, {p.shape}")
        if len(t) < 2:
            raise InputError("reader odometry needs at least two poses to place reads on the track")
        if np.any(np.diff(t) <= 0):
            raise InputError("reader odometry time stamps must increase strictly")
        if not np.all(np.isfinite(p)):
            raise InputError("reader odometry has a non-finite pose")

    def antenna_xyz(self, timestamp_us) -> np.ndarray:
        """Antenna position at the given times, shape (R, 3), by linear interpolation of the poses.

        Times outside the odometry span are clamped to its ends (callers drop them first).
        """
        t = np.asarray(timestamp_us, dtype=float)
        t0 = self.timestamp_us.astype(float)
        x = np.interp(t, t0, self.pose[:, 0])
        y = np.interp(t, t0, self.pose[:, 1])
        yaw = np.interp(t, t0, np.unwrap(self.pose[:, 2]))
        ox, oy, oz = self.antenna_offset
        c, s = np.cos(yaw), np.sin(yaw)
        return np.column_stack([x + c * ox - s * oy, y + s * ox + c * oy, np.full_like(x, oz)])

    def to_dict(self) -> dict:
        return {"timestamp_us": self.timestamp_us.tolist(), "pose": self.pose.tolist(),
                "antenna_offset": list(self.antenna_offset), "frame": self.frame}

    @classmethod
    def from_dict(cls, d: Mapping) -> ReaderOdometry:
        try:
            return cls(np.asarray(d["timestamp_us"], dtype=np.int64), np.asarray(d["pose"], dtype=float),
                       tuple(float(v) for v in d.get("antenna_offset", (0.0, 0.0, 0.3))),
                       str(d.get("frame", "reader/odom")))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"reader odometry needs 'timestamp_us' and 'pose' lists: {exc}") from exc


@dataclass(frozen=True)
class Pass:
    """Everything one SAR pass yields on the reader side: reads, odometry, frequency plan."""

    reads: ReadLog
    odometry: ReaderOdometry
    plan: FrequencyPlan = field(default_factory=FrequencyPlan.fixed)
    pass_id: str = "pass"
