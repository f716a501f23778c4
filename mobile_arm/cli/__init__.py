"""The `mobile-arm` command: one entry point, subcommands registered by each package.

Every command module exposes ``register(sub)``; it imports only the standard library at module
level so that ``mobile-arm --help`` starts fast, and imports what its command needs in its
``run`` function.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import drivers.cli
import perception.cli
from mobile_arm.cli import check, config, inspect, run, sim

COMMANDS = (check, sim, inspect, run, config, drivers.cli, perception.cli)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mobile-arm",
        description="Configuration-aware safe control (CBF) for a mobile robotic arm.",
    )
    parser.add_argument("--config", help="TOML config file (default: built-in defaults)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in COMMANDS:
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Parse `argv`, run the chosen subcommand, return its exit code."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except KeyboardInterrupt:
        return 130
    except (ValueError, OSError, RuntimeError) as e:
        print(f"mobile-arm {args.command}: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
