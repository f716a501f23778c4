"""`mobile-arm` subcommands of the perception package."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    """Add this package's subcommands to the `mobile-arm` parser."""
