"""The default fetch policy: measure what the next decision needs, and no more.

A scan costs the reader robot 10–100 s; a grasp that misses costs more. The paper's policy
(:class:`rfcompass.planner.fetch.FetchTask`) scans the same way at every step and moves D/2 at a
time. :class:`InformedFetch` keeps the same phases and events but chooses by what each decision
depends on, using the estimate's uncertainty (the localization's task-long fusion):

navigating — the decision is where to drive. A **coarse scan** (few, fast passes) gives the
    direction and distance. The base then drives straight to the stand-off from the part
    (``standoff``), less ``nav_sigmas`` times the distance's uncertainty so that it never
    overshoots — but at least half the way (the paper's D/2: a far scan's σ is tens of
    centimetres, and stopping 2 σ short crept), capped at ``max_step``, turning to face it. When
    the estimate, carried through the move by the odometry, puts the part within the arm's reach
    (its centre ``reach_sigmas`` standard deviations inside), the task positions the hand
    **without scanning first** (the ``navigate`` mode ends there, as it does when a scan finds the
    part in reach); otherwise it scans coarsely again. An estimate whose centre is within reach
    but too uncertain to be sure of it, with no move left to make (the stand-off less
    ``nav_sigmas`` σ at most ``min_step`` away),
    counts as in reach too — after the base has driven the rest of the way to the stand-off at once,
    without a scan, when that is more than ``position_tol`` (stopping short left the part at the
    edge of the arm's reach, outside it as often as in) —: the fine scans from here shrink its
    uncertainty, base steps would not —
    but when its σ towards the arm's mount exceeds ``settle_sigma``, a coarse scan round all four
    sides checks it first, once per spot (a scan from afar that mistook a reflection for the part
    leaves such an estimate metres off, and the hand would go over nothing).
    A move the base cannot make (halved down to ``min_step``: a wall, the room's edge) says the
    estimate is wrong: the next coarse scan goes round all four sides, as after a coarse scan that
    placed nothing. **A search**: when a scan round all four sides places nothing but one pass
    alone read the part (the scan's ``one_pass``, ``rfc.estimate`` v2: where on that pass it was
    read, a bearing without a range), the part lies beyond where the passes cross; the base drives
    ``search_step`` towards it and scans round four sides again, at most ``max_searches`` times.
    **Exploring**: when such a scan read none of the part's tags at all and no scan has placed it
    yet (beyond every pass's reading range, no direction known) — or the last estimate put it
    within ``ghost_range`` of where the base now stands, a ghost that a scan from afar took for the
    part, which is then dropped —, the base drives to the next point
    of rings round where the fetch started (four ``explore`` m out, eight twice as far, ... at most
    ``max_explores``) and scans from there. So it does after ``lost_scans`` scans in a row that
    placed nothing, whatever their passes read and wherever the last estimate was (it is dropped:
    none of them confirmed it); the task gives up only once the exploration is spent.
positioning — the hand goes over the estimate: that is where the grasp will be made, and the hand's
    own tags then sit next to the part's, where the partitions are finest (§4.2.B). Then the
    grasp service is asked. Two fine scans in a row that place nothing say the part is not where
    the hand was put, or that the gripper sits on one of its tags (in contact with the metal a tag
    is detuned past reading): the hand goes back to its rest pose and the task navigates again, from
    a coarse scan on all four sides.
grasping — the grasp service answers ``go`` when the chance that the grasp holds reaches its
    threshold; then the gripper closes at once: **no scan once the margin is met**. Otherwise a
    **fine scan** (more, slower passes round the robot; each repeat from the same spot turns its
    passes by ``fine_turn`` so that they see other multipath), and the hand follows the estimate if
    it moved by more than ``position_tol``. **A scan that no longer shrinks the uncertainty** (its
    centre's σ by less than ``min_shrink``) says the next one from here would not either: repeats
    from one spot share the robot's multipath, so the gripper closes then rather than after
    ``max_fine`` scans — unless the estimate has no orientation (one part tag placed): a close would
    guess the part's turn, so while turns remain the base turns in place instead (as after a miss)
    and the fine scans start again, from a heading where the other tag may be read. **A grasp that
    missed is evidence**: the part is not where that close would
    have held it. Every grasp plan carries the task's misses (carried through base moves by the
    odometry) and the grasp service answers with the likeliest close given the estimate *and*
    them (across the part, :func:`rfcompass.grasp.model.search_hand`) and its chance. While that
    chance is at least ``search_p``, the gripper closes there at once (a close costs the robots
    a few seconds, a fine scan ~50 s), at most ``max_search`` times in a row; then — or when the
    chance is lower — the base turns in place (``reposition_turn``, to either side, at most
    ``max_repositions`` times), so that the next fine scans see the part through other multipath
    and count as another viewpoint in the fusion, and the task scans and tries again. **A close
    beyond the reach**: when the grasp service's likeliest close after misses lies beyond the arm's
    reach while the estimate is within it (``out_of_reach``: the part at the edge of the reach, the
    estimate short of it), the base moves, without turning, so that that hand lies where the
    stand-off puts a part, and the close is planned again at once (at most ``max_reach_moves``
    times; then such a close is made at the edge of the reach).

The scans are described as ``rfc.scan.request`` plans (:attr:`InformedSettings.coarse` /
``fine``); the planner's robot time is what they cost, so both are settings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..catalog.model import Gripper, Part, Robot
from ..core.frames import Rigid2, concat
from ..grasp.model import OUTCOMES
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


def _coarse() -> dict:
    return {"passes": 2, "length": 2.0, "stand": 1.2, "speed": 0.5}


def _fine() -> dict:
    return {"passes": 4, "length": 2.0, "stand": 1.2, "speed": 0.25}


@dataclass(frozen=True)
class InformedSettings:
    """What :class:`InformedFetch` adds to :class:`~rfcompass.planner.fetch.PlannerSettings`.

    Attributes
    ----------
    coarse, fine : dict
        Scan plans (``rfc.scan.request`` ``plan``) while navigating and for the grasp.
    nav_sigmas : float
        A navigation move stops this many standard deviations of the distance short of the stand-off.
    reach_sigmas : float
        The part is in reach when its centre lies this many standard deviations inside the arm's reach.
    settle_sigma : float
        An estimate whose centre is within reach with no move left (:meth:`InformedFetch.settled`)
        but whose σ towards the arm's mount exceeds this (m) is checked first by a coarse scan
        round all four sides from where the base stands, once per spot: an estimate that uncertain
        may be metres off (a scan from afar that mistook a reflection for the part), and the hand
        would be put over nothing. (``inf``: never checked.)
    fine_turn : float
        Each fine scan from the same spot turns its look directions by this much, radians.
    max_fine : int
        Fine scans per grasp attempt before closing anyway.
    max_fine_after_miss : int or None
        The same once a grasp has missed (None: ``max_fine``). A fetch with misses is searching
        across the part with the misses as evidence, which a close tests in seconds where a fine
        scan takes ~50 s. 1 kept every grasp of the tuning seeds (LOS) and took 4 min off the robot
        time's p90, but grasped 11 of 18 evaluation scenes against 14 (docs/benchmarks.md): not
        the default.
    min_shrink : float
        A fine scan that shrinks the σ of the estimate's centre by less than this share is the
        last of the attempt: the gripper closes (0 keeps scanning up to ``max_fine``).
    turn_after_miss : bool
        After a missed grasp, turn the base in place (the paper policy's ``reposition_turn``, at most
        ``max_repositions`` times) before measuring again.
    search_p : float
        After a miss, close again without a scan where the grasp service's plan (given the misses)
        holds with at least this chance (1 never does: every miss is followed by a scan). 0.1: the
        chances the grasp service gives on its error mix (``error_mix``) are lower than on the
        covariance as it comes, and at 0.2 the planner scanned where it used to close (tuning seeds,
        docs/benchmarks.md "2026-12-18, the grasp's error mix").
    max_search : int
        Closes in a row after misses without a scan between.
    min_evidence : float
        ... and only while the misses leave at least this share of the estimate's weight (the grasp
        service's ``evidence``, ``rfc.grasp`` v3: the chance under the estimate's error model of
        closing on nothing where and as the robot did). Misses round an estimate that is off by more
        than its covariance says leave little of it, and closes without a new scan then seldom hold;
        below this the base turns and scans instead (0: the evidence is not looked at; a grasp
        service that does not send it counts as agreeing).
    max_searches : int
        Search moves in a fetch: a scan round all four sides that placed nothing, after one pass
        alone read the part (its ``one_pass``), drives the base towards where it was read (0: never).
    search_step : float
        A search move's length, metres: one pass hardly tells the range, and the part it read alone
        is mostly beyond it.
    explore : float
        When a scan round all four sides read none of the part's tags (no pass came within their
        reading range), the base drives to the next point of rings round where the fetch started
        and scans again (:func:`explore_points`): four points this far out (ahead, left, behind,
        right of its first heading), then eight twice as far, and so on, metres (0: never).
    max_explores : int
        Points of the exploration in a fetch (12: the first two rings).
    ghost_range : float
        A scan round all four sides that read none of the part's tags says that an estimate which put
        the part within this distance of the base (m) was wrong — a ghost of a reflection, placed by a
        scan from afar: it is dropped and the fetch explores round its start as if no scan had placed
        the part (0: never; an estimate kept drives the lost scans to the end of the task).
    max_reach_moves : int
        Base moves in a fetch towards a close that the grasp service, after misses, put beyond the
        arm's reach (``out_of_reach`` with the estimate's centre within it): the base moves so that
        that hand lies where the stand-off puts a part, and the close is planned again at once,
        without a scan. Once they are spent, such a close is made at the edge of the reach (0:
        never move; always so).
    """

    coarse: dict = field(default_factory=_coarse)
    fine: dict = field(default_factory=_fine)
    nav_sigmas: float = 2.0
    reach_sigmas: float = 2.0
    settle_sigma: float = 0.15
    fine_turn: float = math.radians(45.0)
    max_fine: int = 4
    max_fine_after_miss: int | None = None
    min_shrink: float = 0.1
    turn_after_miss: bool = True
    search_p: float = 0.1
    max_search: int = 3
    min_evidence: float = 0.0
    max_searches: int = 3
    search_step: float = 1.5
    explore: float = 2.5
    max_explores: int = 12
    ghost_range: float = 2.0
    max_reach_moves: int = 2

    def __post_init__(self):
        from ..core.errors import ConfigError

        for name in ("max_searches", "max_explores", "max_fine", "max_search", "max_fine_after_miss",
                     "max_reach_moves"):
            v = getattr(self, name)
            if v is None and name == "max_fine_after_miss":
                continue
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ConfigError(f"informed.{name} is a count (an integer >= 0), got {v!r}")
        if not (isinstance(self.search_step, int | float) and math.isfinite(self.search_step) and self.search_step > 0):
            raise ConfigError(f"informed.search_step is a length in metres > 0, got {self.search_step!r}")
        if not (isinstance(self.settle_sigma, int | float) and self.settle_sigma > 0):
            raise ConfigError(f"informed.settle_sigma is a length in metres > 0, got {self.settle_sigma!r}")
        if not (isinstance(self.min_evidence, int | float) and 0.0 <= self.min_evidence <= 1.0):
            raise ConfigError(f"informed.min_evidence is a share in [0, 1], got {self.min_evidence!r}")
        if not (isinstance(self.explore, int | float) and math.isfinite(self.explore) and self.explore >= 0):
            raise ConfigError(f"informed.explore is a length in metres >= 0 (0: no exploration), got {self.explore!r}")
        if not (isinstance(self.ghost_range, int | float) and math.isfinite(self.ghost_range)
                and self.ghost_range >= 0):
            raise ConfigError(f"informed.ghost_range is a length in metres >= 0 (0: never), got {self.ghost_range!r}")


def explore_points(spacing: float, count: int) -> list[tuple[float, float]]:
    """The first ``count`` points of the exploration round a start, as (distance, bearing): ring
    ``n`` (1, 2, ...) holds ``4 n`` points ``n · spacing`` out, evenly round, visited
    counter-clockwise; ring 1 starts straight ahead, each later ring half a step on from the last
    point of the one before (points of one ring then lie between those of the next)."""
    out: list[tuple[float, float]] = []
    n, a = 1, 0.0
    while len(out) < count:
        step = 2 * math.pi / (4 * n)
        for j in range(4 * n):
            if len(out) == count:
                break
            out.append((n * spacing, math.remainder(a + j * step, 2 * math.pi)))
        a += (4 * n - 1) * step + 0.5 * 2 * math.pi / (4 * (n + 1))
        n += 1
    return out


def centre_sigma(e: Estimate) -> float:
    """Root of the trace of the estimate's centre covariance, m."""
    return math.sqrt(max(0.0, float(np.trace(np.asarray(e.cov)[:2, :2]))))


