"""``fintwin serve``."""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="(not yet)")
    p.set_defaults(run=lambda args: 1)
