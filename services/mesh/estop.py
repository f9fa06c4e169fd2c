"""``rfcompass estop [--release] [--robot R]``: stop a robot's base and arm at once, or let it move again.

Publishes an ``rfc.estop`` on ``{prefix}/{robot}/estop`` (highest priority, express) and waits
until the robot says so in its status (the world's ``guard`` state), sending the same message again
every second until then (one put may be lost), so the command returns only once the stop was
received; exit 0 when confirmed, 1 when the robot did not confirm within ``--timeout`` (the message
was still sent), 2 when no session could be opened. The planner
pauses its task on the stop and resumes it, measuring again, only on ``--release``::

    rfcompass estop --reason "person in the cell"
    rfcompass estop --release
    rfcompass estop --certs tls --identity alice --connect tls/rfc-workstation:7447

With an access control (``--certs``), only an operator identity may send it.
"""

from __future__ import annotations

import argparse
import sys
import time
import uuid

from . import keys
from .monitor import tool_config
from .settings import add_zenoh_arguments

RESEND_S = 1.0  # an unconfirmed e-stop is sent again after this long


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--release", action="store_true", help="release the e-stop (the robot may move again)")
    parser.add_argument("--robot", default="youbot", help="which robot (default youbot)")
    parser.add_argument("--prefix", default=keys.DEFAULT_PREFIX, help="key prefix of the deployment")
    parser.add_argument("--reason", default="", help="why, in words (shown in the task state and the robot's log)")
    parser.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the robot to confirm")
    add_zenoh_arguments(parser)


def body(robot: str, release: bool, reason: str = "") -> dict:
    """An ``rfc.estop`` body (a fresh id)."""
    keys.check_name(robot, "robot")
    return {"estop_id": f"estop-{uuid.uuid4().hex[:12]}", "robot": robot,
            "action": "release" if release else "stop", "reason": reason}


def confirmed(session, prefix: str, release: bool, timeout: float) -> bool:
    """Whether the robot's status shows the e-stop engaged (or released) within ``timeout``."""
    from .runtime import statuses

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        left = end - time.monotonic()
        for st in statuses(session, prefix, service="world", timeout=max(0.1, min(1.0, left))).values():
            guard = st.get("extra", {}).get("guard", {})
            if "estop" in guard and guard["estop"] != release:
                return True
        time.sleep(0.1)
    return False


def send_until_confirmed(put, check, timeout: float, resend: float = RESEND_S) -> tuple[bool, int]:
    """Put the message, then wait up to ``resend`` s for the robot to confirm it (``check(seconds)``);
    put it again while it does not, until ``timeout`` s have passed. Returns (confirmed, puts).

    One put can be lost on its way (a link that drops a packet, a subscriber the route to which was
    still being set up): an e-stop is only done once the robot says so, so it is repeated until
    then — the robot treats the same stop (or release) again as a no-op.
    """
    end = time.monotonic() + timeout
    puts = 0
    while True:
        put()
        puts += 1
        left = end - time.monotonic()
        if check(max(0.0, min(resend, left))):
            return True, puts
        if time.monotonic() >= end:
            return False, puts


def run(args: argparse.Namespace) -> int:
    import zenoh

    from . import codec

    try:
        conf = tool_config(args)
        msg = body(args.robot, args.release, args.reason)
    except Exception as exc:
        print(f"rfcompass estop: {exc}", file=sys.stderr)
        return 2
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        print(f"rfcompass estop: no Zenoh session ({exc})", file=sys.stderr)
        return 2
    with session:
        key = keys.ESTOP.key(args.prefix, robot=args.robot)
        pub = session.declare_publisher(key, **keys.ESTOP.qos.zenoh_options())
        # a fresh session learns of the robot's subscriber shortly after it opens: wait for it
        # (bounded), so that the stop is not sent to nobody
        end = time.monotonic() + min(2.0, args.timeout)
        while not pub.matching_status and time.monotonic() < end:
            time.sleep(0.01)
        payload = codec.encode("rfc.estop", msg, frame="")
        encoding = zenoh.Encoding(codec.ENCODING).with_schema("rfc.estop.v1")
        what = "released" if args.release else "engaged"
        ok, puts = send_until_confirmed(lambda: pub.put(payload, encoding=encoding),
                                        lambda t: confirmed(session, args.prefix, args.release, t), args.timeout)
        if ok:
            again = f" (sent {puts} times)" if puts > 1 else ""
            print(f"e-stop {msg['estop_id']} {what} on {args.robot}{again}")
            return 0
    print(f"rfcompass estop: sent {msg['estop_id']} on {key} {puts} times, but the robot did not confirm it "
          f"within {args.timeout:g} s (is it running, and may this identity put on {key}?)", file=sys.stderr)
    return 1
