"""LLRP (sllurp) report conversion on stored report dicts.

The dicts below have the shape sllurp 3.x's decoder produces for RO_ACCESS_REPORT TagReportData
with the Impinj tag content selector on (``EPC-96``/``EPC`` as hexlified bytes, TV parameters as
integers, Impinj custom parameters 56/57 as integers); the older list-wrapped form is included.
No reader is involved.
"""

import numpy as np
import pytest

from rfcompass.core.errors import InputError
from rfcompass.tag_sensing.backends.llrp import llrp_config, reads_from_sllurp

REPORTS = [
    {"EPC-96": b"e28011600001000000000001", "EPC": b"e28011600001000000000001", "AntennaID": 1,
     "ChannelIndex": 7, "FirstSeenTimestampUTC": 1_700_000_000_123_456, "PeakRSSI": -52,
     "ImpinjRFPhaseAngle": 2048, "ImpinjPeakRSSI": -5234, "ImpinjRFDopplerFrequency": -120},
    {"EPC": b"e28011600011000000000002", "AntennaID": 2, "ChannelIndex": 50,
     "FirstSeenTimestampUTC": 1_700_000_000_125_000, "ImpinjRFPhaseAngle": 4095, "ImpinjPeakRSSI": -6100},
    {"EPC-96": "E28011600001000000000003", "AntennaID": [1], "ChannelIndex": [1],
     "FirstSeenTimestampUTC": [1_700_000_000_126_000], "ImpinjRFPhaseAngle": [0], "PeakRSSI": [-70]},
]


def test_conversion_of_stored_reports():
    log = reads_from_sllurp(REPORTS)
    assert log.epc.tolist() == ["E28011600001000000000001", "E28011600011000000000002", "E28011600001000000000003"]
    assert log.antenna_id.tolist() == [1, 2, 1]
    assert log.channel_index.tolist() == [7, 50, 1]
    assert log.phase_raw.tolist() == [2048, 4095, 0]
    assert log.rssi_dbm.tolist() == [-52.5, -61.0, -70.0]  # 1/100 dBm, to the 0.5 dB reporting step
    assert log.timestamp_us.tolist() == [1_700_000_000_123_456, 1_700_000_000_125_000, 1_700_000_000_126_000]
    # raw 2048 is pi: the sample's phase is -pi (convention: sample = amp * exp(-1j * phase))
    assert np.angle(log.samples()[0]) == pytest.approx(np.pi, abs=1e-9) or np.angle(log.samples()[0]) == \
        pytest.approx(-np.pi, abs=1e-9)


def test_a_report_without_phase_says_which_selector_to_enable():
    bad = dict(REPORTS[1])
    del bad["ImpinjRFPhaseAngle"]
    with pytest.raises(InputError, match="EnableRFPhaseAngle"):
        reads_from_sllurp([REPORTS[0], bad])


def test_reader_config_enables_the_impinj_fields():
    cfg = llrp_config(antennas=(1, 2))
    sel = cfg["impinj_tag_content_selector"]
    assert sel == {"EnableRFPhaseAngle": True, "EnablePeakRSSI": True, "EnableRFDopplerFrequency": True}
    assert cfg["tag_content_selector"]["EnableChannelIndex"] and cfg["impinj_reports"]


def test_config_is_accepted_by_sllurp_when_installed():
    llrp = pytest.importorskip("sllurp.llrp", reason="sllurp is the optional 'llrp' extra")
    conf = llrp.LLRPReaderConfig(llrp_config())
    assert conf.impinj_tag_content_selector["EnableRFPhaseAngle"] is True


# -- a real LLRP session over TCP (sllurp against the loopback reader of llrp_emulator.py) ---------------------------


@pytest.fixture(scope="module")
def sim_pass():
    """One SAR pass of the simulated world: its reads (hopping on the FCC plan), odometry and plan."""
    from rfcompass.tag_sensing.backends import get_source
    from rfcompass.world import World, preset
    from rfcompass.world.tracks import scan_plan

    scene = preset("small_lab", seed=1003, part="table_leg_3", hopping=True)
    world = World(scene)
    track = scan_plan(world.robot.base2world, scene.room.size, 1, stand=1.2, length=0.8)[0]
    (p,) = list(get_source("sim", world=_OneTrack(world, track), tracks=[0]).passes())
    return p


