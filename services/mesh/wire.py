"""The wire contract written out for other languages: ``docs/wire.md`` and the exported JSON Schemas.

:func:`markdown` generates ``docs/wire.md`` from the key table (:mod:`rfcompass.mesh.keys`) and
the schema files (:mod:`rfcompass.mesh.registry`); a test keeps the file equal to it. Regenerate
it after changing a key or a schema::

    rfcompass schemas doc --out docs/wire.md

:func:`export` writes every schema version as a plain JSON Schema file whose ``$ref``\\ s name the
sibling files (``rfc.defs.v1.json#/$defs/pose2``), so that code generators and validators of
other languages resolve them from the folder alone::

    rfcompass schemas export DIR
"""

from __future__ import annotations

import argparse
import json
import pathlib
import struct
import sys
from typing import Any

import numpy as np

from . import codec, keys, registry

# What each rfc.error code means (the rfc.error schema's enum; a test checks both agree).
ERROR_CODES: dict[str, str] = {
    "msgpack": "the payload is not msgpack",
    "envelope": "not a msgpack map with a string `schema` and an integer `version`",
    "unexpected": "a schema this key does not take",
    "version": "a version of the schema the receiver has no file for",
    "schema": "the message does not validate against its schema",
    "shape": "a typed array whose bytes do not match its shape and dtype",
    "dtype": "a dtype that may not travel",
    "nonfinite": "NaN or infinity anywhere in the message",
    "body": "a body that sets envelope fields (a producer bug)",
    "bad_request": "a query this key does not take: a payload where none is taken, none where one is "
                   "needed, fields that contradict the key",
    "unknown_robot": "a robot (or reader) the catalog does not know or this service does not handle",
    "unknown_part": "a part the catalog does not know",
    "unknown_gripper": "a gripper the catalog does not know",
    "unknown_tag": "a tag that is not on the named robot or part",
    "geometry": "impossible geometry: a move that leaves the room, an increment over 1 m or π, negative "
                "distances, no pass possible",
    "not_ready": "the service cannot answer yet (e.g. still waiting for the catalog)",
    "no_estimate": "nothing to answer yet: no estimate of that part so far",
    "infeasible": "no pose agrees with the measurements",
    "busy": "a task is still running",
    "timeout": "what the answer waited for did not come in time",
    "internal": "the service failed on a valid input (a bug); it keeps running",
    # the motion guard's refusals of an rfc.cmd (rfc.error v2; see rfcompass.guard.motion)
    "not_active_task": "a command of another task than the active one (and not the first of a new task)",
    "out_of_sequence": "a command whose seq or stamp is older than the last accepted one",
    "replay": "the command already accepted for this task, sent again",
    "stale": "a command stamped too long before (or after) the robot's clock: a recording played back",
    "outside_envelope": "a motion beyond the robot's limits: step, turn, speed, workspace or reach",
    "estop": "the e-stop is engaged (only stop passes)",
    "no_planner": "no planner holds its liveliness token, so nothing may move",
}

EXAMPLE_STAMP_NS = 1_700_000_000_123_456_789
EXAMPLE_BODY: dict[str, Any] = {
    "robot": "youbot", "seq": 3, "pose": {"x": 1.0, "y": -2.0, "yaw": 0.5},
    "covariance": np.diag([1e-4, 2e-4, 3e-4]), "travel": 1.5, "moving": False,
}


def example_message() -> bytes:
    """The worked example of ``docs/wire.md``: an ``rfc.odom`` encoded by our codec."""
    return codec.encode("rfc.odom", EXAMPLE_BODY, frame="youbot/odom", stamp_ns=EXAMPLE_STAMP_NS)


# -- export ------------------------------------------------------------------------------------

def _file_refs(value: Any) -> Any:
    """``urn:rfcompass:rfc.defs.v1#/x`` → ``rfc.defs.v1.json#/x``, recursively."""
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if k == "$ref" and isinstance(v, str) and v.startswith(registry.URN):
                target, _, frag = v[len(registry.URN):].partition("#")
                out[k] = f"{target}.json" + (f"#{frag}" if frag else "")
            else:
                out[k] = _file_refs(v)
        return out
    if isinstance(value, list):
        return [_file_refs(v) for v in value]
    return value


