"""Proximity from a SAR pass: multipath profiles per tag and their DTW distances (paper §4.1)."""

from .matrix import ProximityMatrix, proximity_matrix
from .methods import DEFAULT_METHOD, REGISTRY, get_method

__all__ = ["DEFAULT_METHOD", "REGISTRY", "ProximityMatrix", "get_method", "proximity_matrix"]