class _OneTrack:
    """The world, its pass on a given track (the sim source asks by index)."""

    def __init__(self, world, track):
        self.world, self.track = world, track

    def sar_pass(self, _i):
        return self.world.sar_pass(self.track, pass_id="p0")


def emulator():
    """tests/sensing/llrp_emulator.py (loaded by path: the tests are not a package)."""
    import importlib.util
    import pathlib
    import sys

    pytest.importorskip("sllurp.llrp", reason="sllurp is the optional 'llrp' extra")
    name = "rfcompass_tests_llrp_emulator"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, pathlib.Path(__file__).with_name("llrp_emulator.py"))
        sys.modules[name] = module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    return sys.modules[name]


def _emulated(p):
    return [emulator().Read(*r.values()) for r in p.reads.to_records()]


def _llrp_pass(p, emulator, **options):
    from rfcompass.tag_sensing.backends import get_source

    src = get_source("llrp", host="127.0.0.1", port=emulator.port, odometry_passes=[(p.pass_id, p.odometry)],
                     plan=p.plan, **options)
    (got,) = list(src.passes())
    return got, src


@pytest.fixture(scope="module")
def sim_sweep(sim_pass):
    from rfcompass.tag_sensing import SweepConfig, assemble_sweep

    return assemble_sweep(sim_pass, SweepConfig())


def _same_reads_and_sweep(got, p, b):
    from rfcompass.tag_sensing import SweepConfig, assemble_sweep

    for col in ("epc", "antenna_id", "channel_index", "phase_raw", "rssi_dbm", "timestamp_us"):
        np.testing.assert_array_equal(getattr(got.reads, col), getattr(p.reads, col), err_msg=col)
    a = assemble_sweep(got, SweepConfig())
    assert a.epcs == b.epcs and len(a.epcs) > 3
    np.testing.assert_array_equal(a.iq, b.iq)
    np.testing.assert_array_equal(a.antenna_xyz, b.antenna_xyz)


def test_llrp_session_gives_the_sim_backends_reads_and_sweep(sim_pass, sim_sweep):
    LlrpEmulator = emulator().LlrpEmulator

    reads = _emulated(sim_pass)
    assert len(set(sim_pass.reads.channel_index.tolist())) > 5  # the pass hops: channel indices matter
    with LlrpEmulator(reads) as reader:
        got, src = _llrp_pass(sim_pass, reader)
    _same_reads_and_sweep(got, sim_pass, sim_sweep)
    assert src.rejected == [] and reader.connections == 1
    # the ROSpec sllurp set up asks for Impinj phase and peak RSSI, and for the channel, antenna and time
    (asked,) = reader.rospecs
    assert asked["impinj_phase"] and asked["impinj_peak_rssi"] and asked["start_trigger"] == 1
    sel = asked["selector"]
    assert sel["EnableChannelIndex"] and sel["EnableAntennaID"] and sel["EnableFirstSeenTimestamp"]
    assert reader.received[:1] == ["IMPINJ_ENABLE_EXTENSIONS"] and "ADD_ROSPEC" in reader.received


def test_llrp_session_survives_a_dropped_connection(sim_pass, sim_sweep):
    LlrpEmulator = emulator().LlrpEmulator

    reads = _emulated(sim_pass)
    with LlrpEmulator(reads, drop_after=len(reads) // 2) as reader:
        got, src = _llrp_pass(sim_pass, reader)
    assert reader.connections == 2 and src.connections == 2
    assert reader.received.count("ADD_ROSPEC") == 2 and reader.received.count("ENABLE_ROSPEC") == 2
    _same_reads_and_sweep(got, sim_pass, sim_sweep)


def test_llrp_reader_that_is_not_there_says_so():
    from rfcompass.core.errors import BackendUnavailable
    from rfcompass.mesh.procs import free_port
    from rfcompass.tag_sensing.backends import get_source

    pytest.importorskip("sllurp.llrp", reason="sllurp is the optional 'llrp' extra")
    src = get_source("llrp", host="127.0.0.1", port=free_port(), odometry_passes=[])
    with pytest.raises(BackendUnavailable, match="cannot connect"):
        list(src.passes())
