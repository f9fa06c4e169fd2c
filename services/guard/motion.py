"""The motion guard: what a robot checks before it moves, whoever sent the command.

Pure logic (no Zenoh, no clock of its own): a robot driver — the simulated world, or a real
base and arm driver — asks :meth:`MotionGuard.check` about every ``rfc.cmd`` before executing it,
tells it about the e-stop (:meth:`MotionGuard.estop` / :meth:`MotionGuard.release`) and about
the planner's liveliness token (:meth:`MotionGuard.planner`), and asks :attr:`MotionGuard.may_move`
between the small steps of a motion, so that a motion in progress stops as soon as either says so.

A command is refused, with an ``rfc.error`` code and a sentence, when

- ``not_active_task``: it belongs to another task than the active one, and is not the first
  command (``seq`` 1) of a new task stamped after the last accepted command;
- ``replay``: its ``seq`` is the one already accepted for this task (the same command again);
- ``out_of_sequence``: its ``seq`` is lower than the last accepted one, or its stamp is older
  than its predecessor's;
- ``stale``: it was stamped more than ``max_age`` seconds before the robot's own wall clock (or
  more than ``max_ahead`` after it): a recording played back later;
- ``estop``: the e-stop is engaged (only ``stop`` passes);
- ``no_planner``: no planner holds its liveliness token (the dead man: motion only while a
  planner is there to watch it);
- ``outside_envelope``: a base step longer than ``max_step`` or a turn over ``max_turn``, a
  speed above the limits, a base goal outside the workspace, a hand target beyond reach.

Commands without ``task_id``/``seq`` (``rfc.cmd`` v1) are not from any task and are refused.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

from ..core.errors import ConfigError
from ..core.frames import Rigid2, concat

MOTIONS = ("move_base", "move_hand", "grasp", "release")
CODES = ("estop", "no_planner", "not_active_task", "replay", "out_of_sequence", "stale", "outside_envelope")


@dataclass(frozen=True)
class GuardSettings:
    """The safety envelope and the time window of commands.

    Attributes
    ----------
    max_age : float
        A command stamped longer ago than this by the robot's wall clock is refused, seconds.
    max_ahead : float
        ... and one stamped further than this in the future (clocks of the hosts disagree), seconds.
    max_step : float
        Longest base displacement of one command, metres.
    max_turn : float
        Largest base turn of one command, radians.
    max_speed, max_turn_speed, max_hand_speed : float
        Base m/s, base rad/s, hand m/s: a command asking for more is refused; the robot's own
        speeds must stay within them (checked by :meth:`MotionGuard.check_speeds`).
    workspace : tuple of 4 float
        ``(x_min, y_min, x_max, y_max)`` the base centre must stay inside, in the odometry frame
        (where the base started), metres; empty: a disc of ``workspace_radius``.
    workspace_radius : float
        Metres from where the base started (when ``workspace`` is empty).
    hand_margin : float
        The hand target must lie within the arm's reach minus this, metres.
    """

    max_age: float = 2.0
    max_ahead: float = 2.0
    max_step: float = 2.0
    max_turn: float = math.pi
    max_speed: float = 0.5
    max_turn_speed: float = 1.0
    max_hand_speed: float = 0.3
    workspace: tuple[float, ...] = ()
    workspace_radius: float = 10.0
    hand_margin: float = 0.0

    def __post_init__(self):
        for name in ("max_age", "max_ahead", "max_step", "max_turn", "max_speed", "max_turn_speed",
                     "max_hand_speed", "workspace_radius"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ConfigError(f"guard {name} must be a positive number, got {v!r}")
        if self.workspace and (len(self.workspace) != 4 or not (self.workspace[0] < self.workspace[2]
                                                                and self.workspace[1] < self.workspace[3])):
            raise ConfigError(f"guard workspace is (x_min, y_min, x_max, y_max) with min < max, got {self.workspace}")
        if not (isinstance(self.hand_margin, int | float) and self.hand_margin >= 0):
            raise ConfigError(f"guard hand_margin must be >= 0, got {self.hand_margin!r}")


@dataclass(frozen=True)
class Verdict:
    """What the guard says about one command: ``code`` None when it may run."""

    code: str | None = None
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.code is None


OK = Verdict()


@dataclass
class MotionGuard:
    """The guard's state: the active task's sequence, the e-stop, the dead man, the counts.

    Parameters
    ----------
    settings : GuardSettings
    arm_mount : tuple of 2 float
        Shoulder in the base frame, metres.
    reach : float
        Arm reach from the shoulder, metres.
    """

    settings: GuardSettings
    arm_mount: tuple[float, float] = (0.15, 0.0)
    reach: float = 0.655
    task_id: str | None = None
    last_seq: int = 0
    last_stamp_ns: int = 0
    estopped: bool = False
    estop_reason: str = ""
    planners: int = 0
    counts: Counter = field(default_factory=Counter)

    # -- state the driver reports ------------------------------------------------------------
    def estop(self, reason: str = "") -> bool:
        """Engage the e-stop; True when it was not engaged yet."""
        was = self.estopped
        self.estopped, self.estop_reason = True, reason
        return not was

    def release(self) -> bool:
        """Release the e-stop; True when it was engaged."""
        was = self.estopped
        self.estopped, self.estop_reason = False, ""
        return was

    def planner(self, alive: int) -> None:
        """How many planner tokens are alive now."""
        self.planners = max(0, int(alive))

    @property
    def may_move(self) -> bool:
        """Whether a motion may go on (between its steps)."""
        return not self.estopped and self.planners > 0

    def stop_code(self) -> Verdict:
        """Why motion must stop now (``OK`` when it may go on)."""
        if self.estopped:
            return Verdict("estop", f"the e-stop is engaged{': ' + self.estop_reason if self.estop_reason else ''}")
        if self.planners <= 0:
            return Verdict("no_planner", "no planner holds its liveliness token (dead man): no motion without one")
        return OK

    def check_speeds(self, speed: float, turn_speed: float, hand_speed: float) -> None:
        """Raise :class:`ConfigError` when the robot's own speeds exceed the envelope."""
        s = self.settings
        for name, v, most in (("speed", speed, s.max_speed), ("turn speed", turn_speed, s.max_turn_speed),
                              ("hand speed", hand_speed, s.max_hand_speed)):
            if v > most + 1e-12:
                raise ConfigError(f"the robot's {name} {v:g} exceeds the guard's limit {most:g}")

    # -- the check -------------------------------------------------------------------------
    def check(self, cmd: dict, stamp_ns: int, now_ns: int, base2odom: Rigid2) -> Verdict:
        """May this command run? Counts the verdict.

        The sequence and the time are checked first: a command that passes them is the task's
        latest (a copy of it is a replay), even if the e-stop, the dead man or the envelope then
        refuse it — except that a new task's first command takes over from the active task only
        when it is inside the envelope. ``stop`` always passes.

        Parameters
        ----------
        cmd : dict
            The ``rfc.cmd`` body (``action``, ``target``, ``task_id``, ``seq``, speeds).
        stamp_ns : int
            The command's stamp, ns since the epoch.
        now_ns : int
            The robot's own wall clock, ns since the epoch.
        base2odom : Rigid2
            Where the robot believes its base is (odometry frame), for the workspace bounds.
        """
        v = OK if cmd["action"] == "stop" else self._verdict(cmd, stamp_ns, now_ns, base2odom)
        self.counts[v.code or "accepted"] += 1
        return v

    def _verdict(self, cmd: dict, stamp_ns: int, now_ns: int, base2odom: Rigid2) -> Verdict:
        v = self._sequence(cmd, stamp_ns, now_ns)
        if not v.ok:
            return v
        envelope = self._envelope(cmd, base2odom)
        if envelope.ok or cmd["task_id"] == self.task_id:
            # a new task takes over only with a command the robot could carry out
            self.task_id, self.last_seq, self.last_stamp_ns = cmd["task_id"], cmd["seq"], stamp_ns
        stop = self.stop_code()
        return stop if not stop.ok else envelope

    def _sequence(self, cmd: dict, stamp_ns: int, now_ns: int) -> Verdict:
        task, seq = cmd.get("task_id"), cmd.get("seq")
        if task is None or seq is None:
            return Verdict("not_active_task", "a command without task_id and seq (rfc.cmd v1) is not from any task")
        if task != self.task_id:
            if seq != 1 or stamp_ns <= self.last_stamp_ns:
                return Verdict("not_active_task", f"command {seq} of task {task!r}; the active task is "
                                                  f"{self.task_id!r} (a new task starts with seq 1)")
        elif seq == self.last_seq:
            return Verdict("replay", f"command {seq} of task {task!r} was already received")
        elif seq < self.last_seq:
            return Verdict("out_of_sequence", f"command {seq} of task {task!r} comes after {self.last_seq}")
        elif stamp_ns < self.last_stamp_ns:
            return Verdict("out_of_sequence", f"command {seq} of task {task!r} is stamped "
                                              f"{(self.last_stamp_ns - stamp_ns) / 1e9:.3f} s before its predecessor")
        age = (now_ns - stamp_ns) / 1e9
        if age > self.settings.max_age:
            return Verdict("stale", f"command stamped {age:.2f} s ago (more than {self.settings.max_age:g} s): "
                                    "refused as a replay")
        if -age > self.settings.max_ahead:
            return Verdict("stale", f"command stamped {-age:.2f} s in the future (more than "
                                    f"{self.settings.max_ahead:g} s): are the hosts' clocks synchronised?")
        return OK

    def _envelope(self, cmd: dict, base2odom: Rigid2) -> Verdict:
        s = self.settings
        action = cmd["action"]
        speed, turn_speed = cmd.get("speed"), cmd.get("turn_speed")
        if action == "release":
            return OK
        t = cmd.get("target")
        if t is None:
            return Verdict("outside_envelope", f"{action} needs a target")
        if action == "move_base":
            d = math.hypot(t["x"], t["y"])
            if d > s.max_step:
                return Verdict("outside_envelope", f"a base step of {d:.2f} m is longer than {s.max_step:g} m")
            if abs(t["yaw"]) > s.max_turn:
                return Verdict("outside_envelope", f"a turn of {t['yaw']:.2f} rad is more than {s.max_turn:g} rad")
            if speed is not None and speed > s.max_speed:
                return Verdict("outside_envelope", f"base speed {speed:g} m/s is over {s.max_speed:g} m/s")
            if turn_speed is not None and turn_speed > s.max_turn_speed:
                return Verdict("outside_envelope",
                               f"turn speed {turn_speed:g} rad/s is over {s.max_turn_speed:g} rad/s")
            goal = concat(Rigid2(t["x"], t["y"], t["yaw"]), base2odom)
            if s.workspace:
                x0, y0, x1, y1 = s.workspace
                inside = x0 <= goal.x <= x1 and y0 <= goal.y <= y1
            else:
                inside = math.hypot(goal.x, goal.y) <= s.workspace_radius
            if not inside:
                return Verdict("outside_envelope", f"the base would end at ({goal.x:.2f}, {goal.y:.2f}) m (odometry "
                                                   "frame), outside the workspace")
            return OK
        # move_hand, grasp: a hand pose in the base frame
        if speed is not None and speed > s.max_hand_speed:
            return Verdict("outside_envelope", f"hand speed {speed:g} m/s is over {s.max_hand_speed:g} m/s")
        r = math.hypot(t["x"] - self.arm_mount[0], t["y"] - self.arm_mount[1])
        if r > self.reach - s.hand_margin + 1e-9:
            return Verdict("outside_envelope", f"the hand target is {r:.3f} m from the shoulder, beyond the reach of "
                                               f"{self.reach - s.hand_margin:.3f} m")
        return OK

    def status(self) -> dict:
        """Counts and state, for the driver's status."""
        return {"accepted": self.counts["accepted"], "refused": {c: self.counts[c] for c in CODES if self.counts[c]},
                "task_id": self.task_id, "last_seq": self.last_seq, "estop": self.estopped,
                "planners": self.planners}
