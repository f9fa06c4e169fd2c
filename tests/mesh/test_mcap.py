"""MCAP recordings: bundled schemas that stand alone, every message decoded by its declared encoding with the
`mcap` reader, `rfcompass record -o X.mcap` against a router and `rfcompass replay` of the file."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import threading

import jsonschema
import msgpack
import numpy as np
import pytest

mcap_reader = pytest.importorskip("mcap.reader", reason="MCAP is the optional 'record' extra")

from rfcompass.mesh import codec, keys, registry  # noqa: E402
from rfcompass.mesh.mcapfile import KEY_META, RAW, McapRecording, Record, bundled_schema, from_json  # noqa: E402
from rfcompass.mesh.record import read  # noqa: E402

CLI = [sys.executable, "-m", "rfcompass.cli"]


def odom(seq):
    return codec.encode("rfc.odom", {"robot": "youbot", "seq": seq, "pose": {"x": 0.1 * seq, "y": 0.0, "yaw": 0.0},
                                     "covariance": np.eye(3) * 1e-4, "travel": 0.1 * seq, "moving": True},
                        frame="youbot/odom", stamp_ns=1_700_000_000_000_000_000 + seq)


def arm():
    return codec.encode("rfc.arm", {"robot": "youbot", "hand": {"x": 0.4, "y": 0.0, "yaw": 0.0}, "moving": False,
                                    "gripper": "open", "holding": None}, frame="youbot/base")


def decode_all(data: bytes):
    """(channel, schema, decoded message) of every message, by the channel's declared encodings."""
    out = []
    for schema, channel, message in mcap_reader.make_reader(io.BytesIO(data)).iter_messages():
        if channel.message_encoding == "msgpack":
            value = msgpack.unpackb(message.data, raw=False)
        elif channel.message_encoding == "json":
            value = json.loads(message.data)
        else:
            value = message.data
        out.append((channel, schema, value, message))
    return out


@pytest.mark.parametrize("name", sorted(registry.names()))
def test_every_bundled_schema_stands_alone(name):
    for version in registry.versions(name):
        for enc in ("msgpack", "json"):
            doc = bundled_schema(name, version, enc)
            assert "urn:rfcompass:rfc.defs" not in json.dumps(doc)
            jsonschema.Draft202012Validator.check_schema(doc)
            # resolvable without any registry: every $ref is local
            jsonschema.Draft202012Validator(doc).iter_errors({})
            assert ("x-msgpack-type" in json.dumps(doc)) == (enc == "msgpack" and "array" in json.dumps(doc))


@pytest.mark.parametrize("encoding", ["msgpack", "json"])
def test_channels_schemas_and_messages_decode_by_their_encoding(encoding):
    buf = io.BytesIO()
    rec = McapRecording(buf, encoding, "rfc/**")
    payloads = [odom(i) for i in range(5)]
    for i, p in enumerate(payloads):
        rec.add(Record(2_000 + i, "rfc/youbot/odom", p, "application/msgpack;rfc.odom.v1", publish_ns=None))
    rec.add(Record(3_000, "rfc/youbot/arm", arm(), "application/msgpack"))
    rec.add(Record(3_001, "rfc/youbot/odom", b"\x00bad", "zenoh/bytes"))
    rec.add(Record(3_002, "rfc/youbot/odom", b"", "", kind="delete"))
    rec.finish()
    got = decode_all(buf.getvalue())
    assert len(got) == 8
    wire = [g for g in got if g[0].message_encoding == encoding]
    assert {c.topic for c, *_ in wire} == {"rfc/youbot/odom", "rfc/youbot/arm"}
    for channel, schema, value, message in wire:
        assert schema.encoding == "jsonschema" and channel.metadata[KEY_META] == channel.topic
        doc = json.loads(schema.data)
        # the message validates against the channel's schema alone (no registry)
        errors = list(jsonschema.Draft202012Validator(doc).iter_errors(value))
        assert not errors, errors[0].message
        assert schema.name == f"{value['schema']}.v{value['version']}"
        if value["schema"] == "rfc.odom":
            back = from_json(value) if encoding == "json" else value
            cov = codec.decode(msgpack.packb(back, use_bin_type=True)).body["covariance"]
            np.testing.assert_array_equal(cov, np.eye(3) * 1e-4)
            assert message.publish_time == value["stamp_ns"] and message.log_time == 2_000 + value["seq"]
    raw = [g for g in got if g[0].message_encoding == RAW]
    assert len(raw) == 1 and raw[0][2] == b"\x00bad" and raw[0][1] is None


def wait_matching(pub, timeout=15.0) -> bool:
    matched = threading.Event()
    listener = pub.declare_matching_listener(lambda status: status.matching and matched.set())
    try:
        return pub.matching_status.matching or matched.wait(timeout)
    finally:
        listener.undeclare()


@pytest.mark.mesh
@pytest.mark.parametrize("encoding", ["msgpack", "json"])
def test_record_mcap_then_replay(endpoint, session, tmp_path, encoding):
    out = tmp_path / "odom.mcap"
    rec = subprocess.Popen([*CLI, "record", "rfc/youbot/**", "-o", str(out), "--count", "12", "--encoding", encoding,
                            "--connect", endpoint], stderr=subprocess.PIPE, text=True)
    try:
        pub = session.declare_publisher("rfc/youbot/odom")
        assert wait_matching(pub), "the recorder never subscribed"
        payloads = [odom(i) for i in range(12)]
        for p in payloads:
            pub.put(p, encoding="application/msgpack")
        assert rec.wait(30) == 0, rec.stderr.read()
        pub.undeclare()
    finally:
        if rec.poll() is None:
            rec.kill()
            rec.wait()
    got = [g for g in decode_all(out.read_bytes()) if g[0].metadata.get(KEY_META)]
    assert [g[0].topic for g in got] == ["rfc/youbot/odom"] * 12
    assert all(g[0].message_encoding == encoding for g in got)
    # publish time: the sample's Zenoh time stamp (near the log time) when it has one, else the message's stamp_ns
    stamps = [codec.decode(odom(i)).stamp_ns for i in range(12)]
    for g, stamp in zip(got, stamps, strict=True):
        assert g[3].publish_time == stamp or abs(g[3].publish_time - g[3].log_time) < 10e9

    header, records = read(str(out))
    assert header["format"] == "mcap" and header["keyexpr"] == "rfc/youbot/**"
    assert [r["payload"] for r in records] == payloads

    received: list[bytes] = []
    done = threading.Event()

    def on(sample):
        received.append(sample.payload.to_bytes())
        if len(received) == 12:
            done.set()

    sub = session.declare_subscriber("rfc/youbot/odom", on)
    token = session.liveliness().declare_token(keys.SVC_TOKEN.key(service="replaytest", instance="main"))
    try:
        p = subprocess.run([*CLI, "replay", str(out), "--rate", "0", "--wait-for", "replaytest",
                            "--connect", endpoint], capture_output=True, text=True, timeout=60)
        assert p.returncode == 0, p.stderr
        assert done.wait(15), f"received {len(received)} of 12"
    finally:
        token.undeclare()
        sub.undeclare()
    assert received == payloads
