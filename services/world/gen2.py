"""EPC Gen2 inventory: slot timing of a link profile and the Q algorithm's rounds.

Timing follows the Gen2 air interface (EPCglobal UHF Class 1 Gen 2 v2.0.1 = ISO/IEC 18000-63,
§6.3.1.2 and Table 6.16): reader-to-tag symbols in PIE with ``data-0 = Tari``, ``data-1 =
pie * Tari``, ``RTcal = data-0 + data-1``, ``TRcal = DR / BLF`` with DR = 64/3; a Query starts with
the preamble (delimiter 12.5 µs, data-0, RTcal, TRcal), the other commands with the frame-sync
(the same without TRcal); the average reader bit is ``(data-0 + data-1) / 2``. Tag replies last
``M / BLF`` per bit (FM0: M = 1) with a preamble of 6 bits plus a pilot tone (TRext = 1: 16 bits
in Miller, 12 in FM0). ``T1 = max(RTcal, 10 / BLF)``, ``T2 = 10 / BLF`` (the spec allows 3-20),
and an empty slot is closed after T1 plus one tag preamble (the time the reader needs to see
that none starts). A slot is

- empty: QueryRep + T1 + preamble;
- a collision: QueryRep + T1 + RN16 + T2 (the RN16s garble, no ACK);
- a read: QueryRep + T1 + RN16 + T2 + ACK + T1 + PC/EPC/CRC (128 bits) + T2;

and a round begins with a Query instead of a QueryRep.

Inventory (:func:`inventory`): rounds of ``2**Q`` slots; every powered tag takes part in every
round (session 0, dual target) and replies in a slot drawn uniformly; a slot with one reply is a
read, with more a collision unless the strongest reply is ``capture_db`` above the sum of the
others (capture). Q follows the Q algorithm of the spec's Annex D (``Qfp`` up by ``C`` per
collision, down by ``C`` per empty slot, clipped to 0..15), applied at the end of each round
rather than with a QueryAdjust inside it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

try:
    from . import _gen2
except ImportError as exc:  # a source tree, or a build older than its sources
    raise ImportError("rfcompass.world's compiled inventory loop is missing or stale: reinstall the package "
                      "(pip install . or pip install -e .), which builds it") from exc

DELIMITER_S = 12.5e-6
EPC_REPLY_BITS = 16 + 96 + 16 + 1  # PC, EPC-96, CRC-16, dummy bit
RN16_BITS = 16 + 1


@dataclass(frozen=True)
class SlotTimes:
    """Durations of one slot of each kind, seconds."""

    empty: float
    collision: float
    read: float
    query_extra: float  # a round's first slot: a Query instead of a QueryRep

    @classmethod
    def of(cls, tari_s: float, blf_hz: float, miller: int, pie: float = 2.0) -> SlotTimes:
        """Slot times of the link profile (Tari, backscatter link frequency, Miller M, PIE ratio)."""
        d0, d1 = tari_s, pie * tari_s
        rtcal = d0 + d1
        trcal = (64.0 / 3.0) / blf_hz
        bit_r = 0.5 * (d0 + d1)
        fsync = DELIMITER_S + d0 + rtcal
        query, rep, ack = fsync + trcal + 22 * bit_r, fsync + 4 * bit_r, fsync + 18 * bit_r
        bit_t = miller / blf_hz
        preamble = (16 + 6 if miller > 1 else 12 + 6) * bit_t
        rn16, epc = preamble + RN16_BITS * bit_t, preamble + EPC_REPLY_BITS * bit_t
        t1, t2 = max(rtcal, 10.0 / blf_hz), 10.0 / blf_hz
        collision = rep + t1 + rn16 + t2
        return cls(rep + t1 + preamble, collision, collision + ack + t1 + epc + t2, query - rep)


def inventory(powered: np.ndarray, strength_dbm: np.ndarray, dt: float, duration: float, times: SlotTimes,
              rng: np.random.Generator, q_start: float = 4.0, c: float = 0.3,
              capture_db: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
    """Gen2 inventory rounds over a pass.

    Parameters
    ----------
    powered : ndarray of bool, shape (N, G)
        Tag ``i`` is powered at grid time ``g * dt`` (seconds from the start).
    strength_dbm : ndarray, shape (N, G)
        Power of its reply at the reader then (for capture).
    dt, duration : float
        Grid step and length of the pass, seconds.
    times : SlotTimes
    rng : numpy Generator
        The tags' slot draws.
    q_start, c : float
        Initial ``Qfp`` and the Q algorithm's step.
    capture_db : float
        The strongest of colliding replies is read when this much above the sum of the others
        (``inf``: never).

    Returns
    -------
    t, who : ndarray, shape (R,)
        Time of each read (end of its slot, seconds) and the tag read.
    """
    powered = np.ascontiguousarray(powered, dtype=np.uint8)
    if not powered.size:
        return np.zeros(0), np.zeros(0, int)
    p_lin = np.ascontiguousarray(10.0 ** (np.asarray(strength_dbm, float) / 10.0))
    capture = 10.0 ** (capture_db / 10.0) if math.isfinite(capture_db) else math.inf
    t_all, who_all = _gen2.rounds(powered, p_lin, float(dt), float(duration), times.empty, times.collision,
                                  times.read, times.query_extra, rng, float(q_start), float(c), capture)
    return _in_slot_order(t_all, who_all.astype(int), duration)


def _in_slot_order(t_all: np.ndarray, who_all: np.ndarray, duration: float) -> tuple[np.ndarray, np.ndarray]:
    order = np.argsort(t_all, kind="stable")  # reads in the order of their slots
    t_all, who_all = t_all[order], who_all[order]
    keep = t_all <= duration
    return t_all[keep], who_all[keep]


def inventory_reference(powered: np.ndarray, strength_dbm: np.ndarray, dt: float, duration: float,
                        times: SlotTimes, rng: np.random.Generator, q_start: float = 4.0, c: float = 0.3,
                        capture_db: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
    """:func:`inventory` in numpy, round by round (the compiled loop's reference; same draws, same reads)."""
    n_grid = powered.shape[1]
    anyone = np.flatnonzero(powered.any(axis=0))
    # grid cells where the set of powered tags changes (a lone tag at Q = 0 is read until then)
    change = np.r_[np.flatnonzero(np.any(powered[:, 1:] != powered[:, :-1], axis=0)) + 1, n_grid]
    p_lin = 10.0 ** (strength_dbm / 10.0)
    capture = 10.0 ** (capture_db / 10.0) if math.isfinite(capture_db) else math.inf
    out_t, out_who = [], []
    t, qfp = 0.0, float(q_start)
    in_view: dict[int, np.ndarray] = {}
    while t < duration:
        g = min(int(t / dt), n_grid - 1)
        tags = in_view.get(g)
        if tags is None:
            tags = in_view[g] = np.flatnonzero(powered[:, g])
        if not len(tags):
            # nobody answers: the reader's Q falls to 0 and it keeps querying until a tag wakes
            k = int(np.searchsorted(anyone, g))
            if k >= len(anyone):
                break
            qfp = 0.0
            t = max(t + times.query_extra + times.empty, float(anyone[k]) * dt)
            continue
        q = round(qfp)
        if len(tags) == 1 and q == 0:
            # one tag, one slot per round: every round reads it, until the powered set changes
            until = min(duration, float(change[np.searchsorted(change, g, side="right")]) * dt)
            step = times.query_extra + times.read
            ends = t + step * np.arange(1, max(1, math.ceil((until - t) / step)) + 1)
            out_t.append(ends)
            out_who.append(np.full(len(ends), tags[0]))
            t = float(ends[-1])
            continue
        n_slots = 1 << q
        slot = (rng.random(len(tags)) * n_slots).astype(np.int64)
        same = slot[:, None] == slot[None, :]  # tags replying in the same slot (a handful: tiny matrices)
        alone = same.sum(axis=1) == 1
        if capture < math.inf and not alone.all():
            p = p_lin[tags, g]
            alone |= p >= capture * (same @ p - p)  # captured: this much above the others in its slot
        count = np.bincount(slot, minlength=n_slots)
        got = np.zeros(n_slots, bool)
        got[slot[alone]] = True
        dur = np.where(got, times.read, np.where(count == 0, times.empty, times.collision))
        dur[0] += times.query_extra
        ends = t + np.cumsum(dur)
        out_t.append(ends[slot[alone]])
        out_who.append(tags[alone])
        n_read = int(got.sum())
        n_empty = int((count == 0).sum())
        qfp = min(15.0, max(0.0, qfp + c * ((n_slots - n_read - n_empty) - n_empty)))
        t = float(ends[-1])
    if not out_t:
        return np.zeros(0), np.zeros(0, int)
    return _in_slot_order(np.concatenate(out_t), np.concatenate(out_who).astype(int), duration)
