"""``gcbha router`` (or ``python -m gcbha.transport.router``): a standalone Zenoh router.

Prints its endpoint (``tcp/HOST:PORT``) on the first line of stdout, then serves until
SIGTERM or SIGINT and closes its session in order. The launcher may embed ``start_router``
instead; this exists so a router can be run (and killed, and restarted) as its own process.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading


def add_router_arguments(parser: argparse.ArgumentParser) -> None:
    from .zenoh import DEFAULT_LEASE_S, LOOPBACK

    parser.add_argument("--port", type=int, default=0, help="TCP port (0: a free one)")
    parser.add_argument("--host", default=LOOPBACK, help="address to listen on")
    parser.add_argument("--also-listen", action="append", default=[], metavar="ENDPOINT",
                        help="another endpoint to listen on, e.g. tcp/10.213.0.1:7447")
    parser.add_argument("--lease", type=float, default=DEFAULT_LEASE_S, help="link lease, s")


def router_main(args: argparse.Namespace) -> int:
    from .zenoh import start_router

    logging.basicConfig(level=logging.WARNING)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    session, endpoint = start_router(args.port, host=args.host, lease_s=args.lease,
                                     also_listen=args.also_listen)
    try:
        sys.stdout.write(endpoint + "\n")
        sys.stdout.flush()
        while not stop.wait(0.2):
            pass
    finally:
        session.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="gcbha-router", description=__doc__.splitlines()[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_router_arguments(parser)
    return router_main(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
