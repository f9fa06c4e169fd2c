"""Sweeps assembled from shuffled, hopping and π-flipped reads."""

import itertools
import math

import numpy as np
import pytest

from rfcompass.core.errors import InputError
from rfcompass.tag_sensing import FrequencyPlan, Pass, ReaderOdometry, ReadLog, SweepConfig, assemble_sweep
from rfcompass.tag_sensing.reads import quantise_phase
from rfcompass.tag_sensing.sweep import (
    FCC_TOP_HZ,
    SPEED_OF_LIGHT,
    _best_turns,
    fit_pieces,
    max_pass_speed,
    pieces,
    resolve_pieces,
)

C = 299_792_458.0
TAGS = {"E28011600001000000000001": np.array([0.4, 2.0, 0.1]),
        "E28011600001000000000002": np.array([-0.3, 1.5, 0.1])}


def synthetic_pass(rng, plan, n=3000, speed=0.1, length=1.2, dwell=0.2, offsets=None, rare=None, tags=None,
                   noise=0.0):
    """Free-space reads of ``tags`` (default TAGS) by an antenna moving along x, with per-channel
    reader offsets and Gaussian phase noise (rad)."""
    tags = TAGS if tags is None else tags
    dur = length / speed
    t = np.sort(rng.uniform(0, dur, n))
    x = speed * t
    ch = (np.floor(t / dwell).astype(int) * 7) % len(plan)
    f = np.asarray(plan.frequencies_hz)[ch]
    offsets = rng.uniform(0, 2 * np.pi, len(plan)) if offsets is None else offsets
    epcs = np.array(list(tags))[rng.integers(0, len(tags), n)]
    pos = np.array([tags[e] for e in epcs])
    d = np.linalg.norm(pos - np.column_stack([x, np.zeros(n), np.full(n, 0.3)]), axis=1)
    phase = 4 * np.pi * f * d / C + offsets[ch] + rng.normal(0.0, noise, n) * (noise > 0)
    reads = ReadLog.from_columns(epcs, np.ones(n), ch + 1, quantise_phase(phase), np.full(n, -50.0),
                                 (1_000_000 + t * 1e6).astype(np.int64))
    if rare:
        extra = ReadLog.from_columns([rare] * 5, [1] * 5, [1] * 5, [0] * 5, [-60.0] * 5,
                                     (1_000_000 + np.linspace(0, dur, 5) * 1e6).astype(np.int64))
        reads = ReadLog.concatenate([reads, extra])
    t_odo = np.arange(0, dur + 1e-9, 0.02)
    odo = ReaderOdometry((1_000_000 + t_odo * 1e6).astype(np.int64),
                         np.column_stack([speed * t_odo, 0 * t_odo, 0 * t_odo]), (0.0, 0.0, 0.3))
    return Pass(reads, odo, plan, "p"), d, f


def expected_iq(antenna_xyz, ref_hz, tags=None):
    return {e: np.exp(-1j * 4 * np.pi * ref_hz * np.linalg.norm(antenna_xyz - p, axis=1) / C)
            for e, p in (TAGS if tags is None else tags).items()}


def coherence(a, b):
    """Coherence of a sweep row ``a`` with the model ``b`` where ``a`` holds samples (bins without a
    read of the tag are zero, not interpolated)."""
    held = a != 0
    return abs(np.vdot(a[held], b[held])) / (np.linalg.norm(a[held]) * np.linalg.norm(b[held]))


def test_shuffled_reads_give_the_same_sweep():
    rng = np.random.default_rng(1)
    p, _, _ = synthetic_pass(rng, FrequencyPlan.fixed(920e6))
    order = rng.permutation(len(p.reads))
    shuffled = Pass(p.reads.select(order), p.odometry, p.plan, "p")
    a, b = assemble_sweep(p), assemble_sweep(shuffled)
    assert a.epcs == b.epcs
    np.testing.assert_allclose(a.iq, b.iq)
    np.testing.assert_allclose(a.antenna_xyz, b.antenna_xyz)


