"""The fetch task as a state machine: navigate, position the hand, grasp (paper §4.2.B, §6).

Pure logic, no transport: the runner feeds observations and results in and carries the
returned :class:`Action` out. One task::

    task = FetchTask(robot, part, gripper, settings)
    action = task.start()                          # Scan()
    action = task.on_observation(obs)              # after each scan: MoveBase / MoveHand / PlanGrasp / Scan
    action = task.on_motion_done(ok, message)      # after MoveBase / MoveHand: Scan()
    action = task.on_grasp_plan(decision, hand)    # after PlanGrasp: CloseGripper / Scan / MoveBase
    action = task.on_grasp_result(success)         # after CloseGripper: Finish / Scan

Phases
    ``navigating``: move the base D/2 towards φ (and turn to face the part) until the part is
    in reach — the hand tags closer to the part's tags than the base-end tags are (proximity as
    measured, §4.2.B / §6) and the estimated centre within the arm's reach.
    ``positioning``: if the part is nearer the base than ``standoff − backoff_tol`` (navigation
    overshot on an estimate that was too far), back the base off to ``standoff`` first (at most
    ``max_backoffs`` times): the robot's own metal disturbs the tags right at its base, and an arm
    does not grasp at its own footprint. Then put the hand over the estimated part and measure
    again; each hand move adds a new partition of space and the estimate refines. The hand is
    positioned when the hand tags' proximity to the part's tags is under ``positioned_ratio``
    times that of the base tags and the hand target moved less than ``position_tol`` since the
    last hand move.
    ``grasping``: ask the grasp service; ``go`` closes the gripper, ``remeasure`` scans again
    (at most ``max_remeasure`` times, then goes anyway). A failed grasp means the part may have
    been bumped: measure again and retry (§6.3), at most ``max_attempts`` attempts. Scans from
    where the robot stands see the same multipath and give about the same answer, so after
    ``reposition_after`` remeasures in a row, and after a failed grasp, the base first turns in
    place (``reposition_turn``, to either side of the heading it had, at most ``max_repositions``
    times a task): the part is then seen past another part of the robot's body and by passes
    along other lines.

Modes (``PlannerSettings.mode``, for the evaluation of one phase at a time, paper §6)
    ``fetch`` (default): all three phases. ``navigate``: the task ends, successfully, as soon as
    the part is in reach (§6.1). ``localize``: the part is known to be in reach, the task starts
    in ``positioning`` and ends, successfully, where it would ask for a grasp (§6.2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..catalog.model import Gripper, Part, Robot
from ..core.errors import ConfigError, InputError
from ..core.frames import Rigid2, concat


@dataclass(frozen=True)
class PlannerSettings:
    """Thresholds of the fetch task (metres, radians).

    Attributes
    ----------
    max_step : float
        Longest base move, metres (D/2 is capped here).
    min_step : float
        Shortest base move when navigating, metres.
    standoff : float
        Never drive the base centre closer than this to the estimated part centre, metres: where
        the robot stops to position the hand and grasp, clear of its own footprint (0.29 m to the
        front edge) and well inside the arm's reach (docs/sensing.md §5.2 on what it does to the
        sensing).
    backoff_tol : float
        Positioning starts with a base move back to ``standoff`` when the part is nearer than
        ``standoff − backoff_tol``, metres.
    max_backoffs : int
        At most this many such moves in a task.
    face_part : bool
        Turn the base to face the part while moving.
    positioned_ratio : float
        "Hand positioned" when mean hand-tag proximity to the part's tags ≤ this × mean base-tag one.
    position_tol : float
        ... and the hand target moved less than this since the last hand move, metres.
    max_hand_moves : int
        Grasp after this many hand moves even if not positioned.
    reposition_after : int
        Remeasures in a row after which the base turns in place before scanning again; a failed
        grasp turns it too (0: never).
    reposition_turn : float
        How far it turns from the heading it first grasped from, radians (alternately each side).
    max_repositions : int
        Turns at most this many times in a task.
    max_nav_steps, max_scans, max_remeasure, max_attempts : int
        Bounds that make the task end. ``max_attempts`` is 20: a close costs the robots seconds,
        and on the realistic world the grasps from the 11th to the 20th attempt turned 7 of the 17
        fetches that had missed ten times into grasps (tuning and evaluation seeds, 60 scenes: 43
        grasped with 10, 50 with 20; docs/benchmarks.md), at 1–11 min more of robot time for those
        fetches. The ``paper`` profile keeps 10.
    lost_scans : int
        Scans in a row without an estimate before the task gives up (the default policy,
        :class:`~rfcompass.planner.informed.InformedFetch`, explores from elsewhere instead while
        navigating, until its exploration is spent).
    mode : str
        ``fetch`` (navigate, position, grasp), ``navigate`` (end once the part is in reach) or
        ``localize`` (start positioning, end where the grasp would be planned).
    policy : str
        ``informed`` (default: :class:`rfcompass.planner.informed.InformedFetch`, scans chosen for
        the decision at hand) or ``steps`` (this class: the paper's D/2 steps and the same scan
        every time, the ``paper`` profile).
    """

    max_step: float = 1.5
    min_step: float = 0.05
    standoff: float = 0.65
    backoff_tol: float = 0.1
    max_backoffs: int = 2
    face_part: bool = True
    positioned_ratio: float = 0.8
    position_tol: float = 0.02
    max_hand_moves: int = 4
    reposition_after: int = 2
    reposition_turn: float = math.radians(25.0)
    max_repositions: int = 4
    max_nav_steps: int = 20
    max_scans: int = 60
    max_remeasure: int = 3
    max_attempts: int = 20
    lost_scans: int = 4
    mode: str = "fetch"
    policy: str = "informed"

    def __post_init__(self):
        if self.mode not in MODES:
            raise ConfigError(f"planner mode must be one of {MODES}, got {self.mode!r}")
        if self.policy not in POLICIES:
            raise ConfigError(f"planner policy must be one of {POLICIES}, got {self.policy!r}")


MODES = ("fetch", "navigate", "localize")
POLICIES = ("informed", "steps")


# -- actions -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Scan:
    """Ask the reader robot for a scan and wait for the estimate of its sweeps.

    Attributes
    ----------
    plan : dict or None
        The ``rfc.scan.request`` plan (``passes``, ``looks``, ``stand``, ``length``, ``speed``);
        None: the reader's configured scan.
    why : str
        What the scan is for (logged in the task state).
    """

    plan: dict | None = None
    why: str = ""


@dataclass(frozen=True)
class MoveBase:
    """Move the base by ``target`` (displacement in the current base frame); ``why``, when the move
    is not the estimate's (a search, the exploration)."""

    target: Rigid2
    why: str = ""


