"""drake-baxter: haptic teleoperation of a dual 7-DOF Baxter, as a Drake diagram."""

__version__ = "0.1.0"
