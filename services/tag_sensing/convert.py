"""Between the sensing libraries' objects and wire bodies: passes ↔ ``rfc.reads``, sweeps ↔ ``rfc.sweep``.

Pure functions. A pass travels as one or more ``rfc.reads`` batches (``seq`` 0, 1, …; the last
has ``last: true``); every batch carries the reader robot's odometry samples over its time span
and the frequency plan, so a receiver needs nothing else to place the reads on the track.
:class:`PassAssembler` puts batches back together; nothing it loses goes unsaid: a batch missing
in the middle (a gap in ``seq``), a pass whose last batch never came (stalled), a batch that comes
after its pass was closed or twice (late) are counted, and the pass is completed from the batches
that did arrive, with the missing ones named (:class:`Assembled`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import InputError
from .reads import FrequencyPlan, Pass, ReaderOdometry, ReadLog
from .sweep import Sweep


@dataclass(frozen=True)
class Group:
    """Passes made for one scan: ``size`` of them, this is number ``index``, all named ``id``."""

    id: str
    size: int = 1
    index: int = 0

    def body(self) -> dict:
        return {"group": self.id, "group_size": self.size, "group_index": self.index}

    @classmethod
    def of(cls, b: dict) -> Group:
        if not 0 <= b["group_index"] < b["group_size"]:
            raise InputError(f"group_index {b['group_index']} outside a group of {b['group_size']}")
        return cls(b["group"], b["group_size"], b["group_index"])


def pass_batches(p: Pass, reader: str, batch: int = 2000, group: Group | None = None) -> Iterator[dict]:
    """Bodies of the ``rfc.reads`` messages of one pass, in order."""
    group = group or Group(p.pass_id)
    reads, odo = p.reads, p.odometry
    order = np.argsort(reads.timestamp_us, kind="stable")
    n = len(order)
    chunks = [order[i:i + batch] for i in range(0, max(n, 1), batch)] if n else [order]
    t_odo = np.asarray(odo.timestamp_us, dtype=np.int64)
    pose = np.asarray(odo.pose, dtype=float)
    for seq, idx in enumerate(chunks):
        last = seq == len(chunks) - 1
        epc = reads.epc[idx]
        table, index = np.unique(epc.astype(str), return_inverse=True) if len(idx) else (np.array([], str), idx)
        ts = np.asarray(reads.timestamp_us)[idx].astype(np.int64)
        # odometry over this batch's span, with the samples just outside so interpolation works
        if len(ts):
            lo = max(0, int(np.searchsorted(t_odo, ts.min(), side="right")) - 1)
            hi = min(len(t_odo), int(np.searchsorted(t_odo, ts.max(), side="left")) + 1)
        else:
            lo, hi = 0, len(t_odo)
        if last:
            hi = len(t_odo)
        if seq == 0:
            lo = 0
        yield {
            "reader": reader,
            "pass_id": p.pass_id,
            "seq": seq,
            "last": last,
            **group.body(),
            "epcs": [str(e) for e in table],
            "tag_index": np.asarray(index, dtype="<i4"),
            "antenna_id": np.asarray(reads.antenna_id)[idx].astype("<i4"),
            "channel_index": np.asarray(reads.channel_index)[idx].astype("<i4"),
            "phase_raw": np.asarray(reads.phase_raw)[idx].astype("<i4"),
            "rssi_dbm": np.asarray(reads.rssi_dbm)[idx].astype("<f8"),
            "timestamp_us": ts.astype("<i8"),
            "odom_timestamp_us": t_odo[lo:hi].astype("<i8"),
            "odom_pose": pose[lo:hi].astype("<f8"),
            "antenna_offset": np.asarray(odo.antenna_offset, dtype="<f8"),
            "plan_hz": np.asarray(p.plan.frequencies_hz, dtype="<f8"),
            "plan_first_index": int(p.plan.first_index),
        }


def check_batch(b: dict) -> None:
    """Consistency a schema cannot express; raises :class:`InputError`."""
    n = len(b["tag_index"])
    for name in ("antenna_id", "channel_index", "phase_raw", "rssi_dbm", "timestamp_us"):
        if len(b[name]) != n:
            raise InputError(f"rfc.reads: {name} has {len(b[name])} entries, tag_index has {n}")
    if n and (b["tag_index"].min() < 0 or b["tag_index"].max() >= len(b["epcs"])):
        raise InputError("rfc.reads: tag_index points outside the epcs table")
    if n and (b["phase_raw"].min() < 0 or b["phase_raw"].max() > 4095):
        raise InputError("rfc.reads: phase_raw must be 0..4095")
    if len(b["odom_timestamp_us"]) != len(b["odom_pose"]):
        raise InputError("rfc.reads: odom_timestamp_us and odom_pose differ in length")
    if len(b["plan_hz"]) == 0 or np.any(b["plan_hz"] <= 0):
        raise InputError("rfc.reads: the frequency plan needs positive carriers")


@dataclass
class _Partial:
    reader: str
    next_seq: int = 0
    reads: list = field(default_factory=list)
    odom_t: list = field(default_factory=list)
    odom_pose: list = field(default_factory=list)
    offset: tuple = (0.0, 0.0, 0.3)
    plan: FrequencyPlan | None = None
    group: Group | None = None
    missing: list = field(default_factory=list)
    seen: float = 0.0


@dataclass(frozen=True)
class Assembled:
    """A pass put back together.

    Attributes
    ----------
    pass_ : Pass
        The reads and odometry of the batches that arrived.
    group : Group
    missing : tuple of int
        ``seq`` of batches that never arrived before a later one did.
    stalled : bool
        Its last batch never came: completed after ``stall`` seconds without a batch.
    """

    pass_: Pass
    group: Group
    missing: tuple[int, ...] = ()
    stalled: bool = False

    @property
    def complete(self) -> bool:
        return not self.missing and not self.stalled

    def describe(self) -> str:
        what = []
        if self.missing:
            what.append(f"batches {list(self.missing)} lost")
        if self.stalled:
            what.append("its last batch never came")
        return f"pass {self.pass_.pass_id}: " + ("complete" if not what else ", ".join(what))


class PassAssembler:
    """Collects ``rfc.reads`` batches into passes (pure: the caller gives the time).

    :meth:`add` returns the :class:`Assembled` pass when its last batch arrives; a gap in ``seq``
    is noted and the pass goes on; :meth:`expire` completes passes that have had no batch for a
    while. A new pass while ``max_open`` are incomplete completes the oldest as stalled. A batch of
    a pass already completed, or one that arrives twice, is refused (:class:`InputError`, counted
    as ``late``). Counters: ``gaps`` (batches missing), ``stalls``, ``late``, ``abandoned``
    (passes completed early to make room).
    """

    def __init__(self, max_open: int = 4):
        self.open: dict[str, _Partial] = {}
        self.max_open = max_open
        self.closed: deque[str] = deque(maxlen=256)
        self.abandoned = 0
        self.gaps = 0
        self.stalls = 0
        self.late = 0
        self.evicted: list[Assembled] = []

    def add(self, b: dict, now: float = 0.0) -> Assembled | None:
        """One batch at time ``now`` (seconds, any monotonic clock)."""
        check_batch(b)
        group = Group.of(b)
        pid, seq = b["pass_id"], b["seq"]
        part = self.open.get(pid)
        if part is None:
            if pid in self.closed:
                self.late += 1
                raise InputError(f"rfc.reads: batch {seq} of pass {pid} came after the pass was completed")
            while len(self.open) >= self.max_open:
                old = next(iter(self.open))
                self.abandoned += 1
                self.evicted.append(self._close(old, stalled=True))
            part = self.open[pid] = _Partial(b["reader"], group=group)
        if seq < part.next_seq:
            self.late += 1
            raise InputError(f"rfc.reads: pass {pid} got batch {seq} again or late (expected {part.next_seq}); "
                             "ignored")
        if seq > part.next_seq:
            part.missing.extend(range(part.next_seq, seq))
            self.gaps += seq - part.next_seq
        part.next_seq = seq + 1
        part.seen = now
        epcs = np.asarray(b["epcs"], dtype=str)
        part.reads.append((epcs[b["tag_index"]] if len(b["tag_index"]) else np.array([], str),
                           b["antenna_id"], b["channel_index"], b["phase_raw"], b["rssi_dbm"], b["timestamp_us"]))
        part.odom_t.append(b["odom_timestamp_us"])
        part.odom_pose.append(b["odom_pose"])
        part.offset = tuple(float(v) for v in b["antenna_offset"])
        part.plan = FrequencyPlan(tuple(float(f) for f in b["plan_hz"]), int(b["plan_first_index"]))
        if not b["last"]:
            return None
        return self._close(pid)

    def expire(self, now: float, stall: float) -> list[Assembled]:
        """Complete every open pass without a batch for ``stall`` seconds (and those evicted by :meth:`add`)."""
        out, self.evicted = self.evicted, []
        for pid in [p for p, part in self.open.items() if now - part.seen >= stall]:
            out.append(self._close(pid, stalled=True))
        return out

    def _close(self, pid: str, stalled: bool = False) -> Assembled:
        part = self.open.pop(pid)
        self.closed.append(pid)
        if stalled:
            self.stalls += 1
        cols = list(zip(*part.reads, strict=True))
        reads = ReadLog.from_columns(*(np.concatenate(c) for c in cols))
        t = np.concatenate(part.odom_t)
        pose = np.concatenate(part.odom_pose)
        t, keep = np.unique(t, return_index=True)  # batches share their edge samples
        odo = ReaderOdometry(t, pose[keep], part.offset)
        return Assembled(Pass(reads, odo, part.plan, pid), part.group, tuple(part.missing), stalled)


def sweep_body(s: Sweep, reader: str, group: Group | None = None) -> dict:
    """Body of an ``rfc.sweep`` message."""
    return {
        "sweep_id": s.sweep_id,
        "reader": reader,
        **(group or Group(s.sweep_id)).body(),
        "t_start_ns": int(s.t_start_us) * 1000,
        "t_end_ns": int(s.t_end_us) * 1000,
        "epcs": list(s.epcs),
        "antenna": np.asarray(s.antenna_xyz, dtype="<f8"),
        "iq": np.asarray(s.iq, dtype="<c16"),
        "frequency_hz": float(s.frequency_hz),
        "reads_per_tag": np.asarray(s.reads_per_tag or [0] * len(s.epcs), dtype="<i8"),
        "dropped": {str(k): str(v) for k, v in s.dropped.items()},
        **({"notes": {str(k): str(v) for k, v in s.notes.items()}} if s.notes else {}),
    }


def sweep_from_body(b: dict, frame: str) -> Sweep:
    """A :class:`Sweep` from an ``rfc.sweep`` body (its own checks raise :class:`InputError`)."""
    return Sweep(tuple(b["epcs"]), np.asarray(b["antenna"]), np.asarray(b["iq"]), float(b["frequency_hz"]),
                 sweep_id=b["sweep_id"], frame=frame, t_start_us=b["t_start_ns"] // 1000,
                 t_end_us=b["t_end_ns"] // 1000, reads_per_tag=tuple(int(v) for v in b["reads_per_tag"]),
                 dropped=dict(b["dropped"]), notes=dict(b.get("notes", {})))
