"""One exception root for the project, so callers can catch everything we raise."""


class DrakeBaxterError(Exception):
    """Root of every error raised by drake_baxter."""


class ConfigurationError(DrakeBaxterError, ValueError):
    """A parameter, rate, frame, joint or scenario field is invalid."""


class CommandError(DrakeBaxterError, ValueError):
    """A command (twist, pose, joint vector) is not finite or not well formed."""
