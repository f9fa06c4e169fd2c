"""DTW against a brute-force reference; SAR profile steering."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rfcompass.proximity.dtw import dtw_matrix, dtw_reference
from rfcompass.proximity.profiles import SPEED_OF_LIGHT, sar_profiles


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 30), st.integers(0, 30), st.sampled_from(["abs", "sq"]), st.integers(0, 10**6))
def test_vectorised_dtw_equals_the_textbook_recursion(length, band, cost, seed):
    rng = np.random.default_rng(seed)
    a = rng.random((2, length))
    b = rng.random((3, length))
    got = dtw_matrix(a, b, band=band, cost=cost)
    ref = np.array([[dtw_reference(x, y, band=min(band, length - 1), cost=cost) for y in b] for x in a])
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-9)


def test_dtw_of_a_shifted_copy_is_smaller_than_of_another_shape():
    x = np.exp(-0.5 * ((np.arange(90) - 40) / 4.0) ** 2)
    shifted = np.roll(x, 3)
    other = np.exp(-0.5 * ((np.arange(90) - 20) / 4.0) ** 2)
    d = dtw_matrix(x[None], np.vstack([x, shifted, other]), band=9)[0]
    assert d[0] == 0.0 and d[1] < 0.2 * d[2]


def test_dtaidistance_agrees_with_our_squared_cost():
    dtai = pytest.importorskip("dtaidistance.dtw", reason="dtaidistance is in the test extra")
    rng = np.random.default_rng(0)
    a, b = rng.random(91), rng.random(91)
    # dtaidistance's window w allows |i - j| < w, our band allows |i - j| <= band
    assert dtai.distance(a, b, window=10, use_c=True) == pytest.approx(dtw_matrix(a, b, band=9, cost="sq")[0, 0])


def test_round_trip_steering_puts_the_peak_at_the_source_angle():
    f = 920e6
    k = 2 * np.pi * f / SPEED_OF_LIGHT
    s = np.linspace(-0.6, 0.6, 200)
    ant = np.column_stack([s, np.zeros_like(s), np.zeros_like(s)])
    angles = np.radians(np.arange(0, 181))
    for true_deg in (60, 90, 110):
        src = 50.0 * np.array([np.cos(np.radians(true_deg)), np.sin(np.radians(true_deg)), 0.0])
        iq = np.exp(-2j * k * np.linalg.norm(ant - src, axis=1))[None]
        rt = sar_profiles(ant, iq, f, angles)[0]
        assert abs(np.degrees(angles[np.argmax(rt)]) - true_deg) <= 1
        one_way = sar_profiles(ant, iq, f, angles, round_trip=False)[0]
        if true_deg != 90:  # one-way steering misplaces every off-broadside path
            assert abs(np.degrees(angles[np.argmax(one_way)]) - true_deg) > 5
