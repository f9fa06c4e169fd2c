"""The checks of a conformance run, as pure functions over what was observed (no Zenoh).

A run observes :class:`Output` objects — every publication of the stage, every reply it gave to
the checks' queries, every query it sent — and turns them into :class:`Row` objects: one per
check, ``pass``, ``fail`` or ``skip`` with a detail. The key table (:mod:`rfcompass.mesh.keys`)
and the schema registry are read when the checks run: keys, roles, frames and versions are not
written down here.

The comparison with the reference stage (:func:`compare`) works on leniently decoded messages
(:func:`lenient`: msgpack and typed arrays, no schema check), so that a stage with a wrong version
fails the schema check and nothing else. Its tolerances are :data:`TOLERANCES`, each with the
reason it is what it is.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from ..mesh import codec, keys

PASS, FAIL, SKIP = "pass", "fail", "skip"

# Row names, in the order a run reports them.
ALONE = "alone on the mesh"
TOKEN = "liveliness token"
STATUS = "status query"
OUTPUT_KEYS = "output keys"
SCHEMAS = "schemas and versions"
FRAMES = "frames"
STAMPS = "stamps monotonic"
QUERIES = "queries answered"
PAUSE = "pause and resume"
BAD_INPUT = "bad input survived"
REFERENCE = "reference outputs"
BEHAVIOUR = {"catalog": "recorded catalog", "world": "scans and commands", "planner": "recorded task"}

STAGES = ("catalog", "world", "tag_sensing", "odometry", "proximity", "localization", "grasp", "planner", "mocap")
# stages whose outputs are compared with the reference stage's on the same inputs
ALGORITHMIC = ("tag_sensing", "odometry", "proximity", "localization", "grasp", "mocap")
# keys a stage publishes only on an event the checks cannot cause (its start, a file change)
EVENT_ONLY = {"catalog": ("catalog_changed",)}


@dataclass(frozen=True)
class Row:
    """One line of the report: a check, ``pass`` / ``fail`` / ``skip``, and what was seen."""

    check: str
    status: str
    detail: str

    @property
    def failed(self) -> bool:
        return self.status == FAIL

    def as_dict(self) -> dict[str, str]:
        return {"check": self.check, "status": self.status, "detail": self.detail}


def row(check: str, ok: bool, detail: str) -> Row:
    return Row(check, PASS if ok else FAIL, detail)


@dataclass(frozen=True)
class Output:
    """Something the stage sent.

    Attributes
    ----------
    kind : {"put", "reply", "error", "query"}
        A publication, a reply to one of the checks' queries, an error reply, or a query it sent.
    key : str
        The concrete key.
    payload : bytes
        As it arrived.
    phase : str
        Part of the run it came in (``head``, ``mid``, ``bad``, ``tail``).
    ident : tuple, optional
        For replies, what the query was about (the input it answers).
    """

    kind: str
    key: str
    payload: bytes
    phase: str = "head"
    ident: tuple | None = None


def roles(stage: str) -> dict[str, tuple[keys.KeySpec, ...]]:
    """The key table's rows where ``stage`` puts, subscribes, answers and asks (token and status aside)."""
    svc = (keys.SVC_TOKEN, keys.SVC_STATUS)
    return {r: tuple(k for k in keys.KEYS if stage in getattr(k, r) and k not in svc)
            for r in ("put", "sub", "serve", "get")}


# -- decoding ----------------------------------------------------------------------------------

