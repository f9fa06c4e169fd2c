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
    assert Realism.from_dict({"robot_tags": "inlay"}).robot_tags == "inlay" and r.robot_tags == "inlay"
    with pytest.raises(InputError, match="robot_tags is one of on_metal, inlay, got 'paper'"):
        Realism.from_dict({"robot_tags": "paper"})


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
        # a 3 s pass: hopping would have used 15 channels in it
        w = World(preset("small_lab", seed=2, realism=realism))
        p, _ = w.sar_pass(dataclasses.replace(w.scene.tracks[0], length=0.3))
        assert set(p.reads.channel_index.tolist()) == {1} and p.plan.frequencies_hz == (920e6,)


def _free_space(realism: Realism, seed: int = 4) -> Scene:
    """The robot and a part in a room without reflections, scatterers or metal, one track beside them."""
    sc = preset("large_hall", seed=seed, part="table_leg_6", realism=realism)
    return dataclasses.replace(sc, room=dataclasses.replace(sc.room, max_order=0), scatterers=(),
                               realism=dataclasses.replace(sc.realism, body_scatterers=False, shadowing=False,
                                                           near_metal=False))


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


def test_box_crossing_by_hand():
    from rfcompass.world.room import Box

    box = Box((0.0, 0.0, 0.06), (0.58, 0.38, 0.06), yaw=0.0)
    p0 = np.array([[-1.0, 0.0, 0.06], [-1.0, 0.0, 0.2], [0.0, 0.0, 0.09], [-1.0, 0.1, 0.05], [-1.0, 0.3, 0.06]])
    p1 = np.array([[1.0, 0.0, 0.06], [1.0, 0.0, 0.2], [0.0, 0.0, 0.5], [1.0, 0.1, 0.05], [1.0, 0.3, 0.06]])
    # through; above; from the top face upwards; parallel inside the slab; beside
    assert box.crossed(p0, p1).tolist() == [True, False, False, True, False]
    turned = Box((0.0, 0.0, 0.06), (0.58, 0.38, 0.06), yaw=np.pi / 2)  # now 0.38 along x, 0.58 along y
    assert turned.crossed(np.array([[-1.0, 0.25, 0.06]]), np.array([[1.0, 0.25, 0.06]])).tolist() == [True]
    assert not turned.crossed(np.array([[-1.0, 0.32, 0.06]]), np.array([[1.0, 0.32, 0.06]]))[0]


def test_a_tag_behind_the_chassis_is_shadowed_by_its_diffraction_loss():
    from rfcompass.world.channel import Geometry, one_way
    from rfcompass.world.room import Room

    sc = preset("small_lab", seed=2, realism=Realism(body_scatterers=False))
    w = World(dataclasses.replace(sc, room=dataclasses.replace(sc.room, max_order=0), scatterers=()))
    b2w = w.robot.base2world
    ant = np.r_[b2w.apply(np.array([0.0, 2.0])), 0.3][None, :]  # 2 m to the robot's left
    behind = np.r_[b2w.apply(np.array([0.0, -0.22])), 0.06][None, :]  # low, just past its right side
    beside = np.r_[b2w.apply(np.array([0.45, -0.22])), 0.06][None, :]  # in front of the chassis
    g = w.geometry()
    assert [b.name for b in g.boxes] == ["chassis"]
    free = Geometry(Room(g.room.size, g.room.walls, 0))
    for tag, loss in ((behind, 18.0), (beside, 0.0)):
        ratio = abs(one_way(g, ant, tag, 915e6)[0] / one_way(free, ant, tag, 915e6)[0])
        assert 20 * np.log10(ratio) == pytest.approx(-loss, abs=1e-9)
    # the box moves with the base; switched off there is none
    w.robot.move_relative(0.3, 0.0, 0.5)
    box = w.geometry().boxes[0]
    assert (box.centre[0], box.centre[1], box.yaw) == pytest.approx((w.robot.base2world.x, w.robot.base2world.y,
                                                                     w.robot.base2world.yaw))
    assert World(preset("small_lab", seed=2, realism=Realism(shadowing=False))).geometry().boxes == ()


