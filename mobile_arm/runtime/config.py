"""The daemon's `[daemon]` section, and the whole config file checked (or printed) as one.

`load_settings(path)` reads every section the daemon relies on and cross-checks them before
anything connects; `default_toml()` is the full default file, every key with its comment, as
`mobile-arm config --print-default` prints it.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mobile_arm.config import SECTIONS, Config, ConfigError, load_section, read_toml, require

CAMERAS = ("realsense", "file", "synthetic")

# Where each section's dataclass lives (module, class). Sections whose owner has not defined a
# dataclass yet are skipped by `section_types` (and reported as unchecked).
_SECTION_HOMES = {
    "robot": ("mobile_arm.config", "RobotConfig"),
    "limits": ("mobile_arm.config", "LimitsConfig"),
    "filter": ("mobile_arm.config", "FilterConfig"),
    "mecanum": ("mobile_arm.config", "MecanumConfig"),
    "perception": ("perception.config", "PerceptionConfig"),
    "drivers": ("drivers.config", "DriversConfig"),
    "planner": ("mobile_arm.planner", "PlannerConfig"),
    "grasp": ("mobile_arm.grasp", "GraspConfig"),
    "recording": ("mobile_arm.recording", "RecordingConfig"),
    "daemon": ("mobile_arm.runtime.config", "DaemonConfig"),
}


@dataclass(frozen=True)
class DaemonConfig:
    """Onboard daemon: camera rate, watchdog limits (s, m, rad), mission, recording. The control
    period is `filter.dt` (default 0.02 s: 50 Hz)."""

    camera_rate: float = 10.0  # perception thread rate (Hz); a real camera's frame rate caps it
    camera: str = "realsense"  # frame source: "realsense", "file" (camera_file) or "synthetic"
    camera_file: str = ""  # recorded frames (.npz, perception's format) for camera = "file"
    sim_camera_width: int = 320  # synthetic camera image size of `run --sim` (px)
    sim_camera_height: int = 240
    scene: str = ""  # scene file (TOML): the goal region or grasp target; with --sim the world too
    home: bool = True  # run the arm's homing cycle before anything moves
    grasp: bool = True  # after reaching the goal region, grasp the target (needs [goal] target)
    perception_timeout: float = 0.5  # obstacle map older than this while moving: fault (s)
    state_timeout: float = 0.15  # arm status or base feedback older than this: fault (s)
    state_jump: float = 0.05  # reported q moving more than this beyond 2 v_max dt per tick (m, rad)
    overrun: float = 1.5  # a tick still running this many periods after its start: fault
    brake_timeout: float = 1.0  # the filter braking this long without recovering: fault (s)
    perceive_timeout: float = 5.0  # wait for the first fresh obstacle map (and target) (s)
    run_timeout: float = 120.0  # navigate + grasp must be done within this (s)
    supervisor_period: float = 0.002  # watchdog thread poll period (s)
    record: str = ""  # Rerun recording of the run (.rrd); empty: none (or --record)
    live: str = ""  # stream the recording to a viewer at this URL; empty: none (or --live)

    def __post_init__(self) -> None:
        for key in ("camera_rate", "perception_timeout", "state_timeout", "state_jump",
                    "brake_timeout", "perceive_timeout", "run_timeout", "supervisor_period"):
            v = getattr(self, key)
            require("daemon", key, v, v > 0, "a positive number")
        require("daemon", "overrun", self.overrun, self.overrun >= 1.0, "≥ 1 period")
        require("daemon", "camera", self.camera, self.camera in CAMERAS, f"one of {CAMERAS}")
        require("daemon", "camera_file", self.camera_file,
                self.camera != "file" or bool(self.camera_file), "a path when camera = 'file'")
        for key in ("sim_camera_width", "sim_camera_height"):
            v = getattr(self, key)
            require("daemon", key, v, 16 <= v <= 4096, "16 … 4096 px")


@dataclass(frozen=True)
class Settings:
    """Every section the daemon uses, read from one file and cross-checked."""

    core: Config
    daemon: DaemonConfig
    drivers: Any  # drivers.config.DriversConfig
    perception: Any  # perception.config.PerceptionConfig
    source: Path | None = None


def load_settings(path: str | Path | None = None) -> Settings:
    """Read and validate the daemon's sections of `path` (None: defaults); ConfigError names
    the first bad key. Also checks every other section that has a schema."""
    from drivers.config import DriversConfig
    from perception.config import PerceptionConfig

    for name, cls in section_types().items():
        load_section(name, cls, path)
    daemon = load_section("daemon", DaemonConfig, path)
    core = Config.load(path)
    f = core.filter
    gamma = max(f.gamma, f.joint_gamma)
    require("filter", "dt", f.dt, gamma * f.dt <= 1.0 + 1e-12,
            f"≤ 1 / max(filter.gamma, filter.joint_gamma) = {1.0 / gamma:g} s (γ dt ≤ 1)")
    require("daemon", "supervisor_period", daemon.supervisor_period,
            daemon.supervisor_period <= 0.25 * f.dt, f"≤ filter.dt / 4 = {0.25 * f.dt:g} s")
    return Settings(core, daemon, load_section("drivers", DriversConfig, path),
                    load_section("perception", PerceptionConfig, path),
                    Path(path) if path is not None else None)


def section_types() -> dict[str, type]:
    """Section name → its dataclass, for every section whose owner defines one."""
    out: dict[str, type] = {}
    for name in SECTIONS:
        module, cls_name = _SECTION_HOMES[name]
        try:
            cls = getattr(importlib.import_module(module), cls_name)
        except (ImportError, AttributeError):
            continue
        if dataclasses.is_dataclass(cls):
            out[name] = cls
    return out


def unchecked_sections() -> list[str]:
    """Sections of the config file that have no schema yet (accepted, not validated)."""
    return [name for name in SECTIONS if name not in section_types()]


def check_file(path: str | Path) -> list[str]:
    """Validate every section of `path` that has a schema; returns the sections checked.
    Raises ConfigError naming the key and the bad value."""
    read_toml(path)
    load_settings(path)
    return list(section_types())


# -- printing the default file -------------------------------------------------------------


def default_toml() -> str:
    """The full default config file: every section with a schema, every key, its comment."""
    parts = ["# mobile-arm configuration. Every key shows its default; delete what you keep.",
             "# Units are SI (m, rad, s) unless a key's name or comment says otherwise."]
    for name in unchecked_sections():
        parts.append(f"# [{name}]: no settings yet")
    for name, cls in section_types().items():
        parts.append("")
        parts.extend(_table(name, cls()))
    return "\n".join(parts) + "\n"


def _table(name: str, obj: Any) -> list[str]:
    cls = type(obj)
    lines = [f"# {_first_line(cls)}", f"[{name}]"]
    comments = field_comments(cls)
    nested = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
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
