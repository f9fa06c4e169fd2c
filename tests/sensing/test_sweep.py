"""Sweeps assembled from shuffled and hopping reads."""

import numpy as np
import pytest

from rfcompass.core.errors import InputError
from rfcompass.tag_sensing import FrequencyPlan, Pass, ReaderOdometry, ReadLog, SweepConfig, assemble_sweep
from rfcompass.tag_sensing.reads import quantise_phase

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
    return abs(np.vdot(a, b)) / (np.linalg.norm(a) * np.linalg.norm(b))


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