def _arrays(v: Any) -> Any:
    if isinstance(v, dict):
        if set(v) == {"dtype", "shape", "data"} and isinstance(v["data"], bytes | bytearray):
            try:
                return np.frombuffer(bytes(v["data"]), dtype=np.dtype(v["dtype"])).reshape(v["shape"])
            except (TypeError, ValueError):
                return v
        return {k: _arrays(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_arrays(x) for x in v]
    return v


def lenient(payload: bytes) -> dict[str, Any] | None:
    """The message as a map, typed arrays as numpy arrays, without any schema check (None if not a map)."""
    try:
        raw = msgpack.unpackb(bytes(payload), raw=False)
    except Exception:
        return None
    return _arrays(raw) if isinstance(raw, dict) else None


def _spec(key: str, prefix: str) -> keys.KeySpec | None:
    hit = keys.identify(key, prefix)
    return hit[0] if hit else None


def _summary(problems: list[str], limit: int = 3) -> str:
    more = f" (+{len(problems) - limit} more)" if len(problems) > limit else ""
    return "; ".join(problems[:limit]) + more


def _counted(outputs: Iterable[Output]) -> str:
    by: dict[str, int] = defaultdict(int)
    for o in outputs:
        by[o.kind] += 1
    return ", ".join(f"{n} {k}" for k, n in sorted(by.items())) or "nothing"


# -- checks on every output ----------------------------------------------------------------------

_ROLE_OF = {"put": "put", "query": "get", "reply": "serve", "error": "serve"}


def check_output_keys(stage: str, outputs: list[Output], prefix: str) -> Row:
    """Every output is on a key the table lets ``stage`` use that way; every key it puts on was seen."""
    problems = []
    for o in outputs:
        spec = _spec(o.key, prefix)
        if spec is None:
            problems.append(f"{o.kind} on {o.key}: not in the key table")
        elif stage not in getattr(spec, _ROLE_OF[o.kind]):
            problems.append(f"{o.kind} on {o.key}: the key table does not list {stage} under "
                            f"{_ROLE_OF[o.kind]} for {spec.template}")
    seen = {_spec(o.key, prefix) for o in outputs if o.kind == "put"}
    exempt = EVENT_ONLY.get(stage, ())
    missing = [k.template.replace("{prefix}", prefix) for k in roles(stage)["put"]
               if k not in seen and k.name not in exempt]
    if missing:
        problems.append(f"nothing published on {', '.join(missing)}")
    keys_seen = sorted({o.key for o in outputs})
    detail = _summary(problems) if problems else f"{_counted(outputs)} on {len(keys_seen)} key(s)"
    if not problems and exempt:
        detail += f" ({', '.join(exempt)} is sent on start and change only: not required)"
    return row(OUTPUT_KEYS, not problems, detail)


def expected_schema(kind: str, spec: keys.KeySpec) -> str | None:
    if kind == "error":
        return keys.ERROR_SCHEMA
    return spec.reply if kind == "reply" else spec.schema


def check_schemas(outputs: list[Output], prefix: str) -> Row:
    """Every output decodes and validates (schema file of its version) and is the key's schema."""
    problems, seen = [], set()
    for o in outputs:
        spec = _spec(o.key, prefix)
        try:
            msg = codec.decode(o.payload)
        except codec.WireError as exc:
            problems.append(f"{o.kind} on {o.key}: {exc.code}: {exc}")
            continue
        seen.add(msg.full_schema)
        want = expected_schema(o.kind, spec) if spec else None
        if spec is not None and msg.schema != want:
            problems.append(f"{o.kind} on {o.key} carries {msg.schema}, the key table says {want}")
    if not outputs:
        return row(SCHEMAS, False, "no output to check")
    uniq = list(dict.fromkeys(problems))
    return row(SCHEMAS, not problems, _summary(uniq) + f" ({len(problems)} of {len(outputs)})" if problems else
               f"{len(outputs)} message(s) valid: {', '.join(sorted(seen))}")


def check_frames(outputs: list[Output], prefix: str, robot: str, reader: str) -> Row:
    """Every output carries the frame the key table names for it (errors: ``""``)."""
    problems, n = [], 0
    for o in outputs:
        spec = _spec(o.key, prefix)
        m = lenient(o.payload)
        if spec is None or m is None:
            continue  # reported by the key and schema checks
        n += 1
        if o.kind == "error":
            want = ""
        else:
            want = spec.frame_of("reply" if o.kind == "reply" else "message", o.key, prefix, robot=robot,
                                 reader=reader)
        if m.get("frame") != want:
            problems.append(f"{o.kind} on {o.key} has frame {m.get('frame')!r}, the key table says {want!r}")
    if n == 0:
        return row(FRAMES, False, "no output to check")
    uniq = list(dict.fromkeys(problems))
    return row(FRAMES, not problems, _summary(uniq) + f" ({len(problems)} of {n})" if problems else
               f"{n} message(s) in their frames")


def check_stamps(outputs: list[Output]) -> Row:
    """Per key, the publications' (and sent queries') ``stamp_ns`` never go back in arrival order."""
    last: dict[str, int] = {}
    problems, n = [], 0
    for o in outputs:
        if o.kind not in ("put", "query"):
            continue
        m = lenient(o.payload)
        stamp = m.get("stamp_ns") if m else None
        if not isinstance(stamp, int) or isinstance(stamp, bool):
            continue  # reported by the schema check
        n += 1
        if o.key in last and stamp < last[o.key]:
            problems.append(f"{o.key}: {stamp} after {last[o.key]} ({(last[o.key] - stamp) / 1e6:.3f} ms back)")
        last[o.key] = max(stamp, last.get(o.key, stamp))
    if n == 0:
        return Row(STAMPS, SKIP, "no publication to check")
    return row(STAMPS, not problems, _summary(problems) if problems else
               f"{n} stamp(s) non-decreasing on {len(last)} key(s)")


# -- identities: which output answers which input ----------------------------------------------

def _sweep_part(m: Mapping) -> tuple:
    return (m["sweep_id"], m["part"])


# stage -> key name -> identity of a publication on it
IDENTITY: dict[str, dict[str, Callable[[Mapping], tuple]]] = {
    "tag_sensing": {"sweep": lambda m: (m["sweep_id"],)},
    "odometry": {"odom": lambda m: (int(m["stamp_ns"]),)},
    "proximity": {"proximity": lambda m: (m["sweep_id"], m["robot"], m["part"])},
    "localization": {"estimate": _sweep_part},
    "mocap": {"estimate": _sweep_part},
}


def identity(stage: str, o: Output, prefix: str) -> tuple | None:
    """What input an output answers: a reply's query, or from the publication's fields."""
    if o.kind in ("reply", "error"):
        return o.ident
    spec = _spec(o.key, prefix)
    fn = IDENTITY.get(stage, {}).get(spec.name if spec else "")
    m = lenient(o.payload)
    if fn is None or m is None:
        return None
    try:
        return fn(m)
    except (KeyError, TypeError, ValueError):
        return None


def by_identity(stage: str, outputs: Iterable[Output], prefix: str) -> dict[tuple, dict]:
    """identity → the last output with it, decoded leniently (publications and ok replies)."""
    out: dict[tuple, dict] = {}
    for o in outputs:
        if o.kind not in ("put", "reply"):
            continue
        ident = identity(stage, o, prefix)
        m = lenient(o.payload)
        if ident is not None and m is not None:
            out[ident] = m
    return out


# -- tolerances and the comparison with the reference ---------------------------------------------

@dataclass(frozen=True)
class Tolerance:
    """What "the same output" means for one stage, and why."""

    rule: str
    why: str


TOLERANCES: dict[str, Tolerance] = {
    "tag_sensing": Tolerance(
        "same sweeps (ids, EPCs, array shapes); antenna positions within 1 mm; each tag's samples "
        "correlate with the reference's at ≥ 0.99 (Re⟨ref, out⟩ / (|ref| |out|): phase included)",
        "a sweep resamples the reads onto common antenna positions; our stage is deterministic (it "
        "matches bit for bit), another resampler may round differently, but 1 mm is 1/300 of a "
        "wavelength and a correlation of 0.99 is a phase error of about 8°, below what the proximity "
        "methods resolve"),
    "odometry": Tolerance(
        "an odometry message for every wheel message (same stamp); pose within 1e-6 m and 1e-6 rad, "
        "travel within 1e-6 m; covariance within 1 % (Frobenius norm, relative)",
        "composing increments is exact arithmetic (only rounding differs); the covariance follows the "
        "documented first-order propagation with the same slip settings (services/odometry/model.py), "
        "1 % leaves room for another linearisation point"),
    "proximity": Tolerance(
        "the same (robot, part, sweep) messages with the same status and tags; ≥ 95 % of the reference's "
        "comparisons (part tag k closer to robot tag i than to j) the same way; median distance "
        "difference ≤ 1 cm",
        "localization uses the order of the distances (the paper's comparisons) and, with the demo's "
        "`ranges` estimator, the distances in metres; a method may differ in detail, but one that flips "
        "more than 1 in 20 comparisons or moves distances by centimetres changes the estimates"),
    "localization": Tolerance(
        "an estimate for every proximity, with the same status; where ok, the centre within 2 cm and "
        "the orientation within 3° (mod 180°) of the reference's",
        "the estimate is the centre of a feasible region a few centimetres wide: another solver finds "
        "another centre, but the 7.5 cm gripper on a 5 cm part leaves ±1.25 cm, so 2 cm is as far as "
        "another centre may be and still grasp as ours does"),
    "mocap": Tolerance(
        "an estimate for every proximity, with the same status; where ok, the centre within 5 mm and "
        "the orientation within 1° of the reference's",
        "both measure the same simulated truth; 5 mm and 1° are about three times the modelled 1σ "
        "noise (1 mm per axis, 0.3°) of a second motion-capture system"),
    "grasp": Tolerance(
        "a reply to every request with the same decision; hand pose within 5 mm and 1°, margin within "
        "5 mm",
        "the planner acts on the decision (go, remeasure, out of reach); the hand pose is geometry of "
        "the estimate and the gripper, and 5 mm is within the arm's repeatability"),
}


def _fold_pi(a: float) -> float:
    """|a| folded to [0, π/2] (a part's orientation is known up to a half turn)."""
    a = abs(math.remainder(a, math.pi))
    return a


def _cmp_sweep(c: dict, r: dict) -> list[str]:
    if sorted(c["epcs"]) != sorted(r["epcs"]):
        return [f"EPCs {sorted(set(c['epcs']) ^ set(r['epcs']))} differ"]
    if np.shape(c["antenna"]) != np.shape(r["antenna"]) or np.shape(c["iq"]) != np.shape(r["iq"]):
        return [f"shapes antenna {np.shape(c['antenna'])} iq {np.shape(c['iq'])}, reference "
                f"{np.shape(r['antenna'])} {np.shape(r['iq'])}"]
    out = []
    da = float(np.max(np.abs(np.asarray(c["antenna"]) - np.asarray(r["antenna"])))) if np.size(r["antenna"]) else 0
    if da > 1e-3:
        out.append(f"antenna {da * 1e3:.2f} mm off")
    ci = {e: i for i, e in enumerate(c["epcs"])}
    worst = 1.0
    for j, e in enumerate(r["epcs"]):
        a, b = np.asarray(c["iq"])[ci[e]], np.asarray(r["iq"])[j]
        den = float(np.linalg.norm(a) * np.linalg.norm(b))
        corr = float(np.real(np.vdot(b, a))) / den if den > 0 else float(np.allclose(a, b))
        worst = min(worst, corr)
    if worst < 0.99:
        out.append(f"samples correlate at {worst:.4f}")
    return out


def _cmp_odom(c: dict, r: dict) -> list[str]:
    out = []
    pc, pr = c["pose"], r["pose"]
    d = max(abs(pc["x"] - pr["x"]), abs(pc["y"] - pr["y"]))
    dyaw = abs(math.remainder(pc["yaw"] - pr["yaw"], 2 * math.pi))
    if d > 1e-6 or dyaw > 1e-6:
        out.append(f"pose {d:.3g} m / {dyaw:.3g} rad off")
    if abs(c["travel"] - r["travel"]) > 1e-6:
        out.append(f"travel {abs(c['travel'] - r['travel']):.3g} m off")
    cc, cr = np.asarray(c["covariance"], float), np.asarray(r["covariance"], float)
    if cc.shape != cr.shape:
        return [*out, f"covariance shape {cc.shape}"]
    norm = float(np.linalg.norm(cr))
    rel = float(np.linalg.norm(cc - cr)) / norm if norm > 0 else float(np.linalg.norm(cc))
    if rel > 0.01:
        out.append(f"covariance {rel * 100:.2f} % off")
    return out


def _cmp_estimate(c: dict, r: dict, centre: float, yaw: float) -> list[str]:
    if c.get("status") != r.get("status"):
        return [f"status {c.get('status')}, reference {r.get('status')}"]
    if r.get("status") != "ok":
        return []
    out = []
    d = math.hypot(c["x"] - r["x"], c["y"] - r["y"])
    if d > centre:
        out.append(f"centre {d * 100:.2f} cm off")
    if (c.get("yaw") is None) != (r.get("yaw") is None):
        out.append(f"yaw {c.get('yaw')}, reference {r.get('yaw')}")
    elif r.get("yaw") is not None and _fold_pi(c["yaw"] - r["yaw"]) > yaw:
        out.append(f"orientation {math.degrees(_fold_pi(c['yaw'] - r['yaw'])):.2f}° off")
    return out


def _cmp_grasp(c: dict, r: dict) -> list[str]:
    if c.get("decision") != r.get("decision"):
        return [f"decision {c.get('decision')}, reference {r.get('decision')}"]
    out = []
    hc, hr = c["hand"], r["hand"]
    d = math.hypot(hc["x"] - hr["x"], hc["y"] - hr["y"])
    dyaw = abs(math.remainder(hc["yaw"] - hr["yaw"], 2 * math.pi))
    if d > 0.005 or dyaw > math.radians(1.0):
        out.append(f"hand {d * 1e3:.1f} mm / {math.degrees(dyaw):.2f}° off")
    if abs(c["margin"] - r["margin"]) > 0.005:
        out.append(f"margin {abs(c['margin'] - r['margin']) * 1e3:.1f} mm off")
    return out


def _comparisons(c: dict, r: dict) -> tuple[int, int, list[float]]:
    """(agreeing, total) ordered pairs and |Δd| of one proximity message against the reference."""
    try:
        ci = [list(c["object_tags"]).index(t) for t in r["object_tags"]]
        cj = [list(c["robot_tags"]).index(t) for t in r["robot_tags"]]
    except ValueError:
        return 0, -1, []
    dc = np.asarray(c["distance"], float)[np.ix_(ci, cj)]
    dr = np.asarray(r["distance"], float)
    agree = total = 0
    for k in range(dr.shape[0]):
        for i in range(dr.shape[1]):
            for j in range(i + 1, dr.shape[1]):
                if dr[k, i] == dr[k, j]:
                    continue
                total += 1
                agree += bool(np.sign(dc[k, i] - dc[k, j]) == np.sign(dr[k, i] - dr[k, j]))
    return agree, total, list(np.abs(dc - dr).ravel())


def compare(stage: str, outputs: dict[tuple, dict], reference: dict[tuple, dict]) -> Row:
    """The stage's outputs against the reference stage's on the same inputs, by identity.

    Parameters
    ----------
    outputs, reference : dict
        identity → leniently decoded message (:func:`by_identity`).
    """
    tol = TOLERANCES[stage]
    if not reference:
        return Row(REFERENCE, FAIL, "the recording has no reference outputs for this stage: regenerate it")
    missing = [i for i in reference if i not in outputs]
    extra = [i for i in outputs if i not in reference]
    problems = []
    if missing:
        problems.append(f"no output for {len(missing)} of {len(reference)} inputs (first {missing[0]})")
    if extra:
        problems.append(f"{len(extra)} output(s) the reference does not make (first {extra[0]})")
    figures = ""
    if stage == "proximity":
        agree = total = 0
        diffs: list[float] = []
        for ident, r in reference.items():
            if ident not in outputs:
                continue
            c = outputs[ident]
            status, ref_status = c.get("status", "ok"), r.get("status", "ok")  # v1 has no status: ok
            if status != ref_status:
                problems.append(f"{ident}: status {status}, reference {ref_status}")
                continue
            if status != "ok":
                continue  # unplaced, as the reference: no matrix to compare
            a, t, d = _comparisons(c, r)
            if t < 0:
                problems.append(f"{ident}: tags {c.get('object_tags')}/{c.get('robot_tags')} differ from the reference")
                continue
            agree, total, diffs = agree + a, total + t, diffs + d
        frac = agree / total if total else 1.0
        med = float(np.median(diffs)) if diffs else 0.0
        figures = f"; {agree} of {total} comparisons as the reference ({frac * 100:.1f} %), median |Δd| {med:.4g}"
        if frac < 0.95:
            problems.append(f"only {frac * 100:.1f} % of the comparisons agree")
        if med > 0.01:
            problems.append(f"median distance difference {med:.4g}")
    else:
        cmp = {"tag_sensing": _cmp_sweep, "odometry": _cmp_odom, "grasp": _cmp_grasp,
               "localization": lambda c, r: _cmp_estimate(c, r, 0.02, math.radians(3.0)),
               "mocap": lambda c, r: _cmp_estimate(c, r, 0.005, math.radians(1.0))}[stage]
        bad = []
        for ident, r in reference.items():
            if ident in outputs:
                try:
                    found = cmp(outputs[ident], r)
                except (KeyError, TypeError, ValueError, IndexError) as exc:
                    found = [f"cannot compare ({type(exc).__name__}: {exc})"]
                if found:
                    bad.append(f"{ident}: {', '.join(found)}")
        if bad:
            problems.append(f"{len(bad)} of {len(reference)} outside the tolerance: " + _summary(bad, 2))
    if problems:
        return Row(REFERENCE, FAIL, "; ".join(problems) + figures + f" (tolerance: {tol.rule})")
    exact = sum(1 for i, r in reference.items() if i in outputs and _same(outputs[i], r))
    return Row(REFERENCE, PASS, f"{len(reference)} output(s) within the tolerance, {exact} identical{figures}")


def _same(a: Any, b: Any) -> bool:
    """Equal values, arrays element for element (the stamp and solve time aside)."""
    if isinstance(a, dict) and isinstance(b, dict):
        ka, kb = set(a) - {"solve_ms"}, set(b) - {"solve_ms"}
        return ka == kb and all(_same(a[k], b[k]) for k in ka)
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.shape(a) == np.shape(b) and bool(np.array_equal(a, b))
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


# -- report ------------------------------------------------------------------------------------

def table(rows: list[Row], width: int = 100) -> str:
    """The rows as a plain-text table."""
    name_w = max(len(r.check) for r in rows) if rows else 10
    lines = [f"{'check':<{name_w}}  {'result':<6}  detail", f"{'-' * name_w}  ------  {'-' * 6}"]
    for r in rows:
        lines.append(f"{r.check:<{name_w}}  {r.status:<6}  {r.detail}")
    return "\n".join(lines)


def tolerance_table() -> str:
    """The tolerances as the markdown table of ``docs/conformance.md``."""
    lines = ["| stage | same output means | why |", "|---|---|---|"]
    for stage, t in TOLERANCES.items():
        lines.append(f"| `{stage}` | {t.rule.replace('|', chr(92) + '|')} | {t.why.replace('|', chr(92) + '|')} |")
    return "\n".join(lines)