def exported_documents() -> dict[str, dict[str, Any]]:
    """File name → exported document: every schema version, ``$ref``\\ s to sibling files, no ``$id``.

    Without ``$id`` a document's base is where it is read from, so relative references resolve
    from the folder (JSON Schema 2020-12 §8.2.1); the URN stays in ``$comment``.
    """
    out = {}
    for (name, version), doc in sorted(registry.documents().items()):
        d = _file_refs(doc)
        d.pop("$id", None)
        d = {"$schema": d.pop("$schema"), "$comment": f"{registry.URN}{name}.v{version}", **d}
        out[f"{name}.v{version}.json"] = d
    return out


def export(directory: str | pathlib.Path) -> list[pathlib.Path]:
    """Write every exported schema file into ``directory`` (created); returns the paths."""
    directory = pathlib.Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for fname, doc in exported_documents().items():
        path = directory / fname
        path.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
        paths.append(path)
    return paths


# -- annotated hex -----------------------------------------------------------------------------

class _Annotator:
    """Walks msgpack bytes and says what each token is (the formats our codec writes)."""

    def __init__(self, data: bytes):
        self.data = data
        self.pos = 0
        self.rows: list[tuple[int, bytes, str]] = []
        self.dtype: str | None = None

    def take(self, n: int) -> bytes:
        chunk = self.data[self.pos:self.pos + n]
        self.pos += n
        return chunk

    def row(self, start: int, text: str) -> None:
        self.rows.append((start, self.data[start:self.pos], text))

    def value(self, depth: int, label: str = "") -> Any:
        start = self.pos
        b = self.take(1)[0]
        ind = "  " * depth + label
        if b <= 0x7F:
            self.row(start, f"{ind}positive fixint {b}")
            return b
        if 0x80 <= b <= 0x8F or b == 0xDE:
            n = b & 0x0F if b != 0xDE else struct.unpack(">H", self.take(2))[0]
            self.row(start, f"{ind}map, {n} entries")
            out = {}
            for _ in range(n):
                k = self.value(depth + 1, "key ")
                out[k] = self.value(depth + 1, f"{k}: ")
            return out
        if 0x90 <= b <= 0x9F or b == 0xDC:
            n = b & 0x0F if b != 0xDC else struct.unpack(">H", self.take(2))[0]
            self.row(start, f"{ind}array, {n} items")
            return [self.value(depth + 1, f"[{i}] ") for i in range(n)]
        if 0xA0 <= b <= 0xBF or b in (0xD9, 0xDA):
            n = b & 0x1F if b < 0xC0 else (self.take(1)[0] if b == 0xD9 else struct.unpack(">H", self.take(2))[0])
            s = self.take(n).decode("utf-8")
            kind = "fixstr" if b < 0xC0 else ("str 8" if b == 0xD9 else "str 16")
            self.row(start, f'{ind}{kind}, {n} bytes: "{s}"')
            if label == "dtype: ":
                self.dtype = s
            return s
        if b in (0xC0, 0xC2, 0xC3):
            v = {0xC0: None, 0xC2: False, 0xC3: True}[b]
            self.row(start, f"{ind}{'nil' if v is None else str(v).lower()}")
            return v
        if b in (0xC4, 0xC5, 0xC6):
            size = {0xC4: 1, 0xC5: 2, 0xC6: 4}[b]
            n = int.from_bytes(self.take(size), "big")
            self.row(start, f"{ind}bin {8 * size}, {n} bytes follow")
            raw_start = self.pos
            raw = self.take(n)
            text = "raw bytes"
            if self.dtype:
                vals = np.frombuffer(raw, dtype=np.dtype(self.dtype))
                text = f"{len(vals)} × {self.dtype}: " + ", ".join(f"{v:g}" for v in vals)
            for off in range(0, n, 16):
                self.rows.append((raw_start + off, raw[off:off + 16], "  " * (depth + 1) + text if off == 0 else ""))
            return raw
        if b in (0xCA, 0xCB):
            v = struct.unpack(">f" if b == 0xCA else ">d", self.take(4 if b == 0xCA else 8))[0]
            self.row(start, f"{ind}float {32 if b == 0xCA else 64} (big-endian) {v!r}")
            return v
        if 0xCC <= b <= 0xD3:
            size = {0xCC: 1, 0xCD: 2, 0xCE: 4, 0xCF: 8, 0xD0: 1, 0xD1: 2, 0xD2: 4, 0xD3: 8}[b]
            signed = b >= 0xD0
            v = int.from_bytes(self.take(size), "big", signed=signed)
            self.row(start, f"{ind}{'int' if signed else 'uint'} {8 * size} {v}")
            return v
        if b >= 0xE0:
            v = b - 0x100
            self.row(start, f"{ind}negative fixint {v}")
            return v
        raise ValueError(f"msgpack byte 0x{b:02x} at {start} is not one our codec writes")


