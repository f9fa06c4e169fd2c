"""The latest message of each kept key, held by the router so that a restarted service finds its state.

A service that restarts recovers its state from the wire, never from a file another process
writes. The publisher of a state that must outlive it (the planner's task state, the odometry's
pose, the arm, the e-stop: :data:`rfcompass.mesh.keys.KEPT`) may be the one that died, so
another process keeps the latest message of each such key and answers queries on it: the
cell's router, the one process every deployment has and the one that does not restart with a
service. In Zenoh's own router (``zenohd``) a memory storage on the same keys does the same
(``docs/mesh.md``, "State after a restart").

What it keeps is what was published, decoded and checked (a message that does not validate is
refused, as by any subscriber), one per concrete key; a query with a wildcard gets every kept key
it matches. A message with an older stamp than the kept one came late and is ignored — unless its
publisher's clock started over (:func:`rfcompass.mesh.codec.clock_restarted`: older by more than 5 s
while the kept one is stamped more than 5 s in the future, as a restarted simulated world's are):
then it is the state now. The e-stop is the exception: the operators' clocks do not start over with
the robot, and a late stop must not undo a release.
A router that restarts starts empty: the publishers' next messages fill it again
(the odometry republishes every half second, the planner at every step).
"""

from __future__ import annotations

from collections.abc import Iterable

from . import keys
from .codec import Message, clock_restarted
from .runtime import Request, Service


class Keeper:
    """Latest message per concrete key of a set of key templates.

    Parameters
    ----------
    specs : iterable of KeySpec
        The kept rows of the key table.
    prefix : str
        The deployment's key prefix.
    """

    def __init__(self, specs: Iterable[keys.KeySpec], prefix: str = keys.DEFAULT_PREFIX):
        self.specs = tuple(specs)
        self.prefix = prefix
        self.latest: dict[str, Message] = {}
        self.answered = 0

    def on_msg(self, msg: Message, key: str) -> None:
        """Keep ``msg`` as the latest on ``key`` (an older stamp than the kept one is ignored: reordering;
        unless its publisher's clock started over, :func:`~rfcompass.mesh.codec.clock_restarted`)."""
        kept = self.latest.get(key)
        if (kept is None or msg.stamp_ns >= kept.stamp_ns
                or (clock_restarted(kept.stamp_ns, msg.stamp_ns) and not keys.ESTOP.match(key, self.prefix))):
            self.latest[key] = msg

    def matching(self, selector: str) -> list[tuple[str, Message]]:
        """Kept ``(key, message)`` pairs whose key the key expression ``selector`` includes or intersects."""
        import zenoh

        ke = zenoh.KeyExpr(selector)
        return [(k, m) for k, m in sorted(self.latest.items()) if ke.intersects(zenoh.KeyExpr(k))]

    def on_query(self, request: Request) -> None:
        for key, msg in self.matching(request.key):
            request.reply(msg.schema, msg.body, frame=msg.frame, stamp_ns=msg.stamp_ns, key=key)
            self.answered += 1

    def install(self, svc: Service) -> None:
        """Subscribe to the kept keys and answer queries on them in ``svc``'s loop."""
        for spec in self.specs:
            pattern = spec.pattern(self.prefix)
            svc.subscribe(pattern, self.on_msg, expect=spec.schema)
            svc.serve(pattern, self.on_query, expect=None)

    def status(self) -> dict:
        return {"kept": len(self.latest), "answered": self.answered}


def recover(svc: Service, spec: keys.KeySpec, timeout: float = 3.0, **names: str) -> Message | None:
    """The kept message of one concrete key, asked at start-up (blocks up to ``timeout``; None when none is kept)."""
    key = spec.key(svc.prefix, **names)
    for r in svc.query(key, expect=spec.reply, timeout=timeout):
        if r.msg is not None:
            return r.msg
    return None
