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
