"""The world's non-ideal effects: each one present, of its stated size, and off with ``ideal``."""

import dataclasses
import json

import numpy as np
import pytest

from rfcompass.core.errors import ConfigError, InputError
from rfcompass.tag_sensing.reads import PHASE_LEVELS
from rfcompass.world import Realism, Scene, World, preset
from rfcompass.world.service import Settings, scene_for


def _pass(realism: Realism, seed: int = 1, **kw):
    w = World(preset("small_lab", seed=seed, part="table_leg_6", realism=realism, **kw))
    return w.sar_pass()[0]


def test_realism_round_trips_and_ideal_turns_every_switch_off():
    r = Realism()
    assert Realism.from_dict(json.loads(json.dumps(r.to_dict()))) == r
    ideal = Realism.ideal()
    switches = [f.name for f in dataclasses.fields(Realism) if isinstance(getattr(r, f.name), bool)]
    assert switches and all(getattr(r, n) for n in switches) and not any(getattr(ideal, n) for n in switches)
    sc = preset("small_lab", seed=2, ideal=True)
    assert Scene.from_dict(json.loads(json.dumps(sc.to_dict()))).realism == ideal
    assert Realism.from_dict({"pi_ambiguity": False}, ideal) == ideal
    with pytest.raises(InputError, match="unknown entry 'pi_ambiguty'"):
        Realism.from_dict({"pi_ambiguty": False})
    with pytest.raises(InputError, match="true or false"):
        Realism.from_dict({"pi_ambiguity": 1})


def test_runner_settings_ideal_and_single_overrides():
    assert Settings(ideal=True).realism_for() == Realism.ideal()
    assert Settings(realism={"pi_ambiguity": False}).realism_for() == Realism(pi_ambiguity=False)
    assert scene_for(Settings(ideal=True, realism={"pi_ambiguity": True})).realism.pi_ambiguity
    with pytest.raises(ConfigError, match="unknown entry"):
        Settings(realism={"cheese": True})


