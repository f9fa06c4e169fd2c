"""Impinj readers over LLRP through ``sllurp`` (optional extra ``llrp``).

sllurp delivers each RO_ACCESS_REPORT's ``TagReportData`` as a list of dicts. With the Impinj
extensions enabled (``impinj_tag_content_selector``), a report holds ``EPC`` (hexlified bytes,
also under ``EPC-96``), ``AntennaID``, ``ChannelIndex``, ``FirstSeenTimestampUTC`` (µs),
``ImpinjRFPhaseAngle`` (0–4095 for 0–2π) and ``ImpinjPeakRSSI`` (1/100 dBm). Older sllurp
versions wrap scalars in one-element lists; both are accepted.
"""

from __future__ import annotations

import queue
import threading
import time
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


def llrp_config(antennas=(1,), tx_power: int = 0, mode_identifier: int | None = None, reconnect: bool = True,
                reconnect_retries: int = 5) -> dict:
    """``LLRPReaderConfig`` settings that make an Impinj reader report phase, peak RSSI, Doppler.

    The ROSpec sllurp builds from them reports every tag read at once (``report_every_n_tags`` 1)
    with its antenna, channel index, peak RSSI and first-seen time (LLRP's TagReportContentSelector)
    and Impinj's RF phase angle and peak RSSI in 1/100 dBm (ImpinjTagReportContentSelector).
    ``tx_power`` 0 is the reader's highest power; ``reconnect`` makes sllurp connect again (and set
    its ROSpec up again) when the connection drops.
    """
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
        "reconnect": reconnect,
        "reconnect_retries": reconnect_retries,
    }
    if mode_identifier is not None:
        cfg["mode_identifier"] = mode_identifier
    return cfg


@dataclass
class LlrpSource:
    """Live reads from an Impinj reader for passes timed by the reader robot's odometry.

    ``odometry_passes`` yields ``(pass_id, ReaderOdometry)`` once each pass has been driven; the
    reads whose time stamps fall in it make up the pass. A pass is complete when a read stamped
    after its end has arrived, or when the reader, inventorying, has been quiet for ``settle_s``
    seconds, at most ``timeout_s`` seconds after it was asked for; reads stamped later wait for the
    next pass. A dropped connection is taken up again by sllurp (``reconnect``), which sets the
    ROSpec up anew; reads sent before the drop are kept. A report that cannot be used is counted
    in ``rejected`` (with the reason) and the others go on.

    Tested against an LLRP reader emulated on loopback (``tests/sensing/llrp_emulator.py``), not
    against hardware.
    """

    host: str
    odometry_passes: Iterable[tuple[str, ReaderOdometry]] = ()
    port: int = 5084
    plan: FrequencyPlan = field(default_factory=FrequencyPlan.fcc)
    antennas: tuple[int, ...] = (1,)
    reconnect: bool = True
    settle_s: float = 0.5
    timeout_s: float = 30.0
    rejected: list[str] = field(default_factory=list)

    def __post_init__(self):
        try:
            from sllurp.llrp import LLRPReaderClient, LLRPReaderConfig  # noqa: F401
        except ImportError as exc:
            raise BackendUnavailable("the llrp source needs sllurp: pip install 'rf-compass[llrp]'") from exc
        self._queue: queue.Queue = queue.Queue()
        self._inventorying = threading.Event()
        self._gone = threading.Event()
        self.connections = 0

    def _on_report(self, _reader, tag_reports) -> None:
        # sllurp callback thread: hand the dicts over, convert in the consumer
        self._queue.put((time.monotonic(), list(tag_reports)))

    def _on_state(self, _reader, state) -> None:
        from sllurp.llrp import LLRPReaderState

        if state == LLRPReaderState.STATE_INVENTORYING:
            self.connections += 1
            self._inventorying.set()
        else:
            self._inventorying.clear()

    def _collect(self, pending: list[ReadLog], end_us: int) -> list[ReadLog]:
        """Reads until the pass ending at ``end_us`` (reader clock) is complete; raises when the reader is gone."""
        t0 = last = time.monotonic()
        while True:
            try:
                at, reports = self._queue.get(timeout=0.05)
            except queue.Empty:
                at, reports = None, None
            if reports is not None:
                last = at
                try:
                    log = reads_from_sllurp(reports)
                except InputError as exc:
                    self.rejected.append(str(exc))
                else:
                    pending.append(log)
                    if len(log) and log.timestamp_us.max() > end_us:
                        return pending
                continue
            now = time.monotonic()
            if self._inventorying.is_set() and now - last >= self.settle_s and now - t0 >= self.settle_s:
                return pending
            if now - t0 >= self.timeout_s:
                return pending
            if self._gone.is_set():
                raise BackendUnavailable(f"the LLRP reader at {self.host}:{self.port} disconnected and did not "
                                         "come back; check the network and the reader")

    def passes(self) -> Iterator[Pass]:
        from sllurp.llrp import LLRPReaderClient, LLRPReaderConfig, LLRPReaderState

        client = LLRPReaderClient(self.host, self.port,
                                  LLRPReaderConfig(llrp_config(self.antennas, reconnect=self.reconnect)))
        client.add_tag_report_callback(self._on_report)
        for _, state in LLRPReaderState.getStates():
            client.add_state_callback(state, self._on_state)
        closed = threading.Event()
        client.add_disconnected_callback(lambda *_: (self._gone.set(), closed.set()))
        try:
            client.connect()
        except OSError as exc:
            raise BackendUnavailable(f"cannot connect to the LLRP reader at {self.host}:{self.port}: {exc}") from exc
        try:
            pending: list[ReadLog] = []
            for pass_id, odo in self.odometry_passes:
                end = int(odo.timestamp_us[-1])
                log = ReadLog.concatenate(self._collect(pending, end))
                inside = (log.timestamp_us >= odo.timestamp_us[0]) & (log.timestamp_us <= end)
                pending = [log.select(log.timestamp_us > end)]
                yield Pass(log.select(np.flatnonzero(inside)), odo, self.plan, pass_id)
        finally:
            client.disconnect()  # politely: stop and delete the ROSpec, then close
            closed.wait(5.0)
            client.hard_disconnect()
