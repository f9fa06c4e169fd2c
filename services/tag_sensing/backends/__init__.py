"""Sources of passes (reads + odometry): ``sim``, ``replay``, ``llrp``; one file each.

``get_source(name, **options)`` returns an object whose ``passes()`` yields
:class:`rfcompass.tag_sensing.reads.Pass` objects.
"""

from __future__ import annotations

import importlib

from ...core.errors import InputError

_MODULES = {"sim": (".sim", "SimSource"), "replay": (".replay", "ReplaySource"), "llrp": (".llrp", "LlrpSource")}
SOURCES = tuple(_MODULES)


def get_source(name: str, **options):
    """Build the source ``name``; :class:`InputError` for an unknown one (the llrp source raises
    :class:`rfcompass.core.errors.BackendUnavailable` without the ``llrp`` extra)."""
    try:
        module, cls = _MODULES[name]
    except KeyError:
        raise InputError(f"unknown read source {name!r}; known: {', '.join(SOURCES)}") from None
    return getattr(importlib.import_module(module, __name__), cls)(**options)
