"""Serial drivers for the Mirobot arm and the Mecanum base, and their firmware simulators."""
