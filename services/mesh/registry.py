"""The schema registry: JSON Schema 2020-12 files under ``schemas/``, one per message version.

A file ``schemas/rfc.sweep.v1.json`` has ``$id`` ``urn:rfcompass:rfc.sweep.v1`` and describes
version 1 of ``rfc.sweep``. Shared pieces (envelope, typed array, pose) live in
``rfc.defs.v1.json``. Msgpack has a binary type that JSON lacks: the custom keyword
``"x-msgpack-type": "bin"`` marks a field that must be bytes (other implementations may treat
it as an annotation and check it their own way).
"""

from __future__ import annotations

import functools
import importlib.resources
import json
import re
from typing import Any

import jsonschema
import referencing
from jsonschema import Draft202012Validator
from referencing.jsonschema import DRAFT202012

from ..core.errors import SchemaError

URN = "urn:rfcompass:"
_FILE = re.compile(r"^(?P<name>[a-z][a-z0-9_.]*)\.v(?P<version>\d+)\.json$")
DEFS = "rfc.defs"


class WireError(SchemaError):
    """A payload that is not a valid message; ``code`` says which check failed."""

    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code = code


def _msgpack_type(validator, value, instance, schema):
    if value == "bin" and not isinstance(instance, bytes | bytearray):
        yield jsonschema.ValidationError(f"{type(instance).__name__} is not msgpack bin (bytes)")


_Validator = jsonschema.validators.extend(Draft202012Validator, {"x-msgpack-type": _msgpack_type})


@functools.cache
def _load() -> tuple[dict[tuple[str, int], dict[str, Any]], referencing.Registry]:
    files: dict[tuple[str, int], dict[str, Any]] = {}
    resources = []
    root = importlib.resources.files("rfcompass.schemas")
    for entry in sorted(root.iterdir(), key=lambda e: e.name):
        m = _FILE.match(entry.name)
        if not m:
            continue
        doc = json.loads(entry.read_text(encoding="utf-8"))
        name, version = m["name"], int(m["version"])
        expected_id = f"{URN}{name}.v{version}"
        if doc.get("$id") != expected_id:
            raise SchemaError(f"schema file {entry.name} must have $id {expected_id!r}, has {doc.get('$id')!r}")
        files[(name, version)] = doc
        resources.append((expected_id, DRAFT202012.create_resource(doc)))
    registry = referencing.Registry().with_resources(resources)
    return files, registry


def names() -> set[str]:
    """Every message schema name that has a file (the shared ``rfc.defs`` excluded)."""
    return {n for (n, _v) in _load()[0] if n != DEFS}


def versions(name: str) -> set[int]:
    """Versions of ``name`` that have a schema file."""
    return {v for (n, v) in _load()[0] if n == name}


def latest_version(name: str) -> int:
    vs = versions(name)
    if not vs:
        raise SchemaError(f"no schema file for {name!r} under schemas/ (expected {name}.v1.json)")
    return max(vs)


def documents() -> dict[tuple[str, int], dict[str, Any]]:
    """Every schema file: (name, version) → its JSON Schema document (``rfc.defs`` included)."""
    return dict(_load()[0])


def document(name: str, version: int) -> dict[str, Any]:
    """The JSON Schema document of one message version."""
    try:
        return _load()[0][(name, version)]
    except KeyError:
        raise WireError("version", f"no schema file {name}.v{version}.json under schemas/") from None


@functools.cache
def validator(name: str, version: int):
    """A compiled validator for one message version."""
    doc = document(name, version)
    _Validator.check_schema(doc)
    return _Validator(doc, registry=_load()[1])


def validate(message: dict[str, Any]) -> None:
    """Check a message map (envelope included, arrays still as typed maps) against its schema.

    Raises
    ------
    SchemaError
        With the first failing path and what was wrong (``code`` ``schema``).
    """
    name, version = message.get("schema"), message.get("version")
    v = validator(name, version)
    error = jsonschema.exceptions.best_match(v.iter_errors(message))
    if error is not None:
        where = "/".join(str(p) for p in error.absolute_path) or "(message)"
        raise WireError("schema", f"{name}.v{version} at {where}: {error.message}")
