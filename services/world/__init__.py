"""The simulated world: room, tagged bodies, RF channel, reader robot and robot kinematics."""

from .channel import Geometry, one_way, round_trip
from .materials import Surface
from .reader import PassTruth, ReaderConfig, Track, simulate_pass
from .robot import Manipulator, SlipModel, TagMount
from .room import Panel, Room, Scatterer
from .scene import ROOMS, Scene, TagTruth, World, load_catalog, preset

__all__ = [
    "ROOMS", "Geometry", "Manipulator", "Panel", "PassTruth", "ReaderConfig", "Room", "Scatterer", "Scene",
    "SlipModel", "Surface", "TagMount", "TagTruth", "Track", "World", "load_catalog", "one_way", "preset",
    "round_trip", "simulate_pass",
]
