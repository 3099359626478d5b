"""``tigrasp viewer``: the browser viewer (Viser) for annotators and reviewers, a client of the REST API."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--api", required=True, help="base URL of the tigrasp API, e.g. http://127.0.0.1:8000"
    )
    parser.add_argument("--host", default="127.0.0.1", help="address to serve the viewer on")
    parser.add_argument("--port", type=int, default=8080, help="port to serve the viewer on")


def run(args: argparse.Namespace) -> int:
    import time

    from cli.service_options import interrupt_on_sigterm
    from web.app import make_server

    interrupt_on_sigterm()
    server = make_server(args.api, args.host, args.port)
    print(f"tigrasp viewer on http://{server.get_host()}:{server.get_port()} (API {args.api})", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        server.stop()
    return 0
