"""The application's exception hierarchy.

Every error a user can cause carries enough to be printed as one line that names what was wrong
(the option, the config key and file, the command) and what is allowed. The CLI turns these into
exit code 2 without a traceback.
"""


class RaptorError(Exception):
    """Base of every error Raptor raises on purpose."""


class UsageError(RaptorError):
    """A command-line option has a value outside what is allowed (exit code 2)."""

    def __init__(self, option: str, message: str) -> None:
        super().__init__(f"{option}: {message}")
        self.option = option


class ConfigError(RaptorError):
    """A configuration file is wrong; names the file and the key (exit code 2)."""

    def __init__(self, path: str, key: str, message: str) -> None:
        super().__init__(f"{path}: {key}: {message}")
        self.path = path
        self.key = key


class PlanError(RaptorError):
    """A plan file or plan request cannot be executed (bad schema, does not fit the bed)."""
