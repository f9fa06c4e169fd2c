"""Proximity methods: one file each, looked up by name in :data:`REGISTRY`.

A method maps one sweep and the rows of the object and robot tags to a (K, N) matrix of
distances (smaller = closer). Methods take their options as keyword arguments at construction.
Add one by writing ``methods/<name>.py`` with a class that has ``name`` and
``__call__(sweep, object_rows, robot_rows) -> ndarray`` and listing it in ``_MODULES``. A method
may define ``combine(list_of_matrices) -> matrix`` for several sweeps (default: the mean), or
``joint(sweeps, object_epcs, robot_epcs) -> matrix`` to use all sweeps at once (then
``proximity_matrix`` calls it instead of the per-sweep call).
"""

from __future__ import annotations

import importlib
from typing import Protocol

import numpy as np

from ...core.errors import InputError
from ...tag_sensing.sweep import Sweep


class ProximityMethod(Protocol):
    name: str

    def __call__(self, sweep: Sweep, object_rows: np.ndarray, robot_rows: np.ndarray) -> np.ndarray:
        """Distances of shape (len(object_rows), len(robot_rows)); rows index ``sweep.iq``."""
        ...


# name -> (module, class)
_MODULES: dict[str, tuple[str, str]] = {
    "sar_dtw": (".sar_dtw", "SarDtw"),
    "sar_l1": (".sar_dtw", "SarL1"),
    "coherence": (".coherence", "Coherence"),
    "nearfield": (".nearfield", "NearField"),
    "phase_diff": (".phase_diff", "PhaseDiff"),
    "phase_along": (".phase_along", "PhaseAlong"),
    "multitrack": (".multitrack", "MultiTrack"),
}

REGISTRY = tuple(_MODULES)
DEFAULT_METHOD = "multitrack"  # the one that fetches best; the paper's is "sar_dtw"


def get_method(name: str = DEFAULT_METHOD, **options) -> ProximityMethod:
    """Build the method ``name`` with ``options``; :class:`InputError` for an unknown name/option."""
    try:
        module, cls = _MODULES[name]
    except KeyError:
        raise InputError(f"unknown proximity method {name!r}; known: {', '.join(REGISTRY)}") from None
    klass = getattr(importlib.import_module(module, __name__), cls)
    try:
        return klass(**options)
    except TypeError as exc:
        raise InputError(f"bad option for proximity method {name!r}: {exc}") from exc
