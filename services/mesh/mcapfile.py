"""MCAP recordings of the wire (the ``mcap`` package, extra ``record``).

One channel per key (topic = the Zenoh key) and per message version, with the message's JSON
Schema from our registry, bundled so it stands alone (``$ref`` to the shared definitions copied
into its own ``$defs``), schema encoding ``jsonschema``. Messages keep the wire's encoding,
``msgpack`` (as published), or ``json`` when asked: the same map with every binary field as a
base64 string, which the ``json`` flavour of the schema declares (``contentEncoding: base64``).
Payloads that are not valid messages, and deletions, are kept on a channel of their own
(message encoding ``x-rfcompass-raw`` / ``x-rfcompass-delete``, no schema) so that a replay
reproduces what the wire carried. Every channel of ours has the metadata ``rfcompass.key``;
channels without it (the Foxglove scene, say) are for viewers and are not replayed.

Log time is when the sample arrived at the recorder; publish time is the sample's Zenoh time
stamp when it has one, else the message's own ``stamp_ns``.
"""

from __future__ import annotations

import base64
import copy
import json
from collections.abc import Iterator
from dataclasses import dataclass
from typing import IO, Any

import msgpack

from ..core.errors import BackendUnavailable, InputError
from . import codec, registry

MAGIC = b"\x89MCAP0\r\n"
ENCODINGS = ("msgpack", "json")
RAW = "x-rfcompass-raw"
DELETE = "x-rfcompass-delete"
KEY_META = "rfcompass.key"
PROFILE = "rfcompass"
_DEFS_REF = f"{registry.URN}{registry.DEFS}.v1#"


def _mcap():
    try:
        import mcap.reader
        import mcap.writer
    except ImportError as exc:
        raise BackendUnavailable("MCAP files need the 'mcap' package: pip install 'rf-compass[record]'") from exc
    return mcap


def is_mcap(path: str) -> bool:
    """True when the file starts with MCAP's magic."""
    with open(path, "rb") as f:
        return f.read(len(MAGIC)) == MAGIC


def bundled_schema(name: str, version: int, encoding: str = "msgpack") -> dict[str, Any]:
    """The JSON Schema of one message version, standing alone.

    References to the shared ``rfc.defs`` become local (``#/$defs/...``) and its definitions are
    copied in. With ``encoding="json"`` a binary field (``x-msgpack-type: bin``) becomes a base64
    string (``contentEncoding: base64``), as the message is written.
    """
    if encoding not in ENCODINGS:
        raise InputError(f"message encoding is one of {ENCODINGS}, not {encoding!r}")
    doc = copy.deepcopy(registry.document(name, version))
    defs = copy.deepcopy(registry.document(registry.DEFS, 1)["$defs"])

    def rewrite(node):
        if isinstance(node, dict):
            ref = node.get("$ref")
            if isinstance(ref, str) and ref.startswith(_DEFS_REF):
                node["$ref"] = "#" + ref[len(_DEFS_REF):]
            if encoding == "json" and node.get("x-msgpack-type") == "bin":
                del node["x-msgpack-type"]
                node.update({"type": "string", "contentEncoding": "base64"})
            for v in node.values():
                rewrite(v)
        elif isinstance(node, list):
            for v in node:
                rewrite(v)

    rewrite(defs)
    rewrite(doc)
    clash = set(doc.get("$defs", {})) & set(defs)
    if clash:
        raise InputError(f"{name}.v{version} defines {sorted(clash)} that rfc.defs also defines")
    doc["$defs"] = {**defs, **doc.get("$defs", {})}
    return doc


def to_json(raw: Any) -> Any:
    """A decoded msgpack map as JSON values: bytes become base64 strings."""
    if isinstance(raw, bytes | bytearray):
        return base64.b64encode(bytes(raw)).decode("ascii")
    if isinstance(raw, dict):
        return {k: to_json(v) for k, v in raw.items()}
    if isinstance(raw, list):
        return [to_json(v) for v in raw]
    return raw


def from_json(value: Any) -> Any:
    """Inverse of :func:`to_json` for a message map: the typed arrays' ``data`` back to bytes.

    The typed array's ``data`` is the only binary field of our schemas (``rfc.defs#/$defs/array``).
    """
    if isinstance(value, dict):
        if set(value) == {"dtype", "shape", "data"} and isinstance(value["data"], str):
            return {**value, "data": base64.b64decode(value["data"])}
        return {k: from_json(v) for k, v in value.items()}
    if isinstance(value, list):
        return [from_json(v) for v in value]
    return value


@dataclass
class Record:
    """One recorded sample: arrival time, key, payload as on the wire, Zenoh encoding, kind."""

    t_ns: int
    key: str
    payload: bytes
    encoding: str
    kind: str = "put"
    publish_ns: int | None = None

    def as_dict(self) -> dict:
        return {"t_ns": self.t_ns, "key": self.key, "payload": self.payload, "encoding": self.encoding,
                "kind": self.kind}


