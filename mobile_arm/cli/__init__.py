"""The `mobile-arm` command: one entry point, subcommands registered by each package.

Every command module exposes ``register(sub)``; it imports only the standard library at module
level so that ``mobile-arm --help`` starts fast, and imports what its command needs in its
``run`` function. Before a command runs, the whole config file is validated
(`common.load_config_file`, passed on as ``args.config_file``); errors raised as ValueError,
OSError or RuntimeError become one line ``mobile-arm CMD: error: ...`` and exit 1; Ctrl-C exits
130 and SIGTERM, SIGHUP (terminal closed), SIGQUIT 128 + signal number, all as exceptions, so
every command's cleanup stops the robot.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Iterator, Sequence

from mobile_arm.cli.common import (
    EXIT_SIGINT,
    CommandLine,
    DefaultsFormatter,
    OneLineParser,
    Terminated,
    UsageError,
    check_paths,
    load_config_file,
    signals_as_exceptions,
)
from mobile_arm.errors import MobileArmError
from mobile_arm.exit_codes import ExitCode

#: The command modules, in `--help` order; imported when the parser is built (inside
#: `main`'s signal handling, so a Ctrl-C during start-up is exit 130, not a traceback).
COMMANDS = ("check", "sim", "inspect", "run", "config", "drivers", "perceive", "record_camera")
CONFIG_HELP = "TOML config file (default: built-in defaults); before or after the command"
#: Commands that stop on every stop signal from the start, also one their caller ignores (a
#: script's background job ignores SIGINT): the daemon, which installs its own handlers later.
DAEMONS = ("run",)


class _Version(argparse.Action):
    """`--version`: the installed distribution's version and the safety filter's kernels in
    use, C or numpy (looked up only when asked)."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS,
                 **kwargs: object) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS,
                         help="print the version and exit")

    def __call__(self, parser: argparse.ArgumentParser, *args: object) -> None:
        from importlib.metadata import PackageNotFoundError, version

        from mobile_arm.safety import kernels

        try:
            text = version("mobile-arm")
        except PackageNotFoundError:
            text = "unknown (not installed)"
        print(f"mobile-arm {text} (kernels: {kernels.IMPLEMENTATION})")
        parser.exit(0)


def build_parser() -> argparse.ArgumentParser:
    """The `mobile-arm` parser: every command, `--config` accepted at any level."""
    parser = OneLineParser(
        prog="mobile-arm",
        description="Configuration-aware safe control (CBF) for a mobile robotic arm.",
        formatter_class=DefaultsFormatter,
    )
    parser.add_argument("--version", action=_Version)
    parser.add_argument("--config", help=CONFIG_HELP)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"mobile_arm.cli.{name}").register(sub)
    for p in _subparsers(parser):
        p.formatter_class = DefaultsFormatter
        if not any("--config" in a.option_strings for a in p._actions):
            p.add_argument("--config", default=argparse.SUPPRESS, help=CONFIG_HELP)
    return parser


def _subparsers(parser: argparse.ArgumentParser) -> Iterator[argparse.ArgumentParser]:
    """Every parser below `parser` (commands and their actions)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for p in dict.fromkeys(action.choices.values()):
                yield p
                yield from _subparsers(p)


def main(argv: Sequence[str] | None = None) -> int:
    """Parse `argv`, validate the config file, run the chosen subcommand, return its exit
    code."""
    args = sys.argv[1:] if argv is None else list(argv)
    if sys.stderr is None:  # started with stderr closed (`2>&-`): print(file=None) would
        sys.stderr = open(os.devnull, "w")  # noqa: SIM115 (for the whole process)
    parsed: argparse.Namespace | None = None
    try:
        with signals_as_exceptions(keep_ignored=_command(args) not in DAEMONS):
            try:
                parser = build_parser()
                if sum(a == "--config" or a.startswith("--config=") for a in args) > 1:
                    parser.error("--config given twice: give one config file")
                parsed = parser.parse_args(args)
                return _run(parsed)
            except KeyboardInterrupt as e:  # said within the handlers: a second one is caught
                _interrupted(e, parsed, _command(args))
                raise
    except KeyboardInterrupt as e:  # and Terminated: SIGTERM, SIGHUP, SIGQUIT
        return e.exit_code if isinstance(e, Terminated) else EXIT_SIGINT
    except BrokenPipeError:  # the reader went away (`| head`): stop writing, quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141


def _command(args: Sequence[str]) -> str | None:
    """The command `args` name, before parsing: the first word that is neither an option nor
    the value of --config."""
    words = iter(args)
    for word in words:
        if word == "--config":
            next(words, None)
        elif not word.startswith("-"):
            return word
    return None


def _interrupted(e: KeyboardInterrupt, args: argparse.Namespace | None, command: str | None
                 ) -> None:
    """The line of a stop signal that reached the command line (before a recorder said what it
    wrote; the daemon's outside its own handling, before or after it): what it left undone."""
    record = getattr(args, "record", None)
    recorder = sys.modules.get("mobile_arm.recording.recorder")
    if record and (recorder is None or str(record) not in recorder.REPORTED):
        print(f"interrupted before the run started; recording {record} not written",
              file=sys.stderr, flush=True)
    elif command in DAEMONS:
        name = e.name if isinstance(e, Terminated) else "SIGINT"
        print(f"mobile-arm {command}: stopped by {name}; no driver connected", file=sys.stderr,
              flush=True)


def _run(args: argparse.Namespace) -> int:
    """Validate the config file, run the command; its errors as one line (exit 1)."""
    out = CommandLine(args.command)
    try:
        with out.notices():
            args.config_file = load_config_file(args.config)
            check_paths(args)
            return int(args.run(args) or 0)
    except UsageError as e:
        out.error(f"{e} (see mobile-arm {args.command} --help)")
        return int(ExitCode.USAGE)
    except (ValueError, RuntimeError, MobileArmError) as e:
        out.error(str(e))
        return 1
    except OSError as e:
        if isinstance(e, BrokenPipeError):
            raise
        out.error(f"{e.strerror}: {e.filename}" if e.strerror and e.filename else str(e))
        return 1


if __name__ == "__main__":
    sys.exit(main())
