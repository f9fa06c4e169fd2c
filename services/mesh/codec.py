"""The wire codec: msgpack messages with an envelope, typed binary arrays and schema checks.

A message is a msgpack map with ``schema`` (name), ``version`` (integer), ``stamp_ns``
(integer ns since the Unix epoch) and ``frame``, plus its body. A numpy array travels as
``{"dtype": "<f8", "shape": [M, 3], "data": <bin>}``. :func:`encode` and :func:`decode` check
every message against its JSON Schema (``schemas/<name>.v<version>.json``) and reject
non-finite numbers, so that a service never works on NaN or on a payload it does not
understand.

Examples
--------
>>> raw = encode("rfc.odom", {...}, frame="odom")
>>> msg = decode(raw, expect="rfc.odom")
>>> msg.body["covariance"].shape
(3, 3)
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from . import registry as _schemas
from .registry import WireError

__all__ = ["ENCODING", "Message", "WireError", "decode", "encode", "envelope", "peek"]

ENVELOPE = ("schema", "version", "stamp_ns", "frame")
ENCODING = "application/msgpack"

# dtypes that may travel; little-endian, fixed size (the schema repeats this list).
DTYPES = frozenset({"<f8", "<f4", "<c16", "<c8", "<i8", "<i4", "<i2", "<u8", "<u4", "<u2", "|u1", "|i1", "|b1"})


@dataclass(frozen=True, slots=True)
class Message:
    """A decoded message: envelope fields and the body (arrays as numpy arrays)."""

    schema: str
    version: int
    stamp_ns: int
    frame: str
    body: dict[str, Any]

    def __getitem__(self, item: str) -> Any:
        return self.body[item]

    def get(self, item: str, default: Any = None) -> Any:
        return self.body.get(item, default)

    @property
    def full_schema(self) -> str:
        return f"{self.schema}.v{self.version}"


# A publisher's clock started over (a restarted robot or simulated world, a clock stepped back) when a
# state comes stamped this much older than the last one *and* that last one is stamped this much in
# the future of our own clock: the simulated world's clock runs ahead of the wall clock while it acts,
# so the next world starts behind it. A message that merely came late (recovered after a link was
# down) is older than the last one but the last one is not in the future.
CLOCK_RESTART_NS = 5_000_000_000


def clock_restarted(last_ns: int, new_ns: int, now: int | None = None) -> bool:
    """Whether a state stamped ``new_ns`` after one stamped ``last_ns`` comes from a clock that started
    over (see :data:`CLOCK_RESTART_NS`); ``now``: our clock (default the wall clock)."""
    now = now_ns() if now is None else now
    return last_ns - new_ns > CLOCK_RESTART_NS and last_ns - now > CLOCK_RESTART_NS


def now_ns() -> int:
    """Wall-clock time stamp, ns since the Unix epoch."""
    return time.time_ns()


def _to_wire(value: Any) -> Any:
    """Numpy arrays → typed binary maps; numpy scalars → Python numbers; recursively."""
    if isinstance(value, np.ndarray):
        arr = np.ascontiguousarray(value)
        dt = arr.dtype
        if dt.byteorder == ">" or (dt.byteorder == "=" and not np.little_endian):
            arr = arr.astype(dt.newbyteorder("<"))
        dtype = "|b1" if arr.dtype == np.bool_ else arr.dtype.str
        if dtype not in DTYPES:
            raise WireError("dtype", f"dtype {arr.dtype} cannot travel; use one of {sorted(DTYPES)}")
        return {"dtype": dtype, "shape": list(arr.shape), "data": arr.tobytes()}
    if isinstance(value, Mapping):
        return {str(k): _to_wire(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_to_wire(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _is_array_map(value: Any) -> bool:
    return (
        isinstance(value, dict)
        and len(value) == 3
        and isinstance(value.get("data"), bytes | bytearray)
        and "dtype" in value
        and "shape" in value
    )


def _from_wire(value: Any, path: str) -> Any:
    """Typed binary maps → read-only numpy arrays (sizes checked); recursively."""
    if _is_array_map(value):
        dtype, shape, data = value["dtype"], value["shape"], value["data"]
        if dtype not in DTYPES:
            raise WireError("dtype", f"{path}: dtype {dtype!r} is not one of {sorted(DTYPES)}")
        dt = np.dtype(dtype)
        n = math.prod(shape) if shape else 1
        if n * dt.itemsize != len(data):
            raise WireError(
                "shape", f"{path}: shape {shape} of {dtype} needs {n * dt.itemsize} bytes, got {len(data)}"
            )
        arr = np.frombuffer(bytes(data), dtype=dt).reshape(shape)
        if dt.kind in "fc" and not np.isfinite(arr).all():
            raise WireError("nonfinite", f"{path}: array has NaN or infinite values")
        return arr
    if isinstance(value, dict):
        return {k: _from_wire(v, f"{path}.{k}") for k, v in value.items()}
    if isinstance(value, list):
        return [_from_wire(v, f"{path}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, float) and not math.isfinite(value):
        raise WireError("nonfinite", f"{path}: {value} is not a finite number")
    return value


def envelope(schema: str, body: Mapping[str, Any], *, frame: str, stamp_ns: int | None = None,
             version: int | None = None) -> dict[str, Any]:
    """The message map (before msgpack) for ``body``; the latest schema version by default."""
    version = _schemas.latest_version(schema) if version is None else version
    clash = set(ENVELOPE) & set(body)
    if clash:
        raise WireError("body", f"body of {schema} must not set envelope fields {sorted(clash)}")
    msg = {"schema": schema, "version": int(version), "stamp_ns": int(now_ns() if stamp_ns is None else stamp_ns),
           "frame": str(frame)}
    msg.update(_to_wire(body))
    return msg


def encode(schema: str, body: Mapping[str, Any], *, frame: str, stamp_ns: int | None = None,
           version: int | None = None, validate: bool = True) -> bytes:
    """Build, check and pack one message.

    Parameters
    ----------
    schema : str
        Schema name, e.g. ``"rfc.sweep"``.
    body : mapping
        Fields of the message; numpy arrays become typed binary arrays.
    frame : str
        Frame the message's coordinates are in (``"youbot/base"``, ``"world"``, ...).
    stamp_ns : int, optional
        Time stamp, ns since the Unix epoch; now by default.
    validate : bool
        Check against the schema before packing (a producer bug is caught where it happens).

    Raises
    ------
    WireError
        When the message does not validate (a bug in the producer).
    """
    msg = envelope(schema, body, frame=frame, stamp_ns=stamp_ns, version=version)
    if validate:
        _schemas.validate(msg)
        _from_wire(msg, schema)  # sizes of arrays and finiteness
    return msgpack.packb(msg, use_bin_type=True)


def peek(payload: bytes) -> tuple[str | None, int | None]:
    """Schema name and version of a payload without checking it (``(None, None)`` if unreadable)."""
    try:
        raw = msgpack.unpackb(payload, raw=False)
    except Exception:
        return None, None
    if not isinstance(raw, dict):
        return None, None
    schema, version = raw.get("schema"), raw.get("version")
    return (schema if isinstance(schema, str) else None, version if isinstance(version, int) else None)


def decode(payload: bytes | bytearray | memoryview, expect: str | Iterable[str] | None = None) -> Message:
    """Unpack and check one message.

    Parameters
    ----------
    payload : bytes
        What arrived on the wire.
    expect : str or iterable of str, optional
        Schema name(s) acceptable here; anything else is rejected.

    Returns
    -------
    Message
        Envelope and body; arrays as read-only numpy arrays.

    Raises
    ------
    WireError
        ``code`` is ``msgpack`` (not msgpack), ``envelope`` (no schema/version/stamp/frame),
        ``unexpected`` (a schema not accepted here), ``version`` (unsupported version),
        ``schema`` (does not validate), ``shape``/``dtype`` (bad array) or ``nonfinite``.
    """
    try:
        raw = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True)
    except Exception as exc:
        raise WireError("msgpack", f"payload is not msgpack ({type(exc).__name__}: {exc})") from exc
    if not isinstance(raw, dict):
        raise WireError("envelope", f"a message is a msgpack map, got {type(raw).__name__}")
    schema, version = raw.get("schema"), raw.get("version")
    if not isinstance(schema, str) or not isinstance(version, int) or isinstance(version, bool):
        raise WireError("envelope", "message has no string 'schema' and integer 'version'")
    if expect is not None:
        accepted = {expect} if isinstance(expect, str) else set(expect)
        if schema not in accepted:
            raise WireError("unexpected", f"expected {' or '.join(sorted(accepted))}, got {schema}")
    if version not in _schemas.versions(schema):
        known = _schemas.versions(schema)
        raise WireError(
            "version",
            f"{schema} version {version} is not supported here (supported: {sorted(known) or 'none'})",
        )
    _schemas.validate(raw)
    body = _from_wire({k: v for k, v in raw.items() if k not in ENVELOPE}, schema)
    return Message(schema, version, raw["stamp_ns"], raw["frame"], body)


def error_body(code: str, message: str, *, service: str = "", key: str = "") -> dict[str, Any]:
    """Body of an ``rfc.error`` reply."""
    return {"code": code, "message": message, "service": service, "key": key}


def summarize(value: Any, width: int = 80) -> str:
    """One short line describing a decoded body (arrays as dtype[shape]), for logs and monitors."""

    def short(v: Any) -> str:
        if isinstance(v, np.ndarray):
            return f"{v.dtype.str}{list(v.shape)}"
        if isinstance(v, float):
            return f"{v:.4g}"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k}: {short(x)}" for k, x in v.items()) + "}"
        if isinstance(v, list):
            inner = ", ".join(short(x) for x in v[:4])
            return f"[{inner}{', …' if len(v) > 4 else ''}]"
        if isinstance(v, bytes):
            return f"<{len(v)} bytes>"
        return repr(v)

    text = short(value)
    return text if len(text) <= width else text[: width - 1] + "…"
