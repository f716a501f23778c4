"""Firmware simulators that speak the devices' bytes on a pseudo-terminal."""
