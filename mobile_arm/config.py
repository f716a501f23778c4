"""One TOML file configures the robot; every entry has a default.

Sections are frozen dataclasses. A section owned by another package (``perception``, ``drivers``)
defines its own dataclass and builds it with :meth:`Config.section` from the file `Config.load`
read (or reads it alone with :func:`load_section`), so every package shares one file, one parser
and one kind of error. Units are SI (m, rad, s) unless a field's name says otherwise.
"""

from __future__ import annotations

import dataclasses
import math
import os
import stat
import tomllib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")

#: The one registry of config sections, in file order: name → where its dataclass lives
#: ("module:Class"; None for the core sections, which are fields of `Config`). A section not
#: listed here is an error; a package adding a section adds its line here, and nothing else.
SECTIONS: dict[str, str | None] = {
    "robot": None, "limits": None, "filter": None, "mecanum": None,
    "perception": "perception.config:PerceptionConfig",
    "drivers": "drivers.config:DriversConfig",
    "planner": "mobile_arm.planning.planner:PlannerConfig",
    "grasp": "mobile_arm.planning.grasp:GraspConfig",
    "recording": "mobile_arm.recording.recorder:RecordingConfig",
    "daemon": "mobile_arm.runtime.config:DaemonConfig",
    "sim": "mobile_arm.sim.config:SimConfig",
}


class ConfigError(ValueError):
    """A config entry is missing, mistyped or out of range; the message names the key."""


def require(section: str, key: str, value: Any, ok: bool, expected: str) -> None:
    """Raise ConfigError naming `section.key` unless `ok`."""
    if not ok:
        raise ConfigError(f"{section}.{key} = {value!r}: expected {expected}")


def within(section: str, obj: Any, ranges: Mapping[str, tuple[float, float, str]], *,
           low_open: bool = True) -> None:
    """Every value of each key of `obj` (a number or a tuple of numbers) finite, > lo (≥ lo
    unless `low_open`) and ≤ hi: the physically plausible range of that key, in its unit;
    ConfigError naming `section.key`, the value and the range otherwise."""
    for key, (lo, hi, unit) in ranges.items():
        v = getattr(obj, key)
        values = v if isinstance(v, tuple) else (v,)
        ok = all(math.isfinite(x) and (lo < x if low_open else lo <= x) and x <= hi
                 for x in values)
        span = f"{'(' if low_open else '['}{lo:g}, {hi:g}]"
        require(section, key, v, ok, f"value(s) in {span} {unit}".rstrip())


#: `RobotConfig.protect` choices: every body the robot carries, or the paper's abstraction.
PROTECT_CHOICES = ("whole_robot", "paper")


@dataclass(frozen=True)
class RobotConfig:
    """Geometry of the mobile base, arm mount, link capsules, camera and tool.

    `protect = "whole_robot"` (default) makes the corners of the base, camera and tool boxes
    edge points; `"paper"` keeps the paper's abstraction (joint points J1, J2, J3, J5, J6 with
    their capsules, and the base corners), leaving camera and gripper unprotected.
    """

    base_size: tuple[float, float, float] = (0.42, 0.40, 0.20)  # length x, width y, height z (m)
    arm_mount: tuple[float, float, float] = (0.10, 0.0, 0.20)  # arm's base in the base frame (m)
    link_radius: float = 0.03  # capsule radius of every arm link (m), unless link_radii is set
    # Per-link capsule radii J1-J2, J2-J3, J3-J5, J5-J6 (m); empty: link_radius for all four.
    link_radii: tuple[float, ...] = ()
    # Camera on the link between J3 and J4, as xyz (m) and rpy (rad) in the J3 frame: on top of
    # the forearm (x3 is "up" at the zero pose, y3 along the forearm), looking along the forearm
    # and tilted 30° down.
    camera_xyz: tuple[float, float, float] = (0.045, 0.06, 0.0)  # position in the J3 frame (m)
    camera_rpy: tuple[float, float, float] = (-2 * math.pi / 3, math.pi / 2, 0.0)  # rpy (rad)
    # RealSense D435 body (m) along the camera axes x (width), y (height), z (depth); centred on
    # the optical frame in x and y, reaching from the front glass (z = 0) back to z = −depth.
    camera_size: tuple[float, float, float] = (0.090, 0.025, 0.025)
    # Gripper box (m): x and y across the J6 frame, and its length beyond J6 (away from J5).
    tool_size: tuple[float, float, float] = (0.05, 0.03, 0.06)
    tool_offset: float = 0.05  # tool point beyond J6 (along −z6), between the fingers (m)
    protect: str = "whole_robot"  # points kept clear: "whole_robot" | "paper" (see above)

    def __post_init__(self) -> None:
        within("robot", self, {"base_size": (0.0, 5.0, "m"), "camera_size": (0.0, 0.5, "m"),
                                "tool_size": (0.0, 0.5, "m")})
        require("robot", "link_radius", self.link_radius, 0 <= self.link_radius <= 0.2,
                "a radius in [0, 0.2] m")
        radii = self.link_radii
        ok = len(radii) in (0, 4) and all(r >= 0 for r in radii)
        require("robot", "link_radii", radii, ok, "[] or 4 radii ≥ 0 m (J1-J2 … J5-J6)")
        ok = self.protect in PROTECT_CHOICES
        require("robot", "protect", self.protect, ok, f"one of {list(PROTECT_CHOICES)}")

    @property
    def capsule_radii(self) -> tuple[float, float, float, float]:
        """Radii (m) of the four arm link capsules J1-J2, J2-J3, J3-J5, J5-J6."""
        radii = self.link_radii or (self.link_radius,) * 4
        return (radii[0], radii[1], radii[2], radii[3])


