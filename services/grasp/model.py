"""The grasp model: where to put the hand over a part, whether a grasp succeeds, and whether to
close the gripper now or measure again.

Pure geometry, in the robot base frame (metres, radians). A part is a bar of length ``L`` and
width ``w`` lying flat; its frame has x along its length. The gripper closes from above, its
two fingers moving along the hand's y axis, opening ``a`` (tip to tip).

Hand pose
    Over the estimated part centre, hand yaw = part yaw (mod π), so that the fingers close
    across the part's width. Of the two yaws the one closer to the robot's heading is taken.

Success (the decision's model; the simulated world decides by contact geometry instead,
:mod:`rfcompass.world.contact`, and uses this one only when ideal)
    With the true part centre at ``(e_along, e_lat)`` in the hand frame and the orientation
    error ``Δθ`` (folded into (-π/2, π/2] by the bar's symmetry), the bar's cross-section along
    the closing axis is ``w / cos Δθ`` and must fit between the fingers::

        |e_lat| + w / (2 cos Δθ) <= a / 2      and      |e_along| <= L / 2 - finger_half_width

    The finger pads have a length ``pad`` along the hand's x: at an orientation error the bar's
    cross-section under them widens by ``(pad / 2) |tan Δθ|``; beyond ``max_misalign`` the closing
    fingers cannot square the bar up and it slips (defaults 0 and 90°: the paper's trace-driven
    model of §6.3; the grasp service sets the gripper's own).

Go or re-measure (``p_go`` given: the default)
    The chance that the grasp holds, over the estimate's covariance and the arm's repeatability
    (:func:`success_probability`, a fixed set of samples so that the same estimate always gives the
    same answer), must reach ``p_go``; otherwise the decision is ``remeasure``. With calibrated
    covariances the share of "go" decisions that grasp is then about ``p_go``.

Go or re-measure (``k`` only: the paper profile)
    The estimate's spread along the closing axis ``σ_lat`` and in orientation ``σ_θ`` (from the
    estimate's covariance) must leave that margin at ``k`` standard deviations::

        k σ_lat + w / (2 cos(k σ_θ)) <= a / 2

    otherwise the decision is ``remeasure``. A hand pose beyond the arm's reach gives
    ``out_of_reach`` either way — and so, after misses and with ``reach_gain`` given, does a search
    whose likeliest close lies beyond the reach (:func:`plan_grasp`): the base has to move closer.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError
from ..core.frames import Rigid2, wrap_angle

# what a robot may sense of a close that held nothing (rfc.cmd.state ``code``, rfc.grasp.request v3
# ``outcomes``; "unknown" besides): the descent stopped on the part, the fingers closed fully, it slipped
OUTCOMES = ("contact", "empty", "slipped")


def fold_half_turn(angle: float) -> float:
    """Angle folded into [-π/2, π/2) (a bar looks the same turned by π)."""
    return float(wrap_angle(2.0 * angle) / 2.0)


@dataclass(frozen=True)
class GraspModel:
    """A part of ``width`` × ``length`` and a gripper of ``aperture``, metres.

    Raises
    ------
    InputError
        When the part is not narrower than the aperture (it can never be grasped).
    """

    width: float
    length: float
    aperture: float
    finger_half_width: float = 0.01
    pad: float = 0.0
    max_misalign: float = math.pi / 2
    pad_thickness: float = 0.01

    def __post_init__(self):
        for name in ("width", "length", "aperture"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"grasp model: {name} must be a positive length, got {v}")
        if self.width >= self.aperture:
            raise InputError(f"a part {self.width * 100:.1f} cm wide cannot fit a gripper opening "
                             f"{self.aperture * 100:.1f} cm")

    def needed(self, lateral: float, dyaw: float) -> float:
        """Half-opening the part needs at this lateral offset and orientation error, metres."""
        # at 90° the bar's cross-section is its length: never narrower than that
        c = max(math.cos(fold_half_turn(dyaw)), self.width / max(self.length, self.width))
        return abs(lateral) + self.width / (2.0 * c)

    def succeeds(self, hand2base: Rigid2, part2base: Rigid2) -> bool:
        """Whether closing the gripper at ``hand2base`` grasps the part truly at ``part2base``."""
        rel = hand2base.inverse().apply(np.array([part2base.x, part2base.y]))
        return bool(self.holds(np.array([rel[0]]), np.array([rel[1]]),
                               np.array([part2base.yaw - hand2base.yaw]))[0])

    def holds(self, along: np.ndarray, lateral: np.ndarray, dyaw: np.ndarray) -> np.ndarray:
        """Vectorised :meth:`succeeds`: part centre ``(along, lateral)`` in the hand frame, turn ``dyaw``."""
        d = np.asarray(wrap_angle(2.0 * np.asarray(dyaw, float)) / 2.0)  # a bar looks the same turned by π
        c = np.maximum(np.cos(d), self.width / max(self.length, self.width))
        need = np.abs(lateral) + self.width / (2.0 * c) + 0.5 * self.pad * np.abs(np.tan(d))
        return ((need <= self.aperture / 2.0) & (np.abs(along) <= self.length / 2.0 - self.finger_half_width)
                & (np.abs(d) <= self.max_misalign))

    def _section(self, dyaw: np.ndarray) -> np.ndarray:
        """Half the bar's cross-section along the closing axis under the pads, metres."""
        d = np.asarray(wrap_angle(2.0 * np.asarray(dyaw, float)) / 2.0)
        c = np.maximum(np.cos(d), self.width / max(self.length, self.width))
        return self.width / (2.0 * c) + 0.5 * self.pad * np.abs(np.tan(d))

    def lands_on(self, along: np.ndarray, lateral: np.ndarray, dyaw: np.ndarray) -> np.ndarray:
        """Whether a finger pad coming down lands on the part (part centre ``(along, lateral)`` in
        the hand frame, turn ``dyaw``): the pads' centres are ``aperture / 2 + pad_thickness / 2``
        either side of the hand across the closing axis."""
        y = 0.5 * self.aperture + 0.5 * self.pad_thickness
        near = np.minimum(np.abs(np.asarray(lateral) - y), np.abs(np.asarray(lateral) + y))
        return (near <= self._section(dyaw) + 0.5 * self.pad_thickness) & self._under_pads(along)

    def between(self, along: np.ndarray, lateral: np.ndarray, dyaw: np.ndarray) -> np.ndarray:
        """Whether the part reaches into the space between the pads (whatever lands on it)."""
        return (np.abs(np.asarray(lateral)) - self._section(dyaw) < 0.5 * self.aperture) & self._under_pads(along)

    def _under_pads(self, along: np.ndarray) -> np.ndarray:
        """Whether the part, its centre ``along`` the hand's x, reaches under the pads' length."""
        return np.abs(along) <= 0.5 * self.length + 0.5 * max(self.pad, 2.0 * self.finger_half_width)

    def outcome_likelihood(self, outcome: str, along: np.ndarray, lateral: np.ndarray, dyaw: np.ndarray,
                           trust: float) -> np.ndarray:
        """Weight of each part pose given a close that held nothing and what the robot sensed of it
        (see :func:`search_hand`): ``contact`` — a pad lands on the part there; ``empty`` — the
        part is neither under a pad nor between them; ``slipped`` — it is between them but not held;
        ``unknown`` — it is not held. ``1 - trust`` where the pose contradicts the outcome."""
        held = self.holds(along, lateral, dyaw)
        if outcome == "contact":
            fits = self.lands_on(along, lateral, dyaw)
        elif outcome == "empty":
            fits = ~(self.lands_on(along, lateral, dyaw) | self.between(along, lateral, dyaw))
        elif outcome == "slipped":
            fits = self.between(along, lateral, dyaw) & ~held
        else:
            fits = ~held
        return np.where(fits, 1.0, 1.0 - trust)

    @property
    def slack(self) -> float:
        """Lateral error tolerated with a perfect orientation, metres: (a − w) / 2."""
        return (self.aperture - self.width) / 2.0


