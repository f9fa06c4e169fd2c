#!/usr/bin/env python3
"""Replay recorded fetches through the localization under fusion settings: how far off, and how well
covered by their covariance, are the estimates made with the part in reach (docs/sensing.md §5.5).

A recording is ``rfcompass record`` of a whole ``rfcompass demo`` (every key, truth included):

    rfcompass demo --listen tcp/127.0.0.1:7491 --room small_lab --seed 101 --out run &
    rfcompass record --connect tcp/127.0.0.1:7491 -o small_lab-101.rec --duration 440 'rfc/**'
    python tools/fusion_replay.py small_lab-101.rec cluttered_office-101.rec ...

The proximity messages, odometry, arm and task states are fed in their recorded order to
:class:`rfcompass.localization.service.LocalizationNode` (its own code, no Zenoh) once per setting;
each estimate published while the planner held the part in reach is compared with the world's truth
at its stamp. One table row per setting: centre error median / p90, share of estimates whose centre
lies inside their 1σ / 2σ ellipse (Gaussian: 39 / 86 %), median squared Mahalanobis distance (1.39).
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np

from rfcompass.catalog.model import default_catalog
from rfcompass.core.frames import Rigid2, concat
from rfcompass.localization import service as ls
from rfcompass.mesh.codec import WireError, decode
from rfcompass.mesh.record import read

CAT = default_catalog()


class _Sink:
    """What the node needs of a service: ``publish``, recorded."""

    def __init__(self):
        self.out: list[tuple[dict, int]] = []

    def publish(self, key, schema, body, frame=None, stamp_ns=None):
        self.out.append((body, stamp_ns))


def load(path: str) -> list[tuple[str, object]]:
    _header, records = read(path)
    out = []
    for r in records:
        try:
            out.append((r["key"], decode(r["payload"])))
        except WireError:
            continue
    return out


def replay(msgs, fusion: dict) -> list[tuple[float, float]]:
    """(centre error m, squared Mahalanobis distance) of every estimate made with the part in reach."""
    sink = _Sink()
    node = ls.LocalizationNode(sink, ls.Settings(fusion_settings=fusion), CAT)
    truth: dict[str, list[tuple[int, dict]]] = {}
    out = []
    for key, m in msgs:
        if key.startswith("rfc/sim/truth/"):
            truth.setdefault(key.rsplit("/", 1)[1], []).append((m.stamp_ns, m.body["pose"]))
        elif key.endswith("/odom"):
            node.on_odom(m, key)
        elif key.endswith("/arm"):
            node.on_arm(m, key)
        elif key.endswith("/task/state"):
            node.on_task_state(m, key)
        elif "/proximity/" in key:
            near, n = m.body["part"] in node.in_reach, len(sink.out)
            try:
                node.on_proximity(m, key)
            except Exception:  # a proximity the service refuses is refused here too
                continue
            if not near or len(sink.out) == n or sink.out[-1][0].get("status") != "ok":
                continue
            body, stamp = sink.out[-1]
            rb, pt = (min(truth.get(b, [(0, None)]), key=lambda q: abs(q[0] - stamp))[1]
                      for b in ("youbot", body["part"]))
            if rb is None or pt is None:
                continue
            rel = concat(Rigid2(pt["x"], pt["y"], pt["yaw"]), Rigid2(rb["x"], rb["y"], rb["yaw"]).inverse())
            d = np.array([body["x"] - rel.x, body["y"] - rel.y])
            c = np.asarray(body["uncertainty"]["covariance"])[:2, :2]
            out.append((float(np.hypot(*d)), float(d @ np.linalg.solve(c, d))))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recordings", nargs="+")
    ap.add_argument("--near-only", nargs="+", default=["false", "true"], choices=["false", "true"])
    ap.add_argument("--task-share", nargs="+", type=float, default=[0.5, 1.0])
    ap.add_argument("--fit-scale", nargs="+", default=["off"], choices=["off", "fit", "all"])
    ap.add_argument("--drive-share", type=float, default=None,
                    help="the scans to drive by (default: the same as --task-share, as chosen in §5.5)")
    a = ap.parse_args()
    data = [load(p) for p in a.recordings]
    print(f"{len(a.recordings)} recording(s): {' '.join(a.recordings)}")
    print("| near_only | task_share | fit_scale | estimates | error median / p90 | 1σ / 2σ | d² median |")
    print("|---|---|---|---|---|---|---|")
    for near, share, fs in itertools.product(a.near_only, a.task_share, a.fit_scale):
        fusion = {"near_only": near == "true", "task_share": share, "fit_scale": fs,
                  "drive_share": share if a.drive_share is None else a.drive_share}
        r = np.array([x for msgs in data for x in replay(msgs, fusion)]).reshape(-1, 2)
        if not len(r):
            print(f"| {near} | {share:g} | {fs} | 0 | — | — | — |")
            continue
        e, m2 = r[:, 0], r[:, 1]
        print(f"| {near} | {share:g} | {fs} | {len(r)} | "
              f"{100 * np.median(e):.1f} / {100 * np.percentile(e, 90):.1f} cm | "
              f"{100 * np.mean(m2 <= 1):.0f} / {100 * np.mean(m2 <= 4):.0f} % | {np.median(m2):.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
