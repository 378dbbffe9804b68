"""``python -m gcbha.transport.probe --router tcp/HOST:PORT``: a diagnostic endpoint.

It joins a swarm over Zenoh and answers, which is how the tests and the benchmark drive
real OS processes and how an operator checks that a machine can reach a router:

- ``--member``: declare a liveliness token under its name;
- ``--echo``: republish every payload received on ``ping`` to ``pong/<name>``;
- ``--serve``: answer requests on ``echo`` with the request payload;
- ``--send-note N``: publish N ``note`` messages (signed with ``--key`` when given);
- ``--flood N --size B``: publish N payloads of B bytes on ``flood`` as fast as it can.

It prints ``READY <name>`` once set up, and ``CLOSED {stats}`` after an orderly shutdown on
SIGTERM, SIGINT or end of stdin (unless ``--no-stdin``).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import os
import signal
import sys

import numpy as np

from .messages import Body, Sender
from .zenoh import ZenohTransport


class Note(Body):
    """The probe's own message (the transport knows no swarm's)."""

    text: str


PROTOCOL = {"note": Note}


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gcbha-probe", description=__doc__.splitlines()[0])
    p.add_argument("--name", default="probe")
    p.add_argument("--swarm", default="default")
    p.add_argument("--router", action="append", default=[], help="router endpoint (repeatable)")
    p.add_argument("--mode", choices=("peer", "client"), default="peer")
    p.add_argument("--key", default=os.environ.get("GCBHA_SWARM_KEY"), help="swarm key")
    p.add_argument("--faults", default=None, help="fault model as JSON")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--member", action="store_true")
    p.add_argument("--echo", action="store_true")
    p.add_argument("--serve", action="store_true")
    p.add_argument("--send-note", type=int, default=0, metavar="N")
    p.add_argument("--flood", type=int, default=0, metavar="N",
                   help="publish N payloads of --size bytes on flood, as fast as possible")
    p.add_argument("--size", type=int, default=256)
    p.add_argument("--no-stdin", action="store_true", help="do not stop at end of stdin")
    return p


async def run(args: argparse.Namespace) -> dict:
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    if not args.no_stdin:
        loop.add_reader(sys.stdin.fileno(), lambda: sys.stdin.readline() or stop.set())
    faults = json.loads(args.faults) if args.faults else None
    t = await ZenohTransport.open(args.name, args.swarm, router=args.router, mode=args.mode,
                                  faults=faults, rng=np.random.default_rng(args.seed))
    try:
        if args.member:
            t.declare_member(args.name)
        if args.echo:
            def echo(topic: str, payload: bytes) -> None:
                loop.create_task(t.publish(f"pong/{args.name}", payload))
            t.subscribe("ping", echo)
        if args.serve:
            async def answer(payload: bytes) -> bytes:
                return payload
            t.serve("echo", answer)
        sender = Sender(args.swarm, args.name, key=args.key, protocol=PROTOCOL)
        if args.send_note:
            await t.wait_for_subscribers("note", timeout=10)
        for _ in range(args.send_note):
            await t.publish("note", sender.encode("note", {"text": "hello"}, loop.time()))
        if args.flood:
            await t.wait_for_subscribers("flood", timeout=10)
            filler = bytes(max(0, args.size - 8))
            for i in range(args.flood):
                await t.publish("flood", i.to_bytes(8, "big") + filler)
        sys.stdout.write(f"READY {args.name}\n")
        sys.stdout.flush()
        await stop.wait()
    finally:
        if not args.no_stdin:
            loop.remove_reader(sys.stdin.fileno())
        await t.close()
    return t.stats.as_dict()


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.WARNING)
    stats = asyncio.run(run(_parser().parse_args(argv)))
    sys.stdout.write(f"CLOSED {json.dumps(stats)}\n")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
