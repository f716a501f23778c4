"""`mobile-arm config`: print the full default config file, or check one.

    mobile-arm config --print-default > robot.toml   # every section, every key, commented
    mobile-arm config --check robot.toml             # validate; errors name key and value
"""

from __future__ import annotations

import argparse

#: The core library's sections (mobile_arm.config), printed first.
CORE_SECTIONS = {name: ("mobile_arm.config", cls) for name, cls in (
    ("robot", "RobotConfig"), ("limits", "LimitsConfig"), ("filter", "FilterConfig"),
    ("mecanum", "MecanumConfig"))}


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
    """(section name → dataclass for every section with one, names of sections without)."""
    import importlib

    from mobile_arm.cli.common import SECTION_SCHEMAS
    from mobile_arm.config import SECTIONS

    homes = {**CORE_SECTIONS, **SECTION_SCHEMAS}
    found, missing = {}, []
    for name in SECTIONS:
        module, cls = homes[name]
        try:
            found[name] = getattr(importlib.import_module(module), cls)
        except (ImportError, AttributeError):
            missing.append(name)
    return found, missing


def run(args: argparse.Namespace) -> int:
    from mobile_arm.config import build_section, read_toml
    from mobile_arm.runtime.config import default_toml, load_settings

    found, missing = schemas()
    if args.print_default:
        print(default_toml(found, missing), end="")
        return 0
    data = read_toml(args.check)
    for name, cls in found.items():
        build_section(cls, data.get(name, {}), name)
    load_settings(args.check)
    unchecked = sorted(set(data) & set(missing))
    note = f"; sections without a schema yet (not checked): {unchecked}" if unchecked else ""
    print(f"{args.check}: ok ({len(found)} sections checked{note})")
    return 0
