"""Key table, schemas and the msgpack codec (no Zenoh)."""

from __future__ import annotations

import contextlib
import json
import pathlib
import re

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rfcompass.core.errors import InputError
from rfcompass.mesh import codec, keys, registry

ROOT = pathlib.Path(__file__).resolve().parents[2]


def odom_body(**over):
    body = {"robot": "youbot", "seq": 3, "pose": {"x": 1.0, "y": -2.0, "yaw": 0.5},
            "covariance": np.diag([1e-4, 2e-4, 3e-4]), "travel": 1.5, "moving": False}
    body.update(over)
    return body


def test_every_key_has_schema_files():
    for spec in keys.KEYS:
        for schema in spec.schemas:
            assert registry.versions(schema), f"{spec.template}: no schema file for {schema}"
    assert registry.versions("rfc.error")


def test_every_schema_file_is_used_and_valid_2020_12():
    used = keys.all_schemas()
    for name in registry.names():
        assert name in used, f"schemas/{name}.v*.json is not used by any key"
        for v in registry.versions(name):
            doc = registry.document(name, v)
            assert doc["$schema"] == "https://json-schema.org/draft/2020-12/schema"
            registry.validator(name, v)  # check_schema passes


def test_readme_key_table_matches_module():
    text = (ROOT / "README.md").read_text()
    m = re.search(r"### Key table\n(.*?)\n(?=\| key)", text, re.S)
    assert m, "README has no '### Key table' section"
    table = text[m.end():].split("\n\n")[0].strip()
    assert table == keys.markdown_table(), "README key table differs from rfcompass.mesh.keys (regenerate it)"


def test_key_roles_are_exact_and_complete():
    """Every key names who puts, subscribes, answers and asks, with known names only."""
    known = {*keys.SERVICES, keys.OPERATOR, keys.MONITOR, keys.EVALUATION, keys.ROUTER}
    for k in keys.KEYS:
        for role in ("put", "sub", "serve", "get"):
            names = getattr(k, role)
            assert set(names) <= known, f"{k.name}.{role} names {set(names) - known}"
        if "publication" in k.kind:
            assert k.put and k.sub, f"{k.name} is published: it needs publishers and subscribers"
        if "queryable" in k.kind or k.kind == "liveliness token":
            assert k.serve and k.get, f"{k.name} is answered: it needs answerers and askers"
        if k.kind == "queryable":
            assert not k.put and not k.sub, f"{k.name} is only a queryable"
    assert keys.qos_of("rfc/youbot/cmd").priority == "interactive_high"
    assert keys.qos_of("rfc/youbot/odom").congestion == "drop"
    assert keys.qos_of("rfc/nothing/here/at/all") == keys.DEFAULT_QOS


def test_key_fill_match_and_reserved_names():
    k = keys.PROXIMITY.key("rfc", robot="youbot", part="table_leg_3")
    assert k == "rfc/youbot/proximity/table_leg_3"
    assert keys.PROXIMITY.match(k) == {"robot": "youbot", "part": "table_leg_3"}
    assert keys.PROXIMITY.pattern("rfc", robot="youbot") == "rfc/youbot/proximity/*"
    assert keys.identify("rfc/catalog/part/x")[0] is keys.CATALOG_PART
    assert keys.identify("rfc/youbot/cmd/state")[0] is keys.CMD_STATE
    assert keys.identify("rfc/sim/truth/youbot")[0] is keys.TRUTH
    assert keys.identify("rfc/nothing/here/at/all") is None
    with pytest.raises(InputError):
        keys.SWEEP.key("rfc", reader="sim")
    with pytest.raises(InputError):
        keys.ODOM.key("rfc", robot="a/b")


def test_roundtrip_keeps_arrays_and_envelope():
    raw = codec.encode("rfc.odom", odom_body(), frame="youbot/odom", stamp_ns=123)
    msg = codec.decode(raw, expect="rfc.odom")
    assert (msg.schema, msg.version, msg.stamp_ns, msg.frame) == ("rfc.odom", 1, 123, "youbot/odom")
    assert msg["covariance"].dtype == np.dtype("<f8")
    np.testing.assert_array_equal(msg["covariance"], np.diag([1e-4, 2e-4, 3e-4]))
    wire = msgpack.unpackb(raw)
    assert wire["covariance"]["dtype"] == "<f8" and wire["covariance"]["shape"] == [3, 3]
    assert isinstance(wire["covariance"]["data"], bytes)