def hand_yaw_for(part_yaw: float | None, heading: float = 0.0) -> float:
    """Hand yaw closing across a part of orientation ``part_yaw``: the one of the two closer to ``heading``."""
    if part_yaw is None:
        return heading
    return float(heading + fold_half_turn(part_yaw - heading))


@dataclass(frozen=True)
class GraspPlan:
    """What :func:`plan_grasp` decided.

    Attributes
    ----------
    hand : Rigid2
        Hand pose in the base frame.
    decision : str
        ``go``, ``remeasure`` or ``out_of_reach``.
    margin : float
        a/2 minus what the part needs at ``k`` standard deviations, metres (negative: too unsure).
    needed : float
        That need, metres.
    reason : str
        One sentence for logs and the task state.
    probability : float or None
        Chance the grasp holds (the ``p_go`` decision), else None.
    evidence : float or None
        With misses (and ``p_go``): the share of the estimate's weight they leave, the chance under
        its error model of closing on nothing where and as the robot did (:func:`misses_evidence`);
        else None.
    """

    hand: Rigid2
    decision: str
    margin: float
    needed: float
    reason: str
    probability: float | None = None
    evidence: float | None = None


_SAMPLES = np.random.default_rng(20130930).standard_normal((4000, 3))  # fixed: one estimate, one answer
_UNIFORM = np.random.default_rng(20131004).uniform(-np.pi / 2, np.pi / 2, 4000)
GAUSSIAN = ((1.0, 1.0),)  # an error mix of one component: the estimate's covariance as it comes
SEARCH_STEPS = 6  # without a search range: how many of the gripper's slacks across the part the search may go, each way
SEARCH_YAW_STEP = math.radians(4.0)  # the search's turns of the hand: 0, ±1 and ±2 of these
MISS_TRUST = 0.8  # how sure a close's outcome is of where the part is not (1 - the weight of a sample it contradicts)


