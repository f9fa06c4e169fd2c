"""The wire's ``uncertainty`` (``rfc.defs``) of a Gaussian estimate, from its covariance."""

from __future__ import annotations

import math

import numpy as np


def gaussian_uncertainty(cov, yaw_known: bool) -> dict:
    """``sigma_x``, ``sigma_y``, ``sigma_yaw`` (None when the yaw is unknown), ``radius`` (two σ
    along the covariance's widest axis) and ``covariance`` (3, 3, ``<f8``; its yaw row and column
    zero when the yaw is unknown, as the schema has it) of the covariance of ``(x, y, yaw)``."""
    c = np.array(cov, dtype="<f8").reshape(3, 3)
    if not yaw_known:
        c[2, :] = 0.0
        c[:, 2] = 0.0
    sd = np.sqrt(np.maximum(np.diag(c), 0.0))
    return {"sigma_x": float(sd[0]), "sigma_y": float(sd[1]), "sigma_yaw": float(sd[2]) if yaw_known else None,
            "radius": 2.0 * math.sqrt(max(0.0, float(np.linalg.eigvalsh(c[:2, :2]).max()))), "covariance": c}
