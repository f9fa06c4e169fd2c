"""Task-long fusion: every scan of a task places the part's tags; all of them, carried to the robot's
current frame by the odometry, make one estimate whose uncertainty is what they jointly leave.

The paper combines the last three moves within 2 m (§4.3) and forgets the rest. A fetch of a few
minutes gathers many more scans, and the odometry that links them is good to a few centimetres per
metre driven: old scans are worth less, not nothing. Here each scan is a :class:`Sighting` — where
a proximity method located each part tag in the robot frame at that scan, with the fix's covariance
— and :func:`fuse` combines all of them in the frame of the newest pose:

1. **carried by the odometry**: a fix from an earlier scan is moved into the current frame by the
   odometry's relative pose, and its covariance grows by what that relative pose may be wrong by:
   the growth of the odometry's own covariance since that scan (``cov_now − cov_then``, kept
   positive), its heading part acting on the fix's lever arm from the robot's centre — old evidence
   is discounted by the drift the odometry reports, not dropped by count;
2. **scans from one viewpoint share their multipath**: scans made with the base and the hand where
   they were (within ``viewpoint_move`` / ``viewpoint_turn`` / ``viewpoint_hand``) see the same
   reflections, so repeating a scan halves only the part of the error that is noise: a group of
   ``n`` fixes with mean covariance ``C`` counts as ``bias_share · C + (1 − bias_share) · C / n``;
3. **groups** are combined in information form, but ``task_share`` of their covariance is common
   to all of them (the hand is over the part at every fine scan, so the robot's metal errs alike
   from every viewpoint): ``task_share`` of the best group's covariance stays whatever is added
   (``n`` groups of covariance ``C`` leave ``task_share · C + (1 − task_share) · C / n``; a poorer
   group lowers only the rest);
4. **outliers** — a fix more than ``gate`` Mahalanobis units from the fusion of the others — are
   left out, one at a time, worst first;
5. **the part's pose** is the weighted least-squares fit of its tag layout to the fused tag points
   (Gauss–Newton on ``(x, y, θ)``), its covariance the inverse of the fit's information, with
   ``tag_share`` of the tags' covariance common to all of them added to the position.

Pure code (no Zenoh); :class:`Sighting` and :class:`FusionSettings` are plain data.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import InfeasibleError, InputError
from ..core.frames import Rigid2, concat

_J = np.array([[0.0, -1.0], [1.0, 0.0]])  # d/dψ of a rotation at ψ = 0
FIT_SCALES = ("off", "fit", "all", "near")


@dataclass(frozen=True)
class Sighting:
    """One scan's fixes of a part's tags, in the robot's base frame at the scan.

    Attributes
    ----------
    sweep_id : str
    stamp_ns : int
    base2odom : Rigid2
        Odometry pose of the base at the scan.
    odom_cov : (3, 3) ndarray
        The odometry's covariance of ``base2odom`` (x, y, yaw) at the scan.
    travel : float
        Odometry path length at the scan, m.
    hand2base : Rigid2
        Where the hand was (the scans' multipath depends on it).
    fixes : mapping tag id → ((2,) position m, (2, 2) covariance m²)
    near : bool
        Made with the part in the arm's reach and the hand over it (the planner positioning or
        grasping): a fine scan, not one to drive by.
    """

    sweep_id: str
    stamp_ns: int
    base2odom: Rigid2
    odom_cov: np.ndarray
    travel: float
    hand2base: Rigid2
    fixes: Mapping[str, tuple[np.ndarray, np.ndarray]]
    near: bool = False

    def __post_init__(self):
        c = np.asarray(self.odom_cov, float)
        if c.shape != (3, 3) or not np.all(np.isfinite(c)):
            raise InputError(f"sweep {self.sweep_id}: the odometry covariance must be a finite 3 x 3 matrix")
        for tag, (xy, cov) in self.fixes.items():
            xy, cov = np.asarray(xy, float), np.asarray(cov, float)
            if xy.shape != (2,) or cov.shape != (2, 2) or not (np.all(np.isfinite(xy)) and np.all(np.isfinite(cov))):
                raise InputError(f"fix of tag {tag} in sweep {self.sweep_id} needs a finite (2,) position and "
                                 "(2, 2) covariance")
            if np.linalg.eigvalsh(0.5 * (cov + cov.T)).min() <= 0:
                raise InputError(f"fix of tag {tag} in sweep {self.sweep_id} has a covariance that is not positive")


@dataclass(frozen=True)
class FusionSettings:
    """How sightings are combined (see the module doc).

    Attributes
    ----------
    drift_scale : float
        Factor on the odometry's reported covariance growth (1: take it as it comes).
    viewpoint_move, viewpoint_turn, viewpoint_hand : float
        A scan belongs to the viewpoint of the scan before it when the base moved less than this
        (m), turned less than this (rad) and the hand moved less than this (m).
    bias_share : float
        Share (0–1) of a fix's variance common to every scan of one viewpoint.
    gate : float
        Mahalanobis distance beyond which a fix is an outlier.
    max_sightings : int
        At most this many (the newest) are kept.
    task_share : float
        Share (0–1) of a fix's variance common to every viewpoint of the task: the hand is put
        over the part before every fine scan, so the robot's metal stands where it stood and its
        multipath errs alike from every viewpoint; a tag's fused covariance stays above this share
        of its best viewpoint's (1.0: more viewpoints move the estimate, they do not shrink its
        uncertainty; of 0.5 and 1.0, the one whose fused estimates were less overconfident on four
        recorded fetches of tuning seeds, docs/sensing.md §5.5). It holds when every sighting fused
        was made with the part in reach (``Sighting.near``), the hand over it;
    drive_share : float
        The same share otherwise (scans to drive by, from other distances and sides): 0.5, the value
        the navigation ran with (``task_share`` was chosen on fine scans only).
    tag_share : float
        Share (0–1) of a tag's variance common to every tag of the part (what one pass's
        calibration or the robot's metal does to all of them alike): the part's orientation is
        fitted on the rest, and the common share adds whole to its position (0.5: fitted with
        ``multitrack``'s ``spread_scale`` on tuning scenes, docs/sensing.md §5.5).
    near_only : bool
        While the newest sighting was made with the part in reach (``Sighting.near``: the planner
        positioning or grasping), leave out those that were not: the scans to drive by place the
        part's tags a metre off at 2 m (docs/sensing.md, navigation) with covariances that claim
        centimetres, and a fix 10 σ off with a covariance of its own size cannot be told from the
        first fine fixes by the gate. When the task drives again (the part out of reach after
        all), its new scans are not near and every sighting counts again.
    fit_scale : {"off", "fit", "all", "near"}
        The part's tags lie at known places on it (the catalog's layout); where the fused tag
        points disagree with that layout by more than their covariances allow, the covariances are
        too small: the pose's covariance is multiplied by the fit's reduced chi-square
        (``sum r' W r / (2 n - 3)``, n tags, when above 1; never shrunk) — the fitted part only
        (``fit``) or with the tags' common share too (``all``: what pulls one tag off pulls the
        others too, by an amount the fit cannot see). One tag: nothing to test. ``off`` by
        default: ``all`` covered the tuning replays' errors better (docs/sensing.md §5.5), but the
        planner's reach rule (the centre ``reach_sigmas`` σ inside the reach) then held too rarely
        and fetches ended navigating (docs/benchmarks.md). ``near``: ``all``, but only for an
        estimate whose sightings were all made with the part in reach (``Sighting.near``: the
        planner positioning or grasping), whose covariance decides the grasp and not the drive.
    """

    drift_scale: float = 1.0
    viewpoint_move: float = 0.10
    viewpoint_turn: float = math.radians(10.0)
    viewpoint_hand: float = 0.03
    bias_share: float = 0.7
    gate: float = 4.0
    max_sightings: int = 60
    task_share: float = 1.0
    drive_share: float = 0.5
    tag_share: float = 0.5
    near_only: bool = True
    fit_scale: str = "off"

    def __post_init__(self):
        for name in ("drift_scale", "viewpoint_move", "viewpoint_turn", "viewpoint_hand", "gate"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"fusion {name} must be >= 0, got {v}")
        if not 0.0 <= self.bias_share <= 1.0:
            raise InputError(f"fusion bias_share is a share in [0, 1], got {self.bias_share}")
        for name in ("task_share", "drive_share"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise InputError(f"fusion {name} is a share in [0, 1], got {getattr(self, name)}")
        if not 0.0 <= self.tag_share < 1.0:
            raise InputError(f"fusion tag_share is a share in [0, 1), got {self.tag_share}")
        if self.fit_scale not in FIT_SCALES:
            raise InputError(f"fusion fit_scale is one of {', '.join(map(repr, FIT_SCALES))}, not {self.fit_scale!r}")
        if self.max_sightings < 1:
            raise InputError(f"fusion max_sightings must be >= 1, got {self.max_sightings}")


@dataclass(frozen=True)
class Fused:
    """The fusion's result in the robot frame of the newest pose.

    Attributes
    ----------
    x, y : float
        Part centre, m.
    yaw : float or None
        Part orientation, rad (None with one part tag).
    cov : (3, 3) ndarray
        Covariance of (x, y, yaw) (yaw row/column 0 when yaw is None).
    tags : dict tag id → ((2,) point, (2, 2) covariance)
        The fused tag points.
    used, dropped : int
        Fixes used and left out as outliers.
    sightings, viewpoints : int
        Sightings that contributed and the viewpoints they form.
    span_m : float
        Odometry travel between the oldest sighting used and now.
    """

    x: float
    y: float
    yaw: float | None
    cov: np.ndarray
    tags: dict = field(default_factory=dict)
    used: int = 0
    dropped: int = 0
    sightings: int = 0
    viewpoints: int = 0
    span_m: float = 0.0


def viewpoints(sightings: Sequence[Sighting], s: FusionSettings) -> list[int]:
    """Viewpoint index of each sighting (in order; a new one starts when the robot moved)."""
    out: list[int] = []
    first: Sighting | None = None
    for sg in sightings:
        if first is not None:
            rel = concat(sg.base2odom, first.base2odom.inverse())
            moved = math.hypot(rel.x, rel.y) > s.viewpoint_move or abs(rel.yaw) > s.viewpoint_turn
            hand = math.hypot(sg.hand2base.x - first.hand2base.x, sg.hand2base.y - first.hand2base.y)
            if moved or hand > s.viewpoint_hand:
                first = None
        if first is None:
            first = sg
            out.append(out[-1] + 1 if out else 0)
        else:
            out.append(out[-1])
    return out


def drift_between(then_cov: np.ndarray, now_cov: np.ndarray) -> np.ndarray:
    """Covariance (odometry frame, x y yaw) the odometry gathered between two poses: the growth of its
    reported covariance, its negative part dropped."""
    g = np.asarray(now_cov, float) - np.asarray(then_cov, float)
    g = 0.5 * (g + g.T)
    w, v = np.linalg.eigh(g)
    return (v * np.maximum(w, 0.0)) @ v.T


def carried(sg: Sighting, now2odom: Rigid2, now_cov: np.ndarray, s: FusionSettings
            ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """A sighting's fixes in the current frame, with the odometry's drift added to their covariance."""
    then2now = concat(sg.base2odom, now2odom.inverse())
    R = then2now.rotation
    drift = s.drift_scale * drift_between(sg.odom_cov, now_cov)
    odom2now = now2odom.inverse().rotation
    out = {}
    for tag, (xy, cov) in sg.fixes.items():
        p = then2now.apply(np.asarray(xy, float))
        # an error (dx, dy) of the current pose (odometry frame) and dψ of its heading move the point by
        G = np.column_stack([-odom2now, -(_J @ p)])
        c = R @ np.asarray(cov, float) @ R.T + G @ drift @ G.T
        out[tag] = (p, 0.5 * (c + c.T))
    return out


def _combine(fixes: list[tuple[int, np.ndarray, np.ndarray]], bias_share: float,
             task_share: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Fixes (viewpoint, point, cov) of one tag → fused point and covariance."""
    info = np.zeros((2, 2))
    vec = np.zeros(2)
    vps = sorted({f[0] for f in fixes})
    groups: list[np.ndarray] = []
    for vp in vps:
        grp = [f for f in fixes if f[0] == vp]
        n = len(grp)
        mean_cov = sum(f[2] for f in grp) / n
        w = [np.linalg.inv(f[2]) for f in grp]
        wsum = sum(w)
        p = np.linalg.solve(wsum, sum(wi @ f[1] for wi, f in zip(w, grp, strict=True)))
        c = bias_share * mean_cov + (1.0 - bias_share) * mean_cov / n
        groups.append(c)
        ci = np.linalg.inv(c)
        info += ci
        vec += ci @ p
    cov = np.linalg.inv(info)
    point = cov @ vec
    if task_share > 0 and len(vps) > 1:
        # what every viewpoint shares does not average out: its part of the best viewpoint's
        # covariance stays (n viewpoints of covariance C: task_share C + (1 - task_share) C / n);
        # a poorer viewpoint added lowers the rest and leaves that part as it was
        best = min(groups, key=lambda c: float(np.trace(c)))
        cov = task_share * best + (1.0 - task_share) * cov
    return point, cov


