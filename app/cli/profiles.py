"""``fintwin profiles``: the calibrated profiles of a data folder."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from app.cli.common import CliError
from app.config import default_data_dir
from app.profiles import ProfileError, Profiles, parse

HELP = "list, show, delete, export and import calibrated profiles"


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("profiles", help=HELP, description=HELP)
    p.add_argument("--data", type=Path, default=None, metavar="DIR", help=f"default {default_data_dir()}")
    s = p.add_subparsers(dest="action", metavar="ACTION")
    s.required = True
    ls = s.add_parser("list", help="the profiles")
    ls.add_argument("--json", action="store_true")
    sh = s.add_parser("show", help="one profile whole, as JSON")
    sh.add_argument("name")
    de = s.add_parser("delete", help="delete a profile")
    de.add_argument("name")
    ex = s.add_parser("export", help="write a profile to a file")
    ex.add_argument("name")
    ex.add_argument("file", type=Path)
    im = s.add_parser("import", help="add a profile from a file (refused, naming the field at fault, if bad)")
    im.add_argument("file", type=Path)
    im.add_argument("--name", default=None, help="keep it under another name")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    profiles = Profiles(args.data or default_data_dir())
    try:
        return {"list": _list, "show": _show, "delete": _delete, "export": _export, "import": _import}[args.action](
            profiles, args
        )
    except ProfileError as exc:
        raise CliError(str(exc), 1) from None


def _list(profiles: Profiles, args: argparse.Namespace) -> int:
    items = profiles.list()
    if args.json:
        print(json.dumps(items))
        return 0
    if not items:
        print("no profiles yet: fintwin sessions fit ID --save NAME")
        return 0
    for p in items:
        if "broken" in p:
            print(f"{p['name']:24s}  damaged: {p['broken']}")
            continue
        when = time.strftime("%Y-%m-%d %H:%M", time.localtime(p["created_wall"]))
        src = p["source"] or {}
        fitted = ", ".join(f"{k} {v:.4g}" for k, v in p["fitted"].items() if v is not None)
        print(f"{p['name']:24s}  {when}  {p['variant']:8s}  session {src.get('session_id', '-')}  {fitted}")
    return 0


def _show(profiles: Profiles, args: argparse.Namespace) -> int:
    print(json.dumps(profiles.get(args.name).to_dict(), indent=2))
    return 0


def _delete(profiles: Profiles, args: argparse.Namespace) -> int:
    profiles.delete(args.name)
    print(f"deleted profile {args.name!r}")
    return 0


def _export(profiles: Profiles, args: argparse.Namespace) -> int:
    prof = profiles.get(args.name)
    try:
        args.file.write_text(json.dumps(prof.to_dict(), indent=2) + "\n", encoding="utf-8")
    except OSError as exc:
        raise CliError(f"{args.file}: {exc.strerror or exc}", 1) from None
    print(f"wrote {args.file}")
    return 0


def _import(profiles: Profiles, args: argparse.Namespace) -> int:
    try:
        data = args.file.read_bytes()
    except OSError as exc:
        raise CliError(f"{args.file}: {exc.strerror or exc}", 1) from None
    prof = parse(data, args.name)
    profiles.save(prof)
    print(f"imported profile {prof.name!r} ({prof.params.variant_name})")
    return 0
