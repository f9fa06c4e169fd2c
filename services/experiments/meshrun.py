"""Run tasks through the running services, one scene per trial, and keep what the evaluation sees.

:class:`ExperimentMesh` starts a Zenoh router and the services that keep no per-scene state
(catalog, tag_sensing, proximity, grasp) once, as separate processes (:class:`~rfcompass.mesh.procs.Mesh`).
Each :meth:`ExperimentMesh.run_task` then (re)starts the services whose state belongs to one
scene — world (with the trial's scene settings), odometry, the localizer (``localization`` or a
swap-in such as ``mocap``) and the planner (with the trial's task mode) — waits for their
liveliness tokens, asks the planner for the task on ``{prefix}/{robot}/task`` and records the
task states and the simulated truth (:class:`~rfcompass.demo.watch.Recorder`) until the task is
finished. Only this evaluation side reads ``{prefix}/sim/truth/**``.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from ..core.errors import ConfigError
from ..core.frames import Rigid2
from ..demo.watch import Recorder, robot_costs
from ..mesh import keys
from ..mesh.procs import Mesh, client_config, free_port
from ..mesh.runtime import LivenessWatch, query, statuses
from ..world.service import SceneSettings

STABLE = ("catalog", "tag_sensing", "proximity", "grasp")
LOCALIZERS = ("localization", "mocap")
PLANNER_REQUIRES = ["world", "tag_sensing", "proximity", "grasp", "odometry"]


def set_args(values: Mapping[str, object]) -> list[str]:
    """``--set KEY=VALUE`` arguments (VALUE as JSON) of a settings mapping."""
    return [f"{k}={json.dumps(v)}" for k, v in values.items()]


@dataclass
class TaskRun:
    """What one task produced, as the evaluation side saw it.

    Attributes
    ----------
    task_id : str
    ok : bool
        The task ended with state ``done``.
    reason : str
        The planner's last message (or why the run gave up).
    final : dict or None
        The ``finished`` task-state body.
    observations : list of dict
        Task-state bodies of event ``observation`` (one per scan with an estimate).
    states : list of dict
        Every task-state body, in arrival order.
    truth : dict
        body → [(stamp_ns, Rigid2 in the room)] in arrival order (world clock stamps).
    seconds : float
        Wall-clock time of the task.
    costs : dict
        What the task cost the robots (:func:`rfcompass.demo.watch.robot_costs`: ``robot_time_s``,
        ``reader_path_m``, ``passes``, ``scans``), from the world's status before and after it.
    """

    task_id: str
    ok: bool
    reason: str
    final: dict | None
    observations: list[dict]
    states: list[dict]
    truth: dict[str, list[tuple[int, Rigid2]]]
    seconds: float
    recorder: Recorder = field(repr=False)
    costs: dict = field(default_factory=dict)

    def poses(self, body: str) -> list[Rigid2]:
        return [p for _, p in self.truth.get(body, [])]


class ExperimentMesh:
    """The services of the experiments on this machine, on a free loopback port.

    Parameters
    ----------
    out : path
        Folder for the services' logs (``out/logs``).
    overrides : mapping service -> list of "KEY=VALUE"
        Settings given to every start of a service (the user's ``--set``); a trial's own
        settings come after them.
    endpoint : str, optional
        Router endpoint; default ``tcp/127.0.0.1:<free port>`` (never 7447).
    start_timeout : float
        Seconds services may take to show their liveliness token.
    log : callable(str)
        Where progress lines go.
    """

    def __init__(self, out: pathlib.Path, overrides: Mapping[str, Sequence[str]] | None = None,
                 endpoint: str | None = None, start_timeout: float = 60.0,
                 log: Callable[[str], None] | None = None, profile: str | None = None):
        self.out = pathlib.Path(out)
        self.endpoint = endpoint or f"tcp/127.0.0.1:{free_port()}"
        self.user = {k: list(v) for k, v in (overrides or {}).items()}
        self.start_timeout = start_timeout
        self.log = log or (lambda line: print(line, file=sys.stderr, flush=True))
        self.prefix, self.robot = keys.DEFAULT_PREFIX, "youbot"
        self.mesh = Mesh(self.endpoint, self.out / "logs", overrides=dict(self.user), profile=profile)
        self.rec: Recorder | None = None
        self.tasks = 0
        self._session = None
        self._live = None
        self._subs: list = []
        self._workers: list[threading.Thread] = []

    # -- lifetime --------------------------------------------------------------------------
    def __enter__(self) -> ExperimentMesh:
        import zenoh

        try:
            self.mesh.start(["router", *STABLE])
            self._session = zenoh.open(client_config(self.endpoint))
            self._live = LivenessWatch(self._session, self.prefix)
            # only what the evaluation needs: the truth and the task states (not every read)
            for expr in (keys.TRUTH.pattern(self.prefix), keys.TASK_STATE.key(self.prefix, robot=self.robot)):
                sub = self._session.declare_subscriber(expr, zenoh.handlers.FifoChannel(100_000))
                worker = threading.Thread(target=self._pump, args=(sub,), daemon=True)
                worker.start()
                self._subs.append(sub)
                self._workers.append(worker)
            problem = self.mesh.wait_ready(self._live, ["router", *STABLE], self.start_timeout)
            if problem:
                raise ConfigError(f"the services did not start ({problem}); logs in {self.out / 'logs'}")
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self._subs.clear()
        for w in self._workers:
            w.join(5.0)
        self._workers.clear()
        if self._live is not None:
            self._live.close()
            self._live = None
        if self._session is not None:
            self._session.close()
            self._session = None
        self.mesh.close()

    def _pump(self, sub) -> None:
        for sample in sub:
            rec = self.rec
            if rec is not None:
                rec.on_sample(sample)

    # -- services per trial ----------------------------------------------------------------
    def restart(self, settings: Mapping[str, Mapping[str, object]]) -> Recorder:
        """Stop the per-trial services that run, then start ``settings``' services with them.

        ``settings`` maps a service name to the trial's own settings (after the user's). Returns
        the trial's recorder, in place before the new services start (the world publishes the
        truth of the start at once).
        """
        running = [n for n, p in self.mesh.procs.items() if n not in ("router", *STABLE) and p.running()]
        for n in running:
            self.mesh.procs[n].popen.send_signal(signal.SIGTERM)
        for n in running:
            self.mesh.stop(n, signalled=True)
        for n in running:
            if not self._live.wait_gone(n, 10.0):
                raise ConfigError(f"the {n} service's liveliness token stayed after it stopped")
        self.rec = rec = Recorder(self.prefix, self.robot)
        for n, values in settings.items():
            self.mesh.procs.pop(n, None)
            self.mesh.overrides[n] = [*self.user.get(n, ()), *set_args(values)]
        self.mesh.start(list(settings))
        problem = self.mesh.wait_ready(self._live, ["router", *STABLE, *settings], self.start_timeout)
        if problem:
            tails = {n: self.mesh.tail(n, 5) for n in settings}
            raise ConfigError(f"the trial's services did not start ({problem}): {tails}")
        return rec

    def run_task(self, *, world: Mapping[str, object], part: str, mode: str = "fetch", localizer: str = "localization",
                 fetch: Mapping[str, object] | None = None, gripper: str | None = None,
                 timeout: float = 300.0, label: str = "task") -> TaskRun:
        """One task in a fresh scene.

        Parameters
        ----------
        world : mapping
            The world's scene settings (``room``, ``seed``, ``layout``, ``nlos``, ...); the
            localizer gets the same ones when it is a simulated sensor (``mocap``).
        part : str
        mode : str
            Planner mode (``fetch``, ``navigate``, ``localize``).
        localizer : str
            ``localization`` (RF-Compass) or ``mocap``.
        fetch : mapping, optional
            Further planner thresholds (:class:`~rfcompass.planner.fetch.PlannerSettings`).
        gripper : str, optional
        timeout : float
            Seconds the task may take; then it is cancelled.
        """
        if localizer not in LOCALIZERS:
            raise ConfigError(f"localizer is one of {LOCALIZERS}, got {localizer!r}")
        user_fetch = {}
        for kv in self.user.get("planner", ()):
            k, _, v = kv.partition("=")
            if k == "fetch":
                user_fetch = json.loads(v)
        planner = {"fetch": {**user_fetch, **(fetch or {}), "mode": mode},
                   "requires": [*PLANNER_REQUIRES, localizer]}
        # a simulated sensor of the room must see the world's scene
        scene_keys = {f.name for f in dataclasses.fields(SceneSettings)}
        loc = {k: v for k, v in world.items() if k in scene_keys} if localizer == "mocap" else {}
        rec = self.restart({"world": dict(world), "odometry": {}, localizer: loc, "planner": planner})
        self.tasks += 1
        task_id = f"{label}-{self.tasks}"
        body = {"task_id": task_id, "action": "fetch", "part": part}
        if gripper:
            body["gripper"] = gripper
        before = self.world_status()
        t0 = time.monotonic()
        replies = query(self._session, keys.TASK.key(self.prefix, robot=self.robot), schema="rfc.task", body=body,
                        expect="rfc.task.state", timeout=10.0)
        if not replies or not replies[0].ok:
            why = replies[0].describe() if replies else "no reply"
            raise ConfigError(f"the planner refused task {task_id}: {why}")
        final = self._wait_finished(rec, task_id, timeout)
        reason = final["message"] if final else f"no result within {timeout:.0f} s"
        if final is None:
            query(self._session, keys.TASK.key(self.prefix, robot=self.robot), schema="rfc.task",
                  body={"task_id": task_id, "action": "cancel"}, expect="rfc.task.state", timeout=5.0)
        seconds = time.monotonic() - t0
        costs = robot_costs(before, self.world_status())
        with rec.lock:
            states = [m.body for m in rec.states if m.body["task_id"] == task_id]
            truth = {k: list(v) for k, v in rec.truth.items()}
        obs = [s for s in states if s["event"] == "observation"]
        return TaskRun(task_id, bool(final and final["state"] == "done"), reason, final, obs, states, truth,
                       seconds, rec, costs)

    def world_status(self) -> dict:
        """The world's status extras (its clock, passes, scans, reader path), or {} if it did not answer."""
        return statuses(self._session, self.prefix, service="world", timeout=5.0).get("world/main", {}).get("extra", {})

    @staticmethod
    def _wait_finished(rec: Recorder, task_id: str, timeout: float) -> dict | None:
        deadline = time.monotonic() + timeout

        def finished():
            return next((m.body for m in rec.states
                         if m.body["task_id"] == task_id and m.body["event"] == "finished"), None)

        with rec.cond:
            rec.cond.wait_for(lambda: finished() is not None, timeout=max(0.0, deadline - time.monotonic()))
            return finished()
