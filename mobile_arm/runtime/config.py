"""The daemon's `[daemon]` section, the sections it runs on checked together, and the default
config file as text.

`settings_from(config)` takes every section the daemon relies on from the file `config` was
read from (`load_settings(path)` reads the file first) and cross-checks them before anything
connects; `default_toml(sections)` writes sections' defaults as TOML with each key's comment
from its dataclass source (`mobile-arm config --print-default`).
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
import re
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mobile_arm.config import Config, ConfigError, core_sections, require, within

CAMERAS = ("realsense", "file", "synthetic")


@dataclass(frozen=True)
class DaemonConfig:
    """Onboard daemon: camera rate, watchdog limits (s, m, rad), mission, recording. The control
    period is `filter.dt` (default 0.02 s: 50 Hz)."""

    camera_rate: float = 10.0  # perception thread rate (Hz); a real camera's frame rate caps it
    camera: str = "realsense"  # frame source: "realsense", "file" (camera_file) or "synthetic"
    camera_file: str = ""  # recorded frames (.npz, perception's format) for camera = "file"
    scene: str = ""  # scene file (TOML): the goal region or grasp target; with --sim the world too
    home: bool = True  # run the arm's homing cycle before anything moves
    grasp: bool = True  # after reaching the goal region, grasp the target (needs [goal] target)
    perception_timeout: float = 0.5  # obstacle map older than this while moving: fault (s)
    state_timeout: float = 0.25  # arm status or base feedback older than this: fault (s)
    state_jump: float = 0.05  # reported q moving more than this beyond 2 v_max dt per tick (m, rad)
    # A tick still running this many periods after its start: fault. Up to 2 the last command,
    # held 2 dt, stays within the filter's margin (A (2 dt)² / 2 ≤ 2.6 mm < 3.5 mm) and its
    # barrier (2 γ dt ≤ 1); 1.5 faulted `run --sim` on its own simulators' GIL contention.
    overrun: float = 2.0
    brake_timeout: float = 1.0  # the filter braking this long without recovering: fault (s)
    perceive_timeout: float = 5.0  # wait for the first fresh obstacle map (and target) (s)
    run_timeout: float = 120.0  # navigate + grasp must be done within this (s)
    # Space within this of the robot's bounding box at the start is taken as free without
    # being seen: the camera sees nothing nearer than perception.min_depth, nor beside and
    # behind the base, which the planner keeps its clearance from (m)
    start_clearance: float = 0.2
    look: bool = True  # look around before the navigation (scene missions): J1 and J3 sweeps
    look_j1: float = 0.9  # J1 sweep amplitude of the look-around (rad, each side)
    look_pitch: float = 0.5  # J3 tilt that points the camera down in the look-around (rad)
    supervisor_period: float = 0.002  # watchdog thread poll period (s)
    # 1-99: SCHED_FIFO priority of the control loop and the watchdog thread (needs root or
    # CAP_SYS_NICE; the systemd unit grants it); 0: normal scheduling.
    realtime_priority: int = 0
    record: str = ""  # Rerun recording of the run (.rrd); empty: none (or --record)
    live: str = ""  # stream the recording to a viewer at this URL; empty: none (or --live)

    def __post_init__(self) -> None:
        within("daemon", self, {
            "camera_rate": (0.0, 100.0, "Hz"), "perception_timeout": (0.0, 10.0, "s"),
            "state_timeout": (0.0, 5.0, "s"), "state_jump": (0.0, 1.0, "m or rad"),
            "brake_timeout": (0.0, 60.0, "s"), "perceive_timeout": (0.0, 120.0, "s"),
            "run_timeout": (0.0, 3600.0, "s"), "supervisor_period": (0.0, 0.1, "s")})
        within("daemon", self, {"overrun": (1.0, 50.0, "periods"),
                                "start_clearance": (0.0, 2.0, "m"),
                                "look_j1": (0.0, math.pi, "rad"),
                                "look_pitch": (0.0, math.pi, "rad")}, low_open=False)
        require("daemon", "realtime_priority", self.realtime_priority,
                0 <= self.realtime_priority <= 99, "0 (off) or a priority 1 … 99")
        require("daemon", "camera", self.camera, self.camera in CAMERAS, f"one of {CAMERAS}")
        require("daemon", "camera_file", self.camera_file,
                self.camera != "file" or bool(self.camera_file), "a path when camera = 'file'")


@dataclass(frozen=True)
class Settings:
    """The sections the daemon runs on, read from one file and cross-checked; the mission's
    (`grasp`, `planner`) and `recording` come from the same file with `core.section`."""

    core: Config
    daemon: DaemonConfig
    drivers: Any  # drivers.config.DriversConfig
    perception: Any  # perception.config.PerceptionConfig

    @property
    def source(self) -> Path | None:
        """The file the sections come from (the core config's; None: defaults)."""
        return self.core.source


def load_settings(path: str | Path | None = None) -> Settings:
    """Read and validate the sections the daemon uses from `path` (None: defaults), with the
    checks across sections; ConfigError names the first bad key and its value."""
    return settings_from(Config.load(path))


def settings_from(config: Config) -> Settings:
    """The sections the daemon uses, from the file `config` was read from (`Config.section`:
    not read again), with the checks across sections; ConfigError names the first bad key and
    its value."""
    from drivers.config import DriversConfig
    from mobile_arm.model.dh import joint_ranges
    from perception.config import PerceptionConfig

    daemon = config.section("daemon", DaemonConfig)
    f = config.filter
    gamma = max(f.gamma, f.joint_gamma)
    require("filter", "dt", f.dt, gamma * f.dt <= 1.0 + 1e-12,
            f"≤ 1 / max(filter.gamma, filter.joint_gamma) = {1.0 / gamma:g} s (γ dt ≤ 1)")
    require("daemon", "supervisor_period", daemon.supervisor_period,
            daemon.supervisor_period <= 0.25 * f.dt, f"≤ filter.dt / 4 = {0.25 * f.dt:g} s")
    lo, hi = joint_ranges(config.limits)[0]  # the look-around turns J1 by ± look_j1 from 0
    require("daemon", "look_j1", daemon.look_j1, daemon.look_j1 <= min(-lo, hi),
            f"≤ {min(-lo, hi):.4g} rad, within J1's range [{lo:.4g}, {hi:.4g}] rad each side")
    return Settings(config, daemon, config.section("drivers", DriversConfig),
                    config.section("perception", PerceptionConfig))


# -- printing the default file -------------------------------------------------------------


def default_toml(sections: dict[str, type]) -> str:
    """The full default config file: each section's dataclass (name → class, in order) with
    every key, its default and its comment."""
    parts = ["# mobile-arm configuration. Every key shows its default; keep only what you change.",
             "# Units are SI (m, rad, s) unless a key's name or comment says otherwise."]
    for name, cls in sections.items():
        parts.append("")
        parts.extend(_table(name, cls()))
    return "\n".join(parts) + "\n"


def _table(name: str, obj: Any) -> list[str]:
    cls = type(obj)
    lines = [*(f"# {t}" for t in textwrap.wrap(_first_line(cls), 96)), f"[{name}]"]
    comments = field_comments(cls)
    nested = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if type(value) in core_sections():  # that section of the file, printed as its own
            continue
        if dataclasses.is_dataclass(value):
            nested.append((f.name, value))
            continue
        above, inline = comments.get(f.name, ([], ""))
        lines.extend(f"# {c}" for c in above)
        text = _toml_value(value)
        entry = f"{f.name} = {text}" if text is not None else f"# {f.name} = (not set)"
        lines.append(f"{entry}  # {inline}" if inline else entry)
    for key, value in nested:
        lines.append("")
        lines.extend(_table(f"{name}.{key}", value))
    return lines


def _first_line(cls: type) -> str:
    doc = inspect.getdoc(cls) or cls.__name__
    return " ".join(doc.split("\n\n")[0].split())


_FIELD_RE = re.compile(r"^\s{4}(\w+)\s*:")
_COMMENT_RE = re.compile(r"^\s*#\s?(.*)$")


def field_comments(cls: type) -> dict[str, tuple[list[str], str]]:
    """Field name → (comment lines above it, comment at the end of its line), from the source."""
    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):
        return {}
    out: dict[str, tuple[list[str], str]] = {}
    above: list[str] = []
    names = {f.name for f in dataclasses.fields(cls)}
    for line in source.splitlines()[1:]:
        if m := _COMMENT_RE.match(line):
            above.append(m[1])
            continue
        m = _FIELD_RE.match(line)
        if m and m[1] in names and m[1] not in out:
            out[m[1]] = (above, _inline_comment(line))
        above = []
    return out


def _inline_comment(line: str) -> str:
    """The `# ...` comment ending a code line (outside string literals)."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            return line[i + 1:].strip()
    return ""


def _toml_value(value: Any) -> str | None:
    """TOML text of a default value; None for a value TOML cannot hold (None)."""
    if value is None:
        return None
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, str | Path):
        return json.dumps(str(value), ensure_ascii=False)
    if isinstance(value, tuple | list):
        items = [_toml_value(v) for v in value]
        if any(v is None for v in items):
            return None
        return "[" + ", ".join(items) + "]"  # type: ignore[arg-type]
    raise ConfigError(f"cannot write default value {value!r} as TOML")
