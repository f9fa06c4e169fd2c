"""Passes from the simulated world (``rfcompass.world``)."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

from ..reads import Pass


@dataclass
class SimSource:
    """One pass per entry of ``tracks`` (indices into the world's scene), in order."""

    world: object
    tracks: Sequence[int] = (0,)

    def passes(self) -> Iterator[Pass]:
        for i in self.tracks:
            p, _truth = self.world.sar_pass(i)
            yield p
