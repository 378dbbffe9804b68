"""`gcbha router`: the standalone Zenoh router of transport/router.py, with its flags held
to the ranges of `gcbha.flags` (a lease, a host, endpoints) and every refusal in one line."""
from __future__ import annotations

import argparse
import sys

from gcbha import flags

# dest -> the value type it is held to (transport/router.py declares the flags themselves)
TYPES = {"lease": flags.LEASE_S, "host": flags.host, "also_listen": flags.endpoint}


def register(subparsers: argparse._SubParsersAction) -> None:
    from gcbha.transport.router import DESCRIPTION, add_arguments

    p = subparsers.add_parser("router", help="run a standalone Zenoh router for a swarm",
                              description=DESCRIPTION)
    add_arguments(p)
    for action in p._actions:  # noqa: SLF001 - argparse has no public walk
        action.type = TYPES.get(action.dest, action.type)
    p.set_defaults(func=router_main)


def router_main(args: argparse.Namespace) -> int:
    from gcbha.transport.router import serve

    try:
        return serve(args)
    except (OSError, ValueError) as exc:  # what Zenoh refuses of a well-formed endpoint
        print(f"router: {str(exc).split(' at /')[0]}", file=sys.stderr)
        return 2