def annotated_hex(payload: bytes) -> str:
    """Offset, bytes and meaning of every msgpack token of ``payload``, one line each."""
    a = _Annotator(payload)
    a.value(0)
    if a.pos != len(payload):
        raise ValueError(f"{len(payload) - a.pos} bytes after the message")
    lines = [f"{'offset':<7} {'bytes':<48} meaning"]
    for off, chunk, text in a.rows:
        hx = chunk.hex(" ")
        while len(hx) > 47:  # long tokens (strings) wrap at 16 bytes
            lines.append(f"{off:04x}    {hx[:47]:<48} {text}".rstrip())
            hx, off, text, chunk = hx[48:], off + 16, "", chunk[16:]
        lines.append(f"{off:04x}    {hx:<48} {text}".rstrip())
    return "\n".join(lines)


# -- schema summaries --------------------------------------------------------------------------

def _array_desc(p: dict) -> str:
    props = p.get("properties", {})
    dtype = props.get("dtype", {}).get("const", "any dtype")
    shape = props.get("shape", {})
    if "const" in shape:
        dims = [str(d) for d in shape["const"]]
    elif "prefixItems" in shape:
        dims = [str(d.get("const", "N")) for d in shape["prefixItems"]]
    else:
        dims = ["…"]
    return f"array {dtype} [{', '.join(dims)}]"


def _desc(p: dict) -> str:
    """A short type of one schema property."""
    ref = p.get("$ref", "")
    if ref:
        name = ref.rsplit("/", 1)[-1]
        return _array_desc(p) if name == "array" else f"`{name}`"
    if "const" in p:
        return f"= {json.dumps(p['const'])}"
    if "enum" in p:
        return "one of " + ", ".join(f"`{e}`" if e is not None else "null" for e in p["enum"])
    t = p.get("type")
    types = t if isinstance(t, list) else [t] if t else []
    if "array" in types and "items" in p:
        return f"list of {_desc(p['items'])}"
    if "object" in types and "properties" in p:
        return "map {" + ", ".join(p["properties"]) + "}"
    if "anyOf" in p or "oneOf" in p:
        return " or ".join(_desc(x) for x in p.get("anyOf", p.get("oneOf")))
    return " or ".join(str(x) for x in types) if types else "any"


def _schema_section(name: str, version: int) -> list[str]:
    doc = registry.document(name, version)
    required = set(doc.get("required", ()))
    out = [f"#### `{name}` v{version}", "", doc.get("description", ""), "",
           "| field | type | required |", "|---|---|---|"]
    for field, prop in doc.get("properties", {}).items():
        if field in codec.ENVELOPE:
            continue
        note = prop.get("description", "")
        text = _cell(_desc(prop) + (f" — {note}" if note else ""))
        out.append(f"| `{field}` | {text} | {'yes' if field in required else ''} |")
    out.append("")
    return out


# -- the document ------------------------------------------------------------------------------

def _roles(names: tuple[str, ...]) -> str:
    return ", ".join(dict.fromkeys(names)) or "—"


def _cell(text: str) -> str:
    """Markdown table cell text (``|`` escaped: dtypes such as ``|u1`` have one)."""
    return text.replace("|", "\\|")


