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
