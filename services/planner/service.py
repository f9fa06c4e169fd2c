"""``rfcompass run planner``: runs tasks such as "fetch table_leg_3" over the mesh.

Answers ``{prefix}/{robot}/task`` (``rfc.task`` → ``rfc.task.state``) and publishes every step
and event on ``{prefix}/{robot}/task/state``. The logic is :class:`rfcompass.planner.fetch.FetchTask`;
this runner carries its actions out:

- ``Scan``: asks ``{prefix}/{reader}/scan``, then waits for the estimate and the proximity of
  that sweep (``{prefix}/{robot}/estimate/{part}``, ``.../proximity/{part}``; a sweep without
  the part's tags counts as "no estimate", and so does an estimate that is not ``ok``, e.g. the
  localization's ``invalid`` for a scan whose proximity is ``unplaced``: the task acts on it at
  once, without waiting for ``estimate_timeout``; a scan of which only some sweeps came, none with
  the part's tags — the sensing makes no sweep of a pass that read no tag often enough —, counts
  as one that read none of the part once ``estimate_timeout`` has passed after the last, not as a
  timeout to scan again after);
- ``MoveBase`` / ``MoveHand`` / ``CloseGripper``: publishes ``{prefix}/{robot}/cmd`` and waits for
  its ``cmd/state``;
- ``PlanGrasp``: asks ``{prefix}/{robot}/grasp/{part}``.

Services it needs (``requires``) are watched through their liveliness tokens — with ``cell`` set,
only those of that instance name (a deployment of several robots runs one cell of services per
robot, each cell under its own instance name) —: when one goes, the task waits (state
``waiting``) and no timeout runs; when all are back, it resumes, measuring again if it was
waiting for a measurement.

The robot's e-stop (``{prefix}/{robot}/estop``) pauses the task (state ``paused``, event
``estop``): nothing is sent while it holds; only an explicit release (event ``released``) resumes
it, and then by measuring again, whatever it was doing, before it moves. Every command carries
the task's id and its place in the task's sequence (``task_id``, ``seq``) for the robot's guard.

A planner that restarts (killed, crashed, its host rebooted) takes its task up again from the
wire (:meth:`PlannerNode.recover`): the router keeps the latest task state, arm and e-stop
(:data:`rfcompass.mesh.keys.KEPT`). The task state says which task, part and gripper, its phase,
counters and the ``seq`` of its latest command — published (event ``command``) before each
command, so a restarted planner continues the guard's sequence above it; as the command itself
may not have reached the robot, the restarted planner also reads the guard's active task and last
accepted ``seq`` from the robot driver's status (``extra.guard``, as the world gives it) and
continues above that, or starts the sequence again at 1 when the guard holds no command of this
task (a new task's first command, which the guard accepts). The task is rebuilt in
that phase and measures again before it moves (what the old planner knew of the part's pose is
not trusted across the gap: the robot may have moved meanwhile, until the guard's dead man
stopped it); event ``recovered``.
"""

from __future__ import annotations

import itertools
import time
import uuid
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from ..catalog.model import Catalog, CatalogError
from ..core.errors import ConfigError
from ..core.frames import Rigid2
from ..core.uncertainty import gaussian_uncertainty
from ..mesh import keys
from ..mesh.codec import Message
from ..mesh.keeper import recover
from ..mesh.runtime import Refused, Reply, Request, Service
from ..mesh.settings import ServiceSettings
from .fetch import (
    Action,
    CloseGripper,
    Estimate,
    FetchTask,
    Finish,
    MoveBase,
    MoveHand,
    Observation,
    PlanGrasp,
    PlannerSettings,
    Scan,
)
from .informed import InformedSettings, make_task

DEFAULT_REQUIRES = ["world", "tag_sensing", "proximity", "localization", "grasp", "odometry"]


