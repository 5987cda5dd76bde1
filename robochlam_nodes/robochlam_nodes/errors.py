"""The root of robochlam's typed errors; each subpackage derives its own from it."""


class RobochlamError(Exception):
    """An error with a message fit for the user; the CLI prints it as ``ERROR: ...``."""
