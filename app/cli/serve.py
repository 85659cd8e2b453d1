"""``fintwin serve``: the dashboard, the API and the 3D view on the robot (default: simulated)."""

from __future__ import annotations

import argparse
import asyncio
import errno
import os
import socket
import sys
import webbrowser
from pathlib import Path

from app.cli.common import CliError
from app.config import Settings, default_data_dir, is_loopback
from app.link.url import LinkUrlError, parse

HELP = "start the live twin: dashboard, API and 3D view"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help=HELP, description=HELP)
    p.add_argument("--link", default="sim://", metavar="URL",
                   help="robot link: sim:// (default), serial:///dev/rfcomm0?baud=57600, COM5, socket://host:port")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8000, help="dashboard and API port (default 8000; 0: any free port)")
    p.add_argument("--viser-port", type=int, default=8080, help="3D view port (default 8080; the next free one if taken)")
    p.add_argument("--data", type=Path, default=None, metavar="DIR",
                   help=f"where sessions are kept (default {default_data_dir()})")
    p.add_argument("--token", default=os.environ.get("FINTWIN_TOKEN") or None,
                   help="required on every API call and websocket; needed with a non-loopback --host "
                        "(default: $FINTWIN_TOKEN)")
    p.add_argument("--variant", choices=("paper", "extended"), default="paper", help="the prediction's model")
    p.add_argument("--record", action="store_true", help="record a session every time the robot connects")
    p.add_argument("--no-viser", action="store_true", help="no 3D view")
    p.add_argument("--open", action="store_true", help="open the dashboard in a browser")
    p.set_defaults(run=run)


def check_port_free(host: str, port: int) -> None:
    if port == 0:
        return
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise CliError(f"port {port} on {host} is taken (is fintwin already running?): use --port", 1) from None
            raise CliError(f"cannot bind {host}:{port}: {exc.strerror}", 1) from None


def settings_from(args: argparse.Namespace) -> Settings:
    if not 0 <= args.port <= 65535 or not 0 <= args.viser_port <= 65535:
        raise CliError("ports must be within 0-65535")
    try:
        parse(args.link)
    except LinkUrlError as exc:
        raise CliError(f"--link: {exc}") from None
    if not is_loopback(args.host) and not args.token:
        raise CliError(f"--host {args.host} is reachable from other machines: give --token, which every "
                       "command and websocket will then need")
    return Settings(link_url=args.link, host=args.host, port=args.port, viser_port=args.viser_port,
                    data_dir=args.data or default_data_dir(), token=args.token, variant=args.variant,
                    record=args.record, viser=not args.no_viser)


async def serve(settings: Settings, open_browser: bool) -> None:
    import uvicorn

    from app.server import create_app

    app = create_app(settings)
    config = uvicorn.Config(app, host=settings.host, port=settings.port, log_level="warning",
                            ws_per_message_deflate=False, lifespan="on")
    server = uvicorn.Server(config)
    task = asyncio.create_task(server.serve())
    while not server.started:
        if task.done():
            await task
            raise CliError("the server did not start", 1)
        await asyncio.sleep(0.05)
    port = server.servers[0].sockets[0].getsockname()[1]
    shown_host = "127.0.0.1" if settings.host in ("0.0.0.0", "::") else settings.host
    url = f"http://{shown_host}:{port}/dashboard/" + (f"#token={settings.token}" if settings.token else "")
    print(f"fintwin: dashboard at {url}", flush=True)
    scene = app.state.scene
    if scene is not None:
        moved = "" if scene.port == settings.viser_port else f" (port {settings.viser_port} was taken)"
        print(f"fintwin: 3D view at http://{shown_host}:{scene.port}/{moved}", flush=True)
    print(f"fintwin: robot link {settings.link_url}; API docs at http://{shown_host}:{port}/docs", flush=True)
    if open_browser:
        webbrowser.open(url)
    await task


def run(args: argparse.Namespace) -> int:
    settings = settings_from(args)
    check_port_free(settings.host, settings.port)
    try:
        asyncio.run(serve(settings, args.open))
    except KeyboardInterrupt:
        pass
    except OSError as exc:
        print(f"fintwin serve: error: {exc}", file=sys.stderr)
        return 1
    return 0
