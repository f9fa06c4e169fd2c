"""Our odometry with one flaw, for the conformance tests: ``python broken_odometry.py FLAW [run args]``.

FLAW is ``version`` (publishes a schema version that has no file), ``no_token`` (never declares
its liveliness token), ``dies`` (exits on the first bad input) or ``frame`` (publishes its poses
in frame ``odom`` instead of ``youbot/odom``). Everything else is ``rfcompass run odometry``.
"""

from __future__ import annotations

import os
import sys

import msgpack

from rfcompass.cli import main
from rfcompass.mesh import codec, registry, runtime

FLAWS = ("version", "no_token", "dies", "frame")


def _put(version_shift: int = 0, wrong_frame: str | None = None):
    def put(self, body, *, frame, stamp_ns=None):
        msg = codec.envelope(self.schema, body, frame=wrong_frame or frame, stamp_ns=stamp_ns,
                             version=registry.latest_version(self.schema) + version_shift)
        self._pub.put(msgpack.packb(msg, use_bin_type=True))
        self.service._count(self.key, "out")
    return put


def ready(self, state: str = "ok") -> None:
    self.state = state
    self.is_ready = True  # says it is ready, but no token


def reject(self, route, key, exc) -> None:
    print(f"broken odometry: dying on bad input on {key}: {exc}", file=sys.stderr, flush=True)
    os._exit(3)


if __name__ == "__main__":
    flaw = sys.argv.pop(1)
    if flaw not in FLAWS:
        raise SystemExit(f"flaw is one of {FLAWS}")
    if flaw == "version":
        runtime.Publisher.put = _put(version_shift=1)
    elif flaw == "frame":
        runtime.Publisher.put = _put(wrong_frame="odom")
    elif flaw == "no_token":
        runtime.Service.ready = ready
    elif flaw == "dies":
        runtime.Service.reject = reject
    sys.exit(main(["run", "odometry", "--listen", "tcp/127.0.0.1:0", *sys.argv[1:]]))