def fuse_tags(sightings: Sequence[Sighting], now2odom: Rigid2, now_cov: np.ndarray,
              s: FusionSettings | None = None) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], int, int, set]:
    """Every tag's fused point in the current frame.

    Returns
    -------
    (tags, used, dropped, sightings used)
        ``tags``: tag id → (point (2,), covariance (2, 2)); ``sightings used``: their indices.
    """
    s = s or FusionSettings()
    vps = viewpoints(sightings, s)
    # the hand over the part at every fine scan makes the metal err alike; scans to drive by are
    # made from other distances and sides
    share = s.task_share if sightings and all(sg.near for sg in sightings) else s.drive_share
    per_tag: dict[str, list[tuple[int, int, np.ndarray, np.ndarray]]] = {}
    for i, (sg, vp) in enumerate(zip(sightings, vps, strict=True)):
        for tag, (p, c) in carried(sg, now2odom, now_cov, s).items():
            per_tag.setdefault(tag, []).append((i, vp, p, c))
    out, used, dropped, contributing = {}, 0, 0, set()
    for tag, fixes in per_tag.items():
        fixes = list(fixes)
        while True:
            p, c = _combine([(f[1], f[2], f[3]) for f in fixes], s.bias_share, share)
            if len(fixes) < 3:
                break
            # the fix least consistent with the others (leave-one-out), if beyond the gate
            worst, worst_m = None, 0.0
            for j, f in enumerate(fixes):
                rest = fixes[:j] + fixes[j + 1:]
                pr, cr = _combine([(g[1], g[2], g[3]) for g in rest], s.bias_share, share)
                dv = f[2] - pr
                m = math.sqrt(max(0.0, float(dv @ np.linalg.solve(cr + f[3], dv))))
                if m > worst_m:
                    worst, worst_m = j, m
            if worst is None or worst_m <= s.gate:
                break
            fixes.pop(worst)
            dropped += 1
        out[tag] = (p, c)
        used += len(fixes)
        contributing.update(f[0] for f in fixes)
    return out, used, dropped, contributing


