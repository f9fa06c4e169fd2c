"""From raw reader reads to sweeps: per tag, antenna positions and complex channel samples."""

from .backends import get_source
from .reads import FrequencyPlan, Pass, ReaderOdometry, ReadLog, normalise_epc, phase_to_rad, quantise_phase
from .sweep import Sweep, SweepConfig, assemble_sweep, build_sweep, stitch_phase

__all__ = [
    "FrequencyPlan", "Pass", "ReadLog", "ReaderOdometry", "Sweep", "SweepConfig", "assemble_sweep", "build_sweep",
    "get_source", "normalise_epc", "phase_to_rad", "quantise_phase", "stitch_phase",
]