def test_fixed_channel_samples_follow_the_round_trip_phase():
    rng = np.random.default_rng(2)
    p, _, _ = synthetic_pass(rng, FrequencyPlan.fixed(920e6))
    sw = assemble_sweep(p, SweepConfig(n_positions=120))
    assert sw.antenna_xyz.shape == (120, 3) and sw.iq.shape == (2, 120)
    exp = expected_iq(sw.antenna_xyz, 920e6)
    for e, row in zip(sw.epcs, sw.iq, strict=True):
        assert coherence(row, exp[e]) > 0.999


@pytest.mark.parametrize("stitch", ["joint", "per_tag"])
def test_hopping_reads_are_stitched_to_one_coherent_sweep(stitch):
    """50 FCC channels with random reader offsets: stitched samples keep the geometry's phase."""
    rng = np.random.default_rng(3)
    plan = FrequencyPlan.fcc()
    p, _, _ = synthetic_pass(rng, plan, n=4000)
    sw = assemble_sweep(p, SweepConfig(n_positions=150, stitch=stitch))
    exp = expected_iq(sw.antenna_xyz, sw.frequency_hz)
    for e, row in zip(sw.epcs, sw.iq, strict=True):
        assert coherence(row, exp[e]) > 0.98
    # without stitching (each read taken at face value) the hop offsets scramble the phase
    raw = p.reads.samples()
    assert abs(np.mean(raw[p.reads.epc == sw.epcs[0]] / np.abs(raw[p.reads.epc == sw.epcs[0]]))) < 0.5


def test_joint_stitching_with_many_noisy_tags():
    """Thirteen tags, 0.15 rad phase noise: the shared per-channel offset is estimated from all."""
    gen = np.random.default_rng(7)
    tags = {f"E280116000010000000000{i:02d}": np.array([gen.uniform(-0.6, 0.6), gen.uniform(1.5, 2.5), 0.1])
            for i in range(13)}
    for seed in range(3):
        rng = np.random.default_rng(seed)
        p, _, _ = synthetic_pass(rng, FrequencyPlan.fcc(), n=5000, tags=tags, noise=0.15)
        mean = {}
        for stitch in ("joint", "per_tag"):
            sw = assemble_sweep(p, SweepConfig(n_positions=150, stitch=stitch, min_reads=20))
            exp = expected_iq(sw.antenna_xyz, sw.frequency_hz, tags)
            mean[stitch] = np.mean([coherence(row, exp[e]) for e, row in zip(sw.epcs, sw.iq, strict=True)])
        # per-tag stitching random-walks over ~60 noisy hops (measured ~0.7); joint stays coherent
        assert mean["joint"] > 0.95 and mean["per_tag"] < mean["joint"] - 0.1


def test_rarely_read_tags_are_dropped_with_a_reason():
    rng = np.random.default_rng(4)
    p, _, _ = synthetic_pass(rng, FrequencyPlan.fixed(), rare="E28011600001000000000099")
    sw = assemble_sweep(p)
    assert "E28011600001000000000099" not in sw.epcs
    assert "min_reads" in sw.dropped["E28011600001000000000099"]
    with pytest.raises(InputError, match="dropped"):
        sw.index("E28011600001000000000099")


def test_reads_outside_the_odometry_are_an_error():
    rng = np.random.default_rng(5)
    p, _, _ = synthetic_pass(rng, FrequencyPlan.fixed())
    late = ReadLog(p.reads.epc, p.reads.antenna_id, p.reads.channel_index, p.reads.phase_raw, p.reads.rssi_dbm,
                   p.reads.timestamp_us + 10**9)
    with pytest.raises(InputError, match="time span"):
        assemble_sweep(Pass(late, p.odometry, p.plan))


def test_read_records_round_trip_and_reject_bad_records():
    log = ReadLog.from_records([{"epc": "e28011600001000000000001", "antenna_id": 1, "channel_index": 3,
                                 "phase_raw": 4095, "rssi_dbm": -50.5, "timestamp_us": 12}])
    assert ReadLog.from_records(log.to_records()).to_records() == log.to_records()
    assert log.epc[0] == "E28011600001000000000001"
    with pytest.raises(InputError, match="record 0"):
        ReadLog.from_records([{"epc": "E28011600001000000000001", "channel_index": 1, "phase_raw": 4096,
                               "rssi_dbm": -50, "timestamp_us": 1}])
    with pytest.raises(InputError, match="24 hex"):
        ReadLog.from_records([{"epc": "E2801", "channel_index": 1, "phase_raw": 1, "rssi_dbm": -50,
                               "timestamp_us": 1}])