def test_body_scatterers_cover_chassis_arm_and_gripper_and_follow_the_hand():
    from rfcompass.world.body import LAMBDA

    w = World(preset("small_lab", seed=2))
    body = [s for s in w.geometry().scatterers if s.name.startswith(("chassis", "arm", "palm", "finger"))]
    kinds = {k: [s for s in body if s.name.startswith(k)] for k in ("chassis_edge", "chassis_plate", "arm", "palm",
                                                                   "finger")}
    assert {k: len(v) for k, v in kinds.items()} == {"chassis_edge": 26, "chassis_plate": 12, "arm": 12, "palm": 3,
                                                     "finger": 4}
    # edges at most λ/4 apart, the plate's points at most λ/2; the plate's points in phase give the plate's RCS
    b2w = w.robot.base2world
    edge = np.array([b2w.inverse().apply(np.array(s.position[:2])) for s in kinds["chassis_edge"]])
    front = np.sort(edge[np.isclose(edge[:, 1], 0.19), 0])
    assert np.max(np.diff(front)) <= LAMBDA / 4 + 1e-9
    plate = sum(np.sqrt(s.rcs) for s in kinds["chassis_plate"]) ** 2
    assert plate == pytest.approx(4 * np.pi * (0.58 * 0.38) ** 2 / LAMBDA**2)
    assert all(s.phase == pytest.approx(np.pi) for s in body)
    # the arm and the gripper follow the hand, the chassis does not
    before = {s.name + str(i): s.position for i, s in enumerate(body)}
    w.robot.set_hand(0.45, 0.2, 0.5)
    after = [s for s in w.geometry().scatterers if s.name.startswith(("chassis", "arm", "palm", "finger"))]
    moved = {s.name.split("_")[0] for i, s in enumerate(after) if s.position != before[s.name + str(i)]}
    assert moved == {"arm", "palm", "finger"}
    hand = w.body_pose("hand")
    fingers = np.array([hand.inverse().apply(np.array(s.position[:2])) for s in after if s.name == "finger"])
    np.testing.assert_allclose(np.abs(fingers[:, 1]), 0.075 / 2 + 0.005, atol=1e-9)  # youbot: 7.5 cm aperture
    assert not [s for s in World(preset("small_lab", seed=2, ideal=True)).geometry().scatterers
                if s.name.startswith(("chassis", "arm", "palm", "finger", "base_corner"))]


@pytest.mark.parametrize("robot_tags", ["inlay", "on_metal"])
def test_tags_near_metal_are_detuned_and_their_phase_centre_moves(robot_tags):
    from rfcompass.world.body import detuning_db

    w = World(preset("small_lab", seed=6, part="table_leg_6", realism=Realism(robot_tags=robot_tags)))
    off = World(preset("small_lab", seed=6, part="table_leg_6", realism=Realism(near_metal=False)))
    on_r, off_r = w.radio(), off.radio()
    loss = off_r.gain_db - on_r.gain_db
    shift = np.linalg.norm(on_r.xyz - off_r.xyz, axis=1)
    body = [w.mounts[e][1] for e in on_r.epc]
    robot = [i for i, b in enumerate(body) if b in ("base", "hand")]
    if robot_tags == "on_metal":  # made for metal: no detuning, 6 dB less than an inlay in free air, shifted
        assert robot and all(loss[i] == pytest.approx(6.0) and 0.005 <= shift[i] <= 0.02 for i in robot)
    else:
        for i, b in enumerate(body):
            if b == "base":
                assert 2.0 < loss[i] < 9.0 and 0.005 <= shift[i] <= 0.02  # 3 cm over the top plate: a few dB
            elif b == "hand":
                assert 4.0 < loss[i] < 12.0 and 0.005 <= shift[i] <= 0.02  # on the fingers: more
        assert np.mean([loss[i] for i, b in enumerate(body) if b == "hand"]) > \
            np.mean([loss[i] for i, b in enumerate(body) if b == "base"])
    # a part tag far from the gripper keeps its gain and its phase centre
    part = [i for i, b in enumerate(body) if b == "table_leg_6"]
    s, _ = w.near_metal()
    far = [i for i in part if s[i] > 0.15]
    assert far and all(loss[i] < 0.2 and shift[i] < 0.001 for i in far)
    # ... and loses both when the hand comes down next to it
    tag = next(t for t in w.tags() if t.epc == on_r.epc[part[0]])
    p2b = w.robot.base2world.inverse()
    xy = p2b.apply(tag.xyz[:2])
    w.robot.set_hand(xy[0], xy[1] - (0.075 / 2 + 0.01 + 0.01), 0.0)  # a finger's outer face 1 cm from it
    s2, wgt = w.near_metal()
    r2 = w.radio()
    i = part[0]
    assert s2[i] == pytest.approx(0.01, abs=0.006)  # the hand lands within its repeatability of the command
    assert wgt[i] == pytest.approx(np.exp(-s2[i] / 0.025))
    assert off_r.gain_db[i] - r2.gain_db[i] == pytest.approx(detuning_db(s2[i], 15.0, 0.025))  # ~10 dB
    assert off_r.gain_db[i] - r2.gain_db[i] > 6.0
    assert np.linalg.norm(r2.xyz[i] - tag.xyz) == pytest.approx(wgt[i] * np.linalg.norm(w.centre_shift[tag.epc]))


