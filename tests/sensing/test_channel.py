"""The channel model against closed forms."""

import numpy as np
import pytest

from rfcompass.tag_sensing.reads import PHASE_LEVELS, phase_to_rad, quantise_phase, quantise_rssi
from rfcompass.world.channel import C, Geometry, _bounces, _image_coord, image_indices, one_way, round_trip
from rfcompass.world.materials import Surface
from rfcompass.world.room import Panel, Room

F = 920e6
LAM = C / F


def test_free_space_is_friis_with_spherical_phase():
    g = Geometry(Room(max_order=0))
    ant = np.array([[1.0, 1.0, 0.3]])
    tag = np.array([[3.0, 2.0, 0.3]])
    d = np.linalg.norm(tag - ant)
    h = one_way(g, ant, tag, F)[0]
    assert abs(h) == pytest.approx(LAM / (4 * np.pi * d), rel=1e-9)
    assert np.angle(h * np.exp(1j * 2 * np.pi * d / LAM)) == pytest.approx(0.0, abs=1e-9)


def test_round_trip_phase_slope_along_the_track_is_4pi_over_lambda():
    """d(phase)/ds of the backscatter channel is (4π/λ)·cos(angle to the track) at each point."""
    g = Geometry(Room(size=(50, 50, 10), max_order=0))
    s = np.linspace(0, 1.0, 401)
    ant = np.column_stack([10 + s, np.full_like(s, 10.0), np.full_like(s, 1.0)])
    tag = np.array([[10.3, 12.0, 1.0]])
    phase = -np.unwrap(np.angle(round_trip(one_way(g, ant, tag, F))))
    slope = np.gradient(phase, s)
    d_vec = ant - tag
    cos_a = d_vec[:, 0] / np.linalg.norm(d_vec, axis=1)  # d(distance)/ds
    np.testing.assert_allclose(slope[2:-2], 4 * np.pi / LAM * cos_a[2:-2], rtol=0, atol=1e-3 * 4 * np.pi / LAM)


def test_image_path_lengths_of_first_order_images():
    room = Room(size=(6.0, 5.0, 3.0), max_order=1)
    a = np.array([1.0, 2.0, 0.5])
    t = np.array([4.0, 1.5, 0.2])
    expected = {
        (-1, 0, 0): np.linalg.norm(a - [-t[0], t[1], t[2]]),
        (1, 0, 0): np.linalg.norm(a - [12.0 - t[0], t[1], t[2]]),
        (0, -1, 0): np.linalg.norm(a - [t[0], -t[1], t[2]]),
        (0, 0, 1): np.linalg.norm(a - [t[0], t[1], 6.0 - t[2]]),
    }
    for u, length in expected.items():
        img = np.array([_image_coord(t[i], u[i], room.size[i]) for i in range(3)])
        assert np.linalg.norm(a - img) == pytest.approx(length)
    assert len(image_indices(1)) == 7 and len(image_indices(2)) == 25
    assert _bounces(2) == (1, 1) and _bounces(-3) == (2, 1) and _bounces(1) == (0, 1)


def test_single_wall_reflection_matches_a_hand_computed_ray():
    """A room with only one reflecting wall: channel = direct + Γ(θ)·image path."""
    metal = Surface("metal", 0.01)
    glassless = {n: Surface("ceiling_board", 1e-6) for n in ("x1", "y0", "y1", "floor", "ceiling")}
    room = Room(size=(6.0, 5.0, 3.0), walls={"x0": metal, **glassless}, max_order=1)
    a = np.array([[2.0, 2.5, 1.5]])
    t = np.array([[3.0, 2.5, 1.5]])
    h = one_way(Geometry(room), a, t, F)[0]
    k = 2 * np.pi / LAM
    direct = LAM / (4 * np.pi * 1.0) * np.exp(-1j * k * 1.0)
    image = -1.0 * LAM / (4 * np.pi * 5.0) * np.exp(-1j * k * 5.0)  # PEC, TE, normal incidence: Γ = -1
    # the other surfaces are a micrometre of ceiling board: reflection below 1e-4
    assert h == pytest.approx(direct + image, abs=2e-4 * abs(direct))


def test_board_transmission_at_normal_incidence_is_the_slab_formula():
    room = Room(size=(20, 20, 10), max_order=0)
    board = Panel((5.0, 5.0, 2.0), (1, 0, 0), (0, 0, 1), 1.5, 2.2, Surface("wood", 0.04))
    a = np.array([[4.0, 5.0, 2.0]])
    t = np.array([[6.0, 5.0, 2.0]])
    free = one_way(Geometry(room), a, t, F)[0]
    through = one_way(Geometry(room, [board]), a, t, F)[0]
    _, trans = Surface("wood", 0.04).coefficients(1.0, F)
    assert through / free == pytest.approx(trans)
    assert 0.8 < abs(trans) < 1.0  # 4 cm of wood at 920 MHz: a fraction of a dB, a phase delay
    beside = np.array([[6.0, 7.0, 2.0]])  # misses the 1.5 m wide board
    assert one_way(Geometry(room, [board]), a, beside, F)[0] == pytest.approx(one_way(Geometry(room), a, beside, F)[0])


def test_phase_and_rssi_quantisation_steps():
    step = 2 * np.pi / PHASE_LEVELS
    p = np.array([0.0, step * 0.49, step * 0.51, 2 * np.pi - step * 0.4, 7.0])
    q = quantise_phase(p)
    assert q.tolist() == [0, 0, 1, 0, round((7.0 - 2 * np.pi) / step)]
    assert np.max(np.abs(np.angle(np.exp(1j * (phase_to_rad(quantise_phase(np.linspace(0, 6.2, 999)))
                                                - np.linspace(0, 6.2, 999)))))) <= step / 2 + 1e-12
    assert quantise_rssi([-52.26, -52.24, -60.75]).tolist() == [-52.5, -52.0, -61.0]
