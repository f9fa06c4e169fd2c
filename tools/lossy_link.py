#!/usr/bin/env python3
"""A lossy, slow network link in user space: a UDP relay that drops and delays datagrams.

What ``tc qdisc ... netem loss 10% delay 50ms 20ms`` does to a link, for machines whose kernel has
no netem: every datagram from a client to the target and back is dropped with probability
``--loss`` or else sent on after a delay drawn from a normal distribution (``--delay`` ±
``--jitter``, never negative; as with netem, a jittered delay can reorder datagrams). Zenoh's
``quic`` transport runs over UDP with the same TLS certificates as ``tls``, so a client that
connects to ``quic/RELAY`` instead of the router meets the loss and the delay at the packet level
and QUIC's own retransmission and congestion control deal with them, as TCP's do under netem.

    python tools/lossy_link.py --listen 10.0.0.1:7449 --to 10.0.0.1:7448 --loss 0.1 --delay 0.05 --jitter 0.02

It runs until SIGTERM or SIGINT and then prints one JSON line: datagrams forwarded and dropped in
each direction. ``--seconds`` bounds its run.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import random
import signal
import sys


def endpoint(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit():
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)


class Link:
    """Loss and delay of one direction, and what it did."""

    def __init__(self, loss: float, delay: float, jitter: float, rng: random.Random):
        self.loss, self.delay, self.jitter, self.rng = loss, delay, jitter, rng
        self.forwarded = 0
        self.dropped = 0

    def send(self, loop, fn, data: bytes) -> None:
        if self.rng.random() < self.loss:
            self.dropped += 1
            return
        self.forwarded += 1
        loop.call_later(max(0.0, self.rng.gauss(self.delay, self.jitter)), fn, data)


class Upstream(asyncio.DatagramProtocol):
    """The relay's socket towards the target for one client: what comes back goes to that client."""

    def __init__(self, relay: Relay, client):
        self.relay, self.client = relay, client
        self.transport = None

    def connection_made(self, transport):
        self.transport = transport

    def datagram_received(self, data, addr):
        self.relay.back.send(self.relay.loop, lambda d: self.relay.transport.sendto(d, self.client), data)


class Relay(asyncio.DatagramProtocol):
    def __init__(self, target, loss: float, delay: float, jitter: float, seed: int | None):
        rng = random.Random(seed)
        self.target = target
        self.loop = asyncio.get_running_loop()
        self.out = Link(loss, delay, jitter, rng)  # client → target
        self.back = Link(loss, delay, jitter, rng)  # target → client
        self.upstreams: dict[tuple, Upstream] = {}
        self.pending: dict[tuple, list[bytes]] = {}
        self.transport = None

    def connection_made(self, transport):
        self.transport = transport

    def datagram_received(self, data, addr):
        up = self.upstreams.get(addr)
        if up is None or up.transport is None:
            first = addr not in self.pending
            self.pending.setdefault(addr, []).append(data)
            if first:
                self.loop.create_task(self._open(addr))
            return
        self.out.send(self.loop, up.transport.sendto, data)

    async def _open(self, client) -> None:
        _, up = await self.loop.create_datagram_endpoint(lambda: Upstream(self, client), remote_addr=self.target)
        self.upstreams[client] = up
        for data in self.pending.pop(client, []):
            self.out.send(self.loop, up.transport.sendto, data)

    def report(self) -> dict:
        return {"clients": len(self.upstreams), "to_target": {"forwarded": self.out.forwarded,
                                                              "dropped": self.out.dropped},
                "to_clients": {"forwarded": self.back.forwarded, "dropped": self.back.dropped}}


async def serve(args) -> dict:
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    transport, relay = await loop.create_datagram_endpoint(
        lambda: Relay(args.to, args.loss, args.delay, args.jitter, args.seed), local_addr=args.listen)
    print(json.dumps({"listening": f"{args.listen[0]}:{args.listen[1]}", "to": f"{args.to[0]}:{args.to[1]}",
                      "loss": args.loss, "delay_s": args.delay, "jitter_s": args.jitter}), flush=True)
    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(stop.wait(), timeout=args.seconds)
    transport.close()
    for up in relay.upstreams.values():
        if up.transport is not None:
            up.transport.close()
    return relay.report()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--listen", type=endpoint, required=True, help="HOST:PORT clients send to (UDP)")
    ap.add_argument("--to", type=endpoint, required=True, help="HOST:PORT of the target (UDP)")
    ap.add_argument("--loss", type=float, default=0.1, help="share of datagrams dropped, each direction")
    ap.add_argument("--delay", type=float, default=0.05, help="mean one-way delay, seconds")
    ap.add_argument("--jitter", type=float, default=0.02, help="standard deviation of the delay, seconds")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--seconds", type=float, default=3600.0, help="stop after this long")
    args = ap.parse_args(argv)
    if not 0.0 <= args.loss < 1.0 or args.delay < 0 or args.jitter < 0 or args.seconds <= 0:
        ap.error("--loss is in [0, 1), --delay and --jitter >= 0, --seconds > 0")
    print(json.dumps(asyncio.run(serve(args))), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
