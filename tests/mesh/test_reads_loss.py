"""Nothing lost silently: reads batches missing, late or stopped, at the assembler and in tag_sensing."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from rfcompass.core.errors import InputError
from rfcompass.mesh import codec
from rfcompass.tag_sensing.convert import PassAssembler, pass_batches
from rfcompass.tag_sensing.reads import FrequencyPlan, Pass, ReaderOdometry, ReadLog
from rfcompass.tag_sensing.service import Settings, TagSensingNode

EPCS = ["E2000000000000000000000A", "E2000000000000000000000B"]


def make_pass(pass_id="p1", n=1200, seconds=10.0) -> Pass:
    """Reads of two tags along a 1.2 m straight track (phases of the round trip to each tag)."""
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0, seconds * 1e6, n)).astype(np.int64) + 1_000_000
    tag = rng.integers(0, 2, n)
    x = 1.2 * (t - t[0]) / (t[-1] - t[0])
    d = np.hypot(x - np.where(tag == 0, 0.4, 0.8), 1.0)
    phase = np.mod(4 * np.pi * d / 0.326, 2 * np.pi)
    raw = np.round(phase / (2 * np.pi) * 4096) % 4096
    reads = ReadLog.from_columns(np.array(EPCS)[tag], np.ones(n), np.ones(n), raw, np.full(n, -55.0), t)
    t_odo = np.linspace(t[0] - 1000, t[-1] + 1000, 200).astype(np.int64)
    pose = np.column_stack([np.linspace(0, 1.2, 200), np.zeros(200), np.zeros(200)])
    return Pass(reads, ReaderOdometry(t_odo, pose, (0.0, 0.0, 0.3)), FrequencyPlan((915e6,), 1), pass_id)


def batches(p: Pass) -> list[dict]:
    return list(pass_batches(p, "reader", batch=200))


def test_a_gap_is_noted_and_the_pass_completed_from_what_arrived():
    a = PassAssembler()
    bs = batches(make_pass())
    assert len(bs) == 6
    for b in bs[:2] + bs[3:-1]:
        assert a.add(b, 0.0) is None
    done = a.add(bs[-1], 0.0)
    assert done.missing == (2,) and not done.stalled and not done.complete
    assert len(done.pass_.reads.epc) == 1000 and a.gaps == 1
    with pytest.raises(InputError, match="after the pass was completed"):
        a.add(bs[2], 0.0)  # the lost batch comes after all: too late, said so
    assert a.late == 1


def test_a_pass_that_stopped_is_completed_after_the_stall_time_and_duplicates_are_refused():
    a = PassAssembler()
    bs = batches(make_pass())
    for b in bs[:3]:
        a.add(b, 10.0)
    with pytest.raises(InputError, match="again or late"):
        a.add(bs[1], 11.0)
    assert a.expire(20.0, stall=15.0) == []
    (done,) = a.expire(25.0, stall=15.0)
    assert done.stalled and done.missing == () and len(done.pass_.reads.epc) == 600
    assert (a.stalls, a.late, a.open) == (1, 1, {})


def test_first_batches_lost_still_starts_the_pass():
    a = PassAssembler()
    bs = batches(make_pass())
    for b in bs[2:-1]:
        a.add(b, 0.0)
    assert a.add(bs[-1], 0.0).missing == (0, 1)


class FakeService:
    def __init__(self):
        self.published = []
        self.log = SimpleNamespace(warning=lambda *a, **k: None, info=lambda *a, **k: None)

    def publish(self, key, schema, body, *, frame="", stamp_ns=None):
        codec.encode(schema, body, frame=frame, stamp_ns=stamp_ns)
        self.published.append(body)

    def _guard(self, where, fn, *args):
        try:
            return fn(*args)
        except InputError:
            return None


def msg(b):
    return codec.decode(codec.encode("rfc.reads", b, frame="reader/odom"))


def test_tag_sensing_recovers_a_pass_with_a_gap_and_counts_one_it_cannot():
    svc = FakeService()
    node = TagSensingNode(svc, Settings(min_reads=20, min_coverage=0.5))  # one batch of six: too little
    good = batches(make_pass("p1"))
    for b in good[:1] + good[2:]:
        node.on_reads(msg(b), "rfc/reader/reads")
    assert len(svc.published) == 1 and (node.incomplete, node.recovered, node.lost) == (1, 1, 0)
    # a pass of which only its first batch came, and then nothing: too little to make a sweep of; it
    # is published empty (no tags, each tag it read in dropped), so that no consumer waits for it
    short = batches(make_pass("p2"))
    node.on_reads(msg(short[0]), "rfc/reader/reads")
    node.assembler.open["p2"].seen -= 100.0  # as if the stall time had passed
    node.check_stalls()
    assert len(svc.published) == 2 and (node.incomplete, node.recovered, node.lost, node.empty) == (2, 1, 1, 1)
    empty = svc.published[-1]
    assert empty["sweep_id"] == "p2" and list(empty["epcs"]) == [] and empty["dropped"]
    assert all("min_reads" in why or "min_coverage" in why for why in empty["dropped"].values())
    assert node.assembler.stalls == 1 and node.assembler.gaps == 1


def test_a_pass_that_kept_no_tag_is_an_empty_sweep_on_the_wire_and_an_error_elsewhere():
    """assemble_sweep raises for a pass of which no tag survives unless asked for the empty sweep
    (as the service does): no rows, the track's n_positions antenna positions, why per tag; it
    validates as rfc.sweep and reads back. A pass whose antenna never moved stays an error."""
    from rfcompass.tag_sensing import SweepConfig, assemble_sweep
    from rfcompass.tag_sensing.convert import sweep_body, sweep_from_body
    from rfcompass.tag_sensing.sweep import NoTagError

    p = make_pass("p3")
    cfg = SweepConfig(min_reads=10_000)
    with pytest.raises(NoTagError, match="no tag was read often enough"):
        assemble_sweep(p, cfg)
    sw = assemble_sweep(p, cfg, empty_ok=True)
    assert sw.epcs == () and sw.iq.shape == (0, cfg.n_positions) and sw.antenna_xyz.shape == (cfg.n_positions, 3)
    assert sw.dropped and all("min_reads 10000" in why for why in sw.dropped.values())
    full = assemble_sweep(p, SweepConfig())
    assert np.allclose(sw.antenna_xyz[:, :2], full.antenna_xyz[:, :2], atol=0.02)  # the same track
    m = codec.decode(codec.encode("rfc.sweep", sweep_body(sw, "reader"), frame=sw.frame))
    back = sweep_from_body(m.body, m.frame)
    assert back.epcs == () and back.iq.shape == (0, cfg.n_positions) and back.dropped == sw.dropped