#: Mirobot joint speed limits J1..J6 (deg/s): the datasheet's and the firmware's factory $11x
#: (reset.xml, deg/min / 60), see drivers/README.md (protocol notes). The firmware ones bind
#: the arm's real speed.
DATASHEET_SPEED_DEG_S = (31.0, 65.0, 28.0, 110.0, 33.0, 66.0)
FIRMWARE_SPEED_DEG_S = (30.0, 25.0, 30.0, 30.0, 25.0, 2500.0 / 60.0)


#: The Mirobot firmware's factory soft limits J1..J6 as (min, max) degrees: $13x / −$14x
#: (drivers/README.md, protocol notes). The arm refuses a target outside them.
FIRMWARE_RANGE_DEG = (
    (-100.0, 160.0), (-30.0, 70.0), (-170.0, 60.0), (-350.0, 350.0), (-205.0, 36.0),
    (-360.0, 360.0),
)


@dataclass(frozen=True)
class LimitsConfig:
    """Joint ranges and velocity limits: joints in rad/s (J1..J6), base in m/s and rad/s.

    `joint_range_deg` are the arm firmware's soft limits (set them to the board's $13x / $14x);
    the model's joint ranges are these ∩ the DH table's (`mobile_arm.model.dh.joint_ranges`), so
    the model, workspace, goal region, IK, filter, planner and the arm driver all use one range
    and nothing is planned that the arm refuses. The firmware simulator takes them as its own.
    """

    # Joint speed limits J1..J6 (rad/s): the smaller of the datasheet and firmware max speeds,
    # as the arm must follow every command the filter allows (or it lags behind the checked
    # trajectory).
    joint_velocity: tuple[float, ...] = tuple(
        math.radians(min(speeds))
        for speeds in zip(DATASHEET_SPEED_DEG_S, FIRMWARE_SPEED_DEG_S, strict=True)
    )
    base_velocity: tuple[float, float, float] = (0.5, 0.5, 1.0)  # |vx|, |vy| (m/s), |wz| (rad/s)
    base_travel: tuple[float, float, float] = (50.0, 50.0, 100.0)  # |x|, |y| (m), |yaw| (rad)
    # The firmware soft limits J1..J6 as [min, max] degrees (the board's $13x / −$14x).
    joint_range_deg: tuple[tuple[float, float], ...] = FIRMWARE_RANGE_DEG

    def __post_init__(self) -> None:
        n = len(self.joint_velocity)
        require("limits", "joint_velocity", self.joint_velocity, n == 6, "6 values (J1..J6)")
        ranges = self.joint_range_deg
        require("limits", "joint_range_deg", [list(r) for r in ranges], len(ranges) == 6,
                "6 [min, max] pairs in degrees (J1..J6)")
        for i, (lo, hi) in enumerate(ranges):
            require("limits", f"joint_range_deg[J{i + 1}]", [lo, hi], lo < hi,
                    "[min, max] with min < max (degrees)")
        within("limits", self, {"joint_velocity": (0.0, 10.0, "rad/s"),
                                 "base_velocity": (0.0, 5.0, "m/s, m/s, rad/s"),
                                 "base_travel": (0.0, 1e4, "m, m, rad")})


#: QP2 backends (`mobile_arm.safety.qp`); the first is the default, the measured winner
#: (tools/bench_qp.py).
QP_SOLVERS = ("daqp", "proxqp")


