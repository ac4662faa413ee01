"""The teleoperation loop's LeafSystems, one per module."""