@dataclass
class Settings(ServiceSettings):
    """Planner settings.

    Attributes
    ----------
    requires : list of str
        Services a task needs; while one is missing the task waits.
    scan_timeout : float
        Seconds of wall time a scan may take, from the request to the reader's "done", before
        scanning again (a simulated reader computes its passes in this time).
    estimate_timeout : float
        Seconds to wait, once the scan is done and after each of its sweeps that comes later, for
        its estimate before scanning again.
    cmd_timeout : float
        Seconds to wait for a motion command to finish before giving the task up.
    query_timeout : float
        Seconds a scan or grasp query may take.
    max_retries : int
        Timed-out scans in a row before the task fails.
    busy_retry : float
        Seconds before asking again when the reader refused a scan as busy (still making a scan
        asked for before a restart, say).
    resume_within : float
        A restarted planner takes up a task whose latest state is at most this old, seconds.
    cell : str
        Instance name of the services of this robot's cell (a fleet runs one cell per robot):
        only their tokens count for ``requires``; empty: any instance (one robot).
    fetch : dict
        Fields of :class:`rfcompass.planner.fetch.PlannerSettings` (thresholds of the task).
    informed : dict
        Fields of :class:`rfcompass.planner.informed.InformedSettings` (the scans of the default
        policy).
    """

    requires: list[str] = field(default_factory=lambda: list(DEFAULT_REQUIRES))
    scan_timeout: float = 120.0
    estimate_timeout: float = 30.0
    cmd_timeout: float = 30.0
    query_timeout: float = 20.0
    max_retries: int = 3
    busy_retry: float = 2.0
    resume_within: float = 300.0
    cell: str = ""
    fetch: dict = field(default_factory=dict)
    informed: dict = field(default_factory=dict)

    def check(self) -> None:
        self.positive("scan_timeout", "estimate_timeout", "cmd_timeout", "query_timeout", "max_retries",
                      "busy_retry", "resume_within")
        try:
            self.fetch_settings()
            self.informed_settings()
        except TypeError as exc:
            raise ConfigError(f"planner fetch settings: {exc}") from exc

    def fetch_settings(self) -> PlannerSettings:
        return PlannerSettings(**self.fetch)

    def informed_settings(self) -> InformedSettings:
        return InformedSettings(**self.informed)


def _solution(e: Estimate) -> dict:
    """An :class:`Estimate` as the wire's ``solution`` (rfc.defs): pose, covariance, σ and radius."""
    return {"x": float(e.x), "y": float(e.y), "yaw": None if e.yaw is None else float(e.yaw), "phi": e.phi,
            "distance": e.distance, "uncertainty": gaussian_uncertainty(e.cov, e.yaw is not None)}


def _pose(p: dict) -> Rigid2:
    return Rigid2(p["x"], p["y"], p["yaw"])


def _pose_body(r: Rigid2) -> dict:
    return {"x": r.x, "y": r.y, "yaw": r.yaw}


