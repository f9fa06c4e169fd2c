"""``rfcompass run localization``: proximity and odometry in, part pose estimates out; answers queries.

Subscribes ``{prefix}/{robot}/proximity/*`` (``rfc.proximity``), ``{prefix}/{robot}/odom``
(``rfc.odom``) and ``{prefix}/{robot}/arm`` (``rfc.arm``). Per (robot, part) it keeps a window
of moves — the last ``max_moves`` sweeps within ``max_travel`` metres of travel — each with the
odometry pose and the hand pose at the sweep's time (when the moves contradict each other the
oldest are dropped until a region exists), builds a
:class:`~rfcompass.localization.Problem` (poses relative to the oldest move, hand tags where
the hand was), solves it with :func:`~rfcompass.localization.localize` and publishes an
``rfc.estimate`` on ``{prefix}/{robot}/estimate/{part}`` after every new proximity message,
also when no pose agrees (``status: infeasible``) and when the sweep gives no fix of the part
(``status: invalid``, the reason in ``message``): a proximity of ``status: unplaced`` (the
proximity stage read the part's tags but placed none of them; its ``one_pass``, where one pass
alone read them, is passed on with the estimate), or one the estimator cannot use
(too few robot tags for a fix). The planner then measures again at once. The same key answers
queries ("where is table_leg_3?") with the latest estimate, or an ``rfc.error``
(``no_estimate``, ``unknown_part``).

It also reads the planner's ``{prefix}/{robot}/task/state`` (``rfc.task.state``): while the
task says ``positioning`` or ``grasping`` a part, the planner has decided that the part is
within the arm's reach (§4.2.B), so the part's estimates are bounded by the box round the arm's
reach disk (catalog ``arm.mount``, ``arm.reach``; setting ``reach_bound``). Without it, a few
wrong comparisons can leave a feasible region that runs out to ``max_range`` and put the centre
metres away from a part under the hand.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from ..catalog.model import Catalog, CatalogError
from ..core.errors import InfeasibleError, InputError, ProblemError
from ..core.frames import Rigid2, concat
from ..core.uncertainty import gaussian_uncertainty
from ..mesh import keys
from ..mesh.codec import Message, clock_restarted
from ..mesh.runtime import Refused, Request, Service
from ..mesh.settings import ServiceSettings
from . import LocalizeSettings, Problem, localize
from .fusion import FusionSettings, Sighting, fuse, trilaterate

FUSIONS = ("task", "window")


@dataclass
class Settings(ServiceSettings):
    """Localization service settings.

    Attributes
    ----------
    fusion : str
        ``task`` (default): every scan of the task, carried by the odometry to the robot's frame
        at the newest scan (:mod:`rfcompass.localization.fusion`; needs proximity in metres, as
        ``multitrack`` measures it); ``window``: the paper's last ``max_moves`` scans within
        ``max_travel`` through the engine (``engine``), the ``paper`` profile.
    fusion_settings : dict
        Fields of :class:`~rfcompass.localization.fusion.FusionSettings`.
    fix_sigma : float
        Standard deviation per axis of a tag's fix placed from its distances, metres, when the
        proximity message does not say (task fusion).
    bump_sigma : float
        A grasp that missed may have bumped the part: every earlier fix of it gets this much more
        uncertainty per axis, metres (task fusion).
    max_moves : int
        Moves combined per estimate (paper: 3; ``window``).
    max_travel : float
        ... within this much travel, metres (paper: 2 m; ``window``).
    engine : dict
        Further :class:`~rfcompass.localization.LocalizeSettings` fields (``estimator``: default
        ``ranges``, the fit to distances in metres; the ``paper`` profile's ``comparisons``;
        ``solver``, ``max_range``, ``epsilon_step``, ...).
    history : int
        Odometry and arm samples kept to look poses up at sweep times.
    reach_bound : bool
        Bound a part's centre by the arm's reach while the planner's task state says it is
        positioning the hand over that part or grasping it.
    """

    fusion: str = "task"
    fusion_settings: dict = field(default_factory=dict)
    fix_sigma: float = 0.02
    bump_sigma: float = 0.015
    max_moves: int = 3
    max_travel: float = 2.0
    engine: dict = field(default_factory=lambda: {"estimator": "ranges"})
    history: int = 5000
    reach_bound: bool = True

    def check(self) -> None:
        from ..core.errors import ConfigError

        self.positive("max_moves", "max_travel", "history", "fix_sigma")
        if not (isinstance(self.bump_sigma, int | float) and self.bump_sigma >= 0):
            raise ConfigError(f"bump_sigma must be >= 0 m, got {self.bump_sigma!r}")
        if self.fusion not in FUSIONS:
            raise ConfigError(f"fusion is one of {FUSIONS}, got {self.fusion!r}")
        try:
            self.engine_settings()
            self.fusion_config()
        except (ConfigError, InputError, TypeError) as exc:
            raise ConfigError(f"localization engine settings: {exc}") from exc

    def fusion_config(self) -> FusionSettings:
        return FusionSettings(**self.fusion_settings)

    def engine_settings(self) -> LocalizeSettings:
        return LocalizeSettings.from_mapping({**self.engine, "max_moves": self.max_moves,
                                              "max_travel": self.max_travel})


class History:
    """Time-stamped samples; :meth:`at` gives the latest one not after a time.

    A sample from a clock that started over (:func:`rfcompass.mesh.codec.clock_restarted`: minutes
    older than the newest, which is stamped minutes in our future — a restarted simulated world after
    the last one, whose state the router kept) clears the samples of the old clock: they would
    otherwise pass for the latest once the new clock reaches their stamps."""

    def __init__(self, size: int):
        self.t: deque[int] = deque(maxlen=size)
        self.v: deque = deque(maxlen=size)
        self.restarts = 0

    def add(self, stamp_ns: int, value) -> None:
        if self.t and clock_restarted(self.t[-1], stamp_ns):
            self.t.clear()
            self.v.clear()
            self.restarts += 1
        if self.t and stamp_ns < self.t[-1]:
            i = bisect.bisect_right(list(self.t), stamp_ns)
            self.t.insert(i, stamp_ns)
            self.v.insert(i, value)
        else:
            self.t.append(stamp_ns)
            self.v.append(value)

    def at(self, stamp_ns: int):
        """The latest sample at or before ``stamp_ns`` (the earliest if all are later; None if empty)."""
        if not self.t:
            return None
        i = bisect.bisect_right(self.t, stamp_ns)
        return self.v[max(i - 1, 0)]


@dataclass(frozen=True)
class MoveRecord:
    sweep_id: str
    stamp_ns: int
    base2odom: Rigid2
    travel: float
    robot_tags: dict
    proximity: list


def window(moves: list[MoveRecord], max_moves: int, max_travel: float) -> list[MoveRecord]:
    """The last ``max_moves`` moves spanning at most ``max_travel`` metres of travel (oldest first)."""
    out = moves[-max_moves:]
    while len(out) > 1 and out[-1].travel - out[0].travel > max_travel:
        out = out[1:]
    return out


def reach_box(robot) -> dict:
    """``bounds`` of a problem: the box round a catalog robot's arm reach disk, in its base frame
    at the last move (where the robot is when it positions the hand)."""
    (mx, my), r = robot.arm_mount, robot.arm_reach
    return {"frame": "last", "x": [mx - r, mx + r], "y": [my - r, my + r]}


def problem_dict(robot_layout: dict, part_layout: dict, moves: list[MoveRecord], pid: str,
                 bounds: dict | None = None) -> dict:
    """The ``rfcompass localize`` input for a window of moves (poses in the oldest move's frame)."""
    odom2first = moves[0].base2odom.inverse()
    return {
        "id": pid,
        "bounds": bounds,
        "robot_tags": [{"id": k, "xy": list(v)} for k, v in robot_layout.items()],
        "object_tags": [{"id": k, "xy": list(v)} for k, v in part_layout.items()],
        "moves": [{"pose": concat(m.base2odom, odom2first).as_list(),
                   "robot_tags": [{"id": k, "xy": list(v)} for k, v in m.robot_tags.items()],
                   "proximity": m.proximity} for m in moves],
    }


def estimate_body(est, robot: str, part: str, sweep_id: str, moves: int, travel: float) -> dict:
    """``rfc.estimate`` body of an engine estimate."""
    sx, sy, syaw = est.std
    (xlo, xhi), (ylo, yhi), _ = est.extent
    cov = np.array(est.cov, dtype="<f8")
    if est.yaw is None:
        cov[2, :] = 0.0
        cov[:, 2] = 0.0
    return {
        "robot": robot, "part": part, "sweep_id": sweep_id, "status": "ok", "message": "",
        "moves": moves, "window_travel": travel,
        "x": est.x, "y": est.y, "yaw": est.yaw, "phi": est.phi, "distance": est.distance,
        "uncertainty": {"sigma_x": sx, "sigma_y": sy, "sigma_yaw": syaw,
                        "radius": 0.5 * math.hypot(xhi - xlo, yhi - ylo), "covariance": cov},
        "epsilon": float(est.epsilon or 0.0), "used": int(est.used), "dropped": int(est.dropped),
        "solve_ms": float(est.solve_ms),
    }


class LocalizationNode:
    def __init__(self, svc: Service, s: Settings, catalog: Catalog):
        self.svc = svc
        self.s = s
        self.engine = s.engine_settings()
        self.catalog = catalog
        self.odom = History(s.history)
        self.arm = History(s.history)
        self.moves: dict[tuple[str, str], list[MoveRecord]] = {}
        self.latest: dict[tuple[str, str], tuple[dict, str, int]] = {}
        self.solved = 0
        self.infeasible = 0
        self.unplaced = 0  # proximity messages that placed none of the part's tags (rfc.proximity v3)
        self.trimmed = 0
        self.in_reach: set[str] = set()  # parts the planner of this robot holds to be in reach
        self.fusion = s.fusion_config()
        self.sightings: dict[tuple[str, str], list[Sighting]] = {}
        self.bumps = 0
        self.task_parts: dict[str, str] = {}  # task id -> part (a new task starts a part's track afresh)

    def on_odom(self, msg: Message, key: str) -> None:
        if msg["robot"] != self.s.robot:
            raise Refused("unknown_robot", f"odometry of {msg['robot']!r}; this service localizes for {self.s.robot!r}")
        p = msg["pose"]
        self.odom.add(msg.stamp_ns, (Rigid2(p["x"], p["y"], p["yaw"]), float(msg["travel"]),
                                     np.asarray(msg["covariance"], dtype=float)))

    def on_task_state(self, msg: Message, key: str) -> None:
        """Note which parts the planner holds to be within the arm's reach (see the module), when a
        task starts (a part's track starts afresh) and when a grasp missed (the part may have moved)."""
        state, part = msg["state"], msg["part"]
        event, task = msg.body.get("event"), msg.body.get("task_id")
        if part and event == "accepted" and self.task_parts.get(task) != part:
            self.task_parts[task] = part
            self.sightings.pop((self.s.robot, part), None)
            self.moves.pop((self.s.robot, part), None)
        if part and event == "grasp_result" and msg.body.get("message") != "grasped":
            self.bump(part)
        if state in ("positioning", "grasping") and part:
            self.in_reach.add(part)
        elif state not in ("waiting", "accepted") and part:  # navigating or ended: it may be anywhere
            self.in_reach.discard(part)
        elif state == "idle":
            self.in_reach.clear()

    def on_arm(self, msg: Message, key: str) -> None:
        if msg["robot"] != self.s.robot:
            raise Refused("unknown_robot", f"arm state of {msg['robot']!r}; this service localizes for "
                          f"{self.s.robot!r}")
        h = msg["hand"]
        self.arm.add(msg.stamp_ns, Rigid2(h["x"], h["y"], h["yaw"]))

    def on_proximity(self, msg: Message, key: str) -> None:
        b = msg.body
        robot, part = b["robot"], b["part"]
        fields = keys.PROXIMITY.match(key, self.s.prefix)
        if fields != {"robot": robot, "part": part}:
            raise Refused("bad_request", f"proximity for {robot}/{part} arrived on {key}")
        try:
            rob = self.catalog.robot(robot)
            prt = self.catalog.part(part)
        except CatalogError as exc:
            raise Refused("unknown_part" if "part" in str(exc) else "unknown_robot", str(exc)) from exc
        if b.get("status", "ok") != "ok":  # rfc.proximity v3: the scan placed none of the part's tags
            self.unplaced += 1
            self.publish_invalid(robot, part, b["sweep_id"], msg.stamp_ns, b["message"], b.get("one_pass"))
            return
        d = b["distance"]
        if d.shape != (len(b["object_tags"]), len(b["robot_tags"])):
            raise Refused("shape", f"distance is {d.shape}, tags are {len(b['object_tags'])} x {len(b['robot_tags'])}")
        unknown = (set(b["object_tags"]) - set(prt.tag_positions())) | (set(b["robot_tags"]) - set(rob.ids()))
        if unknown:
            raise Refused("unknown_tag", f"tags {sorted(unknown)} are not on {robot} / {part}")
        if np.any(d < 0):
            raise Refused("geometry", "proximity distances must be >= 0")
        win = self.moves.setdefault((robot, part), [])
        if any(m.sweep_id == b["sweep_id"] for m in win):
            raise Refused("bad_request", f"sweep {b['sweep_id']} of {part} already used")
        odo = self.odom.at(msg.stamp_ns)
        base2odom, travel, odom_cov = odo if odo is not None else (Rigid2.identity(), 0.0, np.zeros((3, 3)))
        hand = self.arm.at(msg.stamp_ns) or rob.default_hand
        if self.s.fusion == "task":
            self.sight(b, msg.stamp_ns, rob, prt, base2odom, odom_cov, travel, hand, odo is not None)
            return
        prox = [{"object_tag": o, "robot_tag": r, "distance": float(d[i, j])}
                for i, o in enumerate(b["object_tags"]) for j, r in enumerate(b["robot_tags"])]
        if odo is None and win:
            win.clear()  # without odometry, earlier moves cannot be placed relative to this one
        win.append(MoveRecord(b["sweep_id"], msg.stamp_ns, base2odom, travel, rob.tag_positions(hand), prox))
        # a proximity may come late (a scan group completed by its timeout): keep the moves in time order
        win.sort(key=lambda m: m.stamp_ns)
        win[:] = window(win, self.s.max_moves, self.s.max_travel)
        if all(m.sweep_id != b["sweep_id"] for m in win):
            self.svc.log.info("proximity of sweep %s came after newer ones and is older than the window of %d "
                              "move(s): not used", b["sweep_id"], len(win))
            return
        self.solve(robot, part, rob, prt, win, msg.stamp_ns, b["sweep_id"])

    # -- task-long fusion ---------------------------------------------------------------------
    def fixes(self, b: dict, robot_xy: dict) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Where this proximity places each part tag (robot frame), with the fix's covariance."""
        d = b["distance"]
        rows = [j for j, r in enumerate(b["robot_tags"]) if r in robot_xy]
        if len(rows) < 3:
            raise Refused("geometry", f"task fusion places a tag from its distances to >= 3 robot tags; sweep "
                          f"{b['sweep_id']} gives {len(rows)}")
        r = np.array([robot_xy[b["robot_tags"][j]] for j in rows], dtype=float)
        cov = b.get("covariance")
        if cov is not None and np.shape(cov) != (len(b["object_tags"]), 2, 2):
            raise Refused("bad_request", f"sweep {b['sweep_id']}: covariance has shape {np.shape(cov)}, not "
                          f"({len(b['object_tags'])}, 2, 2) (one per object tag)")
        out = {}
        for i, tag in enumerate(b["object_tags"]):
            p, rms = trilaterate(d[i, rows], r)
            if cov is not None:
                # the proximity method located the tag and says how well (multitrack's jackknife);
                # the trilateration's misfit adds to it
                c = 0.5 * (np.asarray(cov[i], float) + np.asarray(cov[i], float).T) + rms * rms * np.eye(2)
                if not (np.all(np.isfinite(c)) and np.linalg.eigvalsh(c).min() > 0):
                    raise Refused("bad_request", f"sweep {b['sweep_id']}: covariance of tag {tag} is not positive")
                out[tag] = (p, c)
                continue
            sigma = max(self.s.fix_sigma, rms)
            out[tag] = (p, sigma * sigma * np.eye(2))
        return out

    def sight(self, b, stamp_ns, rob, prt, base2odom, odom_cov, travel, hand, have_odom) -> None:
        robot, part = b["robot"], b["part"]
        lst = self.sightings.setdefault((robot, part), [])
        if any(sg.sweep_id == b["sweep_id"] for sg in lst):
            raise Refused("bad_request", f"sweep {b['sweep_id']} of {part} already used")
        if not have_odom and lst:
            lst.clear()  # without odometry, earlier scans cannot be placed relative to this one
        try:
            fixes = self.fixes(b, rob.tag_positions(hand))
        except Refused as exc:
            self.publish_invalid(robot, part, b["sweep_id"], stamp_ns, str(exc))
            raise
        sg = Sighting(b["sweep_id"], stamp_ns, base2odom, odom_cov, travel, hand, fixes, near=part in self.in_reach)
        lst.append(sg)
        lst.sort(key=lambda x: x.stamp_ns)
        del lst[:-self.fusion.max_sightings]
        newest = lst[-1]
        key = keys.ESTIMATE.key(self.s.prefix, robot=robot, part=part)
        frame = f"{robot}/base"
        t0 = time.perf_counter()
        try:
            f = fuse(lst, prt.tag_positions(), newest.base2odom, newest.odom_cov, newest.travel, self.fusion)
        except InfeasibleError as exc:
            self.infeasible += 1
            self.svc.publish(key, "rfc.estimate", {"robot": robot, "part": part, "sweep_id": b["sweep_id"],
                                                   "status": "infeasible", "message": str(exc), "moves": len(lst),
                                                   "window_travel": 0.0}, frame=frame, stamp_ns=newest.stamp_ns)
            return
        body = {
            "robot": robot, "part": part, "sweep_id": newest.sweep_id, "status": "ok", "message": "",
            "moves": f.sightings, "window_travel": f.span_m,
            "x": f.x, "y": f.y, "yaw": f.yaw, "phi": math.atan2(f.y, f.x), "distance": math.hypot(f.x, f.y),
            "uncertainty": gaussian_uncertainty(f.cov, f.yaw is not None),
            "epsilon": 0.0, "used": int(f.used), "dropped": int(f.dropped),
            "solve_ms": (time.perf_counter() - t0) * 1e3,
        }
        self.solved += 1
        self.latest[(robot, part)] = (body, frame, newest.stamp_ns)
        self.svc.publish(key, "rfc.estimate", body, frame=frame, stamp_ns=newest.stamp_ns)

    def publish_invalid(self, robot: str, part: str, sweep_id: str, stamp_ns: int, why: str,
                        one_pass: dict | None = None) -> None:
        """An estimate of ``status: invalid`` for a sweep that gives no fix of the part, saying why: the
        planner acts on it at once (it measures again) instead of waiting for an estimate. The
        proximity's ``one_pass`` (one pass alone read the part there) is passed on as it came: a
        direction to search in, not a fix, so it is kept out of the fusion."""
        held = (self.sightings if self.s.fusion == "task" else self.moves).get((robot, part), ())
        body = {"robot": robot, "part": part, "sweep_id": sweep_id, "status": "invalid", "message": why,
                "moves": len(held), "window_travel": 0.0}
        if one_pass is not None:
            body["one_pass"] = dict(one_pass)
        self.svc.publish(keys.ESTIMATE.key(self.s.prefix, robot=robot, part=part), "rfc.estimate", body,
                         frame=f"{robot}/base", stamp_ns=stamp_ns)

    def bump(self, part: str) -> None:
        """A grasp of ``part`` missed: its earlier fixes get ``bump_sigma`` more uncertainty."""
        lst = self.sightings.get((self.s.robot, part))
        if not lst or self.s.bump_sigma <= 0:
            return
        extra = self.s.bump_sigma ** 2 * np.eye(2)
        lst[:] = [dataclasses.replace(sg, fixes={t: (p, c + extra) for t, (p, c) in sg.fixes.items()}) for sg in lst]
        self.bumps += 1

    def solve(self, robot, part, rob, prt, win, stamp_ns, sweep_id) -> None:
        key = keys.ESTIMATE.key(self.s.prefix, robot=robot, part=part)
        frame = f"{robot}/base"
        base = {"robot": robot, "part": part, "sweep_id": sweep_id, "moves": len(win),
                "window_travel": win[-1].travel - win[0].travel}
        est = None
        bounds = reach_box(rob) if self.s.reach_bound and part in self.in_reach else None
        # When the window's moves contradict each other (wrong comparisons, wheel slip), the
        # oldest moves go first: the latest move alone decides rather than nothing at all.
        for first in range(len(win)):
            try:
                problem = Problem.from_json(problem_dict(win[-1].robot_tags, prt.tag_positions(), win[first:],
                                                         sweep_id, bounds))
                est = localize(problem, self.engine)
            except InfeasibleError as exc:
                error = exc
                continue
            except (ProblemError, InputError) as exc:
                self.svc.publish(key, "rfc.estimate", {**base, "status": "invalid", "message": str(exc)},
                                 frame=frame, stamp_ns=stamp_ns)
                raise
            if first:
                self.trimmed += first
                win[:] = win[first:]
            break
        if est is None:
            self.infeasible += 1
            self.svc.publish(key, "rfc.estimate", {**base, "status": "infeasible", "message": str(error)},
                             frame=frame, stamp_ns=stamp_ns)
            return
        travel = win[-1].travel - win[0].travel
        body = estimate_body(est, robot, part, sweep_id, len(win), travel)
        self.solved += 1
        self.latest[(robot, part)] = (body, frame, stamp_ns)
        self.svc.publish(key, "rfc.estimate", body, frame=frame, stamp_ns=stamp_ns)

    def on_query(self, request: Request) -> None:
        import zenoh

        asked = zenoh.KeyExpr(request.key)
        hits = 0
        for (robot, part), (body, frame, stamp) in self.latest.items():
            key = keys.ESTIMATE.key(self.s.prefix, robot=robot, part=part)
            if asked.intersects(zenoh.KeyExpr(key)):
                request.reply("rfc.estimate", body, frame=frame, stamp_ns=stamp, key=key)
                hits += 1
        if hits:
            return
        fields = keys.ESTIMATE.match(request.key, self.s.prefix)
        if fields and fields["part"] not in self.catalog.parts:
            raise Refused("unknown_part", f"the catalog has no part {fields['part']!r}")
        raise Refused("no_estimate", f"no estimate matching {request.key} yet: it comes after the part's tags "
                      "were seen in a sweep")


    def take_up(self, svc: Service) -> None:
        """After a (re)start: the arm's pose and the task's state as the router keeps them
        (:data:`rfcompass.mesh.keys.KEPT`), so that a restarted localization does not wait for them
        to change before it places the hand tags and bounds the estimates."""
        from ..mesh.keeper import recover

        for spec, handler in ((keys.ARM, self.on_arm), (keys.TASK_STATE, self.on_task_state)):
            kept = recover(svc, spec, robot=self.s.robot)
            if kept is not None:
                svc._guard(f"kept {spec.name}", handler, kept, spec.key(self.s.prefix, robot=self.s.robot))


def main(settings: Settings, zconf) -> int:
    from ..catalog.client import run_with_catalog

    with Service("localization", settings, zconf) as svc:
        def start(catalog: Catalog):
            n = LocalizationNode(svc, settings, catalog)
            p, r = settings.prefix, settings.robot
            svc.subscribe(keys.ODOM.key(p, robot=r), n.on_odom, expect="rfc.odom")
            svc.subscribe(keys.ARM.key(p, robot=r), n.on_arm, expect="rfc.arm")
            svc.subscribe(keys.TASK_STATE.key(p, robot=r), n.on_task_state, expect="rfc.task.state")
            svc.subscribe(keys.PROXIMITY.pattern(p, robot=r), n.on_proximity, expect="rfc.proximity")
            svc.serve(keys.ESTIMATE.pattern(p, robot=r), n.on_query, expect=None)
            svc.extra = lambda: {"fusion": settings.fusion, "solved": n.solved, "infeasible": n.infeasible,
                                 "unplaced": n.unplaced,
                                 "moves_dropped": n.trimmed, "bumps": n.bumps,
                                 "clock_restarts": n.odom.restarts + n.arm.restarts,
                                 "sightings": {f"{a}/{b}": len(v) for (a, b), v in n.sightings.items()},
                                 "in_reach": sorted(n.in_reach),
                                 "windows": {f"{a}/{b}": len(w) for (a, b), w in n.moves.items()}}
            svc.ready()
            n.take_up(svc)
            return n

        run_with_catalog(svc, start)
    return 0
