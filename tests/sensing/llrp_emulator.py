"""A test-side LLRP reader on loopback: enough of an Impinj reader for sllurp's client to connect, configure,
add and enable its ROSpec (immediate start) or start it, and receive RO_ACCESS_REPORTs of reads we feed it.

Messages are framed with sllurp's own LLRP header and parameter codecs (``sllurp.llrp_decoder``); the bodies
of what a reader sends (capabilities, statuses, tag reports with the Impinj phase and peak RSSI parameters)
are laid out as LLRP 1.0.1 (sections 16–17) and Impinj's LLRP extensions specify. A report carries only what
the client's ROSpec asked for (its TagReportContentSelector and ImpinjTagReportContentSelector), as a reader
does. ``drop_after`` closes the connection once that many reads were sent (a cable pulled, a reader
rebooting); the rest go out after the client has connected and started its ROSpec again.
"""

from __future__ import annotations

import contextlib
import socket
import struct
import threading
import time
from dataclasses import dataclass, field

from sllurp.llrp_decoder import TYPE_CUSTOM, VENDOR_ID_IMPINJ, msg_header_decode, msg_header_encode, param_header_decode
from sllurp.llrp_proto import Message_struct

T = {name: Message_struct[name]["type"] for name in Message_struct}
SUCCESS = 0
# TagReportContentSelector bits (LLRP 16.2.7.1), most significant first
SELECTOR_BITS = ("EnableROSpecID", "EnableSpecIndex", "EnableInventoryParameterSpecID", "EnableAntennaID",
                 "EnableChannelIndex", "EnablePeakRSSI", "EnableFirstSeenTimestamp", "EnableLastSeenTimestamp",
                 "EnableTagSeenCount", "EnableAccessSpecID")
IMPINJ_TAG_SELECTOR, IMPINJ_PHASE, IMPINJ_PEAK_RSSI = 50, 52, 53
IMPINJ_RF_PHASE_ANGLE, IMPINJ_PEAK_RSSI_VALUE = 56, 57
IMPINJ_ENABLE_EXTENSIONS, IMPINJ_ENABLE_EXTENSIONS_RESPONSE = 21, 22


def tlv(ptype: int, body: bytes = b"") -> bytes:
    return struct.pack("!HH", ptype, 4 + len(body)) + body


def tv(ptype: int, fmt: str, value) -> bytes:
    return struct.pack("!B" + fmt, 0x80 | ptype, value)


def custom(subtype: int, body: bytes) -> bytes:
    return tlv(TYPE_CUSTOM, struct.pack("!II", VENDOR_ID_IMPINJ, subtype) + body)


def status(code: int = SUCCESS, text: str = "") -> bytes:
    raw = text.encode()
    return tlv(287, struct.pack("!HH", code, len(raw)) + raw)


def message(mtype: int, body: bytes, msgid: int = 0, subtype: int = 0) -> bytes:
    vendor = VENDOR_ID_IMPINJ if mtype == TYPE_CUSTOM else 0
    return msg_header_encode(mtype, 1, len(body), msgid, vendor, subtype) + body


def params(data: bytes) -> dict:
    """The parameters of an LLRP body, one level: ``(type, vendor, subtype) -> body`` (the first of each)."""
    out: dict = {}
    pos = 0
    while pos < len(data):
        ptype, vendor, subtype, hdr, length = param_header_decode(data[pos:])
        if not ptype or length <= 0:
            break
        out.setdefault((ptype, vendor, subtype), data[pos + hdr:pos + length])
        pos += length
    return out


def capabilities(msgid: int) -> bytes:
    """GET_READER_CAPABILITIES_RESPONSE of a 4-antenna reader, FCC hop table, one RF mode, 10-32.5 dBm."""
    fw = b"7.1.0"
    general = tlv(137, struct.pack("!HHIIH", 4, 0x4000, VENDOR_ID_IMPINJ, 2001002, len(fw)) + fw)
    powers = b"".join(tlv(145, struct.pack("!HH", i + 1, 1000 + 25 * i)) for i in range(91))
    hops = struct.pack("!BBH", 1, 0, 50) + b"".join(struct.pack("!I", 902750 + 500 * i) for i in range(50))
    freq = tlv(146, struct.pack("!B", 0x80) + tlv(147, hops))
    mode = tlv(328, tlv(329, struct.pack("!IBBBBIIIII", 1002, 0x80, 2, 0, 4, 320000, 1500, 6250, 6250, 0)))
    regulatory = tlv(143, struct.pack("!HH", 840, 1) + tlv(144, powers + freq + mode))
    return message(T["GET_READER_CAPABILITIES_RESPONSE"], status() + general + regulatory, msgid)


