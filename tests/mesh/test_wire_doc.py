"""docs/wire.md follows the key table and the schemas; the exported schemas stand on their own."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import jsonschema
import msgpack
import pytest
import referencing

from rfcompass.mesh import codec, keys, registry, wire
from rfcompass.mesh.procs import Mesh

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_wire_doc_is_generated_from_the_key_table_and_schemas():
    text = (ROOT / "docs" / "wire.md").read_text(encoding="utf-8")
    assert text == wire.markdown(), "docs/wire.md differs: regenerate it (rfcompass schemas doc --out docs/wire.md)"


def test_wire_doc_names_every_key_schema_version_and_code():
    text = wire.markdown()
    for k in keys.KEYS:
        assert f"`{k.template.replace('{prefix}', 'rfc')}`" in text
        for s in k.schemas:
            assert f"`{s}.v{registry.latest_version(s)}`" in text
    code_enum = registry.document("rfc.error", registry.latest_version("rfc.error"))["properties"]["code"]["enum"]
    assert set(wire.ERROR_CODES) == set(code_enum), "every rfc.error code is explained, and only those"


def test_worked_example_decodes_to_what_the_annotation_says():
    payload = wire.example_message()
    msg = codec.decode(payload, "rfc.odom")
    hexdump = wire.annotated_hex(payload)
    assert msg.body["covariance"][1, 1] == 2e-4 and "9 × <f8: 0.0001, 0, 0, 0, 0.0002" in hexdump
    # every byte of the payload is shown once, in order
    shown = bytes.fromhex("".join(line[8:56].replace(" ", "") for line in hexdump.splitlines()[1:]))
    assert shown == payload


def test_every_key_states_the_frames_of_its_messages():
    for k in keys.KEYS:
        if k.kind == "liveliness token" or k.ros_types:  # ROS 2's keys: the frame is in each message's header
            continue
        if "publication" in k.kind or (k.kind == "queryable" and k.schema):
            assert k.frame is not None, f"{k.name}: frame of its messages not stated"
        if k.reply:
            assert k.reply_frame is not None, f"{k.name}: frame of its replies not stated"
    assert keys.ESTIMATE.frame_of("message", "rfc/youbot/estimate/x") == "youbot/base"
    assert keys.SWEEP.frame_of("message", "rfc/r2/sweep", reader="r2") == "r2/odom"


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("schemas")
    p = subprocess.run([sys.executable, "-m", "rfcompass.cli", "schemas", "export", str(out)],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    return out


def test_export_writes_every_version_with_refs_between_the_files(exported, schema_refs):
    files = {p.name for p in exported.glob("*.json")}
    assert files == {f"{n}.v{v}.json" for (n, v) in registry.documents()}
    for p in exported.glob("*.json"):
        doc = json.loads(p.read_text())
        assert "$id" not in doc
        refs = list(schema_refs(doc))
        assert all(r.split("#")[0] in files or r.startswith("#") for r in refs), p.name
        assert not any(r.startswith("urn:") for r in refs), p.name


def test_exported_schemas_validate_real_messages_from_the_folder_alone(exported):
    """A validator that knows nothing but the folder: files resolved by name, no URNs."""
    def retrieve(uri: str):
        return referencing.Resource.from_contents(json.loads((exported / uri).read_text()),
                                                  default_specification=referencing.jsonschema.DRAFT202012)

    reg = referencing.Registry(retrieve=retrieve)
    odom = msgpack.unpackb(wire.example_message(), raw=False)
    schema = json.loads((exported / "rfc.odom.v1.json").read_text())
    v = jsonschema.Draft202012Validator(schema, registry=reg)
    assert not list(v.iter_errors(odom))
    odom["covariance"]["shape"] = [2, 2]
    assert list(v.iter_errors(odom)), "the exported schema still checks the array's shape"


def test_mesh_runs_a_replacement_command_with_the_router_endpoint(tmp_path):
    m = Mesh("tcp/127.0.0.1:7600", tmp_path, commands={"odometry": ["prog", "--x"]})
    assert m.argv("odometry") == ["prog", "--x", "--connect", "tcp/127.0.0.1:7600"]
    assert m.argv("proximity")[1:5] == ["-m", "rfcompass.cli", "run", "proximity"]


def test_demo_replace_is_checked():
    from rfcompass.core.errors import ConfigError
    from rfcompass.demo.cli import _replacements

    assert _replacements(["odometry=python x.py --schemas 'a b'"]) == {"odometry": ["python", "x.py", "--schemas",
                                                                                     "a b"]}
    for bad in ("odometry", "nothing=python x.py", "odometry="):
        with pytest.raises(ConfigError):
            _replacements([bad])