@dataclass(frozen=True)
class MoveHand:
    """Put the hand at ``target`` (base frame)."""

    target: Rigid2


@dataclass(frozen=True)
class PlanGrasp:
    """Ask the grasp service about this estimate (and, given, the hands where the gripper closed on
    nothing since: ``misses``, base frame, and what the robot sensed of each: ``outcomes``,
    ``contact`` / ``empty`` / ``slipped`` / ``unknown``)."""

    estimate: Estimate
    misses: tuple = ()
    outcomes: tuple = ()


@dataclass(frozen=True)
class CloseGripper:
    """Lower the hand at ``hand`` (base frame) and close the gripper."""

    hand: Rigid2


@dataclass(frozen=True)
class Finish:
    success: bool
    reason: str


Action = Scan | MoveBase | MoveHand | PlanGrasp | CloseGripper | Finish


# -- observations ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Estimate:
    """Part pose in the base frame at the scan, with its covariance."""

    x: float
    y: float
    yaw: float | None
    cov: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))

    @property
    def distance(self) -> float:
        return math.hypot(self.x, self.y)

    @property
    def phi(self) -> float:
        return math.atan2(self.y, self.x)


@dataclass(frozen=True)
class Observation:
    """What one scan gave.

    Attributes
    ----------
    estimate : Estimate or None
        None when localization found no region (or the part's tags were not read).
    proximity : dict[(part_tag, robot_tag), float]
        Measured proximity (smaller = closer) of this sweep.
    hand : Rigid2
        Hand pose in the base frame at the scan.
    one_pass : (x, y), optional
        With no estimate: where one pass alone read the part's tags (base frame, metres;
        ``rfc.estimate`` v2 ``one_pass``) — not a fix, a direction to search in.
    read : bool
        Whether the scan's sweeps read any of the part's tags at all (False: none of its passes did).
    """

    estimate: Estimate | None
    proximity: dict[tuple[str, str], float]
    hand: Rigid2
    one_pass: tuple[float, float] | None = None
    read: bool = True


def role_proximity(proximity: dict[tuple[str, str], float], robot: Robot, role: str) -> float | None:
    """Mean proximity between the part's tags and the robot tags of ``role`` (None if none measured)."""
    ids = set(robot.ids(role))
    vals = [v for (_p, r), v in proximity.items() if r in ids]
    return float(np.mean(vals)) if vals else None


def base_proximity(proximity: dict[tuple[str, str], float], robot: Robot) -> float | None:
    ids = {t.id for t in robot.tags if t.body == "base"}
    vals = [v for (_p, r), v in proximity.items() if r in ids]
    return float(np.mean(vals)) if vals else None


