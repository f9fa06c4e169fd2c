"""Metric proximity: the part pose that best explains the measured distances themselves.

The paper's estimator (:func:`rfcompass.localization.localize` with ``estimator="comparisons"``)
keeps only the *order* of the proximities — "part tag k is closer to robot tag i than to j" — so
that any monotone proximity (a DTW distance) works. A proximity method that measures distance in
metres (``multitrack``) says more than that order: with the comparisons the region's size is set
by where the robot's tags happen to draw their bisectors, not by how well the distances were
measured. ``estimator="ranges"`` takes the comparisons' estimate as the start and fits the part
pose ``(x, y, θ)`` in the robot frame of the last move to the distances of every move of the
window by robust least squares (:func:`scipy.optimize.least_squares`, soft-L1 loss at
``range_sigma``)::

    r_tki = | move_t(part_pose) · q_k − p_ti | − d_tki

(``q_k`` part tag k in the part frame, ``p_ti`` robot tag i in move t's robot frame, ``d_tki``
the measured distance). Its covariance is that of a rigid fit of the part's tag layout to tag
positions each known to ``range_sigma`` per axis (or the fit's own residual spread, if larger),
not improved by the number of robot tags or moves: the distances of one tag to all robot tags
come from one located point, and a static multipath biases every move alike.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.frames import concat
from .problem import Problem


def _data(window: Problem):
    """Per measured distance: move index, part-tag offset (part frame), robot tag (move frame), distance."""
    obj = {k: np.asarray(v, float) for k, v in window.object_tags.items()}
    last = window.moves[-1].pose
    t_idx, q, p, d = [], [], [], []
    last2move = []
    for t, mv in enumerate(window.moves):
        last2move.append(concat(last, mv.pose.inverse()))
        tags = mv.robot_tags or window.robot_tags
        for (k, i), dist in mv.proximity.items():
            if k in obj and i in tags and math.isfinite(dist):
                t_idx.append(t)
                q.append(obj[k])
                p.append(np.asarray(tags[i], float))
                d.append(float(dist))
    return np.array(t_idx, int), np.array(q).reshape(-1, 2), np.array(p).reshape(-1, 2), np.array(d), last2move


def fit_ranges(window: Problem, start: tuple[float, float, float | None], sigma: float
               ) -> tuple[np.ndarray, np.ndarray, float, int] | None:
    """Least-squares part pose from measured distances.

    Parameters
    ----------
    window : Problem
        The moves to fit (already windowed); poses in its common frame.
    start : (x, y, yaw or None)
        Starting pose in the robot frame of the last move; ``yaw`` None with one part tag (then
        only the centre is fitted).
    sigma : float
        Scale of the robust loss and floor of the per-axis tag position error, metres.

    Returns
    -------
    (pose (3,), cov (3, 3), rms residual m, distances used) or None
        None when there are fewer than 3 distances or the fit failed.
    """
    from scipy.optimize import least_squares  # here: `rfcompass localize` on comparisons never needs scipy

    t_idx, q, p, d, last2move = _data(window)
    if len(d) < 3:
        return None
    single = start[2] is None
    R = np.array([m.rotation for m in last2move])
    T = np.array([m.translation for m in last2move])

    def tags_in_moves(z):
        c, s = (1.0, 0.0) if single else (math.cos(z[2]), math.sin(z[2]))
        qk = np.column_stack([c * q[:, 0] - s * q[:, 1], s * q[:, 0] + c * q[:, 1]]) + z[:2]
        return np.einsum("nij,nj->ni", R[t_idx], qk) + T[t_idx]

    def resid(z):
        return np.linalg.norm(tags_in_moves(z) - p, axis=1) - d

    z0 = np.array(start[:2] if single else start, float)
    try:
        res = least_squares(resid, z0, loss="soft_l1", f_scale=sigma, x_scale="jac", max_nfev=200)
    except (ValueError, np.linalg.LinAlgError):
        return None
    if not np.all(np.isfinite(res.x)):
        return None
    r = resid(res.x)
    rms = float(np.sqrt(np.mean(r**2)))
    # tag positions (part frame -> last robot frame) of the fitted pose: their Jacobian in (x, y, θ)
    obj = np.array(list(window.object_tags.values()), float).reshape(-1, 2)
    yaw = 0.0 if single else float(res.x[2])
    c, s = math.cos(yaw), math.sin(yaw)
    info = np.zeros((3, 3))
    for qx, qy in obj:
        dq = np.array([-s * qx - c * qy, c * qx - s * qy])  # d(R q)/dθ
        J = np.array([[1.0, 0.0, dq[0]], [0.0, 1.0, dq[1]]])
        info += J.T @ J
    scale = max(sigma, rms) ** 2
    cov = np.zeros((3, 3))
    if single:
        cov[:2, :2] = scale * np.linalg.inv(info[:2, :2])
        pose = np.array([res.x[0], res.x[1], 0.0])
    else:
        cov = scale * np.linalg.inv(info)
        pose = np.array([res.x[0], res.x[1], math.remainder(res.x[2], 2 * math.pi)])
    return pose, cov, rms, len(d)


def inside(pose: np.ndarray, box_n: np.ndarray, box_h: np.ndarray, tol: float = 1e-6) -> bool:
    """Whether the centre of ``pose`` satisfies the bound half-planes ``n·c ≤ h``."""
    return bool(np.all(box_n @ pose[:2] <= box_h + tol))
