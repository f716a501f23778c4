"""mobile-arm: configuration-aware safe control for a mobile robotic arm with CBFs."""

from mobile_arm.cbf import FilterResult, SafetyFilter, Status
from mobile_arm.config import Config, ConfigError
from mobile_arm.mecanum import MecanumKinematics
from mobile_arm.robot import MobileArm
from mobile_arm.safe_sets import Ellipsoid, Polytope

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
