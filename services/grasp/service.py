"""``rfcompass run grasp``: an estimate and a gripper in, a hand pose and go / re-measure out.

Answers ``{prefix}/{robot}/grasp/{part}`` (``rfc.grasp.request`` → ``rfc.grasp``) with
:func:`rfcompass.grasp.model.plan_grasp`; the part's size, the gripper's aperture and the
arm's reach come from the catalog. A request that lists ``misses`` (v2: hands where the gripper
closed on nothing) gets the likeliest close given them too, and every reply says the chance
that it holds (``probability``, v2). The model is described in :mod:`rfcompass.grasp.model`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..catalog.model import Catalog, CatalogError
from ..core.errors import InputError
from ..core.frames import Rigid2
from ..mesh import keys
from ..mesh.runtime import Refused, Request, Service
from ..mesh.settings import ServiceSettings
from .model import MISS_TRUST, GraspModel, check_mix, plan_grasp


@dataclass
class Settings(ServiceSettings):
    """Grasp settings.

    Attributes
    ----------
    decision : str
        ``probability`` (default): ``go`` when the chance the grasp holds, over the estimate's
        covariance and the arm's repeatability, reaches ``p_go``; ``margin`` (the paper profile):
        when the margin at ``k`` standard deviations is met.
    p_go : float
        Chance of holding needed for ``go``.
    hand_sigma, hand_yaw_sigma : float
        The arm's repeatability, m per axis and rad (1σ).
    k : float
        Standard deviations of estimate error the margin must absorb before ``go`` (``margin``).
    finger_half_width : float
        Half the finger width, metres (the part's ends must stay clear of it).
    pad, max_misalign, pad_thickness : float
        Finger pad length along the hand's x (m), the largest turn of the part the closing
        fingers square up (rad) and a pad's thickness across the closing axis (m: where a pad
        coming down lands on the part, the ``contact`` outcome of a request's v3 ``outcomes``).
    miss_trust : float
        How much a request's ``misses`` (v2: where the gripper closed on nothing) say the part is not
        there, in [0, 1): the pose samples a miss would have held weigh ``1 − miss_trust`` (a miss
        may have bumped the part); the hand is then the likeliest close across the part
        (:func:`rfcompass.grasp.model.search_hand`).
    error_mix : tuple of (scale, weight)
        The estimate's error as a mixture of Gaussians of its covariance times ``scale²``
        (:func:`rfcompass.grasp.model.success_probability`): the fused estimates of the tuning
        fetches erred by more than their covariances at the tail (docs/evaluation.md). Fitted to
        their Mahalanobis distances, ``(1, 0.63), (2, 0.37)``; 0.05 of it is kept on 4 so that misses
        that only a far estimate explains can say so (a search after misses weighs the components by
        them). ``[[1, 1]]``: the covariance as it comes.
    search_range : float or None
        How far across the part (m, each way) a close after misses may go from the estimate
        (:func:`rfcompass.grasp.model.search_hand`); None (default): six of the gripper's slacks,
        7.5 cm for the youBot. 0.25 with ``miss_trust`` 0.99 finds parts 10–25 cm off an estimate
        that six slacks never reach (docs/mesh.md §6), but was no better over the fixed scene set
        through the services (docs/benchmarks.md "2026-12-18, night"): not the default.
    reach_gain : float or None
        After misses, answer ``out_of_reach`` with the likeliest close when it lies beyond the arm's
        reach and holds with at least this many times the chance of the best close within it
        (:func:`rfcompass.grasp.model.plan_grasp`): a part at the edge of the reach that the
        estimate put inside it is found only by moving the base closer, which the default planner
        then does. None (default): the search keeps to the reach.
    """

    decision: str = "probability"
    p_go: float = 0.97
    hand_sigma: float = 0.002
    hand_yaw_sigma: float = math.radians(0.2)
    k: float = 1.0
    finger_half_width: float = 0.01
    pad: float = 0.02
    max_misalign: float = math.radians(20.0)
    pad_thickness: float = 0.01
    miss_trust: float = MISS_TRUST
    error_mix: tuple[tuple[float, float], ...] = ((1.0, 0.6), (2.0, 0.35), (4.0, 0.05))
    search_range: float | None = None
    reach_gain: float | None = None

    def check(self) -> None:
        from ..core.errors import ConfigError

        self.positive("finger_half_width")
        if self.decision not in ("probability", "margin"):
            raise ConfigError(f"decision is 'probability' or 'margin', got {self.decision!r}")
        if not 0.0 < self.p_go < 1.0:
            raise ConfigError(f"p_go is a probability in (0, 1), got {self.p_go}")
        for name in ("search_range", "reach_gain"):
            if getattr(self, name) is not None:
                self.positive(name)
        for name in ("k", "hand_sigma", "hand_yaw_sigma", "pad", "pad_thickness"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.miss_trust < 1.0:
            raise ConfigError(f"miss_trust is a share in [0, 1), got {self.miss_trust}")
        try:
            check_mix(self.error_mix)
        except InputError as exc:
            raise ConfigError(f"error_mix: {exc}") from exc
        if not 0.0 < self.max_misalign <= math.pi / 2:
            raise ConfigError(f"max_misalign is an angle in (0, π/2], got {self.max_misalign}")


class GraspNode:
    def __init__(self, svc: Service, s: Settings, catalog: Catalog):
        self.svc = svc
        self.s = s
        self.catalog = catalog
        self.decisions = {"go": 0, "remeasure": 0, "out_of_reach": 0}
        self.searched = 0  # plans that took earlier misses into account

    def on_request(self, request: Request) -> None:
        b = request.msg.body
        fields = keys.GRASP.match(request.key, self.s.prefix)
        if fields is None or fields["part"] != b["part"] or fields["robot"] != b["robot"]:
            raise Refused("bad_request", f"ask {keys.GRASP.key(self.s.prefix, robot=b['robot'], part=b['part'])} "
                          f"for a grasp of {b['part']}, not {request.key}")
        try:
            robot = self.catalog.robot(b["robot"])
            part = self.catalog.part(b["part"])
            gripper = self.catalog.gripper(b.get("gripper") or robot.gripper)
        except CatalogError as exc:
            text = str(exc)
            code = "unknown_gripper" if "gripper" in text else "unknown_part" if "part" in text else "unknown_robot"
            raise Refused(code, text) from exc
        model = GraspModel(part.width, part.length, gripper.aperture, self.s.finger_half_width, self.s.pad,
                           self.s.max_misalign, self.s.pad_thickness)
        e = b["estimate"]
        cov = np.asarray(e["uncertainty"]["covariance"], dtype=float)
        misses = [Rigid2(m["x"], m["y"], m["yaw"]) for m in b.get("misses") or ()]  # rfc.grasp.request v2
        outcomes = list(b.get("outcomes") or ())  # v3: what the robot sensed of each
        if outcomes and len(outcomes) != len(misses):
            raise Refused("bad_request", f"{len(outcomes)} outcomes for {len(misses)} misses: one per miss, in order")
        plan = plan_grasp(model, e["x"], e["y"], e["yaw"], cov, k=self.s.k, arm_mount=robot.arm_mount,
                          reach=robot.arm_reach, p_go=self.s.p_go if self.s.decision == "probability" else None,
                          hand_sigma=self.s.hand_sigma, hand_yaw_sigma=self.s.hand_yaw_sigma, misses=misses,
                          miss_trust=self.s.miss_trust, outcomes=outcomes, mix=self.s.error_mix,
                          search_range=self.s.search_range, reach_gain=self.s.reach_gain)
        self.searched += bool(misses)
        self.decisions[plan.decision] += 1
        request.reply("rfc.grasp", {
            "robot": robot.name, "part": part.name, "gripper": gripper.name, "aperture": gripper.aperture,
            "part_width": part.width, "hand": {"x": plan.hand.x, "y": plan.hand.y, "yaw": plan.hand.yaw},
            "decision": plan.decision, "margin": plan.margin, "needed": plan.needed, "reason": plan.reason,
            "probability": plan.probability, "evidence": plan.evidence,
        }, frame=f"{robot.name}/base", stamp_ns=request.msg.stamp_ns)


def main(settings: Settings, zconf) -> int:
    from ..catalog.client import run_with_catalog

    with Service("grasp", settings, zconf) as svc:
        def start(catalog: Catalog):
            n = GraspNode(svc, settings, catalog)
            svc.serve(keys.GRASP.pattern(settings.prefix, robot=settings.robot), n.on_request,
                      expect="rfc.grasp.request")
            svc.extra = lambda: {"decisions": dict(n.decisions), "searched": n.searched}
            svc.ready()
            return n

        run_with_catalog(svc, start)
    return 0
