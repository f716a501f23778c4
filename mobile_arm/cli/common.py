"""Helpers every `mobile-arm` command shares: the whole config file checked up front, one-line
errors and notices, and signals turned into exceptions.

Standard library only at module level (so `mobile-arm --help` stays fast); a section's schema
module is imported only when the file has that section.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import logging
import math
import os
import re
import signal
import stat
import sys
import typing
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from types import FrameType
from typing import Any

from mobile_arm.signals import INTERRUPTS, handled

EXIT_SIGINT = 130


@dataclasses.dataclass(frozen=True)
class ConfigFile:
    """A config file read and checked as a whole: the core `Config`, which holds every other
    section present in the file (`section(name)` builds the defaults of one that is absent)."""

    core: Any  # mobile_arm.config.Config

    @property
    def path(self) -> Path | None:
        """The file (None: defaults)."""
        return self.core.source

    def section(self, name: str) -> Any:
        """The dataclass of section `name` (from the file, or its defaults)."""
        return self.core.section(name, schema(name))


def load_config_file(path: str | Path | None, option: str = "--config") -> ConfigFile:
    """Read `path` (None: defaults) and validate every section in it; ConfigError names the
    first bad key and value. The file is read here only (its sections are kept in the `Config`,
    see `Config.section`); nothing is printed and no port is opened before this passes."""
    from mobile_arm.config import SECTIONS, Config, read_toml

    if path is not None:
        check_input_path(option, path)
    data = read_toml(path)
    core = Config.from_tables(data, path)
    for name in data:
        if SECTIONS[name] is not None:
            core.section(name, schema(name))
    return ConfigFile(core)


def schema(name: str) -> Any:
    """The dataclass of config section `name` (`mobile_arm.config.SECTIONS`), imported on
    first use."""
    from mobile_arm.config import SECTIONS, Config

    home = SECTIONS[name]
    if home is None:  # a core section: a field of Config
        return typing.get_type_hints(Config)[name]
    module, cls = home.split(":")
    return getattr(importlib.import_module(module), cls)


#: Options that name files a command reads, and files it writes (`check_paths`).
INPUT_OPTIONS = ("config", "scene", "source", "camera_file")
OUTPUT_OPTIONS = ("record", "trajectory", "out")


def check_output_path(option: str, path: str | Path) -> None:
    """OSError unless a new file can be written at `path` (its folder exists and is writable,
    it is not a folder, a pipe or the command's own standard output): checked before a command
    starts, not found out at its end."""
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    if target.is_dir():
        raise OSError(f"{option} {path}: is a folder, expected a file name")
    if not folder.is_dir():
        raise OSError(f"{option} {path}: folder {folder} does not exist")
    if target.exists():
        mode = target.stat().st_mode
        if stat.S_ISFIFO(mode) or stat.S_ISSOCK(mode):
            raise OSError(f"{option} {path}: is a pipe or socket, expected a file name")
        if _is_stdout(target):
            raise OSError(f"{option} {path}: is this command's standard output, expected a file")
    if not os.access(folder, os.W_OK) or (target.exists() and not os.access(target, os.W_OK)):
        raise OSError(f"{option} {path}: not writable")


def check_input_path(option: str, path: str | Path) -> None:
    """OSError for an input that exists but is a pipe or socket (reading it would block);
    a missing file is left to its reader, which says so."""
    target = Path(path)
    if target.exists() and (stat.S_ISFIFO(m := target.stat().st_mode) or stat.S_ISSOCK(m)):
        raise OSError(f"{option} {path}: is a pipe or socket, expected a file")


def _is_stdout(path: Path) -> bool:
    """Whether `path` is the file the command's standard output goes to (/dev/null aside)."""
    try:
        out = os.fstat(1)
    except OSError:
        return False
    here = path.stat()
    return (here.st_dev, here.st_ino) == (out.st_dev, out.st_ino) and (
        path.resolve() != Path(os.devnull))


def _same_file(a: str, b: str) -> bool:
    if os.path.exists(a) and os.path.exists(b):
        return os.path.samefile(a, b)
    return os.path.realpath(a) == os.path.realpath(b)


def check_paths(args: argparse.Namespace, inputs: Sequence[tuple[str, Any]] = (),
                outputs: Sequence[tuple[str, Any]] = ()) -> None:
    """Before anything runs: the command's input options (and `inputs`, e.g. paths its config
    file names) are no pipes; every output option (and `outputs`) names a writable file that
    is none of the inputs and no other output (the same file by `os.path.samefile`, links
    included, or the same resolved path). ValueError or OSError names both."""
    def given(names: Sequence[str]) -> list[tuple[str, str]]:
        return [(f"--{n.replace('_', '-')}", str(v)) for n in names
                if isinstance(v := getattr(args, n, None), str | Path) and str(v)]

    named = given(INPUT_OPTIONS) + [(o, str(p)) for o, p in inputs if p]
    for option, path in named:
        check_input_path(option, path)
    for option, value in given(OUTPUT_OPTIONS) + [(o, str(p)) for o, p in outputs if p]:
        for other, path in named:
            if _same_file(value, path):
                if (other, path) == (option, value):
                    continue  # the same option seen twice (the command line, then the config)
                raise ValueError(f"{option} {value} is the same file as {other} {path}: "
                                 "refusing to overwrite it; name another output file")
        check_output_path(option, value)
        named.append((option, value))


def write_trajectory(path: str, names: Sequence[str], q: Any, t: Any, *,
                     quiet: bool = False) -> None:
    """The trajectory CSV of `sim` and `run --sim`: a header `t,` + the full model's joint
    names, one row per sample: t (s; a number: samples `t` apart from 0, or (n,) times) and
    q (n, nq) in the model's units. Says "trajectory written to PATH" unless `quiet`."""
    import numpy as np

    Q = np.asarray(q, dtype=float)
    times = np.arange(len(Q)) * t if np.ndim(t) == 0 else np.asarray(t, dtype=float)
    try:
        with open(path, "w") as f:
            f.write("t," + ",".join(names) + "\n")
            for ti, row in zip(times, Q, strict=True):
                f.write(f"{ti:.4f}," + ",".join(f"{v:.6f}" for v in row) + "\n")
    except OSError as e:
        raise OSError(f"cannot write the trajectory to {path}: {e.strerror or e}") from None
    if not quiet:
        print(f"trajectory written to {path}")


def number(low: float, high: float, unit: str = "", *, low_open: bool = True) -> Any:
    """An argparse `type` for a finite float in (low, high] (or [low, high]), in `unit`; its
    error names the range, the unit and the text given (a word, NaN or a value outside)."""
    span = f"{'(' if low_open else '['}{low:g}, {high:g}]{' ' + unit if unit else ''}"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        above = value > low if low_open else value >= low
        if not (math.isfinite(value) and above and value <= high):
            raise argparse.ArgumentTypeError(f"expected a number in {span}, got {text}")
        return value

    parse.__name__ = "number"
    return parse


@contextmanager
def recording(args: argparse.Namespace, application_id: str = "mobile_arm",
              stream: Any = None, ticks: Callable[[], int] | None = None) -> Iterator[Any]:
    """The command's `Recorder` (``--record``, ``--live``, ``[recording]``), closed at the end
    of the block with one line on `stream` (default stdout) saying what became of the file:
    written, incomplete, or not written. On an interruption the recording gets the outcome
    "interrupted" (`interruption`), the line says so first ("interrupted at tick N; ...") and
    the interruption goes on. `ticks()`: the run's last tick where the recorder may not see
    it (recording off); default the recorder's."""
    from mobile_arm.recording import Recorder

    rec = Recorder.from_args(args, application_id)
    out = sys.stdout if stream is None else stream
    try:
        yield rec
    except KeyboardInterrupt as e:
        tick = max(rec.tick, ticks() if ticks is not None else -1, 0)
        outcome = interruption(e, tick)
        rec.log_outcome(outcome["outcome"], outcome["reason"], {"ticks": tick})
        rec.close()
        line = rec.report()
        print(f"interrupted at tick {tick}" + (f"; {line}" if line else ""),
              file=sys.stderr, flush=True)
        raise
    rec.close()
    if (line := rec.report()) is not None:
        print(line, file=out, flush=True)


def interruption(e: KeyboardInterrupt, tick: int) -> dict[str, Any]:
    """The outcome of a run stopped by `e` (Ctrl-C, or `Terminated`) at `tick`, as a run's
    JSON summary and its recording say it: outcome "interrupted", reason, ticks, exit code."""
    name = e.name if isinstance(e, Terminated) else "SIGINT"
    code = e.exit_code if isinstance(e, Terminated) else EXIT_SIGINT
    return {"outcome": "interrupted", "reason": f"stopped by {name} at tick {tick}",
            "ticks": tick, "exit_code": code}


class UsageError(Exception):
    """A command line that parses but does not make sense (two options that exclude each
    other): one line and exit 2, like argparse's own errors."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, SIGHUP or SIGQUIT, raised in the main thread like Ctrl-C so every cleanup path
    stops the robot; `signum` is the signal, `exit_code` 128 + signum."""

    def __init__(self, signum: int = signal.SIGTERM) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum
        self.name = signal.Signals(signum).name
        self.exit_code = 128 + signum


def _raise_interrupt(signum: int, frame: FrameType | None) -> None:
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Terminated(signum)


@contextmanager
def signals_as_exceptions(*, keep_ignored: bool = True) -> Iterator[None]:
    """Within the block, SIGTERM, SIGHUP and SIGQUIT raise `Terminated` and SIGINT
    KeyboardInterrupt in the main thread (`signals.handled`: with `keep_ignored`, ignored
    signals stay ignored; the previous handlers come back after it; elsewhere than in the main
    thread, a no-op)."""
    with handled(INTERRUPTS, _raise_interrupt, keep_ignored=keep_ignored):
        yield


@contextmanager
def signals_deferred() -> Iterator[None]:
    """Within the block, the interrupting signals (`INTERRUPTS`) are recorded, not raised, so a
    second Ctrl-C cannot cut a robot's stop short; after it, the first one recorded is raised
    as usual. Python runs signal handlers in the main thread whichever thread the OS delivers
    to, so this holds with driver threads running (a `pthread_sigmask` of the main thread does
    not: the OS hands the signal to another thread). Elsewhere than in the main thread, a
    no-op."""
    pending: list[int] = []
    old: dict[int, Any] = {}
    try:
        with handled(INTERRUPTS, lambda signum, frame: pending.append(signum)) as old:
            yield
    finally:  # also when the block raised: the signal, with that error as its context
        if pending and callable(handler := old.get(pending[0])):
            handler(pending[0], None)


_API_HINTS = (  # Python API advice in library messages → what an operator types
    (re.compile(r"call recover\(\), then home\(\) or unlock\(\)"),
     "run `mobile-arm arm home` (or `mobile-arm arm unlock`)"),
    (re.compile(r"home\(\) or unlock\(\)"), "`mobile-arm arm home` or `mobile-arm arm unlock`"),
    (re.compile(r"\(home or unlock first\)"),
     "(run `mobile-arm arm home` or `mobile-arm arm unlock` first)"),
    (re.compile(r"[,;]? ?call recover\(\)"), ""),
)


def operator_text(message: str) -> str:
    """A library message as the command line says it: one line, no Python API hints."""
    text = " ".join(str(message).split())
    for pattern, replacement in _API_HINTS:
        text = pattern.sub(replacement, text)
    return text


class CommandLine:
    """Where a command's notices and errors go: `mobile-arm CMD: <kind>: <one line>` on
    stderr."""

    def __init__(self, command: str) -> None:
        self.prefix = f"mobile-arm {command}"

    def notice(self, message: str) -> None:
        print(f"{self.prefix}: notice: {operator_text(message)}", file=sys.stderr, flush=True)

    def error(self, message: str) -> None:
        print(f"{self.prefix}: error: {operator_text(message)}", file=sys.stderr, flush=True)

    @contextmanager
    def notices(self) -> Iterator[None]:
        """Show Python warnings and WARNING log records as one-line notices, each text once;
        ERROR records are left to the exception that reports the same fault."""
        seen: set[str] = set()

        def once(text: str) -> None:
            if text not in seen:
                seen.add(text)
                self.notice(text)

        class _Handler(logging.Handler):
            def emit(self, record: logging.LogRecord) -> None:
                if record.levelno < logging.ERROR:
                    once(record.getMessage())

        handler = _Handler(logging.WARNING)
        root = logging.getLogger()
        old_level = root.level
        root.addHandler(handler)
        root.setLevel(logging.WARNING)
        with warnings.catch_warnings():
            warnings.simplefilter("always")
            warnings.showwarning = lambda message, *a, **k: once(str(message))
            try:
                yield
            finally:
                root.removeHandler(handler)
                root.setLevel(old_level)


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line naming the command and pointing at
    its --help (exit 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class DefaultsFormatter(argparse.HelpFormatter):
    """Help that shows each option's default, unless it has none or the text already says
    (a float as the user would type it: 1, not 1.0)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (default is None or default is False or default is argparse.SUPPRESS
                or "default" in text.lower() or not action.option_strings):
            return text
        shown = f"{default:g}" if isinstance(default, float) else "%(default)s"
        return f"{text} (default: {shown})"


def count(minimum: int = 1) -> Any:
    """An argparse `type` for an integer ≥ `minimum`."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer ≥ {minimum}, got {value}")
        return value

    parse.__name__ = f"integer ≥ {minimum}"
    return parse