@dataclass(frozen=True)
class FilterConfig:
    """CBF safety filter (QP2) settings.

    `margin` is the distance δ (m) the filter keeps between every edge point's ball and every
    face. It must cover the FK curvature over one tick at the velocity limits, dt·A/(2γ) (A the
    largest edge-point acceleration, see `mobile_arm.safety.cbf`): the filter uses the larger of the
    two. The default is that bound for the default robot and limits (3.2 mm), rounded up.
    """

    dt: float = 0.02  # control period (s)
    gamma: float = 10.0  # class-K gain, alpha(h) = gamma h (1/s); needs gamma dt <= 1
    joint_gamma: float = 10.0  # class-K gain of the joint-limit barriers (1/s)
    margin: float = 0.0035  # distance kept to every face (m), ≥ the inter-tick bound
    solver: str = QP_SOLVERS[0]  # QP2 backend: "daqp" | "proxqp"

    def __post_init__(self) -> None:
        within("filter", self, {"dt": (0.0, 1.0, "s"), "gamma": (0.0, 1e4, "1/s"),
                                 "joint_gamma": (0.0, 1e4, "1/s")})
        require("filter", "margin", self.margin, 0 <= self.margin <= 0.5,
                "a distance in [0, 0.5] m")
        ok = self.solver in QP_SOLVERS
        require("filter", "solver", self.solver, ok, f"one of {list(QP_SOLVERS)}")


@dataclass(frozen=True)
class MecanumConfig:
    """Four-Mecanum-wheel base geometry (firmware convention, half sizes) and wheel limit."""

    half_wheelbase: float = 0.156  # a: centre to front axle (m)
    half_track: float = 0.176  # b: centre to wheel contact, sideways (m)
    wheel_radius: float = 0.05  # radius of every wheel (m)
    max_wheel_speed: float = 0.6  # rim speed limit of every wheel (m/s)

    def __post_init__(self) -> None:
        within("mecanum", self, {"half_wheelbase": (0.0, 2.0, "m"), "half_track": (0.0, 2.0, "m"),
                                  "wheel_radius": (0.0, 0.5, "m"),
                                  "max_wheel_speed": (0.0, 5.0, "m/s")})


@dataclass(frozen=True)
class Config:
    """The sections the core library owns, and the file they were read from: other packages'
    sections come from it with `section`, without reading the file again."""

    robot: RobotConfig = field(default_factory=RobotConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    mecanum: MecanumConfig = field(default_factory=MecanumConfig)
    source: Path | None = None  # file the config was read from, None for defaults
    # The file's tables as `read_toml` parsed them (None: not read yet; `section` reads them
    # from `source` on first use), and the sections `section` built from them.
    tables: Mapping[str, Any] | None = field(default=None, repr=False, compare=False)
    _sections: dict[tuple[str, type], Any] = field(
        default_factory=dict, init=False, repr=False, compare=False)

    @classmethod
    def load(cls, path: str | Path | None = None) -> Config:
        """Read `path` (TOML); missing entries keep their defaults. None gives all defaults."""
        return cls.from_tables(read_toml(path), path)

    @classmethod
    def from_tables(cls, tables: Mapping[str, Any], path: str | Path | None = None) -> Config:
        """The config of a file `read_toml` parsed into `tables` (from `path`)."""
        hints = typing.get_type_hints(cls)
        sections = {
            f.name: build_section(hints[f.name], tables.get(f.name, {}), f.name)
            for f in dataclasses.fields(cls)
            if f.name in SECTIONS
        }
        return cls(**sections, source=Path(path) if path is not None else None, tables=tables)

    def section(self, name: str, cls: type[T]) -> T:
        """Another package's section `name` of the file as dataclass `cls` (its defaults when
        absent), built and checked on the first call only."""
        key = (name, cls)
        if key not in self._sections:
            self._sections[key] = build_section(cls, self.file_tables().get(name, {}), name,
                                                core=self)
        return self._sections[key]

    def file_tables(self) -> Mapping[str, Any]:
        """The tables of `source` ({} for defaults), read once (a config built in code that
        names its file reads it here)."""
        if self.tables is None:
            object.__setattr__(self, "tables", read_toml(self.source))
        assert self.tables is not None
        return self.tables


#: The largest config or scene file read (bytes): a longer one is a mistake (a device, a log),
#: refused before it is read into memory.
MAX_TEXT_BYTES = 1 << 20


def read_text_file(path: str | Path, what: str, error: type[ValueError] = ValueError) -> str:
    """The UTF-8 text of the regular file `path` of at most `MAX_TEXT_BYTES`; `error` (one line
    naming `what`, e.g. "config file", and the path) for a missing file, a folder, anything
    that is not a regular file (a device, a pipe, a socket: never opened, it could block or
    never end), a longer file or one that is not UTF-8."""
    p = Path(path)
    try:
        mode = os.stat(p).st_mode
    except FileNotFoundError:
        raise error(f"{what} {p} does not exist") from None
    except OSError as e:
        raise error(f"{what} {p} cannot be read: {e.strerror or e}") from None
    if stat.S_ISDIR(mode):
        raise error(f"{what} {p} is a folder, expected a TOML file")
    if not stat.S_ISREG(mode):
        kind = "a pipe or socket" if stat.S_ISFIFO(mode) or stat.S_ISSOCK(mode) else "a device"
        raise error(f"{what} {p} is {kind}, expected a TOML file")
    too_long = error(f"{what} {p} is larger than {MAX_TEXT_BYTES >> 20} MiB: not a TOML "
                     "file of this kind")
    try:
        if os.stat(p).st_size > MAX_TEXT_BYTES:
            raise too_long
        with open(p, "rb") as f:
            raw = f.read(MAX_TEXT_BYTES + 1)
    except OSError as e:
        raise error(f"{what} {p} cannot be read: {e.strerror or e}") from None
    if len(raw) > MAX_TEXT_BYTES:
        raise too_long
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise error(f"{what} {p} is not UTF-8 text (a TOML file is)") from None


def read_toml(path: str | Path | None) -> dict[str, Any]:
    """Parse a config file (`read_text_file`) and reject unknown sections. None gives an empty
    mapping."""
    if path is None:
        return {}
    p = Path(path)
    try:
        data = tomllib.loads(read_text_file(p, "config file", ConfigError))
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"config file {p} is not valid TOML: {e}") from None
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise ConfigError(f"unknown config section(s) {unknown} in {p}; expected {list(SECTIONS)}")
    return data