def fit_pose(tags: Mapping[str, tuple[np.ndarray, np.ndarray]], layout: Mapping[str, Sequence[float]],
             start_yaw: float | None = None, tag_share: float = 0.0,
             fit_scale: str = "off") -> tuple[np.ndarray, np.ndarray]:
    """Part pose ``(x, y, θ)`` whose layout best fits the fused tag points (weighted least squares).

    Parameters
    ----------
    tags : tag id → ((2,) point, (2, 2) covariance), robot frame
    layout : tag id → (x, y) in the part frame (the catalog)
    start_yaw : float, optional
        Starting orientation (default: from the two tags furthest apart).
    tag_share : float
        Share of each tag's covariance common to all tags (see :class:`FusionSettings`): the fit
        weighs the tags by the rest, and the mean common part adds to the position's covariance.
    fit_scale : {"off", "fit", "all"}
        Scale the covariance by the fit's reduced chi-square when above 1 (see :class:`FusionSettings`).

    Returns
    -------
    pose (3,), cov (3, 3)
        With one tag the orientation is unknown: ``pose[2]`` is 0 and ``cov``'s yaw row/column 0;
        the centre is the tag's point, its covariance the tag's plus the ring of the tag's offset
        from the centre (``|q|²/2`` per axis).
    """
    ids = [t for t in layout if t in tags]
    if not ids:
        raise InfeasibleError("no tag of the part was located")
    q = np.array([layout[t] for t in ids], float)
    p = np.array([tags[t][0] for t in ids], float)
    if len(ids) == 1:
        # without an orientation the centre lies on the circle of the tag's lever |q| round the
        # tag, at any angle: its mean is the tag itself and its spread |q|²/2 per axis (a ring's
        # covariance) adds to the tag's own. Subtracting the unturned offset instead put the centre
        # up to 2|q| off with the tag's few centimetres of σ (ten closes 40 cm beside a table leg).
        lever = float(q[0] @ q[0])
        cov = np.zeros((3, 3))
        cov[:2, :2] = tags[ids[0]][1] + 0.5 * lever * np.eye(2)
        return np.array([p[0, 0], p[0, 1], 0.0]), cov
    W = [np.linalg.inv((1.0 - tag_share) * tags[t][1]) for t in ids]
    if start_yaw is None:
        i, j = max(((a, b) for a in range(len(ids)) for b in range(a + 1, len(ids))),
                   key=lambda ab: np.linalg.norm(q[ab[0]] - q[ab[1]]))
        dq, dp = q[j] - q[i], p[j] - p[i]
        start_yaw = math.atan2(dp[1], dp[0]) - math.atan2(dq[1], dq[0])
    th = float(start_yaw)
    c0 = p.mean(axis=0) - q.mean(axis=0) @ np.array([[math.cos(th), math.sin(th)], [-math.sin(th), math.cos(th)]])
    z = np.array([c0[0], c0[1], th])
    for _ in range(20):
        R = np.array([[math.cos(z[2]), -math.sin(z[2])], [math.sin(z[2]), math.cos(z[2])]])
        H = np.zeros((3, 3))
        g = np.zeros(3)
        for qk, pk, Wk in zip(q, p, W, strict=True):
            r = z[:2] + R @ qk - pk
            J = np.column_stack([np.eye(2), R @ _J @ qk])
            H += J.T @ Wk @ J
            g += J.T @ Wk @ r
        step = np.linalg.solve(H, -g)
        z = z + step
        if np.linalg.norm(step[:2]) < 1e-9 and abs(step[2]) < 1e-9:
            break
    z[2] = math.remainder(z[2], 2 * math.pi)
    R = np.array([[math.cos(z[2]), -math.sin(z[2])], [math.sin(z[2]), math.cos(z[2])]])
    H = np.zeros((3, 3))
    for qk, Wk in zip(q, W, strict=True):
        J = np.column_stack([np.eye(2), R @ _J @ qk])
        H += J.T @ Wk @ J
    cov = np.linalg.inv(H)
    common = tag_share * np.mean([tags[t][1] for t in ids], axis=0)  # moves every tag alike
    scale = 1.0
    dof = 2 * len(ids) - 3
    if fit_scale != "off" and dof > 0:
        # the tags' points disagree with the part's known layout by more than their covariances
        # say: the covariances are too small by the fit's reduced chi-square (scaled, never shrunk)
        chi2 = 0.0
        for qk, pk, Wk in zip(q, p, W, strict=True):
            r = z[:2] + R @ qk - pk
            chi2 += float(r @ Wk @ r)
        scale = max(1.0, chi2 / dof)
    cov = scale * cov
    cov[:2, :2] += (scale if fit_scale == "all" else 1.0) * common
    return z, cov


