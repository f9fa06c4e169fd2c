"""One exception tree for the whole project.

Every error a user can cause derives from :class:`InputError`; the message says what was wrong
and, where it helps, what to do instead. Library errors are re-raised ``from`` the original.
"""


class RFCompassError(Exception):
    """Base of every error raised on purpose by rfcompass."""


class InputError(RFCompassError, ValueError):
    """Input that cannot be used: malformed, out of range, unknown ids, NaN, impossible geometry."""


class ProblemError(InputError):
    """A localization problem that is inconsistent in itself (missing tags, bad bounds, ...)."""


class FrameError(InputError):
    """A transform or frame name that is not valid."""


class SchemaError(InputError):
    """A wire message that is not msgpack or does not validate against its schema."""


class ConfigError(RFCompassError):
    """Settings that cannot be used; raised at start-up, before anything runs."""


class InfeasibleError(RFCompassError):
    """No part pose agrees with the measurements, even after outlier rejection."""


class SolverError(RFCompassError):
    """A numerical backend failed or returned something unusable."""


class BackendUnavailable(RFCompassError):
    """An optional backend whose extra is not installed (the message names the extra)."""
