"""`mobile-arm inspect`: placeholder until its issue lands (the owner replaces this module)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    for name in ("inspect",):
        p = sub.add_parser(name, help=f"{name} (not built yet)")
        p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    raise RuntimeError(f"{args.command} is not built yet")
