"""Passes from a recording: JSON lines, one record a line.

Records: ``{"kind": "pass", "pass_id": ..., "plan": {...}, "antenna_offset": [x, y, z], "frame": ...}``
opens a pass; ``{"kind": "odom", "timestamp_us": t, "pose": [x, y, yaw]}`` and
``{"kind": "read", "epc": ..., "antenna_id": ..., "channel_index": ..., "phase_raw": ...,
"rssi_dbm": ..., "timestamp_us": ...}`` fill it; ``{"kind": "end"}`` closes it.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import IO

import numpy as np

from ...core.errors import InputError
from ..reads import FrequencyPlan, Pass, ReaderOdometry, ReadLog


def write_recording(passes: Iterable[Pass], out: IO[str]) -> None:
    """Write passes in the replay format."""
    for p in passes:
        out.write(json.dumps({"kind": "pass", "pass_id": p.pass_id, "plan": p.plan.to_dict(),
                              "antenna_offset": list(p.odometry.antenna_offset), "frame": p.odometry.frame}) + "\n")
        for t, pose in zip(p.odometry.timestamp_us.tolist(), p.odometry.pose.tolist(), strict=True):
            out.write(json.dumps({"kind": "odom", "timestamp_us": t, "pose": pose}) + "\n")
        for r in p.reads.to_records():
            out.write(json.dumps({"kind": "read", **r}) + "\n")
        out.write('{"kind": "end"}\n')


def read_recording(lines: Iterable[str]) -> Iterator[Pass]:
    """Parse the replay format; :class:`InputError` names the line that is wrong."""
    head, odo_t, odo_p, reads = None, [], [], []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            kind = rec["kind"]
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise InputError(f"recording line {n}: not a record with 'kind' ({exc})") from exc
        if kind == "pass":
            head, odo_t, odo_p, reads = rec, [], [], []
        elif head is None:
            raise InputError(f"recording line {n}: '{kind}' before any 'pass' record")
        elif kind == "odom":
            try:
                odo_t.append(int(rec["timestamp_us"]))
                odo_p.append([float(v) for v in rec["pose"]])
            except (KeyError, TypeError, ValueError) as exc:
                raise InputError(f"recording line {n}: an odom record has timestamp_us and pose [x, y, yaw] "
                                 f"({exc})") from exc
        elif kind == "read":
            reads.append(rec)
        elif kind == "end":
            odo = ReaderOdometry(np.asarray(odo_t, np.int64), np.asarray(odo_p, float),
                                 tuple(head.get("antenna_offset", (0.0, 0.0, 0.3))), head.get("frame", "reader/odom"))
            yield Pass(ReadLog.from_records(reads), odo, FrequencyPlan.from_dict(head["plan"]),
                       str(head.get("pass_id", "pass")))
            head = None
        else:
            raise InputError(f"recording line {n}: unknown kind {kind!r}")
    if head is not None:
        raise InputError("recording ends inside a pass (no 'end' record)")


@dataclass
class ReplaySource:
    """Passes of the recording at ``path``."""

    path: str

    def passes(self) -> Iterator[Pass]:
        try:
            with open(self.path, encoding="utf-8") as f:
                yield from read_recording(f)
        except OSError as exc:
            raise InputError(f"cannot read recording {self.path}: {exc}") from exc
