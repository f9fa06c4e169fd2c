"""The localization engine's compiled kernels (Cython, built when the package is installed), imported here
once so that a missing or stale build says what to do."""

try:
    from . import _consensus as consensus
    from ._polygon import (
        arcs_inside,
        clip_many,
        clip_tags,
        first_feasible,
        fused_rows,
        minkowski_sum,
        proximity_ratios,
        region_summary,
        slice_moments,
    )
except ImportError as exc:  # a source tree, or a build older than its sources
    raise ImportError("rfcompass.localization's compiled kernels are missing or stale: reinstall the package "
                      "(pip install . or pip install -e .), which builds them; it needs a C compiler and the "
                      "Python headers") from exc

__all__ = ["arcs_inside", "clip_many", "clip_tags", "consensus", "first_feasible", "fused_rows", "minkowski_sum",
           "proximity_ratios", "region_summary", "slice_moments"]
