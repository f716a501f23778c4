"""mobile-arm: configuration-aware safe control for a mobile robotic arm with CBFs.

The public names load lazily (on first use), so that importing a subpackage such as
`mobile_arm.cli` does not import Pinocchio, coal or the QP solvers.

Layers, one package each, each importing only those below it (`tests/base/test_layers.py`):
`model` < `geometry` < `safety` < `planning` < `recording` < `runtime` < `sim` < `cli`, on the
base modules `config`, `errors`, `signals`. The flat module names of earlier releases
(`mobile_arm.cbf`, `mobile_arm.regions`, ...) still import, as the same module objects as
their new homes (`MOVED`).
"""

from __future__ import annotations

import os
import signal
import sys


def _interrupted_at_start_up(signum: int, frame: object) -> None:
    sys.stderr.write("mobile-arm: interrupted during start-up\n")
    raise SystemExit(128 + signum)


# The `mobile-arm` command: a Ctrl-C before its main() installs the command's own signal
# handling (while Python imports it) is one line and exit 130, never a traceback. A process
# multiprocessing spawned from it (the perception worker, which imports the command's script
# again and never runs main()) ignores SIGINT: the terminal's Ctrl-C reaches the whole process
# group, and the command, which owns the run, says what happened and ends its workers.
if (os.path.basename(sys.argv[0] if sys.argv else "") == "mobile-arm"
        and signal.getsignal(signal.SIGINT) is signal.default_int_handler):
    signal.signal(signal.SIGINT, signal.SIG_IGN if "--multiprocessing-fork" in sys.orig_argv
                  else _interrupted_at_start_up)

import importlib  # noqa: E402
import importlib.machinery  # noqa: E402
import types  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from typing import TYPE_CHECKING, Any, cast  # noqa: E402

#: Public name → the module that defines it.
_HOMES = {
    "Config": "mobile_arm.config",
    "ConfigError": "mobile_arm.config",
    "Ellipsoid": "mobile_arm.safety.safe_sets",
    "FilterResult": "mobile_arm.safety.cbf",
    "MecanumKinematics": "mobile_arm.model.mecanum",
    "MobileArm": "mobile_arm.model.robot",
    "Polytope": "mobile_arm.safety.safe_sets",
    "SafetyFilter": "mobile_arm.safety.cbf",
    "Status": "mobile_arm.safety.cbf",
}

__all__ = [
    "Config",
    "ConfigError",
    "Ellipsoid",
    "FilterResult",
    "MecanumKinematics",
    "MobileArm",
    "Polytope",
    "SafetyFilter",
    "Status",
]

#: Module names of earlier releases → their home now.
MOVED = {
    f"mobile_arm.{old}": f"mobile_arm.{new}" for old, new in {
        "dh": "model.dh", "urdf": "model.urdf", "robot": "model.robot",
        "mecanum": "model.mecanum", "rod": "model.rod", "box": "geometry.box",
        "safe_sets": "safety.safe_sets", "qp": "safety.qp", "cbf": "safety.cbf",
        "scene": "planning.scene", "regions": "planning.regions", "planner": "planning.planner",
        "workspace": "planning.workspace", "goal_region": "planning.goal_region",
        "camera": "planning.camera", "grasp": "planning.grasp", "rerun_log": "recording.rerun_log",
        "inspect": "recording.inspect", "live": "recording.live",
        "grasp_task": "sim.grasp_task", "runtime.world": "sim.world",
    }.items()
}


class _Moved:
    """Imports an old module name as its new home's module object (a meta path finder and
    its loader; no `importlib.abc` base, whose import costs more than the whole package)."""

    def find_spec(self, name: str, path: Sequence[str] | None = None,
                  target: types.ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        loader = cast("importlib.abc.Loader", self)  # a loader by its methods
        return importlib.machinery.ModuleSpec(name, loader) if name in MOVED else None

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> types.ModuleType:
        module = importlib.import_module(MOVED[spec.name])
        spec.loader_state = module.__spec__  # the import machinery sets the alias's spec on it
        return module

    def exec_module(self, module: types.ModuleType) -> None:
        alias = module.__spec__
        assert alias is not None
        module.__spec__ = alias.loader_state  # its own spec back


if not any(isinstance(f, _Moved) for f in sys.meta_path):
    sys.meta_path.append(_Moved())

if TYPE_CHECKING:
    import importlib.abc

    from mobile_arm.config import Config, ConfigError
    from mobile_arm.model.mecanum import MecanumKinematics
    from mobile_arm.model.robot import MobileArm
    from mobile_arm.safety.cbf import FilterResult, SafetyFilter, Status
    from mobile_arm.safety.safe_sets import Ellipsoid, Polytope


def __getattr__(name: str) -> Any:
    """Import a public name's module on first access (PEP 562)."""
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'mobile_arm' has no attribute {name!r}")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
