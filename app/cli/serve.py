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
import types
import typing
import webbrowser
from pathlib import Path
from typing import Any

from pydantic import AliasChoices, ValidationError
from pydantic.fields import FieldInfo

from app.cli.common import CliError
from app.config import Settings
from app.link.url import LinkUrlError, parse
from app.profiles import ProfileError, Profiles
from app.session.faults import StoreOpenError
from app.session.store import Store

HELP = "start the live twin: dashboard, API and 3D view"
# The command line's own spellings where they are not the setting's name (``--name-with-dashes``;
# a true-by-default flag is ``--no-name``), and metavars: every other word of an option
# (its type, help, default, choices) comes from the setting itself (``app.config.Settings``).
SPELLING = {"link_url": "--link", "data_dir": "--data", "allowed_hosts": "--allow-host", "link_hosts": "--link-host"}
METAVAR = {
    "link_url": "URL",
    "data_dir": "DIR",
    "profile": "NAME",
    "refit_s": "S",
    "allowed_hosts": "NAME",
    "link_hosts": "HOST",
    "status_hz": "HZ",
    "max_body_bytes": "BYTES",
    "max_upload_bytes": "BYTES",
}


def _is_bool(field: FieldInfo) -> bool:
    return field.annotation is bool


def _is_list(field: FieldInfo) -> bool:
    return typing.get_origin(field.annotation) is list


def option_of(name: str) -> str:
    """The command line's option for the setting ``name``."""
    field = Settings.model_fields[name]
    if _is_bool(field) and field.default is True:
        return f"--no-{name.replace('_', '-')}"
    return SPELLING.get(name, f"--{name.replace('_', '-')}")


def environment_of(name: str) -> str:
    """The environment variable that sets ``name`` (its alias if it has one)."""
    alias = Settings.model_fields[name].validation_alias
    names = alias.choices if isinstance(alias, AliasChoices) else []
    env = [str(n) for n in names if str(n).startswith("FINTWIN_")]
    return env[0] if env else f"FINTWIN_{name.upper()}"


def _default_text(field: FieldInfo) -> str:
    default = field.get_default(call_default_factory=True)
    if default is None or default == [] or _is_bool(field):
        return ""
    return f"default {default:g}; " if isinstance(default, float) else f"default {default}; "


def _add_setting(p: argparse.ArgumentParser, name: str, field: FieldInfo) -> None:
    kw: dict[str, Any] = {"dest": name, "default": None}
    help_ = f"{field.description} ({_default_text(field)}{environment_of(name)})"
    if _is_bool(field):
        kw.update(action="store_const", const=not field.default)
        if field.default is True:
            help_ = f"turn off: {field.description} ({environment_of(name)}=false)"
    elif _is_list(field):
        kw.update(action="append", help=f"{field.description} (repeatable; {environment_of(name)}, comma-separated)")
    else:
        kind = field.annotation
        if isinstance(kind, types.UnionType):  # str | None: the option takes a str
            kind = next(a for a in typing.get_args(kind) if a is not type(None))
        if typing.get_origin(kind) is typing.Literal:
            kw["choices"] = typing.get_args(kind)
        elif kind in (int, float, Path):
            kw["type"] = kind
    if name in METAVAR:
        kw["metavar"] = METAVAR[name]
    p.add_argument(option_of(name), help=kw.pop("help", help_).replace("%", "%%"), **kw)


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("serve", help=HELP, description=HELP)
    for name, field in Settings.model_fields.items():
        _add_setting(p, name, field)
    p.add_argument("--open", action="store_true", help="open the dashboard in a browser")
    p.set_defaults(run=run)


def settings_from(args: argparse.Namespace) -> Settings:
    """The settings: these options over the environment over the defaults; one line if wrong."""
    given: dict[str, Any] = {name: getattr(args, name) for name in Settings.model_fields}
    try:
        settings = Settings(**{k: v for k, v in given.items() if v is not None})
    except ValidationError as exc:
        e = exc.errors()[0]
        loc = str(e["loc"][0]) if e.get("loc") else ""
        where = option_of(loc) if loc in Settings.model_fields else ""
        raise CliError(f"{where + ': ' if where else ''}{e['msg'].removeprefix('Value error, ')}") from None
    try:
        parse(settings.link_url)
    except LinkUrlError as exc:
        raise CliError(f"{option_of('link_url')}: {exc}") from None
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
            raise CliError(
                f"port {port} on {host} is taken (is fintwin already running?): stop that, or use "
                "--port N (--port 0 for any free port)",
                1,
            ) from None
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
    config = uvicorn.Config(
        app,
        log_level="warning",
        ws_per_message_deflate=False,
        lifespan="on",
        timeout_graceful_shutdown=5,
        ws_max_size=MAX_CLIENT_FRAME,
    )
    server = uvicorn.Server(config)
    print(
        "fintwin: starting (the first start after an install compiles the model's kernels: a minute or more, "
        "minutes on a busy machine)",
        flush=True,
    )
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
        print(
            f"fintwin: 3D view at http://{shown_host}:{port}/viser/ (viser on 127.0.0.1:{scene.port}{moved})",
            flush=True,
        )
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