def test_the_hand_lands_within_the_arms_repeatability_and_the_encoders_report_the_command(stepped_world):
    from rfcompass.core.frames import Rigid2
    from rfcompass.world import Manipulator, Repeatability, load_catalog

    robot = load_catalog()["robots"]["youbot"]
    m = Manipulator.from_catalog(robot, "youbot", Rigid2(1.0, 1.0, 0.0), rng=np.random.default_rng(0),
                                 repeatability=Repeatability(), hand_rng=np.random.default_rng(1))
    err = []
    for i in range(600):
        cmd = (0.45 + 0.1 * np.sin(i), 0.1 * np.cos(i), 0.3 * np.sin(0.7 * i))
        m.set_hand(*cmd)
        assert m.hand_commanded.as_list() == pytest.approx(list(cmd))
        err.append(np.subtract(m.hand2base.as_list(), cmd))
    err = np.array(err)
    assert np.std(err[:, :2], axis=0) == pytest.approx([0.002, 0.002], rel=0.1)
    assert np.degrees(np.std(err[:, 2])) == pytest.approx(0.2, rel=0.1)
    assert np.abs(np.mean(err, axis=0)[:2]).max() < 0.0003
    # the world: from the scene's first hand pose on; ideal: exactly where commanded
    w = World(preset("small_lab", seed=3))
    assert w.robot.hand_commanded.as_list() == pytest.approx(list(w.scene.hand_pose))
    assert 0 < np.hypot(*np.subtract(w.robot.hand2base.as_list()[:2], w.scene.hand_pose[:2])) < 0.01
    exact = World(preset("small_lab", seed=3, ideal=True)).robot
    assert exact.hand2base == exact.hand_commanded
    # the runner publishes the command as the arm's state; the truth key has where the hand is
    svc, node = stepped_world(seed=3)
    _run_cmd(svc, node, "move_hand", {"x": 0.5, "y": 0.05, "yaw": 0.2})
    arm = svc.last("rfc.arm")["hand"]
    assert (arm["x"], arm["y"], arm["yaw"]) == (0.5, 0.05, 0.2)
    truth = [b for _k, sch, b, _t in svc.published if sch == "rfc.truth" and b["kind"] == "hand"][-1]["pose"]
    true_hand = node.world.body_pose("hand")
    assert (truth["x"], truth["y"]) == pytest.approx((true_hand.x, true_hand.y))
    assert node.world.robot.hand2base.as_list() != pytest.approx([0.5, 0.05, 0.2], abs=1e-6)


def _run_cmd(svc, node, action, target=None, part=None):
    """Send the next rfc.cmd v2 of one task to ``node`` and run its motion to the end."""
    import time

    from rfcompass.mesh.codec import Message

    seq = node.test_seq = getattr(node, "test_seq", 0) + 1
    body = {"cmd_id": f"c-{action}-{seq}", "robot": "youbot", "action": action, "task_id": "t", "seq": seq}
    if target is not None:
        body["target"] = target
    if part is not None:
        body["part"] = part
    node.on_cmd(Message("rfc.cmd", 2, time.time_ns(), "youbot/base", body), "k")
    while svc.pump():
        pass


