"""``rfcompass record``: the wire recorder (:mod:`rfcompass.mesh.record`) with the view's scene in MCAP files.

The recorder writes what the wire carried and knows no stage; this command adds, in an MCAP file
and with the Foxglove SDK (extra ``view``), the scene of :class:`~rfcompass.view.scene.McapScene`
on ``/rfcompass/scene``, ``/rfcompass/tf`` and ``/rfcompass/log``, so that Foxglove plays the
recording as a movie. ``--no-scene`` leaves it out; our own format never has it.
"""

from __future__ import annotations

import argparse
import sys
import time

from ..mesh import record


def configure(parser: argparse.ArgumentParser) -> None:
    record.configure(parser)
    parser.add_argument("--no-scene", dest="scene", action="store_false",
                        help="MCAP: leave out the Foxglove scene channels")


def scene(recording, session, prefix: str):
    """The scene beside ``recording``'s wire channels, starting from the catalog and the room; None without the SDK.

    Returns the callable :func:`rfcompass.mesh.record.run` gives every record.
    """
    from .scene import McapScene

    try:
        drawn = McapScene(recording, prefix=prefix)
    except ImportError:
        print("rfcompass record: no Foxglove SDK (pip install 'rf-compass[view]'): the MCAP file has the wire "
              "channels only, no scene", file=sys.stderr)
        return None
    from .cli import fetch_context

    drawn.write(fetch_context(drawn.scene, session, prefix), time.time_ns())
    return drawn.add


def run(args: argparse.Namespace) -> int:
    return record.run(args, scene=scene if args.scene else None)