# --- the reader's π ambiguity -----------------------------------------------------------
def flipped(p: Pass, seed: int) -> Pass:
    """The same reads with π added to a random half of them, as an Impinj reader may report."""
    r = p.reads
    flip = np.random.default_rng(seed).random(len(r)) < 0.5
    raw = ((r.phase_raw.astype(np.int64) + 2048 * flip) % 4096).astype(np.uint16)
    return Pass(ReadLog(r.epc, r.antenna_id, r.channel_index, raw, r.rssi_dbm, r.timestamp_us), p.odometry, p.plan,
                p.pass_id)


def same_up_to_a_phase(a: np.ndarray, b: np.ndarray) -> float:
    """Largest sample-wise phase difference of two rows after removing their mean difference, rad."""
    d = b * np.conj(a)
    d = d[np.abs(d) > 0]
    return float(np.max(np.abs(np.angle(d * np.exp(-1j * np.angle(d.sum()))))))


def test_max_pass_speed_is_lambda_over_8_per_read_at_the_stated_share_of_gaps():
    lam = SPEED_OF_LIGHT / FCC_TOP_HZ
    v = max_pass_speed(30.0)
    assert v == pytest.approx(30.0 * lam / 8 / math.log(100.0))
    assert 0.25 < v < 0.28  # the world's default pass (0.1 m/s) is well inside
    # at that speed the travel between two Poisson reads exceeds λ/8 in 1 % of the gaps
    gaps = np.random.default_rng(0).exponential(v / 30.0, 200_000)
    assert np.mean(gaps > lam / 8) == pytest.approx(0.01, abs=0.002)
    assert max_pass_speed(60.0) == pytest.approx(2 * v)
    with pytest.raises(InputError, match="read rate"):
        max_pass_speed(0.0)


def test_dynamic_programme_finds_the_best_turns():
    rng = np.random.default_rng(1)
    reach, m = 3, 9
    J = rng.normal(size=(m, reach))
    for lag in range(1, reach + 1):
        J[:lag, lag - 1] = 0.0  # no piece before the first

    def score(t):
        return sum(J[j, lag - 1] * (1 if t[j] == t[j - lag] else -1) for j in range(m) for lag in range(1, reach + 1)
                   if j - lag >= 0)

    best = max((score((0, *t)), (0, *t)) for t in itertools.product((0, 1), repeat=m - 1))
    got = _best_turns(J, reach)
    assert score(tuple(int(v) for v in got)) == pytest.approx(best[0])


def test_a_piece_line_is_fitted_through_flipped_reads_and_each_read_put_back():
    rng = np.random.default_rng(2)
    s = np.sort(rng.uniform(0.0, 0.02, 40))
    slope = 25.0  # rad/m, under the round trip's 4π/λ
    true = 1.0 + slope * s + rng.normal(0, 0.05, len(s))
    flip = rng.random(len(s)) < 0.5
    phase = np.mod(true + np.pi * flip, 2 * np.pi)
    piece = np.zeros(len(s), int)
    max_slope = 4 * np.pi * FCC_TOP_HZ / SPEED_OF_LIGHT
    fit = fit_pieces(phase, np.ones(len(s)), s, piece, max_slope)
    assert fit.slope2[0] == pytest.approx(2 * slope, abs=2 * max_slope / 32)  # the periodogram's grid step
    turn = resolve_pieces(phase, s, piece, fit)
    # the resolved phases are the true ones up to one π for the whole piece
    d = np.angle(np.exp(1j * (phase + np.pi * turn - true)))
    assert np.all(np.abs(d) < 0.3) or np.all(np.abs(np.abs(d) - np.pi) < 0.3)


