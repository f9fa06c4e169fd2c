"""MCAP recordings: bundled schemas that stand alone, every message decoded by its declared encoding with the
`mcap` reader (`rfcompass record -o X.mcap` and its replay against a router: tests/mesh/test_tools.py)."""

from __future__ import annotations

import io
import json
import sys

import jsonschema
import msgpack
import numpy as np
import pytest

mcap_reader = pytest.importorskip("mcap.reader", reason="MCAP is the optional 'record' extra")

from rfcompass.mesh import codec, registry  # noqa: E402
from rfcompass.mesh.mcapfile import KEY_META, RAW, McapRecording, Record, bundled_schema, from_json  # noqa: E402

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