class FetchTask:
    """One "fetch PART" task (see the module doc).

    Attributes
    ----------
    phase : str
        ``navigating``, ``positioning``, ``grasping``, ``done`` or ``failed``.
    step : int
        Scans that produced an observation.
    attempts : int
        Grasp attempts.
    path : float
        Base path commanded so far, metres.
    last : Estimate or None
        Latest estimate.
    """

    def __init__(self, robot: Robot, part: Part, gripper: Gripper, settings: PlannerSettings | None = None):
        self.robot = robot
        self.part = part
        self.gripper = gripper
        self.s = settings or PlannerSettings()
        if not robot.ids("hand") or not robot.ids("base_end"):
            raise InputError(f"robot {robot.name!r} needs tags with roles 'hand' and 'base_end' for the reach test")
        self.phase = "positioning" if self.s.mode == "localize" else "navigating"
        self.step = 0
        self.scans = 0
        self.nav_steps = 0
        self.hand_moves = 0
        self.remeasures = 0
        self.attempts = 0
        self.backoffs = 0
        self.repositions = 0
        self._turned = 0.0
        self.lost = 0
        self.path = 0.0
        self.last: Estimate | None = None
        self.hand = robot.default_hand
        self._last_hand_target: Rigid2 | None = None
        self.reason = ""
        self.pending: Action | None = None

    # -- helpers ---------------------------------------------------------------------------
    def _do(self, action: Action) -> Action:
        self.pending = action
        if isinstance(action, Finish):
            self.phase = "done" if action.success else "failed"
            self.reason = action.reason
        elif isinstance(action, Scan):
            self.scans += 1
            if self.scans > self.s.max_scans:
                return self._do(Finish(False, f"gave up after {self.s.max_scans} scans"))
        return action

    def in_reach(self, obs: Observation) -> bool:
        """§4.2.B: hand tags closer to the part's tags than the base-end tags, and centre within reach."""
        hand = role_proximity(obs.proximity, self.robot, "hand")
        end = role_proximity(obs.proximity, self.robot, "base_end")
        if hand is None or end is None or obs.estimate is None:
            return False
        e = obs.estimate
        mount = self.robot.arm_mount
        return hand < end and math.hypot(e.x - mount[0], e.y - mount[1]) <= self.robot.arm_reach

    def positioned(self, obs: Observation, target: Rigid2) -> bool:
        hand = role_proximity(obs.proximity, self.robot, "hand")
        base = base_proximity(obs.proximity, self.robot)
        close = hand is not None and base is not None and hand <= self.s.positioned_ratio * base
        still = (self._last_hand_target is not None
                 and math.hypot(target.x - self._last_hand_target.x,
                                target.y - self._last_hand_target.y) < self.s.position_tol)
        return close and still

    def hand_target(self, e: Estimate) -> Rigid2:
        """Hand over the estimated centre, clipped to the arm's reach."""
        mx, my = self.robot.arm_mount
        dx, dy = e.x - mx, e.y - my
        r = math.hypot(dx, dy)
        limit = self.robot.arm_reach - 1e-3
        if r > limit:
            dx, dy = dx * limit / r, dy * limit / r
        yaw = 0.0 if e.yaw is None else e.yaw
        from ..grasp.model import hand_yaw_for

        return Rigid2(mx + dx, my + dy, hand_yaw_for(yaw if e.yaw is not None else None, 0.0))

    def distance_to_go(self) -> float | None:
        """Distance from the hand to the estimated part centre, metres."""
        if self.last is None:
            return None
        return math.hypot(self.last.x - self.hand.x, self.last.y - self.hand.y)

    def nav_move(self, e: Estimate) -> Rigid2:
        """D/2 towards φ, capped, never closer than ``standoff``; turns to face the part."""
        d = e.distance / 2.0
        d = min(d, self.s.max_step, max(0.0, e.distance - self.s.standoff))
        d = max(d, self.s.min_step)
        phi = e.phi
        yaw = phi if self.s.face_part else 0.0
        return Rigid2(d * math.cos(phi), d * math.sin(phi), yaw)

    def back_off(self, e: Estimate) -> Rigid2:
        """Straight back (away from the part) until it is ``standoff`` from the base centre, facing it."""
        d = e.distance - self.s.standoff  # negative: backwards
        phi = e.phi
        return Rigid2(d * math.cos(phi), d * math.sin(phi), phi if self.s.face_part else 0.0)

    # -- events ----------------------------------------------------------------------------
    def start(self) -> Action:
        return self._do(Scan())

    def on_observation(self, obs: Observation) -> Action:
        if self.phase in ("done", "failed"):
            return self.pending
        self.hand = obs.hand
        if obs.estimate is None:
            self.lost += 1
            if self.lost >= self.s.lost_scans:
                return self._do(Finish(False, f"no estimate of {self.part.name} in {self.lost} scans in a row"))
            return self._do(Scan())
        self.lost = 0
        self.step += 1
        self.last = e = obs.estimate
        if self.phase == "navigating":
            if self.in_reach(obs):
                if self.s.mode == "navigate":
                    return self._do(Finish(True, f"{self.part.name} in reach after {self.nav_steps} base move(s)"))
                self.phase = "positioning"
            else:
                self.nav_steps += 1
                if self.nav_steps > self.s.max_nav_steps:
                    return self._do(Finish(False, f"part not in reach after {self.s.max_nav_steps} moves"))
                move = self.nav_move(e)
                self.path += math.hypot(move.x, move.y)
                return self._do(MoveBase(move))
        if self.phase == "positioning":
            if (self.s.mode != "localize" and self.backoffs < self.s.max_backoffs
                    and e.distance < self.s.standoff - self.s.backoff_tol):
                self.backoffs += 1
                self.hand_moves = 0
                self._last_hand_target = None
                move = self.back_off(e)
                self.path += math.hypot(move.x, move.y)
                return self._do(MoveBase(move))
            target = self.hand_target(e)
            if self.positioned(obs, target) or self.hand_moves >= self.s.max_hand_moves:
                if self.s.mode == "localize":
                    return self._do(Finish(True, f"localized {self.part.name} after {self.hand_moves} hand move(s)"))
                self.phase = "grasping"
                return self._do(PlanGrasp(e))
            self.hand_moves += 1
            self._last_hand_target = target
            return self._do(MoveHand(target))
        # grasping: a new estimate after remeasure or a failed attempt
        return self._do(PlanGrasp(e))

    def measure_again(self) -> Action:
        """The scan to make when a motion was cut short (the e-stop, say): measure before moving again."""
        return self._do(Scan())

    def on_motion_done(self, ok: bool, message: str = "") -> Action:
        last = self.pending
        if not ok and isinstance(last, MoveBase):
            # blocked (a wall, say): try half the move while it is still a step, then measure again
            t = last.target
            length = math.hypot(t.x, t.y)
            self.path -= length
            if length / 2 >= self.s.min_step:
                self.path += length / 2
                return self._do(MoveBase(Rigid2(t.x / 2, t.y / 2, t.yaw)))
        # done, or a hand target out of reach: measure and plan again
        return self._do(Scan())

    def on_grasp_plan(self, decision: str, hand: Rigid2, probability: float | None = None,
                      evidence: float | None = None) -> Action:
        if decision == "go" or (decision == "remeasure" and self.remeasures >= self.s.max_remeasure):
            self.remeasures = 0
            self.attempts += 1
            return self._do(CloseGripper(hand))
        if decision == "remeasure":
            self.remeasures += 1
            if self.remeasures >= self.s.reposition_after and self._may_turn():
                return self._turn()
            return self._do(Scan())
        if decision == "out_of_reach":
            self.phase = "navigating"
            self.hand_moves = 0
            self._last_hand_target = None
            return self._do(Scan())
        raise InputError(f"unknown grasp decision {decision!r}")

    def on_grasp_result(self, success: bool, closed: bool = True, outcome: str | None = None) -> Action:
        if success:
            return self._do(Finish(True, f"grasped {self.part.name} after {self.attempts} attempt(s)"))
        if self.attempts >= self.s.max_attempts:
            return self._do(Finish(False, f"{self.attempts} grasp attempts failed"))
        # §6.3: the part may have been bumped; measure again and retry — from another heading
        # while turns remain, as the estimate that missed would come again from here
        self.phase = "grasping"
        if self._may_turn():
            return self._turn()
        return self._do(Scan())

    def _may_turn(self) -> bool:
        return self.s.mode == "fetch" and self.s.reposition_after > 0 and self.repositions < self.s.max_repositions

    def _turn(self) -> Action:
        """Turn the base in place to ``±reposition_turn`` from its first heading, the other side each time."""
        self.repositions += 1
        self.remeasures = 0
        target = self.s.reposition_turn * (1.0 if self.repositions % 2 else -1.0)
        turn, self._turned = target - self._turned, target
        return self._do(MoveBase(Rigid2(0.0, 0.0, turn)))

    def after_base_move(self, executed_odom: Rigid2) -> None:
        """Keep the last estimate in the new base frame (for distance_to_go between scans), its
        covariance turned with it (the move's own uncertainty is the localization's to add)."""
        if self.last is not None:
            p = concat(Rigid2(self.last.x, self.last.y, self.last.yaw or 0.0), executed_odom.inverse())
            c, s = math.cos(executed_odom.yaw), math.sin(executed_odom.yaw)
            turn = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # old base axes -> new
            cov = turn @ np.asarray(self.last.cov, float) @ turn.T
            self.last = Estimate(p.x, p.y, self.last.yaw if self.last.yaw is None else p.yaw, cov)