def test_pieces_split_at_dwells_gaps_and_length():
    tag = np.array([0, 0, 0, 0, 1, 1, 0])
    s = np.array([0.0, 0.001, 0.002, 0.05, 0.0, 0.001, 0.051])
    dwell = np.array([0, 0, 1, 1, 1, 1, 1])
    p = pieces(tag, s, dwell, max_gap=0.04, max_length=0.02)
    assert p[0] == p[1] != p[2]  # dwell change
    assert p[2] != p[3]  # 4.8 cm gap
    assert p[3] == p[6]  # same tag, same dwell, 1 mm apart (other tags' reads in between)
    assert p[4] == p[5] and p[4] not in p[:4]


@pytest.mark.parametrize("hop", [False, True])
def test_flipped_synthetic_pass_gives_the_unflipped_sweep_and_the_true_channel(hop):
    rng = np.random.default_rng(3)
    plan = FrequencyPlan.fcc() if hop else FrequencyPlan.fixed(920e6)
    p, _, _ = synthetic_pass(rng, plan, n=4000, noise=0.05)
    a = assemble_sweep(p, SweepConfig(n_positions=150))
    b = assemble_sweep(flipped(p, 4), SweepConfig(n_positions=150))
    plain = assemble_sweep(flipped(p, 4), SweepConfig(n_positions=150, pi_ambiguity=False))
    exp = expected_iq(a.antenna_xyz, a.frequency_hz)
    assert a.epcs == b.epcs == tuple(sorted(TAGS)) and not b.notes
    for e in a.epcs:
        assert same_up_to_a_phase(a.iq[a.index(e)], b.iq[b.index(e)]) < 1e-9
        assert coherence(b.iq[b.index(e)], exp[e]) > 0.97
        assert coherence(plain.iq[plain.index(e)], exp[e]) < 0.3  # taken at face value the flips scramble it


def read_bins(sw, p: Pass) -> dict:
    """Per tag, the sweep's bins that hold at least one of its reads (the others are interpolated)."""
    x = p.odometry.antenna_xyz(p.reads.timestamp_us)[:, 0]
    edges = np.r_[sw.antenna_xyz[:, 0] - 0.5 * np.diff(sw.antenna_xyz[:2, 0]), sw.antenna_xyz[-1, 0] + 1.0]
    b = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, sw.n_positions - 1)
    return {e: np.bincount(b[p.reads.epc == e], minlength=sw.n_positions) > 0 for e in sw.epcs}


def test_a_tag_in_fades_too_long_to_bridge_is_reported_and_not_garbled():
    """Three 15 cm stretches without a read of one tag (over ``max_bridge``): its reads fall into
    four groups continuity cannot tie; the sweep says so, and what it keeps is coherent (free
    space: the tag focuses well, so focusing ties them)."""
    rng = np.random.default_rng(5)
    p, _, _ = synthetic_pass(rng, FrequencyPlan.fixed(920e6), n=4000, noise=0.05)
    r = p.reads
    x = p.odometry.antenna_xyz(r.timestamp_us)[:, 0]
    faded = (r.epc == "E28011600001000000000002") & (((x > 0.2) & (x < 0.35)) | ((x > 0.6) & (x < 0.75))
                                                     | ((x > 0.95) & (x < 1.1)))
    p = flipped(Pass(r.select(~faded), p.odometry, p.plan, "p"), 6)
    sw = assemble_sweep(p, SweepConfig(n_positions=120, min_coverage=0.2))
    note = sw.notes["E28011600001000000000002"]
    assert note.startswith("4 groups") and "not tied by continuity" in note
    assert "E28011600001000000000001" not in sw.notes
    row = sw.iq[sw.index("E28011600001000000000002")]
    seen = read_bins(sw, p)["E28011600001000000000002"] & (np.abs(row) > 0)
    exp = expected_iq(sw.antenna_xyz, sw.frequency_hz)["E28011600001000000000002"]
    assert seen.mean() > 0.2 and coherence(row[seen], exp[seen]) > 0.98


