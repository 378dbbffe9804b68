"""`gcbha view REPORT.json`: a finished run in the page of the live view, with a time slider."""
from __future__ import annotations

import argparse
import sys
import time

from gcbha import flags


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("view", help="show a finished run's report in a browser")
    p.add_argument("report", help="a gcbha.report/1 file (gcbha swarm --report)")
    p.add_argument("--web", type=flags.host_port, default=(flags.LOOPBACK, 8080),
                   metavar="[HOST:]PORT", help="where to serve it (default 127.0.0.1:8080)")
    p.set_defaults(func=cmd_view)


def cmd_view(args: argparse.Namespace) -> int:
    """Serve the report's page until Ctrl-C (or SIGTERM)."""
    from .replay import ReportError, load_report
    from .server import WebError, WebServer
    from .sources import ReplaySource

    try:
        model = load_report(args.report)
        server = WebServer(ReplaySource(model), *args.web)
        url = server.start()
    except (ReportError, WebError) as exc:
        print(exc, file=sys.stderr)
        return 2
    print(f"web view of {args.report}: {url} (Ctrl-C to stop)", file=sys.stderr, flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        return 0
    finally:
        server.stop()
