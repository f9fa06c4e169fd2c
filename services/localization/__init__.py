"""Localization by space partitioning (paper §4.2–4.3): proximity → part pose relative to the robot."""