def load_section(name: str, cls: type[T], path: str | Path | None = None) -> T:
    """Read one section of the config file into dataclass `cls`."""
    tables = read_toml(path)
    return build_section(cls, tables.get(name, {}), name, core=Config.from_tables(tables, path))


def build_section(cls: type[T], values: Any, prefix: str, core: Config | None = None) -> T:
    """Build dataclass `cls` from a TOML table, checking every key and value type. A field of
    `cls` typed as a core section (e.g. `LimitsConfig`) is not a key of the table: it is that
    section of `core` (the same file; None: the defaults), so each value has one home."""
    if not isinstance(values, dict):
        raise ConfigError(f"[{prefix}] must be a table, got {values!r}")
    hints = typing.get_type_hints(cls)
    shared = core_sections()
    fields = [f.name for f in dataclasses.fields(cls)  # type: ignore[arg-type]
              if hints[f.name] not in shared]
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ConfigError(f"unknown key(s) {unknown} in [{prefix}]; expected one of {fields}")
    kwargs = {k: _coerce(v, hints[k], f"{prefix}.{k}") for k, v in values.items()}
    kwargs |= {f.name: getattr(core or Config(), shared[hints[f.name]])
               for f in dataclasses.fields(cls)  # type: ignore[arg-type]
               if hints[f.name] in shared}
    return cls(**kwargs)


def core_sections() -> dict[Any, str]:
    """Core section dataclass → its name (a field of `Config`): a field of another section
    typed as one is that section of the same file, not a key (see `build_section`)."""
    hints = typing.get_type_hints(Config)
    return {hints[name]: name for name in SECTIONS if name in hints}


def _coerce(value: Any, hint: Any, key: str) -> Any:
    """Check `value` against the annotation `hint`; ints are accepted for floats."""
    origin = typing.get_origin(hint)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return build_section(hint, value, key)
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, list):
            raise ConfigError(f"{key} must be a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{key} must have {len(args)} entries, got {len(value)}: {value!r}")
        pairs = enumerate(zip(value, args, strict=True))
        return tuple(_coerce(v, a, f"{key}[{i}]") for i, (v, a) in pairs)
    if origin in (typing.Union, types.UnionType):
        errors = []
        for arg in typing.get_args(hint):
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, key)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError("; ".join(errors))
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{key} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{key} must be finite, got {value!r}")
        return float(value)
    if hint is int and (isinstance(value, bool) or not isinstance(value, int)):
        raise ConfigError(f"{key} must be an integer, got {value!r}")
    if hint in (str, bool) and not isinstance(value, hint):
        raise ConfigError(f"{key} must be a {hint.__name__}, got {value!r}")
    return value
