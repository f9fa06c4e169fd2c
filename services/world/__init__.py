"""The simulated world: room, tagged bodies, RF channel, reader robot and robot kinematics."""

from .channel import Geometry, one_way, round_trip
from .materials import Surface
from .reader import PassTruth, ReaderConfig, Track, simulate_pass
from .realism import Realism
from .robot import Manipulator, SlipModel, TagMount
from .room import Panel, Room, Scatterer
from .scene import ROOMS, Scene, TagTruth, World, load_catalog, preset
from .tracks import plan_time, ring_tracks, scan_plan, track_at

__all__ = [
    "ROOMS",
    "Geometry",
    "Manipulator",
    "Panel",
    "PassTruth",
    "ReaderConfig",
    "Realism",
    "Room",
    "Scatterer",
    "Scene",
    "SlipModel",
    "Surface",
    "TagMount",
    "TagTruth",
    "Track",
    "World",
    "load_catalog",
    "one_way",
    "plan_time",
    "preset",
    "ring_tracks",
    "round_trip",
    "scan_plan",
    "simulate_pass",
    "track_at",
]
