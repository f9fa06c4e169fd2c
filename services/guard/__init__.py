"""Motion guard at the robot: commands of the active task only, no replays, a safety envelope, e-stop and dead man.

Pure (no Zenoh): any robot driver calls :class:`MotionGuard` before it moves; the simulated
world does (``rfcompass.world.service``).
"""

from .motion import CODES, GuardSettings, MotionGuard, Verdict

__all__ = ["CODES", "GuardSettings", "MotionGuard", "Verdict"]