def sigma_along(e: Estimate, direction: float) -> float:
    """Standard deviation of the estimate's centre along ``direction`` (radians, base frame)."""
    u = np.array([math.cos(direction), math.sin(direction)])
    return math.sqrt(max(0.0, float(u @ np.asarray(e.cov)[:2, :2] @ u)))


class InformedFetch(FetchTask):
    """The fetch task with the scans chosen for the decision at hand (see the module doc)."""

    def __init__(self, robot: Robot, part: Part, gripper: Gripper, settings: PlannerSettings | None = None,
                 informed: InformedSettings | None = None):
        super().__init__(robot, part, gripper, settings)
        self.i = informed or InformedSettings()
        self.fine_scans = 0  # fine scans since the last base move or grasp attempt
        self.fine_round = 0  # fine scans from the current spot (turns the passes)
        self.planned_sigma: float | None = None  # centre σ at the attempt's last grasp plan
        self.stalls = 0  # attempts closed because a scan no longer shrank the uncertainty
        self.blind_turns = 0  # turns instead of a close with the part's orientation unknown
        self.misses: list[Rigid2] = []  # hands (base frame, carried) where the gripper closed on nothing
        self.outcomes: list[str] = []  # what the robot sensed of each of them (contact, empty, slipped, unknown)
        self.closing: Rigid2 | None = None  # the hand of the close under way
        self.searching = False  # the grasp plan asked for is the one after a miss
        self.searches = 0  # closes after misses since the last scan
        self.all_round: str | None = None  # why the next coarse scan goes round all four sides
        self.parking = False  # the hand goes back to rest before a coarse scan (fine scans placed nothing)
        self.focus: Rigid2 | None = None  # where one pass alone read the part since the last search (base frame)
        self.search_moves = 0  # moves towards such a focus
        self.origin = Rigid2.identity()  # where the fetch started (base frame, carried through moves)
        self.goal: Rigid2 | None = None  # the exploration's point still to reach (base frame, carried)
        self.explored = 0  # points of the exploration visited
        self.checked = False  # a settled but uncertain estimate was checked by a scan from this spot
        self.approached = False  # the last estimate's remaining way to the stand-off was driven
        self.reach_moves = 0  # base moves towards a close beyond the arm's reach
        self.reaching = False  # the base move under way is one of them
        self.reached = False  # the plan asked for is the first after one of them

    # -- scans -----------------------------------------------------------------------------
    def coarse_scan(self) -> Action:
        plan = dict(self.i.coarse)
        if self.lost or self.all_round:
            # the last scan placed no part tag (too few passes crossing at it, or too weak), or the
            # base could not drive where it put the part: the next one goes round all four sides
            why = "the last scan placed no part tag" if self.lost else self.all_round
            self.all_round = None
            plan["passes"] = max(int(plan.get("passes", 2)), 4)
            return self._do(Scan(plan, f"coarse, four sides: {why}"))
        return self._do(Scan(plan, "coarse: where to drive"))

    def went_round(self) -> bool:
        """Whether the scan just observed was a coarse one round all four sides (so is every coarse
        scan of a ``coarse`` plan with four passes)."""
        return (self.phase == "navigating" and isinstance(self.pending, Scan)
                and int((self.pending.plan or {}).get("passes", 0)) >= 4)

    def fine_scan(self) -> Action:
        plan = dict(self.i.fine)
        n = int(plan.get("passes", 4))
        turn = self.i.fine_turn * self.fine_round
        # the square round the robot, starting beside it, turned on every repeat from here
        plan["looks"] = [math.remainder(0.5 * math.pi + turn + k * 2 * math.pi / n, 2 * math.pi) for k in range(n)]
        plan.pop("passes", None)
        self.searches = 0
        self.fine_round += 1
        self.fine_scans += 1
        return self._do(Scan(plan, "fine: for the grasp"))

    # -- geometry --------------------------------------------------------------------------
    def too_close(self, e: Estimate) -> bool:
        """Nearer the base than the stand-off allows, with a back-off left to fix it."""
        return e.distance < self.s.standoff - self.s.backoff_tol and self.backoffs < self.s.max_backoffs

    def reachable(self, e: Estimate) -> bool:
        """The centre lies ``reach_sigmas`` standard deviations inside the arm's reach (and not too close)."""
        return (self.from_mount(e) + self.i.reach_sigmas * self.sigma_to_mount(e) <= self.robot.arm_reach
                and not self.too_close(e))

    def sigma_to_mount(self, e: Estimate) -> float:
        """Standard deviation of the estimated centre along the line from the arm's mount to it, m."""
        mx, my = self.robot.arm_mount
        return sigma_along(e, math.atan2(e.y - my, e.x - mx))

    def settled(self, e: Estimate) -> bool:
        """The centre lies within the arm's reach (no margin) and the estimate does not ask for a move:
        :meth:`nav_gap` is at most the smallest step. Its uncertainty is what keeps it from
        :meth:`reachable`, and only a scan with the hand near the part shrinks that; stepping the
        base would not (it crept ``min_step`` at a time to ``max_nav_steps``)."""
        return (self.from_mount(e) <= self.robot.arm_reach and self.nav_gap(e) <= self.s.min_step
                and not self.too_close(e))

    def arrived(self, e: Estimate) -> Action | None:
        """What ends navigating here, or None (drive on): the hand goes over the part (or, in the
        navigate mode, the task ends) if :meth:`reachable`, or :meth:`settled` with its σ towards the
        mount at most ``settle_sigma`` or already checked from this spot; a settled but more uncertain
        estimate is checked first by a coarse scan round all four sides."""
        if self.reachable(e):
            return self._reached(e)
        if not self.settled(e):
            return None
        gap = e.distance - self.s.standoff
        if gap > self.s.position_tol and not self.approached:
            # no step left by nav_gap's measure (half the way, or stopping 2 σ short), but the stand-off
            # is still ahead: drive the rest of the way at once, no scan (the odometry carries the
            # estimate); stopping here left the part at the edge of the arm's reach, where the
            # estimate's few centimetres put it outside as often as in
            self.approached = True
            self.nav_steps += 1
            self.path += gap
            yaw = e.phi if self.s.face_part else 0.0
            return self._do(MoveBase(Rigid2(gap * math.cos(e.phi), gap * math.sin(e.phi), yaw),
                                     f"the last {gap * 100:.0f} cm to the stand-off"))
        if self.checked or self.sigma_to_mount(e) <= self.i.settle_sigma:
            return self._reached(e)
        self.checked = True
        self.all_round = f"in reach by its centre, but σ {self.sigma_to_mount(e):.2f} m: checked from here first"
        return self.coarse_scan()

    def from_mount(self, e: Estimate) -> float:
        """Distance of the estimated centre from the arm's mount, m."""
        mx, my = self.robot.arm_mount
        return math.hypot(e.x - mx, e.y - my)

    def nav_gap(self, e: Estimate) -> float:
        """How far the base should drive: to the stand-off, short by ``nav_sigmas`` σ of the distance
        but at least half the way there (the paper's D/2), m. A scan from afar places the part with
        a σ of tens of centimetres (the lever arm's share): stopping 2 σ short would creep
        ``min_step`` at a time, a coarse scan each."""
        gap = e.distance - self.s.standoff
        return max(0.5 * gap, gap - self.i.nav_sigmas * sigma_along(e, e.phi))

    def nav_move(self, e: Estimate) -> Rigid2:
        """Straight towards the stand-off by :meth:`nav_gap`, between ``min_step`` and ``max_step``; facing the part."""
        d = min(self.s.max_step, max(self.s.min_step, self.nav_gap(e)))
        yaw = e.phi if self.s.face_part else 0.0
        return Rigid2(d * math.cos(e.phi), d * math.sin(e.phi), yaw)

    # -- events ----------------------------------------------------------------------------
    def start(self) -> Action:
        return self.coarse_scan()

    def on_observation(self, obs: Observation) -> Action:
        if self.phase in ("done", "failed"):
            return self.pending
        self.hand = obs.hand
        if obs.estimate is None:
            self.lost += 1
            if obs.one_pass is not None:
                self.focus = Rigid2(obs.one_pass[0], obs.one_pass[1], 0.0)
            if self.went_round():
                if self.focus is not None and self.search_moves < self.i.max_searches:
                    # all four sides from here placed nothing, but one pass read the part: it is
                    # beyond what these scans cross at; drive towards where that pass read it
                    return self._search()
                why = "no pass read the part"
                if (not obs.read and self.last is not None
                        and math.hypot(self.last.x, self.last.y) <= self.i.ghost_range):
                    # no pass round here read the part, yet the last estimate put it right here: that
                    # estimate was a ghost (a reflection placed by a scan from afar); forget it
                    why += f", though the last estimate put it {math.hypot(self.last.x, self.last.y):.1f} m away"
                    self.last = None
                if not obs.read and self.i.explore > 0 and self.explored < self.i.max_explores and self.last is None:
                    # no pass round here read the part at all, nor has any scan placed it (or only
                    # a ghost): it is beyond their reading range, in no known direction; look from the
                    # next point round the start
                    return self._explore(why)
            if self.lost >= self.s.lost_scans:
                if self.phase == "navigating" and self.i.explore > 0 and self.explored < self.i.max_explores:
                    # this spot places nothing, whatever its passes read (a reflection placed from
                    # afar, or a part beyond where these passes cross): look from the next point
                    # round the start rather than give up; what the last estimate said was not
                    # confirmed by any of these scans and is dropped
                    why = f"{self.lost} scans in a row here placed nothing"
                    if self.last is not None:
                        why += f", though the last estimate put it {math.hypot(self.last.x, self.last.y):.1f} m away"
                    self.last, self.focus = None, None
                    return self._explore(why)
                return self._do(Finish(False, f"no estimate of {self.part.name} in {self.lost} scans in a row"))
            if self.phase != "navigating" and self.lost >= 2:
                # two fine scans with the hand where the estimate is placed nothing: the part is not
                # there, or the gripper sits on one of its tags (a tag in contact with metal is
                # detuned past reading); the hand goes back to its rest pose, and the part is
                # looked for from here all round
                self.phase = "navigating"
                home = self.robot.default_hand
                if math.hypot(self.hand.x - home.x, self.hand.y - home.y) > self.s.position_tol:
                    self.parking = True
                    self.lost = 0  # the tags the gripper covered can be read again: count afresh
                    self.all_round = "fine scans placed nothing; the hand is back at rest"
                    return self._do(MoveHand(home))
            return self.coarse_scan() if self.phase == "navigating" else self.fine_scan()
        self.lost = 0
        self.step += 1
        self.approached = False
        self.last = e = obs.estimate
        if self.phase == "navigating":
            return self._navigate(e)
        return self._position(e)

    def _navigate(self, e: Estimate) -> Action:
        if self.too_close(e):
            self.backoffs += 1
            move = self.back_off(e)
            self.path += math.hypot(move.x, move.y)
            return self._do(MoveBase(move))
        done = self.arrived(e)
        if done is not None:
            return done
        self.nav_steps += 1
        if self.nav_steps > self.s.max_nav_steps:
            return self._do(Finish(False, f"part not in reach after {self.s.max_nav_steps} moves"))
        move = self.nav_move(e)
        self.path += math.hypot(move.x, move.y)
        return self._do(MoveBase(move))

    def _search(self) -> Action:
        """``search_step`` towards where one pass alone read the part, facing it; the next scan goes
        round all four sides."""
        f, self.focus = self.focus, None
        bearing, r = math.atan2(f.y, f.x), math.hypot(f.x, f.y)
        d = min(self.i.search_step, self.s.max_step)
        self.search_moves += 1
        self.lost = 0  # a new place to look from
        self.all_round = (f"searching ({self.search_moves} of {self.i.max_searches}): one pass read the part "
                          f"{r:.1f} m away at {math.degrees(bearing):.0f}°")
        self.path += d
        return self._do(MoveBase(Rigid2(d * math.cos(bearing), d * math.sin(bearing),
                                        bearing if self.s.face_part else 0.0), self.all_round))

    def _explore(self, why: str = "no pass read the part") -> Action:
        """To the next point of the rings round the start (``explore``), facing away from the start;
        the next scan goes round all four sides."""
        r, a = explore_points(self.i.explore, self.explored + 1)[-1]
        self.explored += 1
        self.goal = concat(Rigid2(r * math.cos(a), r * math.sin(a), a), self.origin)
        self.lost = 0
        self.all_round = (f"exploring ({self.explored} of {self.i.max_explores}): {why}; "
                          f"{r:g} m from the start at {math.degrees(a):.0f}° of its heading")
        return self._leg()

    def _leg(self) -> Action:
        """The next straight leg towards :attr:`goal`, ``max_step`` at most (the robot's guard refuses
        longer steps), facing along it; the last one ends the goal."""
        g = self.goal
        d = math.hypot(g.x, g.y)
        step = min(d, self.s.max_step)
        if step >= d - 1e-9:
            self.goal = None
        b = math.atan2(g.y, g.x)
        self.path += step
        return self._do(MoveBase(Rigid2(step * math.cos(b), step * math.sin(b), b if self.s.face_part else 0.0),
                                 self.all_round or ""))

    def _reached(self, e: Estimate) -> Action:
        """The part is in reach: the ``navigate`` mode ends here (§6.1), a fetch positions the hand."""
        if self.s.mode == "navigate":
            return self._do(Finish(True, f"{self.part.name} in reach after {self.nav_steps} base move(s)"))
        self.phase = "positioning"
        return self._position(e)

    def _position(self, e: Estimate) -> Action:
        target = self.hand_target(e)
        if math.hypot(target.x - self.hand.x, target.y - self.hand.y) > self.s.position_tol or \
                abs(math.remainder(target.yaw - self.hand.yaw, 2 * math.pi)) > math.radians(5.0):
            self.hand_moves += 1
            self._last_hand_target = target
            return self._do(MoveHand(target))
        if self.s.mode == "localize":
            return self._do(Finish(True, f"localized {self.part.name} after {self.fine_scans} fine scan(s)"))
        self.phase = "grasping"
        return self._plan(e)

    def _plan(self, e: Estimate) -> Action:
        return self._do(PlanGrasp(e, tuple(self.misses), tuple(self.outcomes)))

    def after_base_move(self, executed_odom: Rigid2) -> None:
        super().after_base_move(executed_odom)
        self.checked = False
        inv = executed_odom.inverse()
        self.misses = [concat(m, inv) for m in self.misses]
        if self.focus is not None:
            self.focus = concat(self.focus, inv)
        if self.goal is not None:
            self.goal = concat(self.goal, inv)
        self.origin = concat(self.origin, inv)

    def measure_again(self) -> Action:
        return self.coarse_scan() if self.phase == "navigating" else self.fine_scan()

    def on_motion_done(self, ok: bool, message: str = "") -> Action:
        last = self.pending
        if isinstance(last, MoveBase) and self.reaching:
            # a move towards a close beyond the reach: the odometry carried the estimate and the
            # misses into the new frame; plan the close again at once (or, blocked, measure here)
            self.reaching = False
            self.fine_round = 0
            self.fine_scans = 0
            self.planned_sigma = None
            if not ok or self.last is None:
                return self.fine_scan()
            self.searching = self.reached = True
            return self._plan(self.last)
        if isinstance(last, MoveBase):
            if ok and self.goal is not None:
                return self._leg()  # on towards the exploration's point
            self.goal = None
            if not ok:
                t = last.target
                if math.hypot(t.x, t.y) / 2 >= self.s.min_step:
                    return super().on_motion_done(ok, message)  # half the move
                # the base cannot drive where the estimate puts the part (a wall, the room's edge):
                # the estimate is wrong, measure again all round rather than from the same side
                self.path -= math.hypot(t.x, t.y)
                self.all_round = "the base could not drive where the estimate is"
                self.phase = "navigating"
                return self.coarse_scan()
            self.fine_round = 0
            self.fine_scans = 0
            self.planned_sigma = None
            if self.phase == "navigating" and self.last is not None:
                # the estimate carried through the move may put the part in reach: hand first (or, in
                # the navigate mode, the end), no scan
                done = self.arrived(self.last)
                if done is not None:
                    return done
            if self.phase == "navigating":
                return self.coarse_scan()
            return self.fine_scan()
        if isinstance(last, MoveHand):
            if self.parking:
                self.parking = False
                if ok:
                    self.hand = last.target
                return self.coarse_scan()
            if not ok:
                return self.fine_scan()  # out of reach after all: measure again
            self.hand = last.target
            if self.s.mode == "localize" or self.fine_scans == 0:
                return self.fine_scan()  # the hand is where the grasp will be: measure there once
            self.phase = "grasping"
            return self._plan(self.last)
        return self.fine_scan()

    def stalled(self) -> bool:
        """The last fine scan shrank the centre's σ by less than ``min_shrink`` since the last plan."""
        if self.i.min_shrink <= 0 or self.planned_sigma is None or self.last is None:
            return False
        return centre_sigma(self.last) > (1.0 - self.i.min_shrink) * self.planned_sigma

    def fine_budget(self) -> int:
        """Fine scans an attempt may take: ``max_fine``, or ``max_fine_after_miss`` once a grasp missed."""
        if self.misses and self.i.max_fine_after_miss is not None:
            return self.i.max_fine_after_miss
        return self.i.max_fine

    def close(self, hand: Rigid2) -> Action:
        self.attempts += 1
        self.fine_scans = 0
        self.planned_sigma = None
        self.closing = hand
        return self._do(CloseGripper(hand))

    def beyond_reach(self, hand: Rigid2) -> bool:
        """Whether ``hand`` (base frame) lies beyond the arm's reach of its mount."""
        mx, my = self.robot.arm_mount
        return math.hypot(hand.x - mx, hand.y - my) > self.robot.arm_reach

    def _reach_for(self, hand: Rigid2) -> Action:
        """The grasp service's close after misses lies beyond the reach: move the base, without turning,
        along the line from the arm's mount to that hand so that it lies as far from the mount as the
        stand-off puts a part (:attr:`InformedSettings.max_reach_moves`)."""
        mx, my = self.robot.arm_mount
        r0 = math.hypot(self.s.standoff - mx, my)
        r = math.hypot(hand.x - mx, hand.y - my)
        d = r - r0
        ux, uy = (hand.x - mx) / r, (hand.y - my) / r
        self.reach_moves += 1
        self.reaching = True
        self.path += d
        return self._do(MoveBase(Rigid2(d * ux, d * uy, 0.0),
                                 f"closer by {d * 100:.0f} cm: the likeliest close after {len(self.misses)} miss(es) "
                                 f"is beyond the arm's reach ({self.reach_moves} of {self.i.max_reach_moves})"))

    def _reach_edge(self, hand: Rigid2) -> Rigid2:
        """``hand`` pulled in along the line from the arm's mount to the edge of the reach."""
        mx, my = self.robot.arm_mount
        r = math.hypot(hand.x - mx, hand.y - my)
        k = (self.robot.arm_reach - 1e-3) / r
        return Rigid2(mx + (hand.x - mx) * k, my + (hand.y - my) * k, hand.yaw)

    def on_grasp_plan(self, decision: str, hand: Rigid2, probability: float | None = None,
                      evidence: float | None = None) -> Action:
        reached, self.reached = self.reached, False
        if (decision == "out_of_reach" and self.misses and self.last is not None
                and self.from_mount(self.last) <= self.robot.arm_reach and self.beyond_reach(hand)):
            # the search after misses wants a close beyond the reach, the estimate itself being within
            # it: the part at the edge of the reach, the estimate short; move closer, or (moves spent)
            # close as far as the arm goes
            self.searching = False
            if self.reach_moves < self.i.max_reach_moves:
                return self._reach_for(hand)
            return self.close(self._reach_edge(hand))
        if self.searching:
            # the plan after a miss: close at once where it is likeliest, or measure from elsewhere
            self.searching = False
            agree = evidence is None or evidence >= self.i.min_evidence
            if decision == "go" or (decision == "remeasure" and probability is not None
                                    and probability >= self.i.search_p and agree):
                self.searches += 1
                return self.close(hand)
            if decision == "remeasure":
                # after a move closer the next scan is from a new spot already: no turn first
                return self.fine_scan() if reached else self._after_miss()
        stalled = decision == "remeasure" and self.stalled()
        enough = decision == "remeasure" and (self.fine_scans >= self.fine_budget() or stalled)  # close anyway
        if enough and self.last is not None and self.last.yaw is None and self._may_turn():
            # one part tag placed: no orientation to close across (a close would be a guess at the
            # part's turn); from another heading its other tag may be read
            self.blind_turns += 1
            self.fine_scans = 0
            self.planned_sigma = None
            return self._turn()
        if decision == "go" or enough:
            self.stalls += int(stalled and self.fine_scans < self.fine_budget())
            return self.close(hand)
        if decision == "remeasure":
            self.remeasures += 1
            self.planned_sigma = centre_sigma(self.last) if self.last is not None else None
            return self.fine_scan()
        if decision == "out_of_reach":
            self.phase = "navigating"
            if self.last is not None:
                # the fine estimate just measured is the best there is: drive by it (bounded by
                # max_nav_steps), a coarse scan would only measure the same part worse
                return self._navigate(self.last)
            return self.coarse_scan()
        return super().on_grasp_plan(decision, hand, probability, evidence)

    def on_grasp_result(self, success: bool, closed: bool = True, outcome: str | None = None) -> Action:
        if success:
            return self._do(Finish(True, f"grasped {self.part.name} after {self.attempts} attempt(s)"))
        if closed and self.closing is not None:
            self.misses = [*self.misses, self.closing][-32:]
            self.outcomes = [*self.outcomes, outcome if outcome in OUTCOMES else "unknown"][-32:]
        self.closing = None
        if self.attempts >= self.s.max_attempts:
            return self._do(Finish(False, f"{self.attempts} grasp attempts failed"))
        self.phase = "grasping"
        if closed and self.last is not None and self.searches < self.i.max_search and self.i.search_p < 1.0:
            self.searching = True
            return self._plan(self.last)
        return self._after_miss()

    def _after_miss(self) -> Action:
        if self.i.turn_after_miss and self._may_turn():
            # the estimate that missed would come again from here: another heading, another viewpoint
            return self._turn()
        return self.fine_scan()


def make_task(robot: Robot, part: Part, gripper: Gripper, settings: PlannerSettings,
              informed: InformedSettings | None = None) -> FetchTask:
    """The task of ``settings.policy``: ``informed`` (default) or ``steps`` (the paper's D/2 steps)."""
    if settings.policy == "steps":
        return FetchTask(robot, part, gripper, settings)
    return InformedFetch(robot, part, gripper, settings, informed)
