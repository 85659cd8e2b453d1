"""``fintwin serve``: the dashboard, the API and the 3D view on the robot (default: simulated).

Options given on the command line override ``FINTWIN_*`` environment variables, which override
the defaults (``app.config.Settings`` holds all three). Everything that can stop the server
is checked before it starts, each with one line that says what to do: the settings (a token
beyond loopback), the link URL, the session store, the profile, the port.
"""

from __future__ import annotations

import argparse
import asyncio
import errno
import socket
import sys
import webbrowser
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from app.cli.common import CliError
from app.config import Settings, default_data_dir
from app.link.url import LinkUrlError, parse
from app.profiles import ProfileError, Profiles
from app.session.store import Store, StoreOpenError
from model.params import BUILT_IN_VARIANTS

HELP = "start the live twin: dashboard, API and 3D view"
OPTION = {"link_url": "--link", "host": "--host", "port": "--port", "viser_port": "--viser-port",
          "data_dir": "--data", "token": "--token", "variant": "--variant", "profile": "--profile",
          "allowed_hosts": "--allow-host", "link_hosts": "--link-host", "refit_s": "--refit-s"}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help=HELP, description=HELP)
    p.add_argument("--link", default=None, metavar="URL",
                   help="robot link: sim:// (default), serial:///dev/rfcomm0?baud=57600, COM5 (Windows), "
                        "socket://host:port (any URL: the command line is trusted)")
    p.add_argument("--host", default=None, help="address to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=None, help="dashboard and API port (default 8000; 0: any free port)")
    p.add_argument("--viser-port", type=int, default=None,
                   help="3D view port (default 8080; the next free one if taken)")
    p.add_argument("--data", type=Path, default=None, metavar="DIR",
                   help=f"where sessions and profiles are kept (default {default_data_dir()})")
    p.add_argument("--token", default=None,
                   help="required on every API call and websocket; needed with a non-loopback --host "
                        "(default: $FINTWIN_TOKEN)")
    p.add_argument("--variant", choices=BUILT_IN_VARIANTS, default=None, help="the prediction's model")
    p.add_argument("--profile", default=None, metavar="NAME", help="predict with a calibrated profile")
    p.add_argument("--record", action="store_true", default=None,
                   help="record a session every time the robot connects")
    p.add_argument("--no-viser", action="store_true", help="no 3D view")
    p.add_argument("--refit-s", type=float, default=None, metavar="S",
                   help="refit the model to the last minute at most every S seconds while the robot swims, and offer "
                        "the result (default 10; 0: never)")
    p.add_argument("--allow-host", action="append", default=None, metavar="NAME",
                   help="another name this server answers to (its Host header), e.g. fish.lab.example (repeatable)")
    p.add_argument("--link-host", action="append", default=None, metavar="HOST",
                   help="a host that socket:// and rfc2217:// links set from the dashboard may reach (repeatable; "
                        "loopback always)")
    p.add_argument("--open", action="store_true", help="open the dashboard in a browser")
    p.set_defaults(run=run)


def settings_from(args: argparse.Namespace) -> Settings:
    """The settings: these options over the environment over the defaults; one line if wrong."""
    given: dict[str, Any] = {"link_url": args.link, "host": args.host, "port": args.port,
                             "viser_port": args.viser_port, "data_dir": args.data, "token": args.token,
                             "variant": args.variant, "profile": args.profile, "record": args.record,
                             "allowed_hosts": args.allow_host, "link_hosts": args.link_host, "refit_s": args.refit_s}
    if args.no_viser:
        given["viser"] = False
    try:
        settings = Settings(**{k: v for k, v in given.items() if v is not None})
    except ValidationError as exc:
        e = exc.errors()[0]
        where = OPTION.get(str(e["loc"][0]), "") if e.get("loc") else ""
        raise CliError(f"{where + ': ' if where else ''}{e['msg'].removeprefix('Value error, ')}") from None
    try:
        parse(settings.link_url)
    except LinkUrlError as exc:
        raise CliError(f"--link: {exc}") from None
    return settings


def preflight(settings: Settings) -> None:
    """The session store and the profile, checked before the server starts."""
    try:
        Store.open(settings.data_dir)
    except StoreOpenError as exc:
        raise CliError(str(exc), 1) from None
    if settings.profile:
        try:
            Profiles(settings.data_dir).get(settings.profile)
        except ProfileError as exc:
            raise CliError(f"--profile {settings.profile}: {exc}", 1) from None


def bind(host: str, port: int) -> socket.socket:
    """The HTTP port, bound before anything else starts (so the 3D view can never take it).

    Made with ``IPPROTO_TCP`` named, not left 0: asyncio turns Nagle's algorithm off
    (TCP_NODELAY) only on connections whose socket says TCP, and with Nagle on, every small
    stream message sent while the last one waits for the browser's delayed ACK is held for up
    to 40 ms (measured here: 20-50 ms stalls at 1 kHz, a few times a minute per client)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    try:
        sock.bind((host.strip("[]"), port))
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise CliError(f"port {port} on {host} is taken (is fintwin already running?): stop that, or use "
                           "--port N (--port 0 for any free port)", 1) from None
        raise CliError(f"cannot bind {host}:{port}: {exc.strerror or exc}: check --host", 1) from None
    sock.listen(128)
    sock.setblocking(False)
    return sock


async def serve(settings: Settings, sock: socket.socket, open_browser: bool) -> None:
    import uvicorn

    from app.api.live import MAX_CLIENT_FRAME
    from app.server import create_app

    app = create_app(settings)
    # ws_max_size: a client's frame over 1 KB is refused by the protocol before it is read whole
    # (uvicorn's default reads up to 16 MiB first)
    config = uvicorn.Config(app, log_level="warning", ws_per_message_deflate=False, lifespan="on",
                            timeout_graceful_shutdown=5, ws_max_size=MAX_CLIENT_FRAME)
    server = uvicorn.Server(config)
    print("fintwin: starting (the first start after an install compiles the model's kernels: a minute or more, "
          "minutes on a busy machine)", flush=True)
    task = asyncio.create_task(server.serve(sockets=[sock]))
    while not server.started:
        if task.done():
            await task
            raise CliError("the server did not start", 1)
        await asyncio.sleep(0.05)
    port = sock.getsockname()[1]
    shown_host = "127.0.0.1" if settings.wildcard else settings.host
    url = f"http://{shown_host}:{port}/dashboard/" + (f"#token={settings.token}" if settings.token else "")
    print(f"fintwin: dashboard at {url}", flush=True)
    scene = app.state.scene
    if scene is not None:
        moved = "" if scene.port == settings.viser_port else f" (port {settings.viser_port} was taken)"
        print(f"fintwin: 3D view at http://{shown_host}:{port}/viser/ (viser on 127.0.0.1:{scene.port}{moved})",
              flush=True)
    print(f"fintwin: robot link {settings.link_url}; API docs at http://{shown_host}:{port}/docs", flush=True)
    if open_browser:
        webbrowser.open(url)
    await task


def run(args: argparse.Namespace) -> int:
    settings = settings_from(args)
    preflight(settings)
    sock = bind(settings.host, settings.port)
    try:
        asyncio.run(serve(settings, sock, args.open))
    except KeyboardInterrupt:
        pass
    except OSError as exc:
        print(f"fintwin serve: error: {exc}", file=sys.stderr)
        return 1
    return 0
