"""Proximity from a SAR pass: multipath profiles per tag and their DTW distances (paper §4.1)."""
