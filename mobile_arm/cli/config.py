"""`mobile-arm config`: print the full default config file, or check one.

    mobile-arm config --print-default > robot.toml   # every section, every key, commented
    mobile-arm config --check robot.toml             # validate; errors name key and value
"""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("config", help="print the default config file or check one",
                       description="Print the full default config file (every section and "
                       "key with its comment), or validate one: errors name the key and the "
                       "bad value.")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--print-default", action="store_true",
                      help="print the full default file (every key with its comment)")
    what.add_argument("--check", metavar="FILE", help="validate FILE: every section and key")
    p.set_defaults(run=run)


def schemas() -> tuple[dict[str, type], list[str]]:
    """(section name → dataclass for every section with one, names of sections without), in
    the order of `mobile_arm.config.SECTIONS`."""
    from mobile_arm.cli.common import _schema
    from mobile_arm.config import SECTIONS

    found = {name: _schema(name, missing_ok=True) for name in SECTIONS}
    return ({name: cls for name, cls in found.items() if cls is not None},
            [name for name, cls in found.items() if cls is None])


def run(args: argparse.Namespace) -> int:
    from mobile_arm.cli.common import load_config_file
    from mobile_arm.runtime.config import default_toml, settings_from

    found, missing = schemas()
    if args.print_default:
        print(default_toml(found, missing), end="")
        return 0
    same = args.config is not None and Path(args.config) == Path(args.check)
    file = args.config_file if same else load_config_file(args.check)
    settings_from(file.core)  # the checks across sections
    unchecked = sorted(set(file.core.file_tables()) & set(missing))
    note = f"; sections without a schema yet (not checked): {unchecked}" if unchecked else ""
    print(f"{args.check}: ok ({len(found)} sections checked{note})")
    return 0
