"""``gcbha router [--port P] [--host H]`` (or ``python -m gcbha.transport.router``): a
standalone Zenoh router.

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

from .zenoh import DEFAULT_LEASE_S, LOOPBACK, start_router

DESCRIPTION = ("A standalone Zenoh router for a swarm: prints its endpoint (tcp/HOST:PORT) on "
               "the first line of stdout, then serves until SIGTERM or SIGINT.")


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a TCP port, 0 to 65535")
    return port


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--port", type=_port, default=0, help="TCP port (0: a free one)")
    parser.add_argument("--host", default=LOOPBACK,
                        help="address to listen on (0.0.0.0: every interface)")
    parser.add_argument("--also-listen", action="append", default=[], metavar="ENDPOINT",
                        help="another endpoint to listen on, e.g. tcp/10.213.0.1:7447")
    parser.add_argument("--lease", type=float, default=DEFAULT_LEASE_S, metavar="S",
                        help="link lease in seconds: a silent link is dropped after it")


def register(subparsers: argparse._SubParsersAction) -> None:
    """`gcbha router`."""
    p = subparsers.add_parser("router", help="run a standalone Zenoh router for a swarm",
                              description=DESCRIPTION)
    add_arguments(p)
    p.set_defaults(func=serve)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m gcbha.transport.router",
                                     description=DESCRIPTION)
    add_arguments(parser)
    logging.basicConfig(level=logging.WARNING)
    return serve(parser.parse_args(argv))


def serve(args: argparse.Namespace) -> int:
    """Runs the router until SIGTERM/SIGINT."""
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    try:
        session, endpoint = start_router(args.port, host=args.host, lease_s=args.lease,
                                         also_listen=args.also_listen)
    except OSError as exc:  # the port is taken, the address is not this machine's, ...
        reason = (f"cannot listen on {args.host}:{args.port}: {exc.strerror}" if exc.strerror
                  else str(exc).split(" at /")[0])  # Zenoh's own message, without its source
        print(f"router: {reason}", file=sys.stderr)
        return 2
    try:
        sys.stdout.write(endpoint + "\n")
        sys.stdout.flush()
        while not stop.wait(0.2):
            pass
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