def fuse(sightings: Sequence[Sighting], layout: Mapping[str, Sequence[float]], now2odom: Rigid2,
         now_cov: np.ndarray, now_travel: float, s: FusionSettings | None = None) -> Fused:
    """The part's pose in the current robot frame from every sighting (see the module doc).

    Raises
    ------
    InfeasibleError
        No sighting located a tag of the part.
    """
    s = s or FusionSettings()
    sightings = list(sightings)[-s.max_sightings:]
    if not sightings:
        raise InfeasibleError("no sighting of the part yet")
    if s.near_only and sightings[-1].near:
        sightings = [sg for sg in sightings if sg.near]
    tags, used, dropped, contributing = fuse_tags(sightings, now2odom, now_cov, s)
    fit_scale = s.fit_scale
    if fit_scale == "near":
        fit_scale = "all" if all(sg.near for sg in sightings) else "off"
    pose, cov = fit_pose(tags, layout, tag_share=s.tag_share, fit_scale=fit_scale)
    single = sum(t in tags for t in layout) == 1
    oldest = min(contributing) if contributing else len(sightings) - 1
    vps = viewpoints(sightings, s)
    span = max(0.0, now_travel - sightings[oldest].travel)
    return Fused(float(pose[0]), float(pose[1]), None if single else float(pose[2]), cov, tags, used, dropped,
                 len(contributing), len({vps[i] for i in contributing}), span)


