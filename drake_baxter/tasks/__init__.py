"""The chapter 6 tasks: plans for the simulated operator, success detectors, the catalogue."""
