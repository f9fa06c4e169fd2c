"""Fixtures shared by the suite: one scan of the demo's chain drawn from the simulated world.

The world's passes cost seconds each, so the scan the sensing tests and the proximity service's
tests both read is simulated once per session.
"""

from __future__ import annotations

import pytest

from rfcompass.catalog.model import default_catalog


def scan_sweeps(seed: int = 2, distance: float = 0.65, n: int = 4, stand: float = 1.2, length: float = 2.0,
                room: str = "small_lab"):
    """The sweeps of one ``scan`` plan of ``n`` passes round the robot, the world and the tracks.

    Defaults: the demo's passes (2 m long, 1.2 m from the robot) in the fetch task's scene, the
    part ``distance`` m off (0.65 m: where the planner stops to position the hand).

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

    scene = fetch_scene(room, seed, "table_leg_3", distance)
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