class PlannerNode:
    def __init__(self, svc: Service, s: Settings, catalog: Catalog):
        self.svc = svc
        self.s = s
        self.catalog = catalog
        p, r = s.prefix, s.robot
        self.k_cmd = keys.CMD.key(p, robot=r)
        self.k_state = keys.TASK_STATE.key(p, robot=r)
        self.alive: set[str] = set()
        self.task: FetchTask | None = None
        self.task_id = ""
        self.t0 = 0.0
        self.action: Action | None = None
        self.wait: tuple | None = None
        self.timer = None
        self.retries = 0
        self.paused = False
        self.ids = itertools.count(1)
        self.id_prefix = ""
        self.estimates: OrderedDict[str, Message] = OrderedDict()
        self.proximity: OrderedDict[str, Message] = OrderedDict()
        self.sweeps_without_part: set[str] = set()
        self.missing_sweeps = 0  # scans taken as reading none of the part with some of their sweeps never come
        # group -> [sweeps come, any with the part's tags, group size, empty sweeps (no tag read often enough)]
        self.group_seen: dict[str, list] = {}
        self.last_obs_estimate: Message | None = None
        self.hand = catalog.robot(r).default_hand
        self.finished = 0
        self.estopped = False
        self.estop_polling = False  # a query of the router's kept e-stop is under way
        self.estops_inferred = 0  # e-stops learnt from the robot's refusals or the kept state, not the message
        self.cmd_seq = 0
        self.recovered = 0
        self.cmd_interrupted = False
        self.resyncing = False
        self.resyncs = 0

    # -- liveliness ------------------------------------------------------------------------
    def on_token(self, key: str, alive: bool) -> None:
        fields = keys.SVC_TOKEN.match(key, self.s.prefix)
        if not fields or (self.s.cell and fields["instance"] != self.s.cell):
            return  # another cell's service (a fleet: each cell's services share an instance name)
        name = fields["service"]
        (self.alive.add if alive else self.alive.discard)(name)
        missing = self.missing()
        if self.task is None:
            return
        if missing and not self.paused:
            self.paused = True
            self._cancel_timer()
            self.publish_state("waiting", f"waiting for {', '.join(sorted(missing))}")
            self.svc.set_state(f"task {self.task_id} waiting for {', '.join(sorted(missing))}")
        elif not missing and self.paused:
            self.paused = False
            self.publish_state("resumed", "every service is back")
            self.svc.set_state(f"running task {self.task_id}")
            self.resume()

    def missing(self) -> set[str]:
        return set(self.s.requires) - self.alive

    # -- tasks -----------------------------------------------------------------------------
    def on_task(self, request: Request) -> None:
        b = request.msg.body
        if b["action"] == "status":
            request.reply("rfc.task.state", self.state_body("status", ""), frame=f"{self.s.robot}/base")
            return
        if b["action"] == "cancel":
            if self.task is None:
                raise Refused("bad_request", "no task is running")
            self.finish(Finish(False, "cancelled"), cancelled=True)
            request.reply("rfc.task.state", self.state_body("finished", "cancelled"), frame=f"{self.s.robot}/base")
            return
        if "part" not in b:
            raise Refused("bad_request", "a fetch task names its part")
        if self.task is not None:
            raise Refused("busy", f"task {self.task_id} ({self.task.part.name}) is still running; cancel it first")
        try:
            robot = self.catalog.robot(self.s.robot)
            part = self.catalog.part(b["part"])
            gripper = self.catalog.gripper(b.get("gripper") or robot.gripper)
        except CatalogError as exc:
            code = "unknown_gripper" if "gripper" in str(exc) else "unknown_part"
            raise Refused(code, str(exc)) from exc
        self.task = make_task(robot, part, gripper, self.s.fetch_settings(), self.s.informed_settings())
        self.task_id = b["task_id"]
        self.id_prefix = self.task_id
        self.cmd_seq = 0
        self.t0 = time.monotonic()
        self.retries = 0
        self.last_obs_estimate = None
        self.svc.set_state(f"running task {self.task_id}")
        request.reply("rfc.task.state", self.state_body("accepted", f"fetch {part.name}"),
                      frame=f"{self.s.robot}/base")
        self.publish_state("accepted", f"fetch {part.name} with gripper {gripper.name}")
        missing = self.missing()
        if missing:
            self.paused = True
            self.publish_state("waiting", f"waiting for {', '.join(sorted(missing))}")
        if self.estopped:
            self.publish_state("estop", "the robot's e-stop is engaged; the task waits for its release")
        self.execute(self.task.start())

    def state_body(self, event: str, message: str) -> dict:
        t = self.task
        est = None
        if t is not None and t.last is not None and self.last_obs_estimate is not None:
            e = self.last_obs_estimate.body
            est = {k: e[k] for k in ("x", "y", "yaw", "phi", "distance", "uncertainty")}
        if t is None:
            state = "idle"
        elif self.estopped and t.phase not in ("done", "failed"):
            state = "paused"
        elif self.paused and t.phase not in ("done", "failed"):
            state = "waiting"
        else:
            state = t.phase
        obs = self.last_obs_estimate
        return {
            "task_id": self.task_id or "none", "action": "fetch", "part": t.part.name if t else None,
            "gripper": t.gripper.name if t else None, "phase": t.phase if t else "idle", "cmd_seq": self.cmd_seq,
            "state": state, "event": event, "step": t.step if t else 0, "message": message,
            "sweep_id": obs["sweep_id"] if obs is not None else None,
            "scan_stamp_ns": obs.stamp_ns if obs is not None else None,
            "estimate": est, "hand": _pose_body(self.hand),
            "distance_to_go": t.distance_to_go() if t else None,
            "attempts": t.attempts if t else 0, "scans": t.scans if t else 0,
            "path": t.path if t else 0.0, "elapsed_s": round(time.monotonic() - self.t0, 3) if t else 0.0,
        }

    def publish_state(self, event: str, message: str) -> None:
        self.svc.publish(self.k_state, "rfc.task.state", self.state_body(event, message),
                         frame=f"{self.s.robot}/base")

    def finish(self, action: Finish, cancelled: bool = False) -> None:
        t = self.task
        self._cancel_timer()
        self.wait = None
        if t is not None and cancelled:
            t.phase = "failed"
        self.publish_state("finished", action.reason)
        self.svc.log.info("task %s finished: %s", self.task_id, action.reason)
        self.finished += 1
        self.task = None
        self.paused = False
        self.svc.set_state("idle")

    # -- actions ---------------------------------------------------------------------------
    def execute(self, action: Action) -> None:
        self.action = action
        if isinstance(action, Finish):
            self.finish(action)
            return
        if self.halted:
            self.wait = ("deferred",)
            return
        if isinstance(action, Scan):
            self.scan(action)
        elif isinstance(action, MoveBase | MoveHand | CloseGripper):
            self.command(action)
        elif isinstance(action, PlanGrasp):
            self.ask_grasp(action)

    def resume(self) -> None:
        if self.task is None or self.action is None:
            return
        if isinstance(self.action, Scan) or (self.wait and self.wait[0] in ("scan", "sweep")):
            self.execute(self.last_scan())  # the measurement may have been lost with the service: measure again
        elif self.wait and self.wait[0] == "cmd":
            # the command, or its outcome, may have been lost while a service or the router was gone
            self.cmd_interrupted = True
            self._arm_timer(self.s.cmd_timeout, self.on_cmd_timeout)
        else:
            self.execute(self.action)

    def last_scan(self) -> Scan:
        """The scan to make again (the task's last one, with its plan)."""
        return self.action if isinstance(self.action, Scan) else Scan()

    def _cancel_timer(self) -> None:
        if self.timer is not None:
            self.timer.cancel()
            self.timer = None

    def _arm_timer(self, seconds: float, fn) -> None:
        self._cancel_timer()
        self.timer = self.svc.call_later(seconds, fn)

    def scan(self, action: Scan | None = None) -> None:
        scan_id = f"{self.id_prefix}-scan{next(self.ids)}"
        self.wait = ("scan", scan_id, None)
        body = {"scan_id": scan_id, "requester": "planner"}
        if action is not None and action.plan:
            body["plan"] = action.plan
        self.svc.request(keys.SCAN.key(self.s.prefix, reader=self.s.reader), self.on_scan_reply,
                         schema="rfc.scan.request", body=body, expect="rfc.scan.reply", timeout=self.s.scan_timeout)
        self._arm_timer(self.s.scan_timeout, self.on_scan_timeout)

    def on_scan_reply(self, reply: Reply) -> None:
        if self.wait is None or self.wait[0] != "scan":
            return
        m = reply.msg
        if m is None and reply.error is not None and reply.error["code"] == "busy":
            # the reader still makes (or the robot still carries out) what was asked before a
            # restart: ask again soon rather than after the whole scan timeout
            self._arm_timer(self.s.busy_retry, self.on_busy)
            return
        if m is None or m["scan_id"] != self.wait[1] or m["state"] == "failed":
            self.svc.log.warning("scan failed: %s", reply.describe() if m is None else m.get("message", m["state"]))
            if not (m is None and reply.timed_out):
                self.publish_state("retry", f"scan failed: {reply.describe() if m is None else m.get('message')}")
            return  # the timer will scan again
        if m["state"] == "accepted":
            # the sweeps of this scan will carry its group id: an estimate may even come first
            self.wait = ("scan", self.wait[1], m["pass_id"])
            self.try_observe()
            return
        self.wait = ("sweep", m["pass_id"])
        self._arm_timer(self.s.estimate_timeout, self.on_scan_timeout)
        self.try_observe()

    def on_busy(self) -> None:
        self.timer = None
        if self.task is not None and not self.halted and self.wait is not None and self.wait[0] == "scan":
            self.scan(self.last_scan())

    def on_scan_timeout(self) -> None:
        self.timer = None
        if self.task is None or self.halted:
            return
        if self.wait is not None and self.wait[0] == "sweep":
            seen = self.group_seen.get(self.wait[1])
            if seen is not None and seen[0] > 0 and not seen[1]:
                # some of the scan's sweeps came, none with the part's tags, and no estimate in
                # ``estimate_timeout`` after the last: the others were not made (a sensing that drops
                # a pass that read no tag often enough; ours publishes it as an empty sweep, which
                # completes the group at once) and no stage will place the part from these
                # — the scan read none of it, which the task acts on (exploring, say) as when all
                # its sweeps come without the part; not a timeout to scan again after
                self.sweeps_without_part.add(self.wait[1])
                self.missing_sweeps += 1
                self.try_observe()
                return
        self.retries += 1
        if self.retries > self.s.max_retries:
            self.finish(Finish(False, f"no estimate after {self.retries} scans in a row timed out"))
            return
        self.publish_state("retry", "no estimate of the last scan in time; scanning again")
        self.execute(self.last_scan())

    def command(self, action: Action) -> None:
        cmd_id = f"{self.id_prefix}-cmd{next(self.ids)}"
        if isinstance(action, MoveBase):
            body = {"action": "move_base", "target": _pose_body(action.target)}
        elif isinstance(action, MoveHand):
            body = {"action": "move_hand", "target": _pose_body(action.target)}
        else:
            body = {"action": "grasp", "target": _pose_body(action.hand), "part": self.task.part.name}
        self.wait = ("cmd", cmd_id, action)
        self.cmd_interrupted = False
        self.cmd_seq += 1
        # the kept task state holds the seq before the command goes: a restarted planner continues above it
        self.publish_state("command", f"{cmd_id}: {_describe(action)}")
        self.svc.publish(self.k_cmd, "rfc.cmd", {"cmd_id": cmd_id, "robot": self.s.robot, "task_id": self.task_id,
                                                 "seq": self.cmd_seq, **body}, frame=f"{self.s.robot}/base")
        self._arm_timer(self.s.cmd_timeout, self.on_cmd_timeout)

    def on_cmd_timeout(self) -> None:
        self.timer = None
        if self.task is not None and not self.halted and self.cmd_interrupted and self.wait and self.wait[0] == "cmd":
            self.lost_command()
            return
        if self.task is not None and not self.halted:
            self.finish(Finish(False, f"the robot did not finish a command within {self.s.cmd_timeout:.0f} s"))

    def ask_grasp(self, action: PlanGrasp) -> None:
        obs = self.last_obs_estimate
        self.wait = ("grasp", obs["sweep_id"])
        # the task's estimate, not the last one observed: after a base move the task carries it into
        # the new frame (asking with the one of the old frame gave out_of_reach for a part the task
        # held in reach, and the two asked each other again and again)
        body = {"robot": self.s.robot, "part": self.task.part.name, "gripper": self.task.gripper.name,
                "sweep_id": obs["sweep_id"], "estimate": _solution(action.estimate)}
        if action.misses:  # rfc.grasp.request v2: where the gripper closed on nothing since
            body["misses"] = [{"x": m.x, "y": m.y, "yaw": m.yaw} for m in action.misses[-32:]]
            if len(action.outcomes) == len(action.misses):  # v3: what the robot sensed of each
                body["outcomes"] = list(action.outcomes[-32:])
        self.svc.request(keys.GRASP.key(self.s.prefix, robot=self.s.robot, part=self.task.part.name),
                         self.on_grasp_reply, schema="rfc.grasp.request", body=body, frame=f"{self.s.robot}/base",
                         expect="rfc.grasp", timeout=self.s.query_timeout)
        self._arm_timer(self.s.query_timeout + 1.0, self.on_grasp_timeout)

    def on_grasp_reply(self, reply: Reply) -> None:
        if self.task is None or self.wait is None or self.wait[0] != "grasp":
            return
        self._cancel_timer()
        if reply.msg is None:
            self.finish(Finish(False, f"grasp service refused: {reply.describe()}"))
            return
        g = reply.msg.body
        action = self.task.on_grasp_plan(g["decision"], _pose(g["hand"]), g.get("probability"), g.get("evidence"))
        turn = ""
        if isinstance(action, MoveBase):
            turn = f"; {_describe(action)}" + ("" if action.why else " to measure from elsewhere")
        self.publish_state("grasp_plan", f"{g['decision']}: {g['reason']}{turn}")
        self.wait = None
        self.execute(action)

    def on_grasp_timeout(self) -> None:
        self.timer = None
        if self.task is not None and not self.halted and self.wait and self.wait[0] == "grasp":
            self.execute(self.action)

    # -- inputs ----------------------------------------------------------------------------
    def _keep(self, store: OrderedDict, msg: Message) -> None:
        store[msg["sweep_id"]] = msg
        while len(store) > 50:
            store.popitem(last=False)

    def on_estimate(self, msg: Message, key: str) -> None:
        if self.task is None or msg["part"] != self.task.part.name:
            return
        self._keep(self.estimates, msg)
        self.try_observe()

    def on_proximity(self, msg: Message, key: str) -> None:
        if self.task is None or msg["part"] != self.task.part.name:
            return
        self._keep(self.proximity, msg)
        self.try_observe()

    def on_sweep(self, msg: Message, key: str) -> None:
        if self.task is None:
            return
        if self.timer is not None and self.wait is not None and self.wait[:2] == ("sweep", msg["group"]):
            # the scan's sweeps still come (the sensing runs behind the reader): its estimate cannot
            # come before them, so the wait runs from the latest one
            self._arm_timer(self.s.estimate_timeout, self.on_scan_timeout)
        epcs = {t.epc for t in self.task.part.tags}
        seen = self.group_seen.setdefault(msg["group"], [0, False, int(msg["group_size"]), 0])
        seen[0] += 1
        seen[3] += not msg["epcs"]  # a pass that kept no tag (tag_sensing's empty sweep)
        seen[1] = seen[1] or bool(epcs & set(msg["epcs"]))
        if seen[0] >= msg["group_size"] and not seen[1]:
            self.sweeps_without_part.add(msg["group"])
            self.try_observe()
        while len(self.group_seen) > 50:
            self.group_seen.pop(next(iter(self.group_seen)))

    def on_arm(self, msg: Message, key: str) -> None:
        self.hand = _pose(msg["hand"])

    def try_observe(self) -> None:
        if self.task is None or self.wait is None or self.halted:
            return
        if self.wait[0] == "sweep":
            sid = self.wait[1]
        elif self.wait[0] == "scan" and self.wait[2] is not None:
            sid = self.wait[2]
        else:
            return
        est = self.estimates.get(sid)
        prox = self.proximity.get(sid)
        if sid in self.sweeps_without_part:
            self.sweeps_without_part.discard(sid)
            obs = Observation(None, {}, self.hand, read=False)
            message = f"sweep {sid} did not see the part's tags"
            came, _, size, empty = self.group_seen.get(sid, (0, False, 0, 0))
            if empty:
                message += f" ({empty} of its {size} passes read no tag often enough)"
            if came < size:
                message += (f" ({came} of its {size} passes came, the others read no tag often enough; "
                            f"no estimate {self.s.estimate_timeout:g} s after the last)")
        elif est is None or (est["status"] == "ok" and prox is None):
            return
        elif est["status"] != "ok":
            op = est.body.get("one_pass")  # rfc.estimate v2: one pass alone read the part there
            obs = Observation(None, {}, self.hand, None if op is None else (float(op["x"]), float(op["y"])))
            message = f"{est['status']}: {est['message']}"
        else:
            proximity = {}
            if prox.body.get("status", "ok") == "ok":  # unplaced (v3): an estimate without RF (mocap)
                pm = prox["distance"]
                proximity = {(o, r): float(pm[i, j]) for i, o in enumerate(prox["object_tags"])
                             for j, r in enumerate(prox["robot_tags"])}
            cov = np.asarray(est["uncertainty"]["covariance"], dtype=float)
            obs = Observation(Estimate(est["x"], est["y"], est["yaw"], cov), proximity, self.hand)
            self.last_obs_estimate = est
            message = ""
        self._cancel_timer()
        self.retries = 0
        self.wait = None
        action = self.task.on_observation(obs)
        if obs.estimate is not None:
            self.publish_state("observation", message or _describe(action))
        else:
            self.publish_state("retry", f"{message}; next: {_describe(action)}")
        self.execute(action)

    def on_cmd_state(self, msg: Message, key: str) -> None:
        b = msg.body
        self.hand = _pose(b["hand"])
        if self.task is None or self.wait is None or self.wait[0] != "cmd" or b["cmd_id"] != self.wait[1]:
            return
        if b["state"] == "accepted":
            self.resyncing = False
            return
        if (b["state"] == "rejected" and b.get("code") == "not_active_task" and self.cmd_seq > 1
                and not self.resyncing and not self.estopped):
            self.resync(self.wait[2])
            return
        if b["state"] in ("rejected", "stopped") and b.get("code") == "estop" and not self.estopped:
            # the robot stopped or refused it for an e-stop whose message this planner did not get
            self.estops_inferred += 1
            self.svc.log.warning("e-stop learnt from the robot: command %s %s", b["cmd_id"], b["state"])
            self.engage_estop(f"the robot's e-stop ({b.get('message') or 'no message'})")
        if self.estopped:
            # cut short (or refused) by the e-stop: the release measures again before anything moves
            self._cancel_timer()
            self.wait = None
            return
        action = self.wait[2]
        self._cancel_timer()
        self.wait = None
        ok = b["state"] == "done"
        if isinstance(action, CloseGripper):
            success = bool(ok and b["grasped"])
            self.publish_state("grasp_result", "grasped" if success else f"grasp failed: {b['message']}")
            self.execute(self.task.on_grasp_result(success, closed=ok, outcome=None if success else b.get("code")))
        else:
            if not ok:
                self.svc.log.warning("command %s %s: %s", b["action"], b["state"], b["message"])
            if ok and isinstance(action, MoveBase):
                self.task.after_base_move(action.target)
            self.execute(self.task.on_motion_done(ok, b["message"]))

    # -- e-stop ----------------------------------------------------------------------------
    @property
    def halted(self) -> bool:
        """Nothing is sent: a service it needs is missing, or the robot's e-stop holds."""
        return self.paused or self.estopped

    def on_estop(self, msg: Message, key: str) -> None:
        b = msg.body
        if b["robot"] != self.s.robot:
            raise Refused("unknown_robot", f"e-stop for robot {b['robot']!r}; this planner drives {self.s.robot!r}")
        why = b["reason"] or "no reason given"
        self.svc.log.warning("e-stop %s %s (%s)%s", b["estop_id"], "engaged" if b["action"] == "stop" else "released",
                             why, "" if self.task is None else f", task {self.task_id}")
        if b["action"] == "stop":
            self.engage_estop(f"e-stop {b['estop_id']} ({why})")
        else:
            self.release_estop(why)

    def engage_estop(self, what: str) -> None:
        """Pause the task until an explicit release: nothing is sent while the e-stop holds."""
        if self.estopped:
            return
        self.estopped = True
        self._cancel_timer()
        if self.task is not None:
            self.publish_state("estop", f"{what}: task paused until an explicit release")
            self.svc.set_state(f"task {self.task_id} paused by the e-stop")

    def release_estop(self, why: str) -> None:
        if not self.estopped:
            return
        self.estopped = False
        if self.task is None:
            return
        self.publish_state("released", f"e-stop released ({why}): measuring again before moving")
        self.svc.set_state(f"running task {self.task_id}")
        self.wait = None
        self.execute(self.task.measure_again())

    def poll_estop(self) -> None:
        """While the e-stop holds, ask the router's kept e-stop every second whether it was released.

        The e-stop is not recovered (a late stop is no longer the robot's to execute), so its
        message can be lost on the way to this planner — a lossy link, or a route not yet set up —
        while the robot got it: the planner would then wait for a release that never comes. The
        router keeps the latest e-stop (it is the first hop of every publisher), so its answer
        decides; a stop learnt only from the robot's refusals (:meth:`on_cmd_state`) is released
        the same way."""
        if not self.estopped or self.estop_polling:
            return
        self.estop_polling = True

        def on_reply(r: Reply) -> None:
            if r.msg is None or r.msg.body["robot"] != self.s.robot or not self.estopped:
                return
            if r.msg.body["action"] == "release":
                self.estops_inferred += 1
                self.svc.log.warning("e-stop released (the router's kept state; its message did not arrive)")
                self.release_estop(r.msg.body["reason"] or "no reason given")

        self.svc.request(keys.ESTOP.key(self.s.prefix, robot=self.s.robot), on_reply, expect="rfc.estop", timeout=2.0,
                         on_done=lambda: setattr(self, "estop_polling", False))


    def resync(self, action: Action) -> None:
        """The robot's guard holds no command of this task: its first one was lost on the way (sent
        while the router was down, say), so every later ``seq`` is refused as ``not_active_task``.
        Start the task's sequence again — the guard accepts ``seq`` 1 of a task that is not its
        active one, stamped after its last command — and send the refused command again, once."""
        self._cancel_timer()
        self.resyncing = True
        self.resyncs += 1
        self.cmd_seq = 0
        self.publish_state("retry", "the robot's guard holds no command of this task (its first was lost): "
                                    "sequence started again at 1")
        self.command(action)

    def lost_command(self) -> None:
        """No outcome of a command that a pause interrupted (the router restarted, say): the guard's
        dead man stopped the motion if the planner's token went; measure where the robot is now."""
        cmd_id = self.wait[1]
        self.wait = None
        self.cmd_interrupted = False
        self.publish_state("retry", f"no outcome of {cmd_id} after the pause: measuring again")
        self.execute(self.task.measure_again())

    # -- restart -------------------------------------------------------------------------
    def recover(self, estop: Message | None, arm: Message | None, state: Message | None,
                guard: dict | None = None) -> bool:
        """Take up the task of the latest kept task state, if one was running (see the module doc).

        Parameters
        ----------
        estop, arm, state : Message or None
            The router's kept ``rfc.estop``, ``rfc.arm`` and ``rfc.task.state`` of this robot.
        guard : dict, optional
            The robot's motion guard as its driver's status gives it (``task_id``, ``last_seq``).

        Returns
        -------
        bool
            Whether a task was taken up.
        """
        if estop is not None and estop["robot"] == self.s.robot:
            self.estopped = estop["action"] == "stop"
        if arm is not None:
            self.hand = _pose(arm["hand"])
        if state is None or self.task is not None:
            return False
        b = state.body
        age = (time.time_ns() - state.stamp_ns) / 1e9
        if (state.version < 3 or b["task_id"] == "none" or b["event"] == "finished"
                or b["phase"] in ("done", "failed", "idle") or age > self.s.resume_within):
            return False
        try:
            robot = self.catalog.robot(self.s.robot)
            part = self.catalog.part(b["part"])
            gripper = self.catalog.gripper(b["gripper"] or robot.gripper)
        except CatalogError as exc:
            self.svc.log.warning("cannot take up task %s: %s", b["task_id"], exc)
            return False
        t = make_task(robot, part, gripper, self.s.fetch_settings(), self.s.informed_settings())
        t.phase = b["phase"]
        t.step, t.scans, t.attempts, t.path = b["step"], b["scans"], b["attempts"], float(b["path"])
        t.hand = self.hand
        self.task, self.task_id, self.cmd_seq = t, b["task_id"], b["cmd_seq"]
        if guard is not None:
            # the guard's word on what it accepted: above its last seq, or seq 1 again if none of ours
            self.cmd_seq = max(self.cmd_seq, int(guard.get("last_seq") or 0)) if guard.get("task_id") == self.task_id \
                else 0
        # ids of this planner's scans and commands differ from those of the one before it
        self.id_prefix = f"{self.task_id}-{uuid.uuid4().hex[:6]}"
        self.t0 = time.monotonic() - float(b["elapsed_s"]) - max(0.0, age)
        self.retries, self.last_obs_estimate, self.wait = 0, None, None
        self.paused = bool(self.missing())
        self.svc.set_state(f"running task {self.task_id} (taken up after a restart)")
        self.publish_state("recovered", f"planner restarted: task {self.task_id} taken up in phase {t.phase} "
                                        f"after command {self.cmd_seq}; measuring again before it moves")
        if self.paused:
            self.publish_state("waiting", f"waiting for {', '.join(sorted(self.missing()))}")
        self.execute(t.measure_again())
        return True


