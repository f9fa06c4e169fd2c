"""Proximity matrix: methods registry, combination of several sweeps, free-space ordering."""

import numpy as np
import pytest

from rfcompass.core.errors import InputError
from rfcompass.proximity import REGISTRY, get_method, proximity_matrix
from rfcompass.tag_sensing import Sweep

C = 299_792_458.0
EPC = [f"E2801160000100000000000{i}" for i in range(4)]


def free_space_sweep(points, heading=0.0, centre=(0.0, 0.0)):
    k = 2 * np.pi * 920e6 / C
    s = np.linspace(-0.6, 0.6, 200)
    u = np.array([np.cos(heading), np.sin(heading), 0.0])
    ant = s[:, None] * u[None, :] + np.array([centre[0], centre[1], 0.3])
    iq = np.vstack([np.exp(-2j * k * np.linalg.norm(ant - p, axis=1)) for p in points])
    return Sweep(tuple(EPC[: len(points)]), ant, iq, 920e6)


def test_registry_builds_every_method_and_rejects_unknown_ones():
    for name in REGISTRY:
        assert get_method(name).name == name
    with pytest.raises(InputError, match="unknown proximity method"):
        get_method("psychic")
    with pytest.raises(InputError, match="bad option"):
        get_method("sar_dtw", colour="blue")


def test_several_sweeps_are_averaged_or_combined_by_the_method():
    pts = [np.array([0.1, 2.0, 0.05]), np.array([0.3, 2.0, 0.1]), np.array([-0.2, 2.4, 0.1])]
    sw = free_space_sweep(pts)
    one = proximity_matrix(sw, [EPC[0]], EPC[1:3], "sar_dtw").distance
    two = proximity_matrix([sw, sw], [EPC[0]], EPC[1:3], "sar_dtw")
    np.testing.assert_allclose(two.distance, one)
    assert two.n_sweeps == 2
    a1 = proximity_matrix(sw, [EPC[0]], EPC[1:3], "phase_along", range_floor=0.0).distance
    a2 = proximity_matrix([sw, sw], [EPC[0]], EPC[1:3], "phase_along", range_floor=0.0).distance
    np.testing.assert_allclose(a2, np.sqrt(2) * a1)


def test_phase_along_measures_the_along_track_separation_in_metres():
    pts = [np.array([0.0, 2.0, 0.1]), np.array([0.2, 2.0, 0.1]), np.array([0.0, 2.3, 0.1])]
    d = proximity_matrix(free_space_sweep(pts), [EPC[0]], EPC[1:3], "phase_along", range_floor=0.0).distance[0]
    assert d[0] == pytest.approx(0.2, abs=0.01)  # 20 cm along the track
    assert d[1] < 0.05  # 30 cm in range: hardly seen from one track
    floored = proximity_matrix(free_space_sweep(pts), [EPC[0]], EPC[1:3], "phase_along").distance[0]
    np.testing.assert_allclose(floored, np.hypot(d, 0.1))
    # a second track at 90 deg sees the range offset as along-track
    both = proximity_matrix([free_space_sweep(pts), free_space_sweep(pts, heading=np.pi / 2, centre=(2.0, 2.1))],
                            [EPC[0]], EPC[1:3], "phase_along", range_floor=0.0).distance[0]
    assert both[1] > 0.2


def test_object_and_robot_lists_are_checked():
    sw = free_space_sweep([np.array([0.0, 2.0, 0.1]), np.array([0.2, 2.0, 0.1])])
    with pytest.raises(InputError, match="both"):
        proximity_matrix(sw, [EPC[0]], [EPC[0], EPC[1]])
    with pytest.raises(InputError, match="not in sweep"):
        proximity_matrix(sw, [EPC[0]], [EPC[3]])