def check_mix(mix: Sequence[tuple[float, float]]) -> tuple[tuple[float, float], ...]:
    """``mix`` as pairs (scale, weight): scales >= 1 and weights >= 0, finite, summing to more than 0."""
    try:
        pairs = tuple((float(s), float(w)) for s, w in mix)
    except (TypeError, ValueError) as exc:
        raise InputError(f"an error mix is pairs (scale, weight), got {mix!r}") from exc
    if not pairs or not all(math.isfinite(s) and math.isfinite(w) and s >= 1.0 and w >= 0.0 for s, w in pairs) \
            or sum(w for _, w in pairs) <= 0.0:
        raise InputError(f"an error mix needs scales >= 1 and weights >= 0 summing to more than 0, got {mix!r}")
    return pairs


def _pose_samples(x: float, y: float, yaw: float | None, cov: np.ndarray, hand_sigma: float,
                  hand_yaw_sigma: float, mix: Sequence[tuple[float, float]] = GAUSSIAN
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Fixed samples of the true part pose (x, y, yaw) about an estimate (see
    :func:`success_probability`): 4000 for each component ``(scale, weight)`` of ``mix`` with a
    weight above 0, the covariance times ``scale²``, one after the other; and each such component's
    share of the mix (its weight over their sum)."""
    xs, ys, yaws, ws = [], [], [], []
    pairs = [(s, w) for s, w in mix if w > 0.0]
    total = sum(w for _, w in pairs)
    for scale, weight in pairs:
        c = np.array(cov, float, copy=True) * scale * scale
        c[0, 0] += hand_sigma**2
        c[1, 1] += hand_sigma**2
        c[2, 2] += hand_yaw_sigma**2
        if yaw is None:
            c[2, :] = 0.0
            c[:, 2] = 0.0
        w, v = np.linalg.eigh(0.5 * (c + c.T))
        e = (_SAMPLES * np.sqrt(np.maximum(w, 0.0))) @ v.T
        xs.append(x + e[:, 0])
        ys.append(y + e[:, 1])
        yaws.append(_UNIFORM if yaw is None else yaw + e[:, 2])
        ws.append(weight / total)
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(yaws), np.array(ws)


def _mean(share: np.ndarray, values: np.ndarray) -> float:
    """The mixture's mean of per-sample ``values`` (its components' means weighed by ``share``)."""
    return float(share @ np.asarray(values, float).reshape(len(share), -1).mean(axis=1))


def _in_hand(hand: Rigid2, px: np.ndarray, py: np.ndarray, pyaw: np.ndarray):
    """Sampled part poses in the hand frame: (along, lateral, turn)."""
    ch, sh = math.cos(hand.yaw), math.sin(hand.yaw)
    dx, dy = px - hand.x, py - hand.y
    return ch * dx + sh * dy, -sh * dx + ch * dy, pyaw - hand.yaw


def _holds_at(model: GraspModel, hand: Rigid2, px: np.ndarray, py: np.ndarray, pyaw: np.ndarray) -> np.ndarray:
    """Whether closing at ``hand`` holds a part at each sampled pose."""
    return model.holds(*_in_hand(hand, px, py, pyaw))


def success_probability(model: GraspModel, hand: Rigid2, x: float, y: float, yaw: float | None,
                        cov: np.ndarray, hand_sigma: float = 0.0, hand_yaw_sigma: float = 0.0,
                        mix: Sequence[tuple[float, float]] = GAUSSIAN) -> float:
    """Chance that closing at ``hand`` holds a part estimated at ``(x, y, yaw)`` with covariance ``cov``.

    The true pose is taken as Gaussian about the estimate (``cov`` of x, y, yaw in the base
    frame) — or, with ``mix`` (pairs ``(scale, weight)``), as a mixture of Gaussians of that
    covariance times ``scale²``, a heavier tail than one Gaussian has —, the hand as landing
    within ``hand_sigma`` (m, per axis) and ``hand_yaw_sigma`` (rad) of where it is sent; an unknown
    orientation (``yaw`` None) is uniform. 4000 fixed samples per component.
    """
    px, py, pyaw, share = _pose_samples(x, y, yaw, cov, hand_sigma, hand_yaw_sigma, mix)
    return _mean(share, _holds_at(model, hand, px, py, pyaw))


def search_hand(model: GraspModel, x: float, y: float, yaw: float | None, cov: np.ndarray,
                misses: Sequence[Rigid2], hand_sigma: float = 0.0, hand_yaw_sigma: float = 0.0,
                miss_trust: float = MISS_TRUST, steps: int | None = None, yaw_step: float = SEARCH_YAW_STEP,
                arm_mount: tuple[float, float] | None = None, reach: float = math.inf,
                outcomes: Sequence[str] = (), mix: Sequence[tuple[float, float]] = GAUSSIAN,
                search_range: float | None = None) -> tuple[Rigid2, float]:
    """Where to close next after the gripper closed on nothing at ``misses``, and the chance it holds.

    A miss is evidence as well as a cost: the part is not where a close at that hand would have
    held it, and what the robot sensed of the close (``outcomes``, one per miss; missing ones
    ``unknown``) says more — ``contact``: the descent stopped on the part, so it lies under one of
    the pads; ``empty``: the fingers closed fully, so it is neither between them nor under a pad;
    ``slipped``: between them but not held (:meth:`GraspModel.outcome_likelihood`). The samples of
    the part pose about the estimate are weighted by the product of those likelihoods, ``1 −
    miss_trust`` where a sample contradicts an outcome (``miss_trust`` < 1: a close may have pushed
    the part, by up to 2 cm in the world's contact model), and of the hands over the estimate
    shifted across the part in steps of the gripper's slack, ``steps`` of them each way (6 by
    default) or as many as reach ``search_range`` (m) when that is given, turned by 0 or
    ±``yaw_step`` / ±2 ``yaw_step``, the one whose weighted chance is highest is taken (the nearest
    to the estimate's on a tie; hands beyond ``reach`` of ``arm_mount`` are not candidates, the
    estimate's own always is). Without misses this is the hand over the estimate and
    :func:`success_probability`.

    A wide ``search_range`` (25 cm) with a high ``miss_trust`` (0.99) finds a part 10–25 cm off an
    estimate that claims 3 cm, which six slacks (7.5 cm for the youBot) and 0.8 never reach: at 0.8
    a sample that one close contradicted keeps a fifth of its weight, and the search comes back to
    the estimate's hand after its fingers closed on nothing there (docs/mesh.md §6). Through the
    services it was no better over the fixed scene set (docs/benchmarks.md "2026-12-18, night"), so
    it is not the default.

    With an error ``mix`` of several scales (:func:`success_probability`), the misses also weigh
    the scales: closes that a narrow covariance makes unlikely (a pad coming down on the part
    close after close, the part 4 cm off where the estimate claims 1.5) move the weight to the
    wider components, and the search goes further across.

    Returns
    -------
    (hand, probability)
        ``probability``: the chance the close at ``hand`` holds, given the estimate *and* the misses.
    """
    hand, p, *_ = _search(model, x, y, yaw, cov, misses, hand_sigma, hand_yaw_sigma, miss_trust, steps, yaw_step,
                          arm_mount, reach, outcomes, mix, search_range)
    return hand, p


def _miss_weights(model: GraspModel, misses: Sequence[Rigid2], outcomes: Sequence[str], miss_trust: float,
                  px: np.ndarray, py: np.ndarray, pyaw: np.ndarray, share: np.ndarray) -> tuple[np.ndarray, float]:
    """Each pose sample's weight — its component's share times the likelihood of every miss's outcome —
    and the share of the samples' weight that the misses leave (1 without misses)."""
    prior = np.repeat(share, len(px) // len(share))
    weight = prior
    for i, m in enumerate(misses):
        outcome = outcomes[i] if i < len(outcomes) else "unknown"
        weight = weight * model.outcome_likelihood(outcome, *_in_hand(m, px, py, pyaw), miss_trust)
    return weight, float(weight.sum() / prior.sum())


def misses_evidence(model: GraspModel, x: float, y: float, yaw: float | None, cov: np.ndarray,
                    misses: Sequence[Rigid2], hand_sigma: float = 0.0, hand_yaw_sigma: float = 0.0,
                    miss_trust: float = MISS_TRUST, outcomes: Sequence[str] = (),
                    mix: Sequence[tuple[float, float]] = GAUSSIAN) -> float:
    """How well the closes that held nothing agree with the estimate: the share of its weight (over
    its error ``mix``) that the misses leave, i.e. the chance under that error model of closing on
    nothing where and as the robot did (1 without misses). Misses close round an estimate that is
    as good as its covariance says keep much of it (after three, a third at the median on drawn
    poses, σ 3.5 cm); round an estimate twice as far off, less, and a close again without a new
    scan then holds far less often (docs/benchmarks.md "2026-12-18, late night")."""
    px, py, pyaw, share = _pose_samples(x, y, yaw, cov, hand_sigma, hand_yaw_sigma, mix)
    return _miss_weights(model, misses, outcomes, miss_trust, px, py, pyaw, share)[1]


def _search(model: GraspModel, x: float, y: float, yaw: float | None, cov: np.ndarray, misses: Sequence[Rigid2],
            hand_sigma: float, hand_yaw_sigma: float, miss_trust: float, steps: int | None, yaw_step: float,
            arm_mount: tuple[float, float] | None, reach: float, outcomes: Sequence[str],
            mix: Sequence[tuple[float, float]],
            search_range: float | None) -> tuple[Rigid2, float, Rigid2, float, float]:
    """:func:`search_hand`'s sweep: the best hand within the reach and its chance, then the best of all
    the candidates, beyond the reach too, and its chance (the same pair when that one is within it),
    and the misses' evidence (:func:`misses_evidence`)."""
    base = Rigid2(x, y, hand_yaw_for(yaw))
    px, py, pyaw, share = _pose_samples(x, y, yaw, cov, hand_sigma, hand_yaw_sigma, mix)
    weight, evidence = _miss_weights(model, misses, outcomes, miss_trust, px, py, pyaw, share)
    total = float(weight.sum())
    if not misses or total <= 0.0:
        p = _mean(share, _holds_at(model, base, px, py, pyaw))
        return base, p, base, p, evidence
    step = max(model.slack, 1e-3)
    if steps is None:
        steps = SEARCH_STEPS if search_range is None else max(1, math.ceil(search_range / step - 1e-9))
    u = np.array([-math.sin(base.yaw), math.cos(base.yaw)])  # across the part (the closing axis)
    best, best_p, best_cost = base, -1.0, math.inf
    out, out_p, out_cost = base, -1.0, math.inf
    for k in range(-steps, steps + 1):
        for j in (0, 1, -1, 2, -2):
            hand = Rigid2(float(x + k * step * u[0]), float(y + k * step * u[1]), float(base.yaw + j * yaw_step))
            beyond = bool(k and arm_mount is not None
                          and math.hypot(hand.x - arm_mount[0], hand.y - arm_mount[1]) > reach)
            p = float(weight @ _holds_at(model, hand, px, py, pyaw)) / total
            cost = abs(k) + abs(j)
            if p > out_p + 1e-9 or (abs(p - out_p) <= 1e-9 and cost < out_cost):
                out, out_p, out_cost = hand, p, cost
            if not beyond and (p > best_p + 1e-9 or (abs(p - best_p) <= 1e-9 and cost < best_cost)):
                best, best_p, best_cost = hand, p, cost
    return best, best_p, out, out_p, evidence


def _offset(hand: Rigid2, x: float, y: float) -> str:
    lat = -math.sin(hand.yaw) * (x - hand.x) + math.cos(hand.yaw) * (y - hand.y)
    return f"{-lat * 100:+.1f} cm across the part from its estimate"


def plan_grasp(model: GraspModel, x: float, y: float, yaw: float | None, cov: np.ndarray | None, *,
               k: float = 1.0, arm_mount=(0.15, 0.0), reach: float = 0.655, p_go: float | None = None,
               hand_sigma: float = 0.0, hand_yaw_sigma: float = 0.0, misses: Sequence[Rigid2] = (),
               miss_trust: float = MISS_TRUST, outcomes: Sequence[str] = (),
               mix: Sequence[tuple[float, float]] = GAUSSIAN, search_range: float | None = None,
               reach_gain: float | None = None) -> GraspPlan:
    """Hand pose and go / re-measure decision from a part estimate.

    Parameters
    ----------
    model : GraspModel
    x, y, yaw : float
        Estimated part pose in the base frame; ``yaw`` None when unknown (one part tag).
    cov : (3, 3) ndarray or None
        Covariance of (x, y, yaw); ``None`` is taken as certainty.
    k : float
        How many standard deviations of error the margin must absorb (when ``p_go`` is None).
    arm_mount, reach : (float, float), float
        The arm's shoulder in the base frame and its reach, metres.
    p_go : float, optional
        Go when :func:`success_probability` reaches it (the default decision of the grasp service).
    hand_sigma, hand_yaw_sigma : float
        The arm's repeatability (m per axis, rad), added to the estimate's uncertainty.
    misses, miss_trust, outcomes :
        Hands (base frame) where the gripper closed on nothing since, and what the robot sensed of
        each; with ``p_go``, the hand and its chance are :func:`search_hand`'s (their evidence taken in).
    mix : sequence of (scale, weight)
        The estimate's error as a mixture of Gaussians of its covariance times ``scale²``
        (:func:`success_probability`); the default is the covariance as it comes.
    search_range : float
        How far across the part (m, each way) the search after misses may close (:func:`search_hand`;
        None: six of the gripper's slacks).
    reach_gain : float, optional
        After misses: when the likeliest close lies beyond the arm's reach (the part at the edge of
        it, the estimate short) and holds with at least this many times the chance of the best close
        within it, the decision is ``out_of_reach`` with that hand and its chance — the base has to
        move closer for it (:class:`rfcompass.planner.informed.InformedFetch` does, without a scan).
        None: the search keeps to the reach, as it always did.
    """
    if not all(math.isfinite(v) for v in (x, y)) or (yaw is not None and not math.isfinite(yaw)):
        raise InputError(f"part estimate must be finite, got ({x}, {y}, {yaw})")
    if k < 0 or not math.isfinite(k):
        raise InputError(f"k must be >= 0, got {k}")
    hand = Rigid2(x, y, hand_yaw_for(yaw))
    cov = np.zeros((3, 3)) if cov is None else np.asarray(cov, float)
    if cov.shape != (3, 3) or not np.isfinite(cov).all():
        raise InputError(f"covariance must be a finite 3x3 matrix, got shape {cov.shape}")
    # spread along the closing axis (hand y) of the centre estimate
    u = np.array([-math.sin(hand.yaw), math.cos(hand.yaw)])
    sigma_lat = math.sqrt(max(0.0, float(u @ cov[:2, :2] @ u)))
    sigma_yaw = math.pi / 2.0 if yaw is None else math.sqrt(max(0.0, float(cov[2, 2])))
    needed = model.needed(k * sigma_lat, min(k * sigma_yaw, math.pi / 2.0))
    margin = model.aperture / 2.0 - needed
    if math.hypot(x - arm_mount[0], y - arm_mount[1]) > reach:
        return GraspPlan(hand, "out_of_reach", margin, needed,
                         f"part centre is {math.hypot(x - arm_mount[0], y - arm_mount[1]):.2f} m from the arm "
                         f"mount, beyond its reach of {reach:.2f} m")
    if p_go is not None:
        if misses:
            hand, p, far, far_p, evidence = _search(model, x, y, yaw, cov, misses, hand_sigma, hand_yaw_sigma,
                                                    miss_trust, None, SEARCH_YAW_STEP, arm_mount, reach, outcomes,
                                                    mix, search_range)
            r_far = math.hypot(far.x - arm_mount[0], far.y - arm_mount[1])
            if reach_gain is not None and r_far > reach and far_p > 0.0 and far_p >= reach_gain * p:
                return GraspPlan(far, "out_of_reach", margin, needed,
                                 f"after {len(misses)} miss(es) the likeliest close, {_offset(far, x, y)}, is "
                                 f"{r_far:.2f} m from the arm mount, beyond its reach of {reach:.2f} m: it holds "
                                 f"with a chance of {far_p:.1%} against {p:.1%} within the reach; the base has to "
                                 f"move closer", probability=far_p, evidence=evidence)
        else:
            evidence = None
            p = success_probability(model, hand, x, y, yaw, cov, hand_sigma, hand_yaw_sigma, mix)
        spread = (f"σ_lat {sigma_lat * 100:.1f} cm, σ_θ {math.degrees(sigma_yaw):.1f}°" if yaw is not None
                  else "orientation unknown (one part tag)")
        decision = "go" if p >= p_go else "remeasure"
        after = (f" after {len(misses)} miss(es) (which leave {evidence:.0%} of the estimate's weight), closing "
                 f"{_offset(hand, x, y)}" if misses else "")
        return GraspPlan(hand, decision, margin, needed, f"{spread}: the grasp holds with a chance of {p:.1%}{after} "
                         f"({'at least' if decision == 'go' else 'under'} {p_go:.0%})", probability=p,
                         evidence=evidence)
    if margin >= 0:
        return GraspPlan(hand, "go", margin, needed,
                         f"σ_lat {sigma_lat * 100:.1f} cm, σ_θ {math.degrees(sigma_yaw):.1f}° leave "
                         f"{margin * 100:.1f} cm of the {model.aperture * 100:.1f} cm opening")
    what = "orientation unknown (one part tag)" if yaw is None else (
        f"σ_lat {sigma_lat * 100:.1f} cm, σ_θ {math.degrees(sigma_yaw):.1f}°")
    return GraspPlan(hand, "remeasure", margin, needed,
                     f"{what}: the part would need {needed * 200:.1f} cm of a {model.aperture * 100:.1f} cm opening")
