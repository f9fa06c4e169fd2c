"""``rfcompass run proximity``: sweeps in, per part the proximity of its tags to the robot's tags out.

Subscribes ``{prefix}/{reader}/sweep`` (``rfc.sweep``). Sweeps of one scan (``group``, e.g.
two perpendicular tracks) are combined: once all ``group_size`` sweeps are in (or
``group_timeout`` seconds after the latest one came: a scan whose sweeps are still coming is
alive), and with the catalog (EPC → robot or part, tag id),
it computes the distance of every part tag in view to every robot tag
in view (:func:`rfcompass.proximity.proximity_matrix`, method from the settings) and publishes
one ``rfc.proximity`` per (robot, part) on ``{prefix}/{robot}/proximity/{part}``, tag ids as in
the catalog. Tags the catalog does not know are counted and skipped; a part needs at least one
tag in view and a robot at least two. A scan is computed once: a sweep of it that comes after
(its group timed out without it) is dropped, logged and counted (``late_sweeps``), as a second
message under the same sweep id would be refused downstream anyway.

A part whose tags a valid scan read but which it gives no proximity to a robot in view (two of
the robot's tags read in the scan, or the robot named in ``robots``) — fewer than two of the
robot's tags read with the part's, the method placed none of the part's tags (``multitrack``:
its passes do not cross there), or the method could not calibrate the scan's passes — is
published all the same, as ``rfc.proximity`` with ``status: unplaced`` and the reason in
``message`` (no tags, no matrix), so that the localization and the planner act on it at once
rather than wait for a proximity that will not come. Such a scan is valid input: it is counted
(``unplaced`` in the status), not rejected.

With ``method = "multitrack"`` the method is built per robot and scan with that robot's
reference tags from the catalog (:func:`rfcompass.proximity.methods.multitrack.robot_references`):
its base tags, and its hand tags at the hand pose last published on ``{prefix}/{robot}/arm``
(``rfc.arm``, while the arm is not moving; before the first one only the base tags, and the
hand tags are located like a part's), the robot's footprint as the region no part tag can be in
(``keep_out``: a part lies beside the base, never under it) and, while the hand is placed away from
its rest pose (over a part), its hand tags' EPCs (``hand_tags``: next to them a weak tag is not
taken for a ghost of the robot's metal; at rest, a part tag is not expected there). The method calibrates
every pass of the scan on them and needs at least 3 read per pass: a (robot, sweeps) combination
without them gives that robot's parts ``unplaced``, counted (``uncalibrated`` in the status) and
logged, and the rest of the scan is still published. The side of the track the robot is on is the
method's ``side`` option (default ``left``, what the world's track plans do).
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict, defaultdict
from dataclasses import dataclass, field

import numpy as np

from ..catalog.model import Catalog
from ..core.errors import InputError
from ..core.frames import Rigid2
from ..mesh import keys
from ..mesh.codec import Message
from ..mesh.runtime import Refused, Service
from ..mesh.settings import ServiceSettings
from ..tag_sensing.convert import sweep_from_body
from . import REGISTRY, get_method, proximity_matrix
from .methods.multitrack import footprint_keep_out, robot_references

# methods built per robot with its reference tags (the catalog's positions in its base frame)
REFERENCED = ("multitrack",)
# the hand farther than this from its rest pose (m) is placed: over a part, the planner put it there
PLACED_HAND = 0.05


@dataclass
class Settings(ServiceSettings):
    """Proximity settings.

    Attributes
    ----------
    method : str
        Proximity method (default ``multitrack``, the one that fetches best; ``sar_dtw`` is the
        paper's, the ``paper`` profile; see ``rfcompass.proximity.REGISTRY``).
    options : dict
        Keyword options of the method.
    robots : list of str
        Robots to compute for; empty: every robot of the catalog with tags in view.
    group_timeout : float
        Seconds to wait, after the latest sweep of a scan came, for its other sweeps before using
        those that came.
    one_pass_bearing_deg : float
        ``multitrack``'s ``one_pass_bearing`` while the hand is at rest, degrees (0: off, the
        default): a scan that places no part tag otherwise gives the tags one pass focused, for a
        bearing to drive by. Measured on 18 evaluation scenes (docs/sensing.md §5.9): with 30° the
        large hall grasped 3 of 6 against 1, the other rooms 7 of 12 against 10 and the robot time
        doubled, so it is off.
    one_pass_sigma_deg : float
        The ``bearing_sigma`` sent with a scan's ``one_pass`` (``rfc.proximity`` v4: a scan that
        placed none of the part's tags, one pass alone focused them: where that pass came nearest
        the focus), degrees. On 55 such tags of tuning scenes the bearing from the robot to that
        place was 12° off the part's (median), 36° (p75; docs/sensing.md §5.10).
    """

    method: str = "multitrack"
    options: dict = field(default_factory=dict)
    robots: list[str] = field(default_factory=list)
    group_timeout: float = 20.0
    one_pass_bearing_deg: float = 0.0
    one_pass_sigma_deg: float = 30.0

    def check(self) -> None:
        from ..core.errors import ConfigError

        self.positive("group_timeout")
        if not 0.0 < self.one_pass_sigma_deg <= 180.0:
            raise ConfigError(f"one_pass_sigma_deg is an angle in (0, 180] degrees, got {self.one_pass_sigma_deg}")
        if not 0.0 <= self.one_pass_bearing_deg < 90.0:
            raise ConfigError(f"one_pass_bearing_deg is 0 (off) or an angle under 90 degrees, "
                              f"got {self.one_pass_bearing_deg}")
        if self.method not in REGISTRY:
            raise ConfigError(f"unknown proximity method {self.method!r}; known: {', '.join(REGISTRY)}")
        if self.method in REFERENCED and "references" in self.options:
            raise ConfigError(f"proximity method {self.method} takes its references from the catalog; "
                              "remove 'references' from the options")
        try:
            get_method(self.method, **self.options)
        except (ValueError, InputError) as exc:
            raise ConfigError(f"proximity method {self.method}: {exc}") from exc


class ProximityNode:
    def __init__(self, svc: Service, s: Settings, catalog: Catalog):
        self.svc = svc
        self.s = s
        self.method = get_method(s.method, **s.options)
        self.arms_watched: set[str] | None = None  # robots whose arm key is subscribed (main: watch_arms)
        self.set_catalog(catalog)
        self.unknown_epcs: set[str] = set()
        self.sweeps = 0
        self.groups: dict[str, dict] = {}
        self.computed: OrderedDict[str, int] = OrderedDict()  # recent scans computed -> sweeps used
        self.late_sweeps = 0
        self.hands: dict[str, Rigid2] = {}  # robot -> hand2base of its last rfc.arm at rest
        self.uncalibrated = 0
        self.last_uncalibrated = ""
        self.unplaced_count = 0
        self.last_unplaced = ""
        self.one_pass_sent = 0  # unplaced messages that carried a one-pass focus

    def set_catalog(self, catalog: Catalog) -> None:
        self.catalog = catalog
        self.index = catalog.epc_index()
        if self.arms_watched is not None:
            self.watch_arms()

    def watch_arms(self) -> None:
        """Subscribe to the arm state of every robot of the catalog not watched yet (a robot added
        later gets its hand pose too). Each robot's own key, not ``rfc/*/arm``: the access control
        names the deployment's robots, and a subscription to the pattern would be refused whole (no
        hand pose ever, the hand tags then located as unknowns)."""
        if self.s.method not in REFERENCED:
            return
        self.arms_watched = self.arms_watched or set()
        for robot in sorted({self.s.robot, *self.catalog.robots} - self.arms_watched):
            self.svc.subscribe(keys.ARM.key(self.s.prefix, robot=robot), self.on_arm, expect="rfc.arm")
            self.arms_watched.add(robot)

    def on_arm(self, msg: Message, key: str) -> None:
        """Keep the hand pose of a robot at rest (the references of ``multitrack``)."""
        b = msg.body
        if b["moving"]:
            self.hands.pop(b["robot"], None)
        else:
            h = b["hand"]
            self.hands[b["robot"]] = Rigid2(h["x"], h["y"], h["yaw"])

    def method_for(self, robot: str):
        """The proximity method for ``robot``: the shared one, or one with its references."""
        if self.s.method not in REFERENCED:
            return self.method
        rob = self.catalog.robot(robot)
        refs = robot_references(rob, self.hands.get(robot))
        keep_out = footprint_keep_out(rob.footprint)  # a part lies beside the base, never under it
        # the hand placed away from its rest pose is over a part (the planner put it there): a weak
        # part tag next to its tags is detuned by the gripper, not a ghost (multitrack's ghost test);
        # at rest, a part tag is not expected there
        hand = self.hands.get(robot)
        rest = rob.default_hand
        placed = hand is not None and math.hypot(hand.x - rest.x, hand.y - rest.y) > PLACED_HAND
        hand_tags = tuple(t.epc for t in rob.tags if t.body == "hand") if placed else ()
        # the task fusion takes the distances for metres: a scan whose passes do not cross places
        # its tags as read from one side (a direction, with its covariance) or not at all
        return get_method(self.s.method, **{"keep_out": keep_out, "hand_tags": hand_tags, "parallel": "one_sided",
                                            "one_pass_bearing": None if placed or not self.s.one_pass_bearing_deg
                                            else math.radians(self.s.one_pass_bearing_deg),
                                            **self.s.options,
                                            "references": refs})

    def on_sweep(self, msg: Message, key: str) -> None:
        b = msg.body
        if b["reader"] != self.s.reader:
            raise Refused("unknown_robot", f"sweep of reader {b['reader']!r}; this service handles {self.s.reader!r}")
        if not 0 <= b["group_index"] < b["group_size"]:
            raise Refused("bad_request", f"group_index {b['group_index']} outside a group of {b['group_size']}")
        sweep = sweep_from_body(b, msg.frame)  # checks shapes, finiteness, carrier
        if b["group"] in self.computed:
            self.late_sweeps += 1
            self.svc.log.warning("scan %s: sweep %d of %d came after the scan was computed from %d sweep(s) "
                                 "(raise group_timeout if the sensing is this slow); dropped", b["group"],
                                 b["group_index"], b["group_size"], self.computed[b["group"]])
            return
        g = self.groups.setdefault(b["group"], {"size": b["group_size"], "sweeps": {}, "t": 0.0,
                                                "stamp": 0, "frame": msg.frame})
        g["t"] = time.monotonic()  # the group's timeout runs from its latest sweep
        g["sweeps"][b["group_index"]] = sweep
        g["stamp"] = max(g["stamp"], msg.stamp_ns)
        if len(g["sweeps"]) >= g["size"]:
            self.compute(b["group"], self.groups.pop(b["group"]))

    def flush(self) -> None:
        """Use incomplete groups once their time is up (a pass may have given no sweep)."""
        now = time.monotonic()
        for gid in [k for k, g in self.groups.items() if now - g["t"] > self.s.group_timeout]:
            g = self.groups.pop(gid)
            self.svc.log.warning("scan %s: %d of %d sweeps arrived; using those", gid, len(g["sweeps"]), g["size"])
            self.svc._guard(f"scan {gid}", self.compute, gid, g)

    def compute(self, gid: str, g: dict) -> None:
        """Proximity of every part in view to every robot in view, over the sweeps that saw them.

        A tag has to be in every sweep used for it (a method with ``partial_sweeps``, as
        ``multitrack``: in one of them at least); a part seen by only some of the scan's sweeps
        (the other track was too far, say) is measured on those. Parts seen by the same sweeps
        are computed in one call.
        """
        sweeps = [g["sweeps"][i] for i in sorted(g["sweeps"])]
        self.computed[gid] = len(sweeps)
        while len(self.computed) > 200:
            self.computed.popitem(last=False)
        robots: dict[str, list[tuple[str, str]]] = defaultdict(list)  # name -> [(epc, tag id)]
        parts: dict[str, list[tuple[str, str]]] = defaultdict(list)
        order: dict[str, int] = {}
        for sw in sweeps:
            for epc in sw.epcs:
                order.setdefault(epc, len(order))
        for epc in order:
            hit = self.index.get(epc)
            if hit is None:
                self.unknown_epcs.add(epc)
                continue
            kind, name, tag_id = hit
            (robots if kind == "robot" else parts)[name].append((epc, tag_id))
        if self.s.robots:
            robots = {n: v for n, v in robots.items() if n in self.s.robots}
        # which sweeps measure each part: those that saw it, keeping its tags seen in all of them
        plan: dict[tuple, list[tuple[str, list]]] = defaultdict(list)
        partial = bool(robots) and getattr(self.method_for(next(iter(robots))), "partial_sweeps", False)
        for part, ptags in parts.items():
            use = tuple(i for i, sw in enumerate(sweeps) if any(e in sw.epcs for e, _ in ptags))
            kept = [(e, t) for e, t in ptags if partial or all(e in sweeps[i].epcs for i in use)]
            if not kept:  # no tag in every such sweep: the sweep that saw most of them
                best = max(use, key=lambda i: sum(e in sweeps[i].epcs for e, _ in ptags))
                use = (best,)
                kept = [(e, t) for e, t in ptags if e in sweeps[best].epcs]
            plan[use].append((part, kept))
        published = 0
        unplaced: list[str] = []
        for use, group_parts in plan.items():
            subset = [sweeps[i] for i in use]
            names = [p for p, _ in group_parts]
            for robot, rtags in robots.items():
                rin = [(e, t) for e, t in rtags if (any if partial else all)(e in sw.epcs for sw in subset)]
                if len(rin) < 2:
                    # a robot in view (2 tags read in the scan, or one this service is set to compute
                    # for) is told; a stray tag of another robot is not
                    if len(rtags) >= 2 or robot in self.s.robots:
                        why = f"{len(rin)} of the robot's tags read in the sweeps that read the part's; 2 needed"
                        unplaced += self.publish_unplaced(gid, g, robot, names, why)
                    continue
                object_epcs = [e for _, ptags in group_parts for e, _ in ptags]
                method = self.method_for(robot)
                try:
                    pm = proximity_matrix(subset, object_epcs, [e for e, _ in rin], method=method)
                except InputError as exc:
                    # e.g. multitrack: a pass read fewer than 3 of the robot's reference tags, or
                    # none of the part tags placed
                    self.uncalibrated += 1
                    self.last_uncalibrated = f"scan {gid}, robot {robot}, parts {names}: {exc}"
                    self.svc.log.warning("%s", self.last_uncalibrated)
                    for part, ptags in group_parts:
                        unplaced += self.publish_unplaced(gid, g, robot, [part], f"method {self.s.method}: {exc}",
                                                          self.one_pass(method, ptags))
                    continue
                if pm.left_out:
                    self.svc.log.warning("scan %s, robot %s: tags left out: %s", gid, robot, pm.left_out)
                if pm.robot_left_out:
                    self.svc.log.warning("scan %s, robot %s: robot tags left out (the others stand): %s",
                                         gid, robot, pm.robot_left_out)
                    rin = [(e, t) for e, t in rin if e in pm.robot_tags]
                row_of = {e: i for i, e in enumerate(pm.object_tags)}
                for part, ptags in group_parts:
                    placed = [(e, t) for e, t in ptags if e in row_of]  # a tag the method could not place: none
                    if not placed:
                        why = "; ".join(f"{t}: {pm.left_out.get(e, 'not placed')}" for e, t in ptags)
                        why = f"method {self.s.method} placed none of the part's tags ({why})"
                        unplaced += self.publish_unplaced(gid, g, robot, [part], why, self.one_pass(method, ptags))
                        continue
                    rows = [row_of[e] for e, _ in placed]
                    body = {"sweep_id": gid, "robot": robot, "part": part, "status": "ok", "message": "",
                            "object_tags": [t for _, t in placed], "robot_tags": [t for _, t in rin],
                            "distance": np.ascontiguousarray(pm.distance[rows], dtype="<f8")}
                    if pm.covariance is not None:  # where the method located each tag: how well
                        body["covariance"] = np.ascontiguousarray(pm.covariance[rows], dtype="<f8")
                    self.svc.publish(keys.PROXIMITY.key(self.s.prefix, robot=robot, part=part), "rfc.proximity",
                                     body, frame=g["frame"], stamp_ns=g["stamp"])
                    published += 1
        self.sweeps += len(sweeps)
        if not published and not unplaced:
            raise Refused("unknown_tag", f"scan {gid} has no robot with two tags and part with one tag in view "
                          f"(robots {sorted(robots)}, parts {sorted(parts)})")

    def one_pass(self, method, ptags: list[tuple[str, str]]) -> dict | None:
        """Where one pass alone focused the part's tags ``[(epc, tag id)]`` (the method's
        ``one_pass_focus``, robot frame), for ``rfc.proximity`` v4's ``one_pass``; None if it kept none."""
        seen = getattr(method, "one_pass_focus", None) or {}
        pts = [np.asarray(seen[e], float) for e, _ in ptags if e in seen]
        if not pts:
            return None
        x, y = np.mean(pts, axis=0)
        return {"x": float(x), "y": float(y), "bearing_sigma": math.radians(self.s.one_pass_sigma_deg),
                "tags": len(pts)}

    def publish_unplaced(self, gid: str, g: dict, robot: str, parts: list[str], why: str,
                         one_pass: dict | None = None) -> list[str]:
        """Say on the wire that this scan gives ``robot`` no proximity of ``parts``, and why
        (``rfc.proximity`` status ``unplaced``, with ``one_pass`` if one pass alone read
        them): its consumers act on it at once. Returns the parts."""
        for part in parts:
            message = f"scan {gid}: no proximity of {part} to {robot}: {why}"
            body = {"sweep_id": gid, "robot": robot, "part": part, "status": "unplaced", "message": message}
            if one_pass is not None:
                body["one_pass"] = one_pass
                self.one_pass_sent += 1
            self.svc.publish(keys.PROXIMITY.key(self.s.prefix, robot=robot, part=part), "rfc.proximity", body,
                             frame=g["frame"], stamp_ns=g["stamp"])
            self.unplaced_count += 1
            self.last_unplaced = message
        return list(parts)


def main(settings: Settings, zconf) -> int:
    from ..catalog.client import run_with_catalog

    with Service("proximity", settings, zconf) as svc:
        def start(catalog: Catalog):
            n = ProximityNode(svc, settings, catalog)
            svc.subscribe(keys.SWEEP.key(settings.prefix, reader=settings.reader), n.on_sweep, expect="rfc.sweep")
            n.watch_arms()
            svc.call_every(0.5, n.flush)
            svc.extra = lambda: {"method": settings.method, "sweeps": n.sweeps,
                                 "unknown_epcs": sorted(n.unknown_epcs)[:20],
                                 "uncalibrated": n.uncalibrated, "last_uncalibrated": n.last_uncalibrated[:300],
                                 "unplaced": n.unplaced_count, "last_unplaced": n.last_unplaced[:300],
                                 "one_pass_sent": n.one_pass_sent,
                                 "late_sweeps": n.late_sweeps,
                                 "hands_known": sorted(n.hands)}
            svc.ready()
            return n

        run_with_catalog(svc, start)
    return 0
