"""The ``fintwin`` command: one subcommand per module in this package."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from app import __version__
from app.cli import lab, monitor, profiles, serve, sessions, simulate, study
from app.cli.common import CliError, OneLineParser

COMMANDS = (serve, simulate, study, lab, monitor, sessions, profiles)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="fintwin", description="A live digital twin of a pectoral-fin robotic fish.")
    parser.add_argument("--version", action="version", version=f"fintwin {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except CliError as exc:
        print(f"fintwin {args.command}: error: {exc}", file=sys.stderr)
        return exc.code
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `fintwin monitor ... | head`: the reader left
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