def trilaterate(distances: np.ndarray, robot_xy: np.ndarray) -> tuple[np.ndarray, float]:
    """The point whose distances to ``robot_xy`` (N, 2) best match ``distances`` (N,), and the rms misfit.

    Linear least squares on differences of squared distances for a start, then Gauss–Newton on
    the distances themselves. Needs three robot tags not on one line.

    Raises
    ------
    InputError
        Fewer than three robot tags, or all on one line.
    """
    r = np.asarray(robot_xy, float)
    d = np.asarray(distances, float)
    if len(r) < 3:
        raise InputError(f"a tag is placed from its distances to at least 3 robot tags, got {len(r)}")
    A = 2.0 * (r[1:] - r[0])
    b = (r[1:] ** 2).sum(axis=1) - (r[0] ** 2).sum() - d[1:] ** 2 + d[0] ** 2
    if np.linalg.matrix_rank(A) < 2:
        raise InputError("the robot tags used lie on one line: a distance fix is ambiguous")
    p = np.linalg.lstsq(A, b, rcond=None)[0]
    for _ in range(30):
        v = p - r
        n = np.maximum(np.linalg.norm(v, axis=1), 1e-9)
        J = v / n[:, None]
        step = np.linalg.lstsq(J, -(n - d), rcond=None)[0]
        p = p + step
        if np.linalg.norm(step) < 1e-9:
            break
    rms = float(np.sqrt(np.mean((np.linalg.norm(p - r, axis=1) - d) ** 2)))
    return p, rms