def _defs_section() -> list[str]:
    defs = registry.document(registry.DEFS, 1)["$defs"]
    out = ["#### `rfc.defs` v1 (shared pieces)", "", "| name | type | meaning |", "|---|---|---|"]
    for name, d in defs.items():
        if name == "envelope":
            continue
        if d.get("type") == "object" and "properties" in d:
            req = set(d.get("required", ()))
            kind = "map: " + ", ".join(f"`{f}`{'' if f in req else ' (optional)'} {_desc(p)}"
                                       for f, p in d["properties"].items())
        else:
            kind = _desc(d)
            if "pattern" in d:
                kind += f", pattern `{d['pattern']}`"
        out.append(f"| `{name}` | {_cell(kind)} | {_cell(d.get('description', ''))} |")
    out.append("")
    return out


def _key_table() -> list[str]:
    out = ["| key | kind | message (→ reply) | put / answer | subscribe / ask | frame (→ reply) | QoS |",
           "|---|---|---|---|---|---|---|"]
    for k in keys.KEYS:
        def sv(s):
            return f"`{s}.v{registry.latest_version(s)}`" if s else "—"
        msg = sv(k.schema) if k.kind != "queryable" or k.schema else "(no payload)"
        if "queryable" in k.kind and k.reply:
            msg = f"{msg} → {sv(k.reply)}" if k.kind == "queryable" or k.reply != k.schema else msg
        if k.kind == "liveliness token":
            msg = "—"
        if k.ros_types:  # ROS 2's own keys: CDR of ROS types, each message's frame in its header
            msg = ", ".join(f"`{t}` (CDR)" for t in k.ros_types)
        frame = "—" if k.frame is None else f"`{k.frame}`" if k.frame else '`""`'
        if k.ros_types:
            frame = "in the ROS header"
        if k.reply_frame is not None:
            rf = f"`{k.reply_frame}`" if k.reply_frame else '`""`'
            frame = rf if k.frame is None else f"{frame} → {rf}"
        qos = k.qos.describe() + (f": {k.qos.why}" if k.qos.why else "") if "publication" in k.kind else "—"
        key = k.template.replace("{prefix}", keys.DEFAULT_PREFIX)
        out.append(f"| `{key}` | {k.kind} | {msg} | {_roles((*k.put, *k.serve))} | {_roles((*k.sub, *k.get))} "
                   f"| {frame} | {qos} |")
    return out