def test_complex_arrays_travel_typed():
    iq = (np.arange(6) + 1j * np.arange(6)[::-1]).reshape(2, 3)
    body = {"sweep_id": "s1", "reader": "reader", "t_start_ns": 1, "t_end_ns": 2, "epcs": ["E200", "E201"],
            "group": "s1", "group_size": 1, "group_index": 0,
            "antenna": np.zeros((3, 3)), "iq": iq, "frequency_hz": 920e6, "reads_per_tag": np.array([4, 5]),
            "dropped": {}}
    msg = codec.decode(codec.encode("rfc.sweep", body, frame="reader/odom"))
    np.testing.assert_array_equal(msg["iq"], iq)


def _mutate(raw, fn):
    d = msgpack.unpackb(raw)
    fn(d)
    return msgpack.packb(d, use_bin_type=True)


@pytest.mark.parametrize("payload,code", [
    (b"\xc1garbage", "msgpack"),
    (msgpack.packb([1, 2, 3]), "envelope"),
    (msgpack.packb({"schema": "rfc.odom"}), "envelope"),
    (msgpack.packb({"schema": "rfc.nothing", "version": 1, "stamp_ns": 0, "frame": ""}), "version"),
])
def test_garbage_is_refused_with_a_code(payload, code):
    with pytest.raises(codec.WireError) as e:
        codec.decode(payload)
    assert e.value.code == code


@pytest.mark.parametrize("mutation,code", [
    (lambda d: d.update(version=2), "version"),
    (lambda d: d["pose"].update(x=float("nan")), "nonfinite"),
    (lambda d: d["pose"].update(x="one"), "schema"),
    (lambda d: d.update(extra=1), "schema"),
    (lambda d: d.pop("travel"), "schema"),
    (lambda d: d.update(travel=-1.0), "schema"),
    (lambda d: d["covariance"].update(shape=[3, 2]), "schema"),
    (lambda d: d["covariance"].update(data=b"\x00" * 8), "shape"),
    (lambda d: d["covariance"].update(data=np.full(9, np.inf).tobytes()), "nonfinite"),
    (lambda d: d["covariance"].update(dtype="<f4"), "schema"),
    (lambda d: d["covariance"].update(data="text"), "schema"),
])
def test_bad_fields_are_refused(mutation, code):
    raw = codec.encode("rfc.odom", odom_body(), frame="odom")
    with pytest.raises(codec.WireError) as e:
        codec.decode(_mutate(raw, mutation), expect="rfc.odom")
    assert e.value.code == code, str(e.value)


def test_unexpected_schema_is_refused():
    raw = codec.encode("rfc.odom", odom_body(), frame="odom")
    with pytest.raises(codec.WireError) as e:
        codec.decode(raw, expect={"rfc.sweep", "rfc.reads"})
    assert e.value.code == "unexpected"


def test_producer_bugs_are_caught_on_encode():
    with pytest.raises(codec.WireError):
        codec.encode("rfc.odom", odom_body(seq=-1), frame="odom")
    with pytest.raises(codec.WireError):
        codec.encode("rfc.odom", odom_body(covariance=np.full((3, 3), np.nan)), frame="odom")
    with pytest.raises(codec.WireError):
        codec.encode("rfc.odom", odom_body(version=1), frame="odom")


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=200))
def test_random_bytes_only_ever_raise_wire_errors(data):
    with contextlib.suppress(codec.WireError):
        codec.decode(data)


@settings(max_examples=100, deadline=None)
@given(st.dictionaries(st.sampled_from(["schema", "version", "stamp_ns", "frame", "robot", "pose", "x"]),
                       st.one_of(st.integers(-2**63, 2**64 - 1), st.floats(), st.text(max_size=5), st.none(),
                                 st.binary(max_size=4)), max_size=7))
def test_random_maps_only_ever_raise_wire_errors(d):
    with contextlib.suppress(codec.WireError):
        codec.decode(msgpack.packb(d, use_bin_type=True))


def test_schemas_are_language_neutral_json(schema_refs):
    """Each file names itself by URN, and every reference resolves within the schema folder (no
    paths, no network), so any JSON Schema 2020-12 validator in any language can load the set."""
    docs = {p.name.removesuffix(".json"): json.loads(p.read_text()) for p in (ROOT / "schemas").glob("*.json")}
    assert len(docs) >= len(keys.all_schemas())
    by_id = {doc["$id"]: doc for doc in docs.values()}
    for name, doc in docs.items():
        assert doc["$id"] == f"urn:rfcompass:{name}", name
        for ref in schema_refs(doc):
            base, _, pointer = ref.partition("#")
            assert base == "" or base in by_id, f"{name}: $ref {ref!r} names no schema of the folder"
            target = by_id[base] if base else doc
            for part in filter(None, pointer.split("/")):
                assert isinstance(target, dict) and part in target, f"{name}: $ref {ref!r} does not resolve"
                target = target[part]
