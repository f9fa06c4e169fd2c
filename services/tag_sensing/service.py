"""``rfcompass run tag_sensing``: raw reads in, one sweep per SAR pass out.

Subscribes ``{prefix}/{reader}/reads`` (``rfc.reads`` batches), puts each pass back together
(:class:`rfcompass.mesh.convert.PassAssembler`: a batch out of sequence drops its pass),
builds the sweep with :func:`rfcompass.tag_sensing.assemble_sweep` and publishes it on
``{prefix}/{reader}/sweep`` (``rfc.sweep``). A pass that yields no sweep (no tag with enough
reads) is counted as rejected and logged.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..mesh import keys
from ..mesh.codec import Message
from ..mesh.convert import PassAssembler, sweep_body
from ..mesh.runtime import Refused, Service
from ..mesh.settings import ServiceSettings
from . import SweepConfig, assemble_sweep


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
    """

    n_positions: int = 200
    min_reads: int = 40
    min_coverage: float = 0.2
    max_open_passes: int = 4
    pi_ambiguity: bool = True

    def check(self) -> None:
        self.positive("n_positions", "min_reads", "min_coverage", "max_open_passes")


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

    def on_reads(self, msg: Message, key: str) -> None:
        if msg["reader"] != self.s.reader:
            raise Refused("unknown_robot", f"reads of reader {msg['reader']!r} on {key}; this service handles "
                          f"{self.s.reader!r}")
        done = self.assembler.add(msg.body)
        if done is None:
            return
        p, group = done
        sweep = assemble_sweep(p, self.cfg)  # InputError when no tag survives: counted, logged
        self.sweeps += 1
        self.tags_with_notes += len(sweep.notes)
        self.svc.publish(self.key, "rfc.sweep", sweep_body(sweep, self.s.reader, group), frame=sweep.frame,
                         stamp_ns=int(sweep.t_end_us) * 1000)


def main(settings: Settings, zconf) -> int:
    with Service("tag_sensing", settings, zconf) as svc:
        node = TagSensingNode(svc, settings)
        svc.subscribe(keys.READS.key(settings.prefix, reader=settings.reader), node.on_reads, expect="rfc.reads")
        svc.extra = lambda: {"sweeps": node.sweeps, "tags_with_notes": node.tags_with_notes,
                             "open_passes": len(node.assembler.open),
                             "abandoned_passes": node.assembler.abandoned}
        svc.ready()
        svc.run()
    return 0