def test_the_world_decides_a_grasp_by_contact_geometry_not_by_the_grasp_model(stepped_world):
    import math

    from rfcompass.core.frames import Rigid2, concat

    def attempt(realism, part_in_base):
        svc, node = stepped_world(seed=4, part="table_leg_3", realism=realism)
        b2w = node.world.robot.base2world
        node.world.parts["table_leg_3"] = concat(Rigid2(*part_in_base), b2w)
        before = node.world.parts["table_leg_3"]
        _run_cmd(svc, node, "grasp", {"x": 0.5, "y": 0.0, "yaw": 0.0}, "table_leg_3")
        state = svc.last("rfc.cmd.state")
        return state["grasped"], state["message"], before, node, svc

    exact = {"hand_repeatability": False}
    turned = (0.5, 0.0, math.radians(25))  # fits between the fingers, but turned beyond the 20° they square up
    ok, why, before, node, svc = attempt(exact, turned)
    assert not ok and "slipped" in why and svc.last("rfc.cmd.state")["code"] == "slipped"
    # what the robot senses of the others: a pad came down on it (the descent stopped), or nothing between
    ok, why, _, _, svc = attempt(exact, (0.5, 0.043, 0.0))
    assert not ok and "pad came down" in why and svc.last("rfc.cmd.state")["code"] == "contact"
    ok, why, _, _, svc = attempt(exact, (0.5, 0.12, 0.0))
    assert not ok and "closed on nothing" in why and svc.last("rfc.cmd.state")["code"] == "empty"
    moved = node.world.parts["table_leg_3"]
    assert 0.003 - 1e-9 <= math.hypot(moved.x - before.x, moved.y - before.y) <= 0.02 + 1e-9
    ok, _, _, node, svc = attempt({**exact, "contact_grasp": False}, turned)
    assert ok  # the grasp service's model (|lat| + w / (2 cos 25°) <= a / 2) would have held it
    assert svc.last("rfc.cmd.state")["code"] is None
    # held: centred between the fingers, squared up, and carried with the hand
    ok, why, _, node, svc = attempt(exact, (0.5, 0.008, math.radians(8)))  # needs 0.8 + 2.67 < 3.75 cm
    assert ok and why == "grasped" and node.holding == "table_leg_3"
    hand = node.world.body_pose("hand")
    part = node.world.parts["table_leg_3"]
    assert (part.x, part.y, part.yaw) == pytest.approx((hand.x, hand.y, hand.yaw), abs=1e-9)
    _run_cmd(svc, node, "move_base", {"x": 0.3, "y": 0.0, "yaw": 0.2})
    hand, part = node.world.body_pose("hand"), node.world.parts["table_leg_3"]
    assert (part.x, part.y) == pytest.approx((hand.x, hand.y), abs=1e-9)


def test_ideal_gives_back_the_closed_form_reader():
    """Ideal, in free space: every read's phase is 4πd/λ plus one constant per tag (the reader's
    single channel offset included), d the true antenna-tag distance; with the defaults it is not."""
    from rfcompass.world.channel import C

    def residual(realism):
        sc = preset("large_hall", seed=4, part="table_leg_6", realism=realism)
        sc = dataclasses.replace(sc, room=dataclasses.replace(sc.room, max_order=0), scatterers=())
        p, truth = World(sc).sar_pass()
        d = np.array([np.linalg.norm(a - truth.tag_xyz[e]) for a, e in zip(truth.antenna_xyz, p.reads.epc,
                                                                           strict=True)])
        f = p.plan.frequency(p.reads.channel_index)
        z = np.exp(1j * (_phase_rad(p) - 4 * np.pi * d * f / C))
        spread = []
        for e in np.unique(p.reads.epc):
            sel = p.reads.epc == e
            spread.append(np.abs(np.angle(z[sel] * np.conj(np.mean(z[sel]))))[:, None])
        return np.median(np.concatenate(spread)), len(p.reads) / 12.0, len(np.unique(p.reads.channel_index))

    ideal_spread, ideal_rate, ideal_channels = residual(Realism.ideal())
    assert ideal_spread < 0.08 and ideal_channels == 1  # receiver noise (20 dB at 2 m) and 12-bit steps only
    assert ideal_rate == pytest.approx(400, rel=0.05)
    real_spread, _, real_channels = residual(Realism())
    assert real_spread > 0.5 and real_channels > 40  # π flips, hops, tag phase, phase centres, metal


def test_all_tags_in_one_channel_call_give_each_tag_its_own_channel():
    # the pass computes every tag's rows in one call (per-row tag patterns); it must be the channel
    # each tag gets alone, path for path: the body's scatterers and boxes, a board's panels
    from rfcompass.world.channel import one_way
    from rfcompass.world.reader import _channels

    w = World(preset("small_lab", seed=5, part="table_leg_6", nlos=True))
    radio, geo = w.radio(), w.geometry()
    assert geo.panels and geo.boxes and geo.scatterers and radio.pattern_of(0) is not None
    rng = np.random.default_rng(0)
    r = 300
    ant = np.column_stack([rng.uniform(0.5, 5.5, r), rng.uniform(0.5, 4.5, r), np.full(r, 0.3)])
    freq = rng.choice(np.linspace(902.75e6, 927.25e6, 50), r)
    who = rng.integers(0, len(radio), r)
    together = _channels(radio, geo, ant, freq, who)
    for i in range(len(radio)):
        sel = who == i
        alone = one_way(geo, ant[sel], radio.xyz[i][None, :], freq[sel], tag_pattern=radio.pattern_of(i))
        np.testing.assert_allclose(together[sel], alone, rtol=1e-12, atol=1e-18)
    # and the per-row pattern is each row's own tag's, for directions of any leading shape
    d = rng.normal(size=(r, 4, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    rows = radio.pattern_rows(who)(d)
    for k in (0, 7, 123):
        np.testing.assert_allclose(rows[k], radio.pattern_of(int(who[k]))(d[k]), rtol=1e-12)