class McapRecording:
    """Writes samples to an MCAP stream: a channel per (key, message version), schemas bundled.

    Parameters
    ----------
    out : binary file
        Where to write (seekable or not).
    encoding : {"msgpack", "json"}
        Message encoding of the wire channels.
    keyexpr : str
        What was recorded (kept in the file's metadata).
    """

    def __init__(self, out: IO[bytes], encoding: str = "msgpack", keyexpr: str = ""):
        if encoding not in ENCODINGS:
            raise InputError(f"message encoding is one of {ENCODINGS}, not {encoding!r}")
        m = _mcap()
        self.encoding = encoding
        self._w = m.writer.Writer(out)
        self._w.start(profile=PROFILE, library="rfcompass")
        self._w.add_metadata("rfcompass.recording", {"keyexpr": keyexpr, "encoding": encoding})
        self._schemas: dict[tuple, int] = {}
        self._channels: dict[tuple, int] = {}
        self._seq: dict[int, int] = {}
        self.count = 0

    def _schema(self, name: str, version: int) -> int:
        k = (name, version, self.encoding)
        if k not in self._schemas:
            data = json.dumps(bundled_schema(name, version, self.encoding), separators=(",", ":")).encode()
            self._schemas[k] = self._w.register_schema(f"{name}.v{version}", "jsonschema", data)
        return self._schemas[k]

    def _channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]) -> int:
        k = (topic, message_encoding, schema_id)
        if k not in self._channels:
            self._channels[k] = self._w.register_channel(topic, message_encoding, schema_id, metadata)
        return self._channels[k]

    def _write(self, channel: int, log_ns: int, publish_ns: int, data: bytes) -> None:
        seq = self._seq.get(channel, 0)
        self._seq[channel] = seq + 1
        self._w.add_message(channel, log_time=log_ns, data=data, publish_time=publish_ns, sequence=seq)
        self.count += 1

    def add(self, rec: Record) -> None:
        """Write one wire sample: on its key's channel when it is a valid message, else kept raw."""
        meta = {KEY_META: rec.key, "zenoh.encoding": rec.encoding}
        if rec.kind == "delete":
            ch = self._channel(rec.key, DELETE, 0, meta)
            self._write(ch, rec.t_ns, rec.publish_ns or rec.t_ns, b"")
            return
        try:
            msg = codec.decode(rec.payload)
        except codec.WireError:
            ch = self._channel(rec.key, RAW, 0, {**meta, "rfcompass.invalid": "true"})
            self._write(ch, rec.t_ns, rec.publish_ns or rec.t_ns, rec.payload)
            return
        sid = self._schema(msg.schema, msg.version)
        ch = self._channel(rec.key, self.encoding, sid, {**meta, "rfcompass.schema": msg.full_schema})
        data = rec.payload
        if self.encoding == "json":
            data = json.dumps(to_json(msgpack.unpackb(rec.payload, raw=False)), separators=(",", ":")).encode()
        self._write(ch, rec.t_ns, rec.publish_ns or msg.stamp_ns, data)

    def add_other(self, topic: str, schema: tuple[str, str, bytes], message_encoding: str, data: bytes,
                  log_ns: int, publish_ns: int | None = None) -> None:
        """Write a message of a channel that is not a wire key (a viewer's scene, say).

        ``schema`` is ``(name, encoding, data)`` as MCAP declares it.
        """
        k = ("other", *schema[:2])
        if k not in self._schemas:
            self._schemas[k] = self._w.register_schema(*schema)
        ch = self._channel(topic, message_encoding, self._schemas[k], {})
        self._write(ch, log_ns, publish_ns or log_ns, data)

    def finish(self) -> None:
        self._w.finish()


def read(path: str) -> tuple[dict, Iterator[dict]]:
    """Header and records (the dicts of :class:`Record`) of an MCAP recording, in log-time order.

    Only channels that carry a wire key (metadata ``rfcompass.key``) are read back; ``json``
    messages are packed to msgpack again, as they travel.
    """
    m = _mcap()
    f = open(path, "rb")  # noqa: SIM115 - closed when the generator ends
    try:
        reader = m.reader.make_reader(f)
        header = {"format": "mcap", "profile": reader.get_header().profile, "keyexpr": None}
        for meta in reader.iter_metadata():
            if meta.name == "rfcompass.recording":
                header.update(meta.metadata)
    except Exception as exc:
        f.close()
        raise InputError(f"{path} is not a readable MCAP file ({type(exc).__name__}: {exc})") from exc

    def records():
        with f:
            for _schema, channel, message in reader.iter_messages():
                key = channel.metadata.get(KEY_META)
                if key is None:
                    continue
                enc = channel.metadata.get("zenoh.encoding", codec.ENCODING)
                if channel.message_encoding == DELETE:
                    yield Record(message.log_time, key, b"", enc, "delete", message.publish_time).as_dict()
                    continue
                data = message.data
                if channel.message_encoding == "json":
                    data = msgpack.packb(from_json(json.loads(data)), use_bin_type=True)
                yield Record(message.log_time, key, data, enc, "put", message.publish_time).as_dict()

    return header, records()