def markdown() -> str:
    """The text of ``docs/wire.md``."""
    env = registry.document("rfc.defs", 1)["$defs"]["envelope"]["properties"]
    dtypes = registry.document("rfc.defs", 1)["$defs"]["array"]["properties"]["dtype"]["enum"]
    error_enum = registry.document(keys.ERROR_SCHEMA, registry.latest_version(keys.ERROR_SCHEMA))[
        "properties"]["code"]["enum"]
    status_doc = registry.document("rfc.status", registry.latest_version("rfc.status"))
    example = example_message()
    L: list[str] = [
        "# The wire contract",
        "",
        "<!-- Generated from rfcompass.mesh.keys and schemas/ by `rfcompass schemas doc --out docs/wire.md`; "
        "tests/mesh/test_wire_doc.py keeps it in sync. Do not edit by hand. -->",
        "",
        "Everything a stage written in another language needs to take the place of one of ours: the keys,",
        "who uses them, the messages and their encoding, queries and errors, liveliness and status. The",
        "JSON Schemas themselves: `rfcompass schemas export DIR` writes every version as a plain JSON",
        "Schema 2020-12 file whose `$ref`s name the sibling files (`rfc.defs.v1.json#/$defs/pose2`).",
        "Whether a stage keeps the contract: `rfcompass conformance STAGE` ([conformance.md](conformance.md)).",
        "",
        "## 1. Keys",
        "",
        f"Every key sits under one prefix (`{keys.DEFAULT_PREFIX}` by default). `{{robot}}`, `{{reader}}`,",
        "`{part}`, `{gripper}`, `{body}`, `{service}` and `{instance}` are single key chunks: letters,",
        "digits, `_`, `-` and `.`, not starting with `.` or `-`; `catalog`, `sim` and `svc` are reserved",
        "as first chunks. *put / answer* publishes on the key, answers its queries or declares its token;",
        "*subscribe / ask* listens, queries or watches. `operator`, `monitor` and `evaluation` are not",
        "stages but people and tools. The frame is the `frame` field every message on the key carries,",
        "with `{robot}` and `{reader}` the deployment's robot and reader names; `\"\"` for messages",
        "without coordinates. Error replies carry `\"\"`.",
        "",
        *_key_table(),
        "",
        "The QoS is how publishers put: `reliable` transport; congestion control `block` (wait rather",
        "than drop: a lost reads batch loses a pass, a lost command a step) or `drop` (state that is",
        "sent again soon); the Zenoh priority; `express` sends at once instead of batching. The order",
        "of priorities: the e-stop (`real_time`) above commands and their states (`interactive_high`),",
        "above the task state and catalog changes (`interactive_low`), above the robot's own state",
        "(`data_high`: wheel, odometry, arm), above the sensing data (`data`: reads, sweeps, proximity,",
        "estimates), above the truth (`data_low`, evaluation only). Every key is reliable: on Wi-Fi a",
        "best-effort reads batch would cost its pass; what the link loses the transport sends again.",
        "What is sent while there is no link at all (a router restarting, a link down) the transport",
        "cannot send again: `recovered (last N cached)` marks the keys whose loss would cost a pass, a",
        "scan or a pose — reads, wheel, arm, sweep, proximity, estimate, command states. They are put",
        "by a Zenoh advanced publisher (`zenoh.ext`) that keeps its last N samples and says its last",
        "sequence number in a heartbeat (every 0.5 s, when it changed), and read by an advanced",
        "subscriber that finds a gap, asks the publisher's cache for it under `{key}/@adv/**` and",
        "delivers in order; what the cache no longer holds is counted `missed` in the subscriber's",
        "status (`rfc.status` v3). Sessions run with `timestamping` on, as the cache needs. Commands",
        "and the e-stop are not recovered: one that comes late is no longer the robot's to execute.",
        "",
        "The router keeps the latest message of the keys it answers for (`router` among the answerers:",
        "task state, odometry, arm, e-stop) and answers queries on them with it: what a restarted",
        "service recovers its state from (`docs/mesh.md`, \"State after a restart\").",
        "",
        "## 2. Messages",
        "",
        "A message is one msgpack map (string keys) carrying the envelope and its body fields at the",
        "same level:",
        "",
        "| field | type | meaning |",
        "|---|---|---|",
        *(f"| `{f}` | {_desc(p)} | {p.get('description', '')} |" for f, p in env.items()),
        "",
        "`schema` and `version` name the schema file `schemas/<schema>.v<version>.json` the message",
        "validates against (the top level allows no other fields: a new or changed field is a new",
        "version). Publications and replies are sent with the Zenoh encoding",
        f"`{codec.ENCODING};<schema>.v<version>`. Units are SI, angles radians, frames ROS REP-103",
        "(x forward, y left, z up, yaw counter-clockwise); `stamp_ns` is the time the content refers",
        "to, in nanoseconds since the Unix epoch. A receiver refuses non-finite numbers anywhere.",
        "",
        "### Typed arrays",
        "",
        "A numeric array is a map of exactly three entries, in this order:",
        "",
        "| field | type | meaning |",
        "|---|---|---|",
        "| `dtype` | str | numpy type string, little-endian, one of "
        + _cell(", ".join(f"`{d}`" for d in dtypes)) + " |",
        "| `shape` | list of non-negative int | dimensions (at most 4); `[]` for a scalar |",
        "| `data` | msgpack bin | `prod(shape) × itemsize` bytes, C order (last index fastest) |",
        "",
        "`<c16` is two `<f8` (real, imaginary) per element; `|b1` one byte 0 or 1. JSON has no binary",
        "type: the schemas mark `data` with `\"x-msgpack-type\": \"bin\"` (an annotation for other",
        "validators) and say the dtype and shape a field must have.",
        "",
        "### Worked example",
        "",
        f"`rfc.odom` v1 as our codec encodes it ({len(example)} bytes): robot `youbot`, seq 3, pose",
        "(1 m, −2 m, 0.5 rad), covariance diag(1e-4, 2e-4, 3e-4) as a 3 × 3 `<f8` array, 1.5 m",
        "travelled, not moving, frame `youbot/odom`. Msgpack numbers are big-endian; the array's `data`",
        "is little-endian, as its dtype says.",
        "",
        "```",
        annotated_hex(example),
        "```",
        "",
        "## 3. Queries, replies and errors",
        "",
        "- A query goes to a queryable's key (or a key expression with `*` / `**`); its payload is a",
        "  message of the key's schema, or nothing where the table says *(no payload)*. Queriers ask",
        "  every matching queryable and keep every reply (`QueryTarget.ALL`, no consolidation).",
        "- A queryable answers with zero or more replies, each a message of the reply schema on the",
        "  concrete key it is about: a wildcard query `rfc/catalog/part/*` gets one reply per part, on",
        "  `rfc/catalog/part/<name>`.",
        "- It refuses with one error reply (Zenoh `reply_err`) whose payload is an `rfc.error` message:",
        "  `code`, `message` (a sentence saying what was wrong), `service`, `key` (the query's key).",
        "- A subscription cannot answer: a bad message is counted (`rejected` in the status), logged,",
        "  and dropped; the service goes on with the next one.",
        "- A service keeps running whatever it receives, and valid messages before and after a bad one",
        "  are handled.",
        "",
        "| code | meaning |",
        "|---|---|",
        *(f"| `{c}` | {ERROR_CODES[c]} |" for c in error_enum),
        "",
        "## 4. Liveliness and status",
        "",
        f"- Each running service declares the liveliness token `{keys.SVC_TOKEN.template}` (prefix,",
        "  service name, instance name; `main` by default) once it can do its work — catalog loaded,",
        "  subscriptions and queryables declared. Seeing the token means *ready*; its disappearance",
        "  means the service is gone (the planner then waits).",
        f"- From the moment its session opens, it answers `{keys.SVC_STATUS.template}` (a query",
        "  without payload) with one `rfc.status` reply (frame `\"\"`):",
        "",
        "| field | type | required |",
        "|---|---|---|",
        *(f"| `{f}` | {_desc(p)}{' — ' + p['description'] if p.get('description') else ''} | "
          f"{'yes' if f in status_doc.get('required', ()) else ''} |"
          for f, p in status_doc["properties"].items() if f not in codec.ENVELOPE),
        "",
        "  `counters` holds `in`, `out`, `rejected` (bad input), `errors` (the service's own failures),",
        "  `dropped` (inbox full) and `queries`; `keys` the same `in`/`out`/`rejected` per key",
        "  expression it declared.",
        "",
        "## 5. Schemas",
        "",
        "Every message schema and its fields (envelope fields left out); `rfc.defs` holds the shared",
        "pieces (`name`, `id`, `tag_id`, `epc`, `pose2`, `point2`, `array`, `solution`, `uncertainty`, ...).",
        "",
    ]
    L += _defs_section()
    for name in sorted(registry.names()):
        for v in sorted(registry.versions(name)):
            L += _schema_section(name, v)
    return "\n".join(L).rstrip() + "\n"


# -- command -----------------------------------------------------------------------------------

def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    ex = sub.add_parser("export", help="write every JSON Schema (all versions) into DIR, $refs between the files")
    ex.add_argument("dir", help="folder to write (created)")
    doc = sub.add_parser("doc", help="print docs/wire.md (the wire contract) generated from the key table")
    doc.add_argument("--out", help="write it to this file instead")


def run(args: argparse.Namespace) -> int:
    if args.action == "export":
        paths = export(args.dir)
        print(f"wrote {len(paths)} schema files to {args.dir}", file=sys.stderr)
        return 0
    text = markdown()
    if args.out:
        pathlib.Path(args.out).write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)
    return 0
