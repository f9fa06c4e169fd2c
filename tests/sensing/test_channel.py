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


def _random_geometry(rng: np.random.Generator) -> Geometry:
    from rfcompass.world.materials import ITU_P2040
    from rfcompass.world.room import WALL_NAMES, Box, Scatterer

    mats = [m for m in ITU_P2040 if m != "metal"]
    size = (rng.uniform(4, 9), rng.uniform(4, 9), rng.uniform(2.5, 4))
    walls = {w: Surface(str(rng.choice(mats)), float(rng.uniform(0.05, 0.3))) for w in WALL_NAMES}
    panels = tuple(Panel((rng.uniform(1, size[0] - 1), rng.uniform(1, size[1] - 1), rng.uniform(0.2, 1.5)),
                         tuple(rng.normal(size=3)) if k else (0.0, 0.0, 1.0), (0, 0, 1) if k else (1, 0, 0),
                         rng.uniform(0.3, 2), rng.uniform(0.3, 2), Surface(str(rng.choice(mats)), 0.04))
                   for k in range(int(rng.integers(0, 4))))
    boxes = tuple(Box((rng.uniform(1, size[0] - 1), rng.uniform(1, size[1] - 1), 0.3),
                      (rng.uniform(0.2, 0.8), rng.uniform(0.2, 0.8), 0.4), rng.uniform(-3, 3), rng.uniform(6, 20))
                  for _ in range(int(rng.integers(0, 3))))
    scat = tuple(Scatterer((rng.uniform(0.2, size[0] - 0.2), rng.uniform(0.2, size[1] - 0.2), rng.uniform(0, 2)),
                           rng.uniform(0.01, 0.5), rng.uniform(0, 2 * np.pi)) for _ in range(int(rng.integers(0, 12))))
    return Geometry(Room(size, walls, int(rng.integers(0, 4))), panels, scat, boxes)


def test_the_compiled_channel_is_the_numpy_formulation_path_for_path():
    """one_way (the compiled kernel, rows split over threads) against one_way_reference (numpy):
    random rooms, walls, panels at any angle (the horizontal ones in TM), turned boxes, scatterers,
    tag patterns per row or one for all, with and without the dipole and the aspect term."""
    from rfcompass.world.channel import THREAD_ROWS, one_way_reference
    from rfcompass.world.tags import TagPattern

    rng = np.random.default_rng(7)
    for case in range(12):
        g = _random_geometry(rng)
        size = g.room.size
        r = 2 * THREAD_ROWS + 37 if case == 0 else int(rng.integers(1, 300))
        ant = np.column_stack([rng.uniform(0.1, size[0] - 0.1, r), rng.uniform(0.1, size[1] - 0.1, r),
                               rng.uniform(0.1, 1.5, r)])
        tag = (np.column_stack([rng.uniform(0.1, size[0] - 0.1, r), rng.uniform(0.1, size[1] - 0.1, r),
                                rng.uniform(0.0, 1.5, r)]) if case % 2 else rng.uniform(0.5, 2.5, (1, 3)))
        freq = rng.choice(np.linspace(902.75e6, 927.25e6, 50), r)
        per_row = case % 3 != 2
        pattern = [None, TagPattern(rng.uniform(-3, 3, r) if per_row else np.asarray(0.4), None, True, 0.1),
                   TagPattern(rng.uniform(-3, 3, r) if per_row else np.asarray(-1.0),
                              rng.normal(0, 0.3, (r, 2, 2)) if per_row else rng.normal(0, 0.3, (2, 2)),
                              case % 4 != 3, 0.05)][case % 3]
        fast = one_way(g, ant, tag, freq, tag_pattern=pattern)
        ref = one_way_reference(g, ant, tag, freq, tag_pattern=pattern)
        np.testing.assert_allclose(fast, ref, rtol=1e-12, atol=1e-20, err_msg=f"case {case}")


def test_a_leg_that_ends_on_a_panel_does_not_cross_it():
    """The NLOS board's posts stand on its plane: their legs are not attenuated by the board (both
    formulations; before, the rounding of a dot product decided, path by path)."""
    from rfcompass.world.channel import one_way_reference
    from rfcompass.world.room import Scatterer

    board = Panel((3.0, 2.5, 1.0), (0.9107036080223856, -0.4130604536081965, 0.0), (0, 0, 1), 1.5, 2.2,
                  Surface("wood", 0.04))
    n, e1, _ = board.axes()
    post = np.asarray(board.centre) + 0.75 * e1
    post[2] = 0.6
    room = Room(size=(6, 5, 3), max_order=0)
    alone = Geometry(room, scatterers=(Scatterer(tuple(post), 0.3, 1.0),))
    with_board = Geometry(room, panels=(board,), scatterers=alone.scatterers)
    rng = np.random.default_rng(3)
    ant = np.asarray(board.centre) + 1.5 * n + rng.normal(0, 0.3, (40, 3)) * [1, 1, 0]
    ant[:, 2] = 0.3
    tag = (np.asarray(board.centre) - 1.5 * n)[None, :] * [1, 1, 0] + [0, 0, 0.6]  # behind the board
    direct = Geometry(room, panels=(board,))
    for f in (one_way, one_way_reference):
        scattered = f(with_board, ant, tag, F) - f(direct, ant, tag, F)
        np.testing.assert_allclose(scattered, f(alone, ant, tag, F) - f(Geometry(room), ant, tag, F), rtol=1e-12)


def test_a_custom_tag_pattern_takes_the_numpy_formulation():
    from rfcompass.world.channel import one_way_reference

    g = Geometry(Room(max_order=1))
    ant = np.array([[1.0, 1.0, 0.3], [2.0, 1.5, 0.3]])
    tag = np.array([[3.0, 2.0, 0.5]])

    def half(d):
        return 0.5 * np.ones(d.shape[:-1], complex)

    np.testing.assert_allclose(one_way(g, ant, tag, F, tag_pattern=half), 0.5 * one_way(g, ant, tag, F), rtol=1e-12)
    np.testing.assert_allclose(one_way(g, ant, tag, F, tag_pattern=half),
                               one_way_reference(g, ant, tag, F, tag_pattern=half), rtol=1e-12)


def test_the_compiled_inventory_makes_the_reference_reads_draw_for_draw():
    import math

    from rfcompass.world.gen2 import SlotTimes, inventory, inventory_reference

    times = SlotTimes.of(12.5e-6, 320e3, 2)
    for seed in range(60):
        r = np.random.default_rng(seed)
        n, grid = int(r.integers(1, 14)), int(r.integers(1, 400))
        powered = np.zeros((n, grid), bool)
        for i in range(n):
            a, b = sorted(r.integers(0, grid, 2))
            powered[i, a:b + 1] = r.random() < 0.8
            if r.random() < 0.3:
                powered[i, r.integers(0, grid, 5)] ^= True
        strength = r.normal(-60, 10, (n, grid))
        capture = (math.inf, 6.0, 0.0)[seed % 3]
        dur = grid * 0.05 * r.uniform(0.8, 1.0)
        fast = inventory(powered, strength, 0.05, dur, times, np.random.default_rng([seed, 1]), 4.0, 0.3, capture)
        ref = inventory_reference(powered, strength, 0.05, dur, times, np.random.default_rng([seed, 1]), 4.0, 0.3,
                                  capture)
        np.testing.assert_array_equal(fast[0], ref[0], err_msg=f"seed {seed}")
        np.testing.assert_array_equal(fast[1], ref[1], err_msg=f"seed {seed}")
