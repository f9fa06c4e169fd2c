"""Impinj readers over LLRP through ``sllurp`` (optional extra ``llrp``).

sllurp delivers each RO_ACCESS_REPORT's ``TagReportData`` as a list of dicts. With the Impinj
extensions enabled (``impinj_tag_content_selector``), a report holds ``EPC`` (hexlified bytes,
also under ``EPC-96``), ``AntennaID``, ``ChannelIndex``, ``FirstSeenTimestampUTC`` (µs),
``ImpinjRFPhaseAngle`` (0–4095 for 0–2π) and ``ImpinjPeakRSSI`` (1/100 dBm). Older sllurp
versions wrap scalars in one-element lists; both are accepted.
"""

from __future__ import annotations

import queue
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np

from ...core.errors import BackendUnavailable, InputError
from ..reads import FrequencyPlan, Pass, ReaderOdometry, ReadLog, quantise_rssi


def _scalar(v):
    if isinstance(v, list | tuple):
        if len(v) != 1:
            raise ValueError(f"expected one value, got {v!r}")
        return v[0]
    return v


def reads_from_sllurp(tag_reports: Iterable[Mapping]) -> ReadLog:
    """Convert sllurp tag report dicts to a :class:`ReadLog`.

    Raises
    ------
    InputError
        A report without phase (the Impinj selector was not enabled) or otherwise unusable; the
        message names the report and the field.
    """
    cols: tuple[list, ...] = ([], [], [], [], [], [])
    for i, r in enumerate(tag_reports):
        try:
            epc = r["EPC"] if "EPC" in r else r["EPC-96"]
            if "ImpinjRFPhaseAngle" not in r:
                raise KeyError("ImpinjRFPhaseAngle (enable impinj_tag_content_selector EnableRFPhaseAngle)")
            phase = int(_scalar(r["ImpinjRFPhaseAngle"]))
            if not 0 <= phase < 4096:
                raise ValueError(f"ImpinjRFPhaseAngle {phase} outside 0..4095")
            rssi = int(_scalar(r["ImpinjPeakRSSI"])) / 100.0 if "ImpinjPeakRSSI" in r else float(_scalar(r["PeakRSSI"]))
            vals = (epc, int(_scalar(r.get("AntennaID", 1))), int(_scalar(r["ChannelIndex"])), phase,
                    rssi, int(_scalar(r["FirstSeenTimestampUTC"])))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"sllurp report {i} is unusable: {exc}") from exc
        for col, v in zip(cols, vals, strict=True):
            col.append(v)
    log = ReadLog.from_columns(*cols)
    # Impinj reports RSSI in 1/100 dBm; keep the reader's 0.5 dB resolution convention
    return ReadLog(log.epc, log.antenna_id, log.channel_index, log.phase_raw, quantise_rssi(log.rssi_dbm),
                   log.timestamp_us)


def llrp_config(antennas=(1,), tx_power: int = 0, mode_identifier: int | None = None) -> dict:
    """``LLRPReaderConfig`` settings that make an Impinj reader report phase, peak RSSI, Doppler."""
    cfg = {
        "antennas": list(antennas),
        "tx_power": {a: tx_power for a in antennas},
        "report_every_n_tags": 1,
        "impinj_reports": True,
        "impinj_tag_content_selector": {"EnableRFPhaseAngle": True, "EnablePeakRSSI": True,
                                        "EnableRFDopplerFrequency": True},
        "tag_content_selector": {"EnableAntennaID": True, "EnableChannelIndex": True, "EnablePeakRSSI": True,
                                 "EnableFirstSeenTimestamp": True, "EnableLastSeenTimestamp": False,
                                 "EnableTagSeenCount": False, "EnableROSpecID": False, "EnableSpecIndex": False,
                                 "EnableInventoryParameterSpecID": False, "EnableAccessSpecID": False},
    }
    if mode_identifier is not None:
        cfg["mode_identifier"] = mode_identifier
    return cfg


@dataclass
class LlrpSource:
    """Live reads from an Impinj reader for passes timed by the reader robot's odometry.

    ``odometry_passes`` yields ``(pass_id, ReaderOdometry)`` once each pass has been driven; the
    reads whose time stamps fall in it make up the pass. Untested against hardware (none here).
    """

    host: str
    odometry_passes: Iterable[tuple[str, ReaderOdometry]] = ()
    port: int = 5084
    plan: FrequencyPlan = field(default_factory=FrequencyPlan.fcc)
    antennas: tuple[int, ...] = (1,)

    def __post_init__(self):
        try:
            from sllurp.llrp import LLRPReaderClient, LLRPReaderConfig  # noqa: F401
        except ImportError as exc:
            raise BackendUnavailable("the llrp source needs sllurp: pip install 'rf-compass[llrp]'") from exc
        self._queue: queue.Queue = queue.Queue()

    def _on_report(self, _reader, tag_reports) -> None:
        # sllurp callback thread: hand the dicts over, convert in the consumer
        self._queue.put(list(tag_reports))

    def passes(self) -> Iterator[Pass]:
        from sllurp.llrp import LLRPReaderClient, LLRPReaderConfig

        client = LLRPReaderClient(self.host, self.port, LLRPReaderConfig(llrp_config(self.antennas)))
        client.add_tag_report_callback(self._on_report)
        client.connect()
        try:
            pending: list[ReadLog] = []
            for pass_id, odo in self.odometry_passes:
                while True:
                    try:
                        pending.append(reads_from_sllurp(self._queue.get_nowait()))
                    except queue.Empty:
                        break
                log = ReadLog.concatenate(pending)
                inside = (log.timestamp_us >= odo.timestamp_us[0]) & (log.timestamp_us <= odo.timestamp_us[-1])
                pending = [log.select(log.timestamp_us > odo.timestamp_us[-1])]
                yield Pass(log.select(np.flatnonzero(inside)), odo, self.plan, pass_id)
        finally:
            client.disconnect()
