"""RF-Compass: robot object manipulation using RFIDs.

Installed, the source folder ``services/`` is the ``rfcompass`` package: one sub-package per
stage (``rfcompass.localization``, ``rfcompass.proximity``, ...) holding the stage's pure
algorithm and a thin Zenoh runner, plus ``rfcompass.core`` for what all stages share.
"""

__version__ = "0.1.0"