def test_pi_ambiguity_flips_half_the_reads_and_nothing_else():
    on = _pass(Realism())
    off = _pass(Realism(pi_ambiguity=False))
    for col in ("epc", "antenna_id", "channel_index", "rssi_dbm", "timestamp_us"):
        np.testing.assert_array_equal(getattr(on.reads, col), getattr(off.reads, col))
    d = (on.reads.phase_raw.astype(int) - off.reads.phase_raw.astype(int)) % PHASE_LEVELS
    assert set(np.unique(d).tolist()) <= {0, PHASE_LEVELS // 2}
    flipped = np.mean(d == PHASE_LEVELS // 2)
    assert len(d) > 2000 and flipped == pytest.approx(0.5, abs=0.03)
    # and per tag, not only overall
    for e in np.unique(on.reads.epc):
        sel = on.reads.epc == e
        assert np.mean(d[sel] == PHASE_LEVELS // 2) == pytest.approx(0.5, abs=0.15)


def test_hopping_is_on_by_default_with_a_new_order_every_pass_and_off_when_ideal():
    w = World(preset("small_lab", seed=2))
    assert Settings().hopping and w.reader.hopping and len(w.reader.plan()) == 50
    orders = []
    for _ in range(2):
        p, _ = w.sar_pass()
        ch = p.reads.channel_index
        assert len(np.unique(ch)) > 40 and p.plan.frequencies_hz[0] == pytest.approx(902.75e6)
        # channels in order of first use: one per 0.2 s dwell
        first = np.sort(np.unique(ch, return_index=True)[1])
        orders.append(ch[first][:20].tolist())
    assert orders[0] != orders[1]
    for realism in (Realism.ideal(), Realism(hopping=False)):
        p, _ = World(preset("small_lab", seed=2, realism=realism)).sar_pass()
        assert set(p.reads.channel_index.tolist()) == {1} and p.plan.frequencies_hz == (920e6,)


def _free_space(realism: Realism, seed: int = 4) -> Scene:
    """The robot and a part in a room without reflections or scatterers, one track beside them."""
    sc = preset("large_hall", seed=seed, part="table_leg_6", realism=realism)
    return dataclasses.replace(sc, room=dataclasses.replace(sc.room, max_order=0), scatterers=(),
                               body_scatterers=False)


def _phase_rad(p):
    return p.reads.phase_raw.astype(float) * 2 * np.pi / PHASE_LEVELS


def test_tag_phase_per_channel_is_the_group_delay_slope_plus_jitter_in_the_reads():
    base = Realism(pi_ambiguity=False, tag_aspect_peak=0.0)
    w_on = World(_free_space(base))
    on, _ = w_on.sar_pass()
    off, _ = World(_free_space(dataclasses.replace(base, tag_phase=False))).sar_pass()
    np.testing.assert_array_equal(on.reads.timestamp_us, off.reads.timestamp_us)  # free space: same reads
    d = np.angle(np.exp(1j * (_phase_rad(on) - _phase_rad(off))))
    f = on.plan.frequency(on.reads.channel_index)
    col = on.reads.channel_index - on.plan.first_index
    model = np.array([2 * np.pi * w_on.tag_delay[e] * (fi - 915e6) + w_on.tag_jitter[e][c]
                      for e, fi, c in zip(on.reads.epc, f, col, strict=True)])
    # what the reads carry is the model's offset, to within receiver noise and the 12-bit step
    assert np.median(np.abs(np.angle(np.exp(1j * (d - model))))) < 0.02
    assert np.std(d) > 0.05


def test_tag_phase_constants_have_the_stated_spread():
    delays, jitter = [], []
    for seed in range(20):
        w = World(preset("small_lab", seed=seed, part="table_leg_6"))
        delays += list(w.tag_delay.values())
        jitter += [j for v in w.tag_jitter.values() for j in v]
    assert np.std(delays) == pytest.approx(0.5e-9, rel=0.15)
    assert np.std(jitter) == pytest.approx(0.1, rel=0.05)
    # and they are the scene's: the same seed draws them again, another seed does not
    a, b = World(preset("small_lab", seed=3)), World(preset("small_lab", seed=3))
    assert a.tag_delay == b.tag_delay and a.tag_delay != World(preset("small_lab", seed=4)).tag_delay


def test_aspect_term_is_smooth_of_the_stated_peak_and_in_the_reads():
    from rfcompass.world.tags import aspect_phase

    w = World(preset("small_lab", seed=5, part="table_leg_6"))
    radio = w.radio()
    psi = np.linspace(-np.pi, np.pi, 3601)
    for i in range(len(radio)):
        a = aspect_phase(radio.aspect[i], psi)
        assert np.max(np.abs(a)) == pytest.approx(0.2, rel=0.01)
        assert np.max(np.abs(np.diff(a))) < 0.2 * 2 * 2 * np.pi / 3600 * 1.01  # second order: smooth
        # the one-way factor carries half of it (the round trip adds a(psi)); its size is the dipole pattern
        yaw = radio.axis_yaw[i]
        d = np.column_stack([np.cos(psi + yaw), np.sin(psi + yaw), np.zeros_like(psi)])
        fac = radio.pattern_of(i)(d)
        np.testing.assert_allclose(-2 * np.angle(fac), a, atol=1e-9)
    # in the reads (free space, no delay or jitter): the phase moves with the antenna's azimuth
    base = Realism(pi_ambiguity=False, tag_delay_sigma=0.0, tag_channel_sigma=0.0)
    w_on = World(_free_space(base))
    on, truth = w_on.sar_pass()
    off, _ = World(_free_space(dataclasses.replace(base, tag_phase=False))).sar_pass()
    d = np.angle(np.exp(1j * (_phase_rad(on) - _phase_rad(off))))
    radio = w_on.radio()
    idx = {e: i for i, e in enumerate(radio.epc)}
    model = np.empty(len(d))
    for e in np.unique(on.reads.epc):
        sel = on.reads.epc == e
        i = idx[e]
        v = truth.antenna_xyz[sel] - radio.xyz[i]
        model[sel] = aspect_phase(radio.aspect[i], np.arctan2(v[:, 1], v[:, 0]) - radio.axis_yaw[i])
    assert np.median(np.abs(np.angle(np.exp(1j * (d - model))))) < 0.02


def test_tag_pattern_is_a_horizontal_dipole_along_the_tag_axis():
    from rfcompass.world.tags import dipole_field

    assert dipole_field(np.array([0.0]))[0] == pytest.approx(1.0)
    assert dipole_field(np.array([1.0]), floor=0.1)[0] == pytest.approx(0.1)
    assert dipole_field(np.cos(np.radians([60.0])))[0] == pytest.approx(np.cos(np.pi / 4) / np.sin(np.radians(60)))
    w = World(preset("small_lab", seed=5, part="table_leg_6"))
    radio = w.radio()
    yaws = {e: y for e, y in zip(radio.epc, radio.axis_yaw, strict=True)}
    base_yaw = w.robot.base2world.yaw
    for t in w.tags():
        want = w.parts[t.body].yaw if t.body not in ("base", "hand") else (
            base_yaw if t.body == "base" else base_yaw + w.robot.hand2base.yaw)
        assert yaws[t.epc] == pytest.approx(want + w.placement[t.epc][3])  # x of its body, turned as placed
    ideal = World(preset("small_lab", seed=5, ideal=True)).radio()
    assert ideal.axis_yaw is None and ideal.delay_s is None and ideal.pattern_of(0) is None


def test_gen2_slot_timing_and_q_algorithm_give_an_r420_like_read_rate():
    from rfcompass.world import ReaderConfig
    from rfcompass.world.gen2 import SlotTimes, inventory

    def rate(times, n, capture_db=float("inf"), seed=1):
        on = np.ones((n, 600), bool)
        strength = np.random.default_rng(seed).normal(-60.0, 5.0, (n, 600))
        t, who = inventory(on, strength, 0.02, 12.0, times, np.random.default_rng(seed), capture_db=capture_db)
        return len(t) / 12.0, np.bincount(who, minlength=n)

    hybrid = ReaderConfig().slot_times()
    one, _ = rate(hybrid, 1)
    assert one == pytest.approx(1.0 / (hybrid.query_extra + hybrid.read), rel=0.01)  # Q = 0: a read a round
    thirteen, counts = rate(hybrid, 13)
    assert 300 < thirteen < 450 and thirteen < 0.9 * one  # collisions and empty slots cost
    assert counts.min() > 0.8 * counts.mean()  # every tag draws its slot alike: fair shares
    captured, _ = rate(hybrid, 13, capture_db=6.0)
    assert thirteen < captured < 1.0 / hybrid.read
    # the same timing with the fastest profile (FM0, 640 kHz, Tari 6.25 us) gives the R420's ~1,100 reads/s
    fast, _ = rate(SlotTimes.of(6.25e-6, 640e3, 1, 1.5), 13)
    assert fast == pytest.approx(1100, rel=0.1)


def test_capture_reads_the_strongest_of_colliding_replies():
    from rfcompass.world import ReaderConfig
    from rfcompass.world.gen2 import inventory

    on = np.ones((6, 600), bool)
    strength = np.full((6, 600), -70.0)
    strength[0] = -55.0  # 15 dB above the others together (5 tags: +7 dB)
    args = (on, strength, 0.02, 12.0, ReaderConfig().slot_times())
    _, none = inventory(*args, np.random.default_rng(2))
    _, cap = inventory(*args, np.random.default_rng(2), capture_db=6.0)
    none, cap = np.bincount(none, minlength=6), np.bincount(cap, minlength=6)
    assert cap[0] > 1.3 * none[0]
    assert abs(none[0] - none[1:].mean()) < 0.2 * none.mean()


def test_world_read_rate_with_the_robots_tags_in_view_is_in_the_r420_band():
    for seed in (1, 2):
        w = World(preset("small_lab", seed=seed, part="table_leg_6"))
        p, _ = w.sar_pass()
        duration = (p.odometry.timestamp_us[-1] - p.odometry.timestamp_us[0]) / 1e6
        assert len(np.unique(p.reads.epc)) == 13
        assert 300 < len(p.reads) / duration < 450
    ideal = World(preset("small_lab", seed=1, part="table_leg_6", ideal=True))
    p, _ = ideal.sar_pass()
    assert len(p.reads) / 12.0 == pytest.approx(400, rel=0.05)  # read_rate_hz shared, no collisions


def _catalog_xyz(w: World, epc: str) -> np.ndarray:
    """Where the catalog says the tag is, in the room (its body's true pose)."""
    _, body, xyz, _ = w.mounts[epc]
    xy = w.body_pose(body).apply(xyz[:2])
    return np.array([xy[0], xy[1], xyz[2]])


def test_tags_sit_off_their_catalog_positions_by_the_stated_spread_fixed_per_scene():
    local = []
    for seed in range(30):
        w = World(preset("small_lab", seed=seed, part="table_leg_6"))
        for t in w.tags():
            pose = w.body_pose(t.body)
            local.append(np.r_[pose.inverse().apply(t.xyz[:2]) - pose.inverse().apply(_catalog_xyz(w, t.epc)[:2]),
                               t.xyz[2] - _catalog_xyz(w, t.epc)[2], w.placement[t.epc][3]])
    local = np.array(local)  # 30 scenes x 13 tags
    assert np.std(local[:, :2], axis=0) == pytest.approx([0.003, 0.003], rel=0.12)
    assert np.max(np.abs(local[:, 2])) <= 0.001 and np.std(local[:, 2]) == pytest.approx(0.001 / np.sqrt(3), rel=0.15)
    assert np.degrees(np.std(local[:, 3])) == pytest.approx(2.0, rel=0.12)
    # fixed per scene: the same seed places them alike, and they move with their body
    a, b = World(preset("small_lab", seed=3)), World(preset("small_lab", seed=3))
    e = a.tags()[2].epc
    np.testing.assert_array_equal(a.placement[e], b.placement[e])
    before = a.body_pose("base").inverse().apply(a.tags()[2].xyz[:2])
    a.robot.move_relative(0.5, 0.2, 0.3)
    np.testing.assert_allclose(a.body_pose("base").inverse().apply(a.tags()[2].xyz[:2]), before, atol=1e-12)
    # the radio turns the tag's axis with it; off, every tag is where the catalog says
    assert a.radio().axis_yaw[2] == pytest.approx(a.body_pose("base").yaw + a.placement[e][3])
    off = World(preset("small_lab", seed=3, realism=Realism(placement=False)))
    for t in off.tags():
        np.testing.assert_allclose(t.xyz, _catalog_xyz(off, t.epc), atol=1e-12)
