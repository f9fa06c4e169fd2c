"""Fixtures shared by the suite: one scan of the demo's chain drawn from the simulated world.

The world's passes cost seconds each, so the scan the sensing tests and the proximity service's
tests both read is simulated once per session.
"""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from rfcompass.catalog.model import default_catalog
from rfcompass.core.errors import InputError


def scan_sweeps(seed: int = 2, distance: float = 0.65, n: int = 4, stand: float = 1.2, length: float = 2.0,
                room: str = "small_lab", realism=None):
    """The sweeps of one ``scan`` plan of ``n`` passes round the robot, the world and the tracks.

    Defaults: the demo's passes (2 m long, 1.2 m from the robot) in the fetch task's scene, the
    part ``distance`` m off (0.65 m: where the planner stops to position the hand); the world's
    realistic defaults unless ``realism`` (a :class:`rfcompass.world.Realism`) says otherwise.

    Returns
    -------
    sweeps : list of Sweep
        One per pass, antenna positions in the reader robot's odometry frame.
    world : World
        After the passes (its truth is the evaluation's, never the estimator's).
    tracks : list of Track
        The passes, room frame.
    """
    from rfcompass.tag_sensing import SweepConfig, assemble_sweep
    from rfcompass.world import World
    from rfcompass.world.service import fetch_scene
    from rfcompass.world.tracks import scan_plan

    scene = fetch_scene(room, seed, "table_leg_3", distance, realism=realism)
    world = World(scene, catalog=default_catalog().to_file_dict())
    tracks = scan_plan(world.robot.base2world, scene.room.size, n, stand, length)
    sweeps = [assemble_sweep(world.sar_pass(t, pass_id=f"p{i}")[0], SweepConfig()) for i, t in enumerate(tracks)]
    return sweeps, world, tracks


@pytest.fixture(scope="session")
def demo_scan():
    """:func:`scan_sweeps` with its defaults, once per session (read-only: do not modify)."""
    return scan_sweeps()


@pytest.fixture(scope="session")
def scan_factory():
    """:func:`scan_sweeps` itself, for a scan of other settings."""
    return scan_sweeps


class SteppedService:
    """Publishing recorded; ``call_later`` queued and run by :meth:`pump` (one loop turn per call)."""

    def __init__(self):
        self.published: list[tuple[str, str, dict, int]] = []
        self.timers: list = []
        self.log = SimpleNamespace(warning=lambda *a, **k: None, info=lambda *a, **k: None,
                                   error=lambda *a, **k: None)
        self.state = ""

    def publish(self, key, schema, body, *, frame="", stamp_ns=None):
        self.published.append((key, schema, body, stamp_ns))

    def call_later(self, delay, fn):
        self.timers.append(fn)

    def post(self, fn):
        fn()

    def set_state(self, state):
        self.state = state

    def _guard(self, where, fn, *args):
        try:
            return fn(*args)
        except InputError:
            return None

    def pump(self, n: int = 1) -> int:
        done = 0
        while self.timers and done < n:
            self.timers.pop(0)()
            done += 1
        return done

    def last(self, schema):
        """The body of the last message of ``schema`` published."""
        return [b for _k, s, b, _t in self.published if s == schema][-1]

    def states(self):
        return [b for _k, s, b, _t in self.published if s == "rfc.cmd.state"]


@pytest.fixture
def stepped_world():
    """A factory: ``(svc, node)``, a world node (scene seed 3, the part 2 m off, ``settings`` on top)
    in process on a :class:`SteppedService`, started, with a planner's token seen (so the motion
    guard lets it move)."""
    from rfcompass.world.service import Settings as WorldSettings
    from rfcompass.world.service import WorldNode

    def make(**settings):
        s = WorldSettings(**{"seed": 3, "distance": 2.0, **settings})
        s.check()
        svc = SteppedService()
        node = WorldNode(svc, s, default_catalog(), background=False)
        node.start()
        node.on_planner_token("rfc/svc/planner/main", True)
        return svc, node

    make.service = SteppedService  # the stand-in alone, for a node built otherwise
    return make


def _refs(node):
    """Every ``$ref`` value in a JSON document, depth first."""
    if isinstance(node, dict):
        for k, v in node.items():
            if k == "$ref":
                yield v
            else:
                yield from _refs(v)
    elif isinstance(node, list):
        for v in node:
            yield from _refs(v)


@pytest.fixture(scope="session")
def schema_refs():
    """A function: every ``$ref`` value in a JSON document."""
    return _refs