def test_a_pass_too_fast_for_the_read_rate_is_reported_and_not_garbled():
    """At 2 m/s the thinned tag is read every ~5 cm (over λ/8): every piece is one read whose slope
    is unknown, so continuity ties none; the sweep reports it and keeps only what it could tie."""
    rng = np.random.default_rng(7)
    p, _, _ = synthetic_pass(rng, FrequencyPlan.fixed(920e6), n=600, speed=2.0, length=2.0, noise=0.05)
    assert max_pass_speed(75 / 1.0) < 2.0  # 600 reads/s over 2 tags, one thinned to 1 in 8
    r = p.reads
    keep = (r.epc != "E28011600001000000000002") | (np.arange(len(r)) % 8 == 0)
    p = flipped(Pass(r.select(keep), p.odometry, p.plan, "p"), 8)
    sw = assemble_sweep(p, SweepConfig(n_positions=100, min_reads=10, min_coverage=0.1))
    assert "E28011600001000000000001" not in sw.notes
    assert "not tied by continuity" in sw.notes.get("E28011600001000000000002", sw.dropped.get(
        "E28011600001000000000002", ""))
    exp = expected_iq(sw.antenna_xyz, sw.frequency_hz)
    for e, seen in read_bins(sw, p).items():
        row = sw.iq[sw.index(e)]
        seen &= np.abs(row) > 0
        assert coherence(row[seen], exp[e][seen]) > 0.97


def test_a_tag_read_over_part_of_the_track_keeps_its_samples_there_and_zeros_elsewhere():
    # the second tag is powered over the first 40 % of the pass only (a dipole's null, a shadow)
    rng = np.random.default_rng(11)
    p, _, _ = synthetic_pass(rng, FrequencyPlan.fcc(), n=4000)
    e1, e2 = list(TAGS)
    t = p.reads.timestamp_us
    late = (p.reads.epc == e2) & (t > t.min() + 0.4 * (t.max() - t.min()))
    part = Pass(p.reads.select(~late), p.odometry, p.plan, "p")
    sw = assemble_sweep(part, SweepConfig(n_positions=120))
    assert set(sw.epcs) == {e1, e2}, sw.dropped  # kept: 40 % >= min_coverage 20 %
    row = sw.iq[sw.index(e2)]
    mask = sw.read_mask[sw.index(e2)]
    # no sample where it was not read (nothing interpolated or extrapolated), samples where it was
    assert not mask[60:].any() and mask[:40].mean() > 0.9, mask
    assert np.all(row[~mask] == 0) and 0.35 <= sw.coverage[sw.index(e2)] <= 0.45
    exp = expected_iq(sw.antenna_xyz, sw.frequency_hz)
    assert coherence(row, exp[e2]) > 0.95  # where read, the samples are the tag's (measured 0.9999)
    # below min_coverage the tag is dropped, saying why
    strict = assemble_sweep(part, SweepConfig(n_positions=120, min_coverage=0.5))
    assert e2 not in strict.epcs and "min_coverage" in strict.dropped[e2]


def test_focusing_recovers_the_groups_signs_of_a_point_source():
    """Reads of a point tag 1.2 m from the track, cut into groups each flipped by π or not: the
    focusing gives every group its sign relative to the strongest, with a clear gain; a group of
    noise only gets a gain near 1 (left for dropping)."""
    from rfcompass.tag_sensing.sweep import focus_groups

    rng = np.random.default_rng(3)
    k2 = 4 * np.pi * 915e6 / 299_792_458.0
    s = np.sort(rng.uniform(0.0, 2.0, 3000))
    z = np.exp(-1j * k2 * np.hypot(s - 0.8, 1.2))  # the channel's round-trip phase
    group = np.minimum((s / 0.4).astype(int), 4)  # five groups along the pass
    flips = np.array([1.0, -1.0, -1.0, 1.0, -1.0])
    z = z * flips[group]
    z[group == 0] *= 1.5  # the reference group: the strongest
    bins = np.minimum((s / 0.01).astype(int), 199)
    sign, gain = focus_groups(s, z, group, k2, bins, 200)
    np.testing.assert_array_equal(sign * flips, np.ones(5))  # the signs undo the flips
    assert np.isinf(gain[0]) and np.all(gain[1:] > 1.2)  # kept: above min_focus_gain (1.1)
    noisy = rng.normal(size=3000) + 1j * rng.normal(size=3000)
    g2 = np.where(group == 4, 1, 0)
    z2 = np.where(g2 == 1, 0.05 * noisy, z)
    _, gain2 = focus_groups(s, z2, g2, k2, bins, 200)
    assert gain2[1] < 1.1