@dataclass
class Read:
    """One read as the reader reports it."""

    epc: str
    antenna_id: int
    channel_index: int
    phase_raw: int
    rssi_dbm: float
    timestamp_us: int


@dataclass
class LlrpEmulator:
    """An LLRP reader on ``127.0.0.1:port`` sending ``reads`` (in order, ``batch`` per report) once started.

    Attributes
    ----------
    connections : int
        Clients accepted so far.
    rospecs : list of dict
        What each ADD_ROSPEC asked to report (``selector`` bits by name, ``impinj_phase``, ``impinj_peak_rssi``).
    received : list of str
        Names of the client's messages, in order.
    """

    reads: list[Read]
    batch: int = 50
    drop_after: int | None = None
    connections: int = 0
    rospecs: list[dict] = field(default_factory=list)
    received: list[str] = field(default_factory=list)
    sent_reads: int = 0

    def __post_init__(self):
        self._srv = socket.socket()
        self._srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._srv.bind(("127.0.0.1", 0))
        self._srv.listen(2)
        self.port = self._srv.getsockname()[1]
        self._stop = threading.Event()
        self._dropped = False
        self._running = False
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self.all_sent = threading.Event()

    def __enter__(self) -> LlrpEmulator:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._srv.close()
        self._thread.join(10)

    # -- the reader ------------------------------------------------------------------------
    def _serve(self) -> None:
        self._srv.settimeout(0.2)
        while not self._stop.is_set():
            try:
                conn, _ = self._srv.accept()
            except (TimeoutError, OSError):
                continue
            self.connections += 1
            with conn:
                self._session(conn)

    def _session(self, conn: socket.socket) -> None:
        conn.settimeout(0.2)
        stamp = struct.pack("!Q", int(time.time() * 1e6))
        self._send(conn, message(T["READER_EVENT_NOTIFICATION"],
                             tlv(246, tlv(128, stamp) + tlv(256, struct.pack("!H", 0)))))
        buf = b""
        reporting = None
        while not self._stop.is_set():
            try:
                chunk = conn.recv(65536)
                if not chunk:
                    return
                buf += chunk
            except TimeoutError:
                chunk = b""
            except OSError:
                return
            while len(buf) >= 10:
                _, _, _, _, _hdr, length, _ = msg_header_decode(buf)
                if len(buf) < length:
                    break
                msg, buf = buf[:length], buf[length:]
                if self._answer(conn, msg) == "start":
                    reporting = threading.Thread(target=self._report, args=(conn,), daemon=True)
                    reporting.start()

    def _send(self, conn: socket.socket, data: bytes) -> None:
        with self._send_lock:  # responses and reports share the socket
            conn.sendall(data)

    def _answer(self, conn: socket.socket, msg: bytes) -> str | None:
        mtype, _vendor, subtype, _, hdr, _, msgid = msg_header_decode(msg)
        body = msg[hdr:]
        name = next((n for n, s in Message_struct.items() if s.get("type") == mtype
                     and (mtype != TYPE_CUSTOM or s.get("subtype") == subtype)), str(mtype))
        self.received.append(name)
        replies = {"GET_READER_CONFIG": "GET_READER_CONFIG_RESPONSE",
                   "SET_READER_CONFIG": "SET_READER_CONFIG_RESPONSE",
                   "DELETE_ACCESSSPEC": "DELETE_ACCESSSPEC_RESPONSE", "DELETE_ROSPEC": "DELETE_ROSPEC_RESPONSE",
                   "ADD_ROSPEC": "ADD_ROSPEC_RESPONSE", "ENABLE_ROSPEC": "ENABLE_ROSPEC_RESPONSE",
                   "START_ROSPEC": "START_ROSPEC_RESPONSE", "STOP_ROSPEC": "STOP_ROSPEC_RESPONSE",
                   "DISABLE_ROSPEC": "DISABLE_ROSPEC_RESPONSE",
                   "CLOSE_CONNECTION": "CLOSE_CONNECTION_RESPONSE"}
        if mtype == TYPE_CUSTOM and subtype == IMPINJ_ENABLE_EXTENSIONS:
            self._send(conn, message(TYPE_CUSTOM, status(), msgid, IMPINJ_ENABLE_EXTENSIONS_RESPONSE))
        elif name == "GET_READER_CAPABILITIES":
            self._send(conn, capabilities(msgid))
        elif name in replies:
            if name == "ADD_ROSPEC":
                self.rospecs.append(self._asked(body))
            if name in ("STOP_ROSPEC", "DISABLE_ROSPEC", "DELETE_ROSPEC"):
                self._running = False
            self._send(conn, message(T[replies[name]], status(), msgid))
            # a ROSpec runs once started, or once enabled when its start trigger is "immediate"
            if name == "START_ROSPEC" or (name == "ENABLE_ROSPEC" and self.rospecs
                                          and self.rospecs[-1]["start_trigger"] == 1):
                self._running = True
                return "start"
        return None

    @staticmethod
    def _asked(body: bytes) -> dict:
        """What an ADD_ROSPEC asks to report: ROSpec (ID u32, priority, state) > ROReportSpec (trigger u8,
        N u16) > TagReportContentSelector (bits) and Impinj's TagReportContentSelector > its Enable* (mode u16)."""
        asked = {"selector": {}, "impinj_phase": False, "impinj_peak_rssi": False, "start_trigger": None}
        rospec = params(body).get((177, 0, 0), b"")
        boundary = params(params(rospec[6:]).get((178, 0, 0), b"")).get((179, 0, 0), b"")
        asked["start_trigger"] = boundary[0] if boundary else None  # 1: immediate (LLRP 16.2.4.1.1.1)
        report = params(rospec[6:]).get((237, 0, 0), b"")
        inside = params(report[3:])
        if (238, 0, 0) in inside:
            bits = struct.unpack("!H", inside[(238, 0, 0)][:2])[0]
            asked["selector"] = {n: bool(bits & (1 << (15 - i))) for i, n in enumerate(SELECTOR_BITS)}
        impinj = params(inside.get((TYPE_CUSTOM, VENDOR_ID_IMPINJ, IMPINJ_TAG_SELECTOR), b""))
        for sub, key in ((IMPINJ_PHASE, "impinj_phase"), (IMPINJ_PEAK_RSSI, "impinj_peak_rssi")):
            raw = impinj.get((TYPE_CUSTOM, VENDOR_ID_IMPINJ, sub))
            asked[key] = raw is not None and struct.unpack("!H", raw[:2])[0] != 0
        return asked

    def _tag(self, r: Read, asked: dict) -> bytes:
        sel = asked["selector"]
        body = tv(13, "12s", bytes.fromhex(r.epc))
        if sel.get("EnableAntennaID"):
            body += tv(1, "H", r.antenna_id)
        if sel.get("EnablePeakRSSI"):
            body += tv(6, "b", round(r.rssi_dbm))
        if sel.get("EnableChannelIndex"):
            body += tv(7, "H", r.channel_index)
        if sel.get("EnableFirstSeenTimestamp"):
            body += tv(2, "Q", r.timestamp_us)
        if asked["impinj_phase"]:
            body += custom(IMPINJ_RF_PHASE_ANGLE, struct.pack("!H", r.phase_raw))
        if asked["impinj_peak_rssi"]:
            body += custom(IMPINJ_PEAK_RSSI_VALUE, struct.pack("!h", round(r.rssi_dbm * 100)))
        return tlv(240, body)

    def _report(self, conn: socket.socket) -> None:
        asked = self.rospecs[-1]
        while self._running and not self._stop.is_set():
            with self._lock:
                lo = self.sent_reads
                hi = min(len(self.reads), lo + self.batch)
                if self.drop_after is not None and not self._dropped and lo >= self.drop_after:
                    self._dropped = True
                    with contextlib.suppress(OSError):
                        conn.shutdown(socket.SHUT_RDWR)
                    return
                if lo >= len(self.reads):
                    self.all_sent.set()
                    return
                payload = b"".join(self._tag(r, asked) for r in self.reads[lo:hi])
                try:
                    self._send(conn, message(T["RO_ACCESS_REPORT"], payload))
                except OSError:
                    return
                self.sent_reads = hi
            time.sleep(0.002)  # a reader reports as it reads, not all at once
