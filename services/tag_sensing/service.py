"""``rfcompass run tag_sensing``: raw reads in, one sweep per SAR pass out.

Subscribes ``{prefix}/{reader}/reads`` (``rfc.reads`` batches), puts each pass back together
(:class:`rfcompass.tag_sensing.convert.PassAssembler`), builds the sweep with
:func:`rfcompass.tag_sensing.assemble_sweep` and publishes it on ``{prefix}/{reader}/sweep``
(``rfc.sweep``). A pass of which no tag was read often enough (``min_reads``, ``min_coverage``)
is published as an **empty sweep** — no tags, the track's antenna positions, every tag it read in
``dropped`` with why — and counted (``empty_sweeps``): the pass was made, and the scan's consumers
(the proximity stage combining a scan's sweeps, the planner waiting for its estimate) act on the
sweeps that came at once instead of waiting out their timeouts for one that never would. A pass
that is unusable itself (the antenna did not move, NaN) is counted as rejected and logged.

Nothing is lost silently. Batches carry their ``seq`` within the pass and the last one says so:
a batch missing before a later one (a gap), a pass whose last batch has not come
``stall_timeout`` seconds after the one before (stalled: longer than Zenoh's 10 s lease, after
which a silent session is closed and what it held is gone), a batch that comes twice or after
its pass are noted. Batches lost on the way (a router restarting, a link down) are asked for
again before any of that: ``reads`` is a recovered key of the key table, so the reader publishes
it through a Zenoh advanced publisher that keeps its last 64 batches and this service reads it
through an advanced subscriber, which finds the gap in the publisher's sequence (or, for the last
batches, in its heartbeat), queries the cache and delivers them in order; what the cache no longer
holds is counted ``missed`` in the status (``keys``). An incomplete pass is completed from the
batches that arrived — the sweep is assembled when they still cover enough of the track
(``min_coverage``, ``min_reads``), the same test as for any pass — or else counted lost and
published empty, as any pass that kept no tag. The status counts it all (``gaps``, ``stalls``,
``late``, ``passes_incomplete``, ``passes_recovered``, ``passes_lost``, ``empty_sweeps``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from ..core.errors import InputError
from ..mesh import keys
from ..mesh.codec import Message
from ..mesh.runtime import Refused, Service
from ..mesh.settings import ServiceSettings
from . import SweepConfig, assemble_sweep
from .convert import Assembled, PassAssembler, sweep_body


@dataclass
class Settings(ServiceSettings):
    """Sweep assembly settings (see :class:`rfcompass.tag_sensing.SweepConfig`).

    Attributes
    ----------
    n_positions : int
        Antenna positions the sweep is resampled to.
    min_reads : int
        Reads a tag needs to be in the sweep.
    min_coverage : float
        Fraction of the track its reads must span (bins without a read hold zero samples).
    max_open_passes : int
        Incomplete passes kept at once.
    pi_ambiguity : bool
        The reader may report a phase as θ or θ + π (Impinj readers do): resolve it while
        assembling (:mod:`rfcompass.tag_sensing.sweep`); ``false`` only for a reader known not to.
    stall_timeout : float
        Seconds without a batch after which an open pass is completed from what arrived.
    """

    n_positions: int = 200
    min_reads: int = 40
    min_coverage: float = 0.2
    max_open_passes: int = 4
    pi_ambiguity: bool = True
    stall_timeout: float = 15.0

    def check(self) -> None:
        self.positive("n_positions", "min_reads", "min_coverage", "max_open_passes", "stall_timeout")


class TagSensingNode:
    def __init__(self, svc: Service, s: Settings):
        self.svc = svc
        self.s = s
        self.cfg = SweepConfig(n_positions=s.n_positions, min_reads=s.min_reads, min_coverage=s.min_coverage,
                               pi_ambiguity=s.pi_ambiguity)
        self.assembler = PassAssembler(s.max_open_passes)
        self.key = keys.SWEEP.key(s.prefix, reader=s.reader)
        self.sweeps = 0
        self.tags_with_notes = 0  # tags kept with some of their reads left out (ambiguous π)
        self.incomplete = 0  # passes with batches lost or a last batch that never came
        self.recovered = 0  # ... that still gave a sweep
        self.lost = 0  # ... that did not
        self.empty = 0  # passes published as empty sweeps (no tag read often enough)

    def on_reads(self, msg: Message, key: str) -> None:
        if msg["reader"] != self.s.reader:
            raise Refused("unknown_robot", f"reads of reader {msg['reader']!r} on {key}; this service handles "
                          f"{self.s.reader!r}")
        done = self.assembler.add(msg.body, time.monotonic())
        if done is not None:
            self.complete(done)

    def check_stalls(self) -> None:
        """Complete the passes that stopped (their last batch has not come): from the loop's timer."""
        for done in self.assembler.expire(time.monotonic(), self.s.stall_timeout):
            self.svc._guard(f"stalled pass {done.pass_.pass_id}", self.complete, done)

    def complete(self, done: Assembled) -> None:
        p, group = done.pass_, done.group
        if not done.complete:
            self.incomplete += 1
            self.svc.log.warning("%s: completing it from the batches that arrived", done.describe())
        try:
            sweep = assemble_sweep(p, self.cfg, empty_ok=True)  # InputError for an unusable pass: counted, logged
        except InputError as exc:
            if not done.complete:
                self.lost += 1
                raise InputError(f"{done.describe()}; what arrived gives no sweep: {exc}") from exc
            raise
        if not sweep.epcs:
            self.empty += 1
            if not done.complete:
                self.lost += 1
            self.svc.log.info("%s: no tag read often enough (%s); published as an empty sweep", done.describe(),
                              "; ".join(f"{k}: {v}" for k, v in sweep.dropped.items()) or "no reads")
        elif not done.complete:
            self.recovered += 1
        self.sweeps += 1
        self.tags_with_notes += len(sweep.notes)
        self.svc.publish(self.key, "rfc.sweep", sweep_body(sweep, self.s.reader, group), frame=sweep.frame,
                         stamp_ns=int(sweep.t_end_us) * 1000)


def main(settings: Settings, zconf) -> int:
    with Service("tag_sensing", settings, zconf) as svc:
        node = TagSensingNode(svc, settings)
        svc.subscribe(keys.READS.key(settings.prefix, reader=settings.reader), node.on_reads, expect="rfc.reads")
        svc.call_every(1.0, node.check_stalls)
        a = node.assembler
        svc.extra = lambda: {"sweeps": node.sweeps, "tags_with_notes": node.tags_with_notes,
                             "open_passes": len(a.open), "abandoned_passes": a.abandoned,
                             "gaps": a.gaps, "stalls": a.stalls, "late": a.late,
                             "passes_incomplete": node.incomplete, "passes_recovered": node.recovered,
                             "passes_lost": node.lost, "empty_sweeps": node.empty}
        svc.ready()
        svc.run()
    return 0
