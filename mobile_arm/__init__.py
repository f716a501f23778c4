"""mobile-arm: configuration-aware safe control for a mobile robotic arm with CBFs.

The public names load lazily (on first use), so that importing a subpackage such as
`mobile_arm.cli` does not import Pinocchio, coal or the QP solvers.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: Public name → the module that defines it.
_HOMES = {
    "Config": "mobile_arm.config",
    "ConfigError": "mobile_arm.config",
    "Ellipsoid": "mobile_arm.safe_sets",
    "FilterResult": "mobile_arm.cbf",
    "MecanumKinematics": "mobile_arm.mecanum",
    "MobileArm": "mobile_arm.robot",
    "Polytope": "mobile_arm.safe_sets",
    "SafetyFilter": "mobile_arm.cbf",
    "Status": "mobile_arm.cbf",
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

if TYPE_CHECKING:
    from mobile_arm.cbf import FilterResult, SafetyFilter, Status
    from mobile_arm.config import Config, ConfigError
    from mobile_arm.mecanum import MecanumKinematics
    from mobile_arm.robot import MobileArm
    from mobile_arm.safe_sets import Ellipsoid, Polytope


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
