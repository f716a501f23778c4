"""mobile-arm: configuration-aware safe control for a mobile robotic arm with CBFs."""

from mobile_arm.config import Config, ConfigError
from mobile_arm.mecanum import MecanumKinematics

__all__ = ["Config", "ConfigError", "MecanumKinematics"]