def robot_guard(svc: Service, driver: str = "world", cell: str = "", timeout: float = 3.0) -> dict | None:
    """The motion guard's state from the robot driver's status (``extra.guard``); None when it does not say."""
    key = keys.SVC_STATUS.pattern(svc.prefix, service=driver, instance=cell or "*")
    for r in svc.query(key, expect="rfc.status", timeout=timeout):
        if r.msg is not None and isinstance(r.msg["extra"].get("guard"), dict):
            return r.msg["extra"]["guard"]
    return None


def _describe(action: Action) -> str:
    if isinstance(action, MoveBase):
        t = action.target
        why = f" ({action.why})" if action.why else ""
        return f"move base ({t.x:+.2f}, {t.y:+.2f}) m, turn {np.degrees(t.yaw):+.0f}°{why}"
    if isinstance(action, MoveHand):
        t = action.target
        return f"hand to ({t.x:.3f}, {t.y:.3f}) m, {np.degrees(t.yaw):+.0f}°"
    if isinstance(action, PlanGrasp):
        return "ask for a grasp"
    if isinstance(action, Scan):
        return f"scan ({action.why})" if action.why else "measure again"
    return type(action).__name__


def main(settings: Settings, zconf) -> int:
    from ..catalog.client import run_with_catalog

    with Service("planner", settings, zconf) as svc:
        def start(catalog: Catalog):
            try:
                catalog.robot(settings.robot)
            except CatalogError as exc:
                raise ConfigError(str(exc)) from exc
            n = PlannerNode(svc, settings, catalog)
            p, r = settings.prefix, settings.robot
            svc.watch(keys.SVC_TOKEN.pattern(p), n.on_token)
            svc.subscribe(keys.ESTIMATE.pattern(p, robot=r), n.on_estimate, expect="rfc.estimate")
            svc.subscribe(keys.PROXIMITY.pattern(p, robot=r), n.on_proximity, expect="rfc.proximity")
            svc.subscribe(keys.SWEEP.key(p, reader=settings.reader), n.on_sweep, expect="rfc.sweep")
            svc.subscribe(keys.CMD_STATE.key(p, robot=r), n.on_cmd_state, expect="rfc.cmd.state")
            svc.subscribe(keys.ARM.key(p, robot=r), n.on_arm, expect="rfc.arm")
            svc.subscribe(keys.ESTOP.key(p, robot=r), n.on_estop, expect="rfc.estop")
            svc.serve(keys.TASK.key(p, robot=r), n.on_task, expect="rfc.task")
            svc.call_every(1.0, n.poll_estop)
            svc.extra = lambda: {"task": n.task_id if n.task else None, "paused": n.paused, "estop": n.estopped,
                                 "estops_inferred": n.estops_inferred,
                                 "missing": sorted(n.missing()), "finished": n.finished, "recovered": n.recovered,
                                 "resyncs": n.resyncs, "missing_sweeps": n.missing_sweeps}
            svc.ready("idle")
            kept = [recover(svc, spec, robot=r) for spec in (keys.ESTOP, keys.ARM, keys.TASK_STATE)]
            n.recovered = int(n.recover(*kept, guard=robot_guard(svc, cell=settings.cell)))
            return n

        run_with_catalog(svc, start)
    return 0
